//! Random scenario mutations through the binary (issue 9): parse + design + a short run.
//!
//! Each case takes a shipped scenario and applies one to three random edits: a number replaced
//! by an extreme or degenerate value, a line deleted or duplicated, an array entry dropped. The
//! case then runs `dsmpc run FILE --runs 2 --steps 6`. Whatever the input, the command must end
//! with exit status 0 (ran), 1 (failed at run time) or 2 (the input was refused), never a panic,
//! an abort or a hang; and when it ran, every number in summary.json is finite or the
//! controller flags why it is not (`diverged_runs`, `values_not_summed`, `non_finite_states`).
//!
//! The draws are seeded per case (ChaCha8 on stream = case), so a failure names the case and
//! prints the exact scenario text to replay.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use common::mutation::mutate;

/// Cases per shipped scenario. Each is one process (a design of four controllers and a run of
/// 2 × 6 steps); most end in milliseconds.
const CASES: u64 = 150;
/// A case that takes longer than this is a failure (the hostile tester's "unbounded time").
const CASE_TIMEOUT: Duration = Duration::from_secs(120);

/// Every number of a controller's summary is finite, or the controller says why not.
fn check_summary(dir: &Path) -> Result<(), String> {
    let text = std::fs::read_to_string(dir.join("summary.json")).map_err(|e| e.to_string())?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let controllers = v["controllers"].as_object().ok_or("no controllers")?;
    for (name, c) in controllers {
        let flagged = ["diverged_runs", "values_not_summed", "non_finite_states"]
            .iter()
            .any(|k| c[*k].as_u64().unwrap_or(0) > 0);
        let mut nulls = Vec::new();
        walk(c, name, &mut nulls);
        // No persistent disturbance leaves no tail for the offset: the one null that needs
        // no divergence to explain it.
        nulls.retain(|p| !(p.ends_with(".mean_output_offset") && c["tail_steps"] == 0));
        // A step at which every realization fell back has no nominal plan to average: its
        // count says so.
        let no_plan = c["nominal_count"]
            .as_array()
            .is_some_and(|a| a.iter().any(|n| n == 0));
        nulls.retain(|p| !(p.ends_with(".mean_nominal_state") && no_plan));
        if !nulls.is_empty() && !flagged {
            return Err(format!("{name}: {nulls:?} are null but nothing is flagged"));
        }
    }
    Ok(())
}

fn walk(v: &serde_json::Value, path: &str, nulls: &mut Vec<String>) {
    match v {
        serde_json::Value::Null => nulls.push(path.to_string()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, path, nulls)),
        serde_json::Value::Object(o) => o
            .iter()
            .for_each(|(k, x)| walk(x, &format!("{path}.{k}"), nulls)),
        _ => {}
    }
}

fn mutation_cases(base_name: &str, stream_offset: u64) {
    let base_path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(base_name);
    let base = std::fs::read_to_string(&base_path).unwrap();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("mutation_{base_name}"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut codes = [0usize; 3];
    for case in 0..CASES {
        let mut rng = ChaCha8Rng::seed_from_u64(20261216);
        rng.set_stream(stream_offset + case);
        let mut text = base.clone();
        for _ in 0..rng.random_range(1..=3) {
            text = mutate(&text, &mut rng);
        }
        let file = dir.join(format!("case{case}.toml"));
        std::fs::write(&file, &text).unwrap();
        let out = dir.join(format!("out{case}"));
        let _ = std::fs::remove_dir_all(&out);
        let args = [
            "run",
            file.to_str().unwrap(),
            "--runs",
            "2",
            "--steps",
            "6",
            "--out",
            out.to_str().unwrap(),
        ];
        let replay = format!("case {case} of {base_name}; scenario:\n{text}");
        let args: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
        let Some((code, stderr)) = common::dsmpc_within(&args, CASE_TIMEOUT) else {
            panic!("did not finish within {CASE_TIMEOUT:?}: {replay}");
        };
        assert!(
            !stderr.contains("panicked") && matches!(code, Some(0..=2)),
            "exit {code:?}, stderr {stderr}\n{replay}"
        );
        let code = code.unwrap() as usize;
        codes[code] += 1;
        if code == 0 {
            if let Err(e) = check_summary(&out) {
                panic!("{e}\n{replay}");
            }
        } else {
            // A refusal or failure says what went wrong.
            assert!(
                stderr.contains("error:"),
                "exit {code} without a message\n{replay}"
            );
            if std::env::var_os("DSMPC_MUTATION_LOG").is_some() {
                eprintln!("case {case}: {}", stderr.trim());
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    // The mutations must exercise both sides: some scenarios still run, some are refused.
    assert!(
        codes[0] > 0 && codes[2] > 0,
        "{base_name}: exit codes {codes:?}"
    );
    eprintln!("{base_name}: {CASES} mutations, exit 0/1/2 = {codes:?}");
}

#[test]
fn mutated_dcdc_scenarios_end_cleanly() {
    mutation_cases("dcdc.toml", 0);
}

#[test]
fn mutated_small_d_scenarios_end_cleanly() {
    mutation_cases("dcdc_small_d.toml", 1000);
}
