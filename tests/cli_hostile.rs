//! Hostile inputs through the binary (issue 9): each case is an exact input that once panicked,
//! aborted or printed a silently wrong number.

mod common;

use std::io::Read;
use std::process::{Command, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dsmpc"))
}

/// `dsmpc design --json | head -c 10`: a reader that closes the pipe early ends the command
/// quietly (141 = 128 + SIGPIPE, or 0 if everything fitted into the pipe), never a panic.
#[test]
fn closed_stdout_is_not_a_panic() {
    for args in [&["design", "--json"][..], &["design"][..]] {
        let mut child = bin()
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = [0u8; 10];
        child.stdout.take().unwrap().read_exact(&mut first).unwrap();
        // The read end is dropped here: later writes see EPIPE.
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        let code = out.status.code();
        assert!(
            matches!(code, Some(0) | Some(141)),
            "{args:?}: {code:?} {stderr}"
        );
    }
}

fn run_code(args: &[&str]) -> (Option<i32>, String) {
    let out = bin().args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Every count argument is bounded where it is parsed, with the bound in the message (these
/// once overflowed, aborted allocating terabytes, or ran without end).
#[test]
fn count_arguments_are_bounded_where_parsed() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hostile_counts");
    let out = dir.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (
            &["run", "--shard", "0/18446744073709551615", "--out", out],
            "--shard",
        ),
        (
            &["run", "--shard", "0/1000000000000", "--out", out],
            "--shard",
        ),
        (
            &["run", "--runs", "2", "--shard", "2/3", "--out", out],
            "would be empty",
        ),
        (
            &["run", "--runs", "18446744073709551615", "--out", out],
            "at most 100000000",
        ),
        (
            &["run", "--steps", "100000000000", "--out", out],
            "at most 10000000",
        ),
        (&["verify", "--runs", "1000000000000"], "at most 100000000"),
        (&["verify", "--runs", "0"], "at least 1"),
        // 1 realization cannot fail the chance-constraint check, whatever happens.
        (&["verify", "--runs", "1"], "use at least 6"),
        (&["bench", "--repeats", "1000000000"], "from 1 to 10000"),
        (
            &["bench", "--repeats", "18446744073709551615"],
            "from 1 to 10000",
        ),
        (&["bench", "--runs", "0"], "from 1 to 10000"),
    ];
    for (args, needle) in cases {
        let (code, stderr) = run_code(args);
        assert_eq!(code, Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    assert!(!dir.join("summary.json").exists());
}

fn dcdc_with_plant_a(a: &str) -> String {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc.toml"))
        .unwrap();
    let mut out = String::new();
    let mut in_plant = false;
    for line in text.lines() {
        if line.starts_with('[') {
            in_plant = line.starts_with("[plant]");
        }
        if in_plant && line.starts_with("A = ") {
            out.push_str(&format!("A = {a}\n"));
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// `dsmpc run TOML --steps S --runs R --out OUT --controller dsrmpc`.
fn run_dsrmpc(
    toml: &std::path::Path,
    steps: &str,
    runs: &str,
    out: &std::path::Path,
) -> (Option<i32>, String) {
    run_code(&[
        "run",
        toml.to_str().unwrap(),
        "--steps",
        steps,
        "--runs",
        runs,
        "--out",
        out.to_str().unwrap(),
        "--controller",
        "dsrmpc",
        // These tests rerun into the same directories; the refusal has its own test.
        "--force",
    ])
}

/// `dsmpc merge DIRS --out OUT`.
fn merge(dirs: &[&str], out: &str) -> (Option<i32>, String) {
    let mut args = vec!["merge"];
    args.extend_from_slice(dirs);
    args.extend_from_slice(&["--out", out, "--force"]);
    run_code(&args)
}

fn summary_of(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// A diverging plant: the exact sums hold every finite value (a mean cost of 1e22 is a number,
/// not NaN), values they cannot hold (non-finite) make the means NaN (`null`) and are counted,
/// NaN states count as violations, the divergence is reported per controller, and the study
/// still ends with a complete summary (no figures, said on stderr).
#[test]
fn diverging_closed_loops_are_counted_not_dropped() {
    let tmp = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    // A = 1.5 I, 58 steps: states reach ~1e10, costs ~1e21. The sums' old limit of 1e20 made
    // this mean NaN; the sums are exact at any magnitude, and a state of 1e10 is not yet
    // "diverged" (1e20 times the scale the constraints give it, issue 24, #7).
    let f = tmp.join("hostile_a15.toml");
    std::fs::write(&f, dcdc_with_plant_a("[[1.5, 0.0], [0.0, 1.5]]")).unwrap();
    let out = tmp.join("hostile_a15_out");
    let (code, stderr) = run_dsrmpc(&f, "58", "6", &out);
    assert_eq!(code, Some(0), "{stderr}");
    let v = summary_of(&out);
    let c = &v["controllers"]["dsrmpc"];
    let cost = c["mean_cost"].as_f64().expect("a finite mean cost");
    assert!(cost > 1e20 && cost.is_finite(), "{cost:e}");
    assert_eq!(c["values_not_summed"].as_u64(), Some(0));
    assert_eq!(c["diverged_runs"].as_u64(), Some(0));

    // A = 3 I, 1000 steps: states overflow to inf and NaN from step ~650 on; every step still
    // counts as violated, and every realization as diverged.
    let f3 = tmp.join("hostile_a3.toml");
    std::fs::write(&f3, dcdc_with_plant_a("[[3.0, 0.0], [0.0, 3.0]]")).unwrap();
    let out3 = tmp.join("hostile_a3_out");
    // Stale figures of an earlier run must not survive.
    std::fs::create_dir_all(&out3).unwrap();
    std::fs::write(out3.join("fig1.svg"), "stale").unwrap();
    let (code, stderr) = run_dsrmpc(&f3, "1000", "4", &out3);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stderr.contains("no figures written"), "{stderr}");
    assert!(!out3.join("fig1.svg").exists());
    let v = summary_of(&out3);
    let c = &v["controllers"]["dsrmpc"];
    assert_eq!(c["diverged_runs"].as_u64(), Some(4));
    assert!(c["non_finite_states"].as_u64().unwrap() > 0);
    let rates = c["violation_rate_any"].as_array().unwrap();
    assert!(
        rates[1..].iter().all(|r| r.as_f64() == Some(1.0)),
        "{rates:?}"
    );
}

/// `merge` refuses (exit 2, naming the difference) shards of different scenarios or settings,
/// tampered accumulators, and an output directory that is one of the shards.
#[test]
fn merge_refuses_what_does_not_form_one_study() {
    let tmp = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hostile_merge");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).unwrap();
    let shard = |name: &str, extra: &[&str], i: usize| -> std::path::PathBuf {
        let d = tmp.join(name);
        let mut args = vec![
            "run",
            "--runs",
            "4",
            "--steps",
            "6",
            "--controller",
            "nominal",
        ];
        let s = format!("{i}/2");
        args.extend_from_slice(&["--shard", &s, "--quiet", "--out", d.to_str().unwrap()]);
        args.extend_from_slice(extra);
        let (code, stderr) = run_code(&args);
        assert_eq!(code, Some(0), "{stderr}");
        d
    };
    let a = shard("a", &[], 0);
    let b = shard("b", &[], 1);
    let merged = tmp.join("m");
    let (code, stderr) = merge(
        &[a.to_str().unwrap(), b.to_str().unwrap()],
        merged.to_str().unwrap(),
    );
    assert_eq!(code, Some(0), "{stderr}");

    // Same name, runs, steps, seed; another x0: a different study.
    let scen = tmp.join("other_x0.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc.toml"))
        .unwrap()
        .replace("x0 = [2.5, 2.8]", "x0 = [2.4, 2.8]");
    std::fs::write(&scen, text).unwrap();
    let other = tmp.join("c");
    let args = [
        "run",
        scen.to_str().unwrap(),
        "--runs",
        "4",
        "--steps",
        "6",
        "--controller",
        "nominal",
        "--shard",
        "1/2",
        "--quiet",
        "--out",
        other.to_str().unwrap(),
    ];
    let (code, stderr) = run_code(&args);
    assert_eq!(code, Some(0), "{stderr}");
    let (code, stderr) = merge(
        &[a.to_str().unwrap(), other.to_str().unwrap()],
        tmp.join("m2").to_str().unwrap(),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("fingerprint"), "{stderr}");

    // Tampered accumulators: an impossible realization count, a truncated array.
    let acc = std::fs::read_to_string(b.join("accumulators.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&acc).unwrap();
    v["controllers"]["nominal"]["runs"] = serde_json::json!(u64::MAX);
    let bad = tmp.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("accumulators.json"), v.to_string()).unwrap();
    let (code, stderr) = merge(
        &[a.to_str().unwrap(), bad.to_str().unwrap()],
        tmp.join("m3").to_str().unwrap(),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("realizations"), "{stderr}");
    let mut v: serde_json::Value = serde_json::from_str(&acc).unwrap();
    v["controllers"]["nominal"]["violations_any"]
        .as_array_mut()
        .unwrap()
        .pop();
    std::fs::write(bad.join("accumulators.json"), v.to_string()).unwrap();
    let (code, stderr) = merge(
        &[a.to_str().unwrap(), bad.to_str().unwrap()],
        tmp.join("m4").to_str().unwrap(),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("violations_any"), "{stderr}");
    let mut v: serde_json::Value = serde_json::from_str(&acc).unwrap();
    v["shard"] = serde_json::json!([1, u64::MAX]);
    std::fs::write(bad.join("accumulators.json"), v.to_string()).unwrap();
    let (code, stderr) = merge(&[bad.to_str().unwrap()], tmp.join("m5").to_str().unwrap());
    assert_eq!(code, Some(2), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");

    // The output may not be one of the inputs.
    let before = std::fs::read_to_string(a.join("accumulators.json")).unwrap();
    let (code, stderr) = merge(
        &[a.to_str().unwrap(), b.to_str().unwrap()],
        a.to_str().unwrap(),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(a.join("accumulators.json")).unwrap(),
        before
    );
}

/// Only regular scenario files of at most 16 MiB are read: `/dev/zero` once grew to 2 GB in a
/// second, a FIFO without writer blocked forever.
#[test]
fn scenario_files_are_regular_and_bounded() {
    let tmp = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let (code, stderr) = run_code(&["design", "/dev/zero"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("not a regular file"), "{stderr}");
    let big = tmp.join("hostile_big.toml");
    std::fs::write(&big, vec![b'#'; (16 << 20) + 1]).unwrap();
    let (code, stderr) = run_code(&["design", big.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("at most 16777216"), "{stderr}");
    let _ = std::fs::remove_file(&big);
    let dir = tmp.join("hostile_dir.toml");
    std::fs::create_dir_all(&dir).unwrap();
    let (code, stderr) = run_code(&["design", dir.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{stderr}");
}

/// A scenario name with control characters (\u0000, ESC) once reached the SVG figures (made
/// well-formed there); since issue 24 #5 it is refused at load, before any figure is drawn.
#[test]
fn control_characters_do_not_break_the_figures() {
    let tmp = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc.toml"))
        .unwrap()
        .replace("name = \"dcdc\"", "name = \"dc\\u0000dc\\u001b\"");
    let f = tmp.join("hostile_nul.toml");
    std::fs::write(&f, text).unwrap();
    let out = tmp.join("hostile_nul_out");
    let _ = std::fs::remove_dir_all(&out);
    let (code, stderr) = run_code(&[
        "run",
        f.to_str().unwrap(),
        "--runs",
        "3",
        "--steps",
        "5",
        "--quiet",
        "--force",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("U+0000"), "{stderr}");
    assert!(
        !stderr.contains('\u{1b}') && !stderr.contains('\0'),
        "{stderr}"
    );
    assert!(!out.join("fig1.svg").exists());
}

/// Two commands cannot write into one output directory at once (they once left one study's
/// summary with the other's figures and a CSV of NUL bytes), and an output path that is a file
/// fails before the study, not after it.
#[test]
fn output_directory_is_locked_and_checked_first() {
    let tmp = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let out = tmp.join("hostile_lock_out");
    let _ = std::fs::remove_dir_all(&out);
    let mut first = bin()
        .args([
            "run",
            "--runs",
            "40000",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the first run holds the lock.
    let lock = out.join(".dsmpc.lock");
    let t0 = std::time::Instant::now();
    while !lock.exists() && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let (code, stderr) = run_code(&[
        "run",
        "--runs",
        "4",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let first_status = first.wait().unwrap();
    assert!(first_status.success());
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("in use by another dsmpc command"),
        "{stderr}"
    );
    // The first run's files are its own: 40000 realizations in the summary.
    let v = summary_of(&out);
    assert_eq!(v["runs"].as_u64(), Some(40000), "{v}");

    let file = tmp.join("hostile_out_is_a_file");
    std::fs::write(&file, "x").unwrap();
    // Checked before the designs: robust tube MPC named alone on DC-DC fails in its design,
    // so the error reported shows which check ran first.
    let (code, stderr) = run_code(&[
        "run",
        "--controller",
        "rtmpc",
        "--quiet",
        "--out",
        file.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("not a directory"), "{stderr}");
}

/// Writes `text` as `name.toml` and runs `dsmpc design` on it (extra arguments appended),
/// with a hang detector: a design that does not end within 120 s fails (it used to run
/// without end on some of these).
fn design_text(name: &str, text: &str, extra: &[&str]) -> (Option<i32>, String) {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hostile_scale");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, text).unwrap();
    let mut args: Vec<&std::ffi::OsStr> = vec!["design".as_ref(), file.as_os_str()];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    common::dsmpc_within(&args, std::time::Duration::from_secs(120))
        .unwrap_or_else(|| panic!("{name}: design did not end"))
}

/// (name, an edit of dcdc.toml, expected exit status, pieces the message must contain).
type ScaleCase<'a> = (&'a str, (&'a str, &'a str), i32, &'a [&'a str]);

/// No message prints a number as hundreds of digits.
fn assert_short_numbers(name: &str, msg: &str) {
    let longest = msg
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .map(str::len)
        .max()
        .unwrap_or(0);
    assert!(
        longest <= 24,
        "{name}: a number of {longest} characters in {msg}"
    );
}

/// Data of extreme scale gets a verdict that is right or a refusal that says what to
/// rescale, and every number in the message is short (issue 9, "wrong diagnoses from scale",
/// "messages without a key").
#[test]
fn scale_verdicts_and_messages() {
    let model_a = "A = [[0.98, 0.0075], [-0.143, 0.976]]";
    let cases: &[ScaleCase] = &[
        (
            "a_diag_1e9",
            (model_a, "A = [[1e9, 0.0], [0.0, 0.5]]"),
            2,
            &["model.A, model.B", "λ = 1e9", "rescale the states"],
        ),
        (
            "a_rank_1e8",
            (model_a, "A = [[0.98, 1e8], [0.0, 0.976]]"),
            2,
            &["model.C, model.D", "badly scaled rather than singular"],
        ),
        (
            // x2 <= 1e-308 leaves the origin no margin but steady states with x2 < -0.76 a
            // margin: the λ-scaled steady states are taken about one of them, and `design`
            // lists each controller as designed or not (here: OCP infeasible at x0), exit 0.
            "f_1e-308",
            ("f = 3.0", "f = 1e-308"),
            0,
            &[],
        ),
        (
            // Once "terminal set LP: b contains NaN or infinite entries".
            "f_1e308",
            ("f = 3.0", "f = 1e308"),
            2,
            &["constraints.state[1].f", "beyond 1e150"],
        ),
        (
            "kalman_extreme",
            (
                "estimator = { kind = \"kalman\" }",
                "estimator = { kind = \"kalman\", disturbance_variance = 1e300, measurement_variance = 1e-300 }",
            ),
            2,
            &["controller.estimator", "must lie in [1e-100, 1e100]"],
        ),
        (
            "samples_1",
            ("[controller]", "[controller]\ntightening = { samples = 1 }"),
            2,
            &[
                "controller.tightening.samples = 1 is too few",
                "at least 62 samples",
            ],
        ),
        (
            "no_input_table",
            (
                "[constraints.input]          # |u| <= 0.8, hard; epsilon is eps_u of (15)\nG = [[1.0], [-1.0]]\ng = [0.8, 0.8]\nepsilon = 0.2\n",
                "",
            ),
            2,
            &["constraints.input: missing field `input`"],
        ),
        (
            "g_row_1e308",
            ("G = [[1.0], [-1.0]]", "G = [[1.7976931348623157e308], [-1.0]]"),
            2,
            &["constraints.input.G row 1", "too large for the row to be normalized"],
        ),
        (
            "horizon_float_1e308",
            ("horizon = 5", "horizon = 1.7976931348623157e308"),
            2,
            &["controller.horizon", "`1.7976931348623157e308`"],
        ),
        (
            // D bounds of 1e19: the emptiness LP once read "relaxed by inf".
            "delta_a_1e19",
            (
                "delta_A = [[0.02, 0.0], [0.0, 0.02]]",
                "delta_A = [[0.02, 9223372036854775807], [0.0, 0.02]]",
            ),
            2,
            &["is empty after tightening", "cross by"],
        ),
    ];
    for (name, (from, to), code, pieces) in cases {
        let (got, err) = design_text(name, &common::dcdc_with(from, to), &[]);
        assert_eq!(got, Some(*code), "{name}: {err}");
        assert!(
            !err.contains("panicked") && !err.contains("LP solver"),
            "{name}: {err}"
        );
        for p in *pieces {
            assert!(err.contains(p), "{name}: expected {p:?} in {err}");
        }
        assert!(!err.contains("by inf"), "{name}: {err}");
        assert_short_numbers(name, &err);
    }
}

/// A polytope D given at the scale 1e-300 (H = 1e-300·[±I], h = 1e-301) is the box ±0.1: it
/// was called unbounded.
#[test]
fn polytope_of_tiny_scale_is_the_same_set() {
    let text = common::dcdc_with(
        "from_mismatch = { delta_A",
        "H = [[1e-300, 0.0], [-1e-300, 0.0], [0.0, 1e-300], [0.0, -1e-300]]\nh = [1e-301, 1e-301, 1e-301, 1e-301]\nunused = { delta_A",
    );
    // Drop the from_mismatch line's remainder: keep the file valid TOML.
    let text: String = text
        .lines()
        .filter(|l| !l.starts_with("unused = "))
        .map(|l| format!("{l}\n"))
        .collect();
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hostile_scale");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("d_tiny.toml");
    std::fs::write(&file, &text).unwrap();
    let out = bin()
        .args(["design", "--json", "--controller", "dsrmpc"])
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let text = v.to_string();
    // η_1^d = σ_D(h_j) = 0.1 for both unit rows.
    let eta_d1 = find_key(&v, "eta_d").expect("eta_d in the design JSON");
    let first = &eta_d1[1];
    for j in 0..2 {
        let e = first[j].as_f64().unwrap_or(f64::NAN);
        assert!((e - 0.1).abs() < 1e-9, "eta_d[1][{j}] = {e}: {text:.300}");
    }
}

fn find_key<'a>(v: &'a serde_json::Value, key: &str) -> Option<&'a serde_json::Value> {
    match v {
        serde_json::Value::Object(o) => o
            .get(key)
            .or_else(|| o.values().find_map(|x| find_key(x, key))),
        serde_json::Value::Array(a) => a.iter().find_map(|x| find_key(x, key)),
        _ => None,
    }
}

/// A state row dominated by one huge entry (x1 + 1e9 x2 <= 2, or 9.2e18) made the Gilbert–Tan
/// row generation re-add a row the LP left violated by its own tolerance, forever. Found by
/// tests/scenario_mutation.rs.
#[test]
fn row_generation_ends_on_badly_scaled_rows() {
    for (name, h) in [
        ("h_1e9", "h = [1.0, 1e9]"),
        ("h_9e18", "h = [1.0, 9223372036854775807]"),
    ] {
        let text = common::dcdc_with("h = [1.0, 0.0]", h);
        for c in ["nominal", "dsrmpc"] {
            let (code, err) = design_text(name, &text, &["--controller", c]);
            assert_eq!(code, Some(2), "{name} {c}: {err}");
            assert!(
                !err.contains("panicked") && !err.contains("LP solver"),
                "{err}"
            );
            assert_short_numbers(name, &err);
        }
    }
}

/// `--runs 1000000 --keep 1000000` advised lowering --runs; it is --keep that holds the
/// trajectories.
#[test]
fn keep_is_named_when_it_binds() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("hostile_keep");
    let (code, err) = run_code(&[
        "run",
        "--runs",
        "1000000",
        "--keep",
        "1000000",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("error: --keep:") && err.contains("lower --keep"),
        "{err}"
    );
}

/// `g = [1e-300, 0.8]` with robust tube MPC's `min_tightening` gain: the search drove K
/// towards the open loop and the E of that slow loop took 7 s before the design failed; a
/// tube that cannot fit is now a typed "not applicable" reason at once. Found by
/// tests/scenario_mutation.rs.
#[test]
fn tube_gain_that_cannot_fit_is_not_applicable() {
    let text = common::dcdc_with("g = [0.8, 0.8]", "g = [1e-300, 0.8]");
    let (code, err) = design_text("tube_g_1e-300", &text, &["--controller", "rtmpc"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("controller.rtmpc.feedback = \"min_tightening\": no stabilizing gain")
            && err.contains("not applicable"),
        "{err}"
    );
    assert_short_numbers("tube_g_1e-300", &err);
}

/// Issue 24 #5: a newline in the scenario name once injected a line into the fragment's
/// comments (an invalid fragment, exit 0), and BEL reached the terminal raw. The name is
/// refused with its key; a newline in the data path is escaped in the fragment's comment.
#[test]
fn control_characters_in_names_and_paths_stay_on_their_line() {
    let evil = common::dcdc_with(
        "name = \"dcdc\"",
        "name = \"evil\\nname = \\\"injected\\\"\"",
    );
    let p = common::write_temp("evil_name", &evil);
    let o = common::dsmpc(&["design", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("name: ") && err.contains("U+000A"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let bel = common::dcdc_with("name = \"dcdc\"", "name = \"ring\\u0007\"");
    let p = common::write_temp("bel_name", &bel);
    let o = common::dsmpc(&["design", p.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains('\u{7}') && err.contains("U+0007"), "{err}");
    // A data path with a newline and BEL: the fragment stays valid TOML, the path escaped.
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("evil\nname = 1\u{7}");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("data.csv");
    let frag = dir.join("frag.toml");
    let o = common::dsmpc(&[
        "simulate",
        "--out",
        data.to_str().unwrap(),
        "--steps",
        "40",
        "--runs",
        "4",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!String::from_utf8_lossy(&o.stderr).contains('\u{7}'));
    let o = common::dsmpc(&[
        "identify",
        data.to_str().unwrap(),
        "--out",
        frag.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains('\u{7}'), "{err}");
    let text = std::fs::read_to_string(&frag).unwrap();
    let parsed: toml::Value = toml::from_str(&text).expect("the fragment is valid TOML");
    assert!(parsed.get("name").is_none(), "a line was injected: {text}");
    assert!(text.contains("evil\\nname = 1\\u{7}"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Issue 24 #12: `identify /dev/zero` read until out of memory, `identify FIFO` blocked
/// forever, and a missing, non-UTF-8 or directory data file exited 1 where a bad scenario
/// exits 2. Every data file is now checked like a scenario file, before it is opened.
#[test]
fn data_files_are_regular_bounded_and_bad_ones_exit_2() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("bad_data_files");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("pipe.csv");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let latin1 = dir.join("latin1.csv");
    std::fs::write(&latin1, b"run,step,x1,x2,u1\n0,0,1,2,\xe9\n").unwrap();
    let missing = dir.join("missing.csv");
    let out = dir.join("frag.toml");
    for (data, needle) in [
        (std::path::PathBuf::from("/dev/zero"), "not a regular file"),
        (fifo.clone(), "not a regular file"),
        (dir.clone(), "a directory"),
        (missing, "No such file"),
        (latin1, "not UTF-8 text (line 2"),
    ] {
        let args: Vec<&std::ffi::OsStr> = vec![
            "identify".as_ref(),
            data.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
            "--force".as_ref(),
        ];
        let (code, err) = common::dsmpc_within(&args, std::time::Duration::from_secs(30))
            .unwrap_or_else(|| panic!("identify {} did not end", data.display()));
        assert_eq!(code, Some(2), "{}: {err}", data.display());
        assert!(err.contains(needle), "{}: {err}", data.display());
        assert!(!out.exists());
    }
}

/// Issue 24 #14: setpoints outside the constraints ran with exit 0 and only an offset as a
/// hint, and `[1e300]` was blamed on x0. Now a warning names the reachable range, and a
/// setpoint beyond any representable constraint is refused with its own key.
#[test]
fn setpoints_are_checked_against_the_admissible_steady_states() {
    for (v, code, needle) in [
        ("5.0", 0, "reach [-3] .. [3]"),
        ("-50.0", 0, "reach [-3] .. [3]"),
        (
            "1e300",
            2,
            "simulation.reference[0].value: 1e300 is beyond 1e150",
        ),
    ] {
        let text = common::dcdc_with(
            "reference = [{ from_step = 0, value = [0.0] }]",
            &format!("reference = [{{ from_step = 0, value = [{v}] }}]"),
        );
        let p = common::write_temp(&format!("setpoint_{}", v.replace(['.', '-'], "_")), &text);
        let o = common::dsmpc(&["design", p.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{v}: {err}");
        assert!(err.contains(needle), "{v}: {err}");
        assert!(!err.contains("x0"), "{v}: {err}");
    }
    // A reachable setpoint gives no warning.
    let o = common::dsmpc(&["design"]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("warning"));
}

/// Issue 24 #20: with plant A = 30 I the nominal controller's fallback applied u1 = 3.5e14
/// against |u| <= 0.8 at step 10 (the projection failed and kept the candidate). Every
/// applied input is now inside U.
#[test]
fn fallback_inputs_stay_inside_u() {
    let text = common::dcdc_with(
        "A = [[1.0, 0.0075], [-0.143, 0.996]]",
        "A = [[30.0, 0.0], [0.0, 30.0]]",
    );
    let p = common::write_temp("plant_a30", &text);
    let out = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("plant_a30_out");
    let o = common::dsmpc(&[
        "run",
        p.to_str().unwrap(),
        "--controller",
        "nominal",
        "--steps",
        "400",
        "--runs",
        "1",
        "--out",
        out.to_str().unwrap(),
        "--force",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "u1").unwrap();
    let mut checked = 0;
    for l in lines {
        let v = l.split(',').nth(col).unwrap_or("");
        if let Ok(u) = v.parse::<f64>() {
            assert!(u.abs() <= 0.8, "{l}");
            checked += 1;
        }
    }
    assert_eq!(checked, 400);
    // The clips are counted, among the fallback steps.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let c = &summary["controllers"]["nominal"];
    let clipped = c["clipped_inputs"].as_u64().unwrap();
    assert!(clipped > 0, "{c}");
    assert!(clipped <= c["infeasible_steps"].as_u64().unwrap(), "{c}");
}

/// Issue 24 #21: `identify --model` refused a scenario without `[uncertainty]`, the very
/// tables it produces. The model loads without them, and the merged scenario loads too.
#[test]
fn identify_takes_a_model_without_uncertainty() {
    let mut text = String::new();
    let mut skip = false;
    for line in dsmpc::scenario::DEFAULT_SCENARIO.lines() {
        if line.starts_with('[') {
            skip = line.starts_with("[uncertainty");
        }
        if !skip {
            text.push_str(line);
            text.push('\n');
        }
    }
    assert!(!text.contains("[uncertainty"), "test setup");
    let model = common::write_temp("model_without_uncertainty", &text);
    let dir =
        std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("model_without_uncertainty");
    std::fs::create_dir_all(&dir).unwrap();
    let (data, frag, merged) = (dir.join("d.csv"), dir.join("f.toml"), dir.join("m.toml"));
    let o = common::dsmpc(&[
        "simulate",
        "--out",
        data.to_str().unwrap(),
        "--steps",
        "100",
        "--runs",
        "10",
        "--force",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = common::dsmpc(&[
        "identify",
        data.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--out",
        frag.to_str().unwrap(),
        "--merged",
        merged.to_str().unwrap(),
        "--force",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let merged_text = std::fs::read_to_string(&merged).unwrap();
    let sc = dsmpc::scenario::Scenario::from_toml_str(&merged_text, "merged").unwrap();
    assert_eq!(sc.problem.model.n_states(), 2);
    // A model without [model] still gets the loader's message, not a placeholder's.
    let bad = common::write_temp("model_without_model", "name = \"x\"\n");
    let o = common::dsmpc(&[
        "identify",
        data.to_str().unwrap(),
        "--model",
        bad.to_str().unwrap(),
        "--out",
        frag.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(o.status.code(), Some(2));
}
