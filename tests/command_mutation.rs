//! The mutation property test of `tests/scenario_mutation.rs` extended to the newer commands
//! (issue 24): `simulate` on mutated scenarios, `identify` on mutated CSV data, and `merge` on
//! mutated shards (accumulators.json, trajectories.csv, figures.json). Whatever the input,
//! each case ends within its time bound with exit 0, 1 or 2, never a panic, and a refusal says
//! what went wrong. A merge of mutated shards either refuses (2) or reproduces the unsplit
//! study exactly: no silently mixed output. Seeded per case (ChaCha8, stream = case); a
//! failure prints the case to replay.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use common::mutation::mutate;

/// Cases per command.
const CASES: u64 = 60;
/// A case that takes longer than this is a failure (an unbounded read or a hang).
const CASE_TIMEOUT: Duration = Duration::from_secs(60);

fn scratch(tag: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("command_mutation_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn rng(case: u64, offset: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(20261222);
    r.set_stream(offset + case);
    r
}

/// Runs the binary with `args` within the bound and checks the exit; returns the code.
fn run_case(args: &[&str], replay: &dyn Fn() -> String) -> i32 {
    let os: Vec<&std::ffi::OsStr> = args.iter().map(std::ffi::OsStr::new).collect();
    let Some((code, stderr)) = common::dsmpc_within(&os, CASE_TIMEOUT) else {
        panic!("did not finish within {CASE_TIMEOUT:?}: {}", replay());
    };
    assert!(
        !stderr.contains("panicked") && matches!(code, Some(0..=2)),
        "exit {code:?}, stderr {stderr}\n{}",
        replay()
    );
    let code = code.unwrap();
    if code != 0 {
        assert!(
            stderr.contains("error:"),
            "exit {code} without a message\n{}",
            replay()
        );
    }
    code
}

#[test]
fn simulate_on_mutated_scenarios_ends_cleanly() {
    let dir = scratch("simulate");
    let base = dsmpc::scenario::DEFAULT_SCENARIO;
    let mut codes = [0usize; 3];
    for case in 0..CASES {
        let mut r = rng(case, 0);
        let mut text = base.to_string();
        for _ in 0..r.random_range(1..=3) {
            text = mutate(&text, &mut r);
        }
        let file = dir.join(format!("case{case}.toml"));
        std::fs::write(&file, &text).unwrap();
        let out = dir.join(format!("case{case}.csv"));
        let closed = if r.random_bool(0.5) {
            "--closed-loop"
        } else {
            "--hold=1"
        };
        let code = run_case(
            &[
                "simulate",
                file.to_str().unwrap(),
                closed,
                "--steps",
                "20",
                "--runs",
                "3",
                "--out",
                out.to_str().unwrap(),
                "--force",
            ],
            &|| format!("simulate case {case} ({closed}); scenario:\n{text}"),
        );
        if code == 0 {
            // What was written reads back as identification data of the model.
            let data = std::fs::read_to_string(&out).unwrap();
            assert!(
                data.starts_with("run,step,x1"),
                "case {case}: {}",
                &data[..data.len().min(80)]
            );
        }
        codes[code as usize] += 1;
    }
    assert!(codes[0] > 0 && codes[2] > 0, "exit codes {codes:?}");
    eprintln!("simulate: {CASES} mutations, exit 0/1/2 = {codes:?}");
}

#[test]
fn identify_on_mutated_data_ends_cleanly() {
    let dir = scratch("identify");
    let data = dir.join("data.csv");
    let o = common::dsmpc(&[
        "simulate",
        "--out",
        data.to_str().unwrap(),
        "--steps",
        "40",
        "--runs",
        "8",
    ]);
    assert!(o.status.success());
    let base = std::fs::read_to_string(&data).unwrap();
    let mut codes = [0usize; 3];
    for case in 0..CASES {
        let mut r = rng(case, 1000);
        let mut text = base.clone();
        for _ in 0..r.random_range(1..=3) {
            text = if r.random_bool(0.15) {
                // A header edit: a column renamed, dropped or repeated.
                let (head, rest) = text.split_once('\n').unwrap_or((&text, ""));
                let mut cols: Vec<String> = head.split(',').map(String::from).collect();
                let k = r.random_range(0..cols.len());
                match r.random_range(0..3) {
                    0 => {
                        cols[k] =
                            ["x9", "u0", "", "run", "k", "\u{feff}x1"][r.random_range(0..6)].into()
                    }
                    1 => {
                        cols.remove(k);
                    }
                    _ => cols.push(cols[k].clone()),
                }
                format!("{}\n{rest}", cols.join(","))
            } else {
                mutate(&text, &mut r)
            };
        }
        let file = dir.join(format!("case{case}.csv"));
        std::fs::write(&file, &text).unwrap();
        let out = dir.join(format!("case{case}.toml"));
        let code = run_case(
            &[
                "identify",
                file.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--force",
            ],
            &|| {
                format!(
                    "identify case {case}; data:\n{}",
                    &text[..text.len().min(4000)]
                )
            },
        );
        if code == 0 {
            // The fragment is valid TOML.
            let frag = std::fs::read_to_string(&out).unwrap();
            assert!(
                frag.parse::<toml::Table>().is_ok(),
                "case {case}: an invalid fragment\n{frag}"
            );
        }
        codes[code as usize] += 1;
    }
    assert!(codes[0] > 0 && codes[2] > 0, "exit codes {codes:?}");
    eprintln!("identify: {CASES} mutations, exit 0/1/2 = {codes:?}");
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_default()
}

#[test]
fn merge_of_mutated_shards_refuses_or_reproduces() {
    let dir = scratch("merge");
    let study = [
        "--runs",
        "6",
        "--steps",
        "12",
        "--quiet",
        "--controller",
        "dsrmpc",
        "--controller",
        "nominal",
    ];
    let whole = dir.join("whole");
    let o = common::dsmpc(&[&["run", "--out", whole.to_str().unwrap()], &study[..]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let shards: Vec<PathBuf> = (0..2).map(|i| dir.join(format!("shard{i}"))).collect();
    for (i, s) in shards.iter().enumerate() {
        let shard = format!("{i}/2");
        let o = common::dsmpc(
            &[
                &["run", "--out", s.to_str().unwrap(), "--shard", &shard],
                &study[..],
            ]
            .concat(),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let files = [
        "accumulators.json",
        "trajectories.csv",
        "figures.json",
        "summary.json",
    ];
    let mut codes = [0usize; 3];
    for case in 0..CASES {
        let mut r = rng(case, 2000);
        // Fresh copies of the shards, one file of one shard mutated.
        let copies: Vec<PathBuf> = (0..2)
            .map(|i| dir.join(format!("case{case}_shard{i}")))
            .collect();
        for (s, c) in shards.iter().zip(&copies) {
            let _ = std::fs::remove_dir_all(c);
            std::fs::create_dir_all(c).unwrap();
            for f in files {
                std::fs::copy(s.join(f), c.join(f)).unwrap();
            }
        }
        let target = copies[r.random_range(0..2)].join(files[r.random_range(0..files.len())]);
        let original = String::from_utf8(read(&target)).unwrap();
        let mut text = original.clone();
        for _ in 0..r.random_range(1..=2) {
            text = mutate(&text, &mut r);
        }
        std::fs::write(&target, &text).unwrap();
        let out = dir.join(format!("case{case}_out"));
        let _ = std::fs::remove_dir_all(&out);
        let replay = || format!("merge case {case}: {} mutated", target.display());
        let code = run_case(
            &[
                "merge",
                copies[0].to_str().unwrap(),
                copies[1].to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ],
            &replay,
        );
        // accumulators.json is the shard's record (the source of the statistics, nothing to
        // check it against); trajectories.csv and figures.json are checked against it: a
        // merge that accepts a mutated one reproduces the unsplit study's file (a mutation
        // that keeps the bytes' meaning cannot pass the checksum), never a mix.
        let checked = target.ends_with("trajectories.csv") || target.ends_with("figures.json");
        if code == 0 && checked {
            for f in ["trajectories.csv", "fig1.svg"] {
                assert!(
                    read(&out.join(f)) == read(&whole.join(f)),
                    "{f} differs\n{}",
                    replay()
                );
            }
        }
        codes[code as usize] += 1;
        for c in &copies {
            let _ = std::fs::remove_dir_all(c);
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(codes[2] > 0, "exit codes {codes:?}");
    eprintln!("merge: {CASES} mutations, exit 0/1/2 = {codes:?}");
}
