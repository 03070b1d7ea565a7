//! `dsmpc run` writes the summary and the trajectories with the interface keys.

mod common;

use common::dsmpc;

#[test]
fn run_writes_summary_and_trajectories() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("run_out");
    let _ = std::fs::remove_dir_all(&dir);
    let out = dsmpc(&[
        "run",
        "--runs",
        "8",
        "--steps",
        "12",
        "--seed",
        "3",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("dsrmpc"), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(v["scenario"], "dcdc");
    assert_eq!(v["runs"], 8);
    assert_eq!(v["steps"], 12);
    assert_eq!(v["seed"], 3);
    let c = &v["controllers"]["dsrmpc"];
    for key in [
        "violation_rate",
        "violation_rate_any",
        "mean_state",
        "mean_output",
        "mean_input",
        "input_violations",
        "infeasible_steps",
        "solve_time_us",
        "mean_cost",
    ] {
        assert!(c.get(key).is_some(), "missing {key}");
    }
    // Two chance rows, then the operating region's four hard rows (D from a mismatch bound).
    assert_eq!(c["violation_rate"].as_array().unwrap().len(), 6);
    assert_eq!(c["violation_rate"][0].as_array().unwrap().len(), 13);
    assert_eq!(c["mean_state"].as_array().unwrap().len(), 13);
    assert!(c["solve_time_us"]["median"].is_number() && c["solve_time_us"]["p99"].is_number());
    let csv = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "controller,run,step,x1,x2,u1,y1,setpoint1,fallback"
    );
    // All four controllers run on the DC-DC scenario (robust tube MPC with its own gain).
    assert_eq!(lines.count(), 4 * 8 * 13);
    assert!(
        v["skipped"].as_object().is_none_or(|o| o.is_empty()),
        "{}",
        v["skipped"]
    );
}

#[test]
fn same_seed_same_trajectories() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let mut csvs = vec![];
    for (i, threads) in ["1", "2"].iter().enumerate() {
        let dir = base.join(format!("repro_{i}"));
        let _ = std::fs::remove_dir_all(&dir);
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
            .args(["run", "--runs", "6", "--steps", "10", "--quiet", "--out"])
            .arg(&dir)
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(out.status.success());
        csvs.push(std::fs::read_to_string(dir.join("trajectories.csv")).unwrap());
    }
    assert_eq!(csvs[0], csvs[1]);
}

/// summary.json without its timing fields.
fn summary_without_timing(dir: &std::path::Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for (_, c) in v["controllers"].as_object_mut().unwrap().iter_mut() {
        c.as_object_mut().unwrap().remove("solve_time_us");
    }
    v
}

#[test]
fn summary_is_the_same_with_one_and_two_threads() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let mut sums = vec![];
    for threads in ["1", "2"] {
        let dir = base.join(format!("threads_{threads}"));
        let _ = std::fs::remove_dir_all(&dir);
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
            .args(["run", "--runs", "64", "--steps", "20", "--quiet", "--out"])
            .arg(&dir)
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(out.status.success());
        sums.push(summary_without_timing(&dir));
    }
    assert_eq!(sums[0], sums[1]);
}

#[test]
fn merged_shards_equal_the_unsplit_study() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("shards");
    let _ = std::fs::remove_dir_all(&base);
    let mut dirs = vec![];
    for i in 0..3 {
        let d = base.join(format!("part{i}"));
        let out = dsmpc(&[
            "run",
            "--runs",
            "45",
            "--steps",
            "15",
            "--quiet",
            "--shard",
            &format!("{i}/3"),
            "--out",
            d.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        dirs.push(d);
    }
    let merged = base.join("merged");
    let mut args = vec!["merge".to_string()];
    args.extend(dirs.iter().map(|d| d.to_str().unwrap().to_string()));
    args.extend(["--out".to_string(), merged.to_str().unwrap().to_string()]);
    let out_merge = dsmpc(&args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert!(
        out_merge.status.success(),
        "{}",
        String::from_utf8_lossy(&out_merge.stderr)
    );
    let whole = base.join("whole");
    let out = dsmpc(&[
        "run",
        "--runs",
        "45",
        "--steps",
        "15",
        "--quiet",
        "--out",
        whole.to_str().unwrap(),
    ]);
    assert!(out.status.success());
    assert_eq!(
        summary_without_timing(&merged),
        summary_without_timing(&whole)
    );
    // The merged trajectories are the unsplit run's, byte for byte (realization order).
    assert_eq!(
        std::fs::read_to_string(merged.join("trajectories.csv")).unwrap(),
        std::fs::read_to_string(whole.join("trajectories.csv")).unwrap()
    );
    // So are the figures, drawn by merge from the shards' figures.json, the merged
    // statistics and every shard's kept realizations.
    for f in ["fig1.svg", "violation.svg", "phase.svg", "fig1.png"] {
        assert!(
            std::fs::read(merged.join(f)).unwrap() == std::fs::read(whole.join(f)).unwrap(),
            "{f} of the merged study differs from the unsplit one's"
        );
    }
    // A shard says what it ran: 15 of the study's 45, with global realization ids.
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dirs[1].join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(v["shard"], "1/3");
    assert_eq!(v["runs"], 15);
    assert_eq!(v["study_runs"], 45);
    let csv = std::fs::read_to_string(dirs[1].join("trajectories.csv")).unwrap();
    let mut ids: Vec<usize> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    ids.dedup();
    assert_eq!(&ids[..4], &[1, 4, 7, 10]);
    assert!(ids.iter().all(|r| r % 3 == 1));
    // merge prints the table of the whole study.
    let text = String::from_utf8_lossy(&out_merge.stdout).to_string();
    assert!(text.contains("45 realizations"), "{text}");
    assert!(
        text.contains("dsrmpc") && text.contains("mean cost"),
        "{text}"
    );
    // A missing shard is refused.
    let out = dsmpc(&[
        "merge",
        dirs[0].to_str().unwrap(),
        dirs[1].to_str().unwrap(),
        "--out",
        base.join("bad").to_str().unwrap(),
    ]);
    assert_ne!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing"));
}

/// A shard output (shard `shard` of 2; 10 realizations of 6 steps unless `extra` says
/// otherwise).
fn shard_run(dir: &std::path::Path, shard: &str, extra: &[&str]) {
    let _ = std::fs::remove_dir_all(dir);
    let mut args = vec!["run", "--quiet", "--shard", shard, "--out"];
    args.push(dir.to_str().unwrap());
    for (key, default) in [("--runs", "10"), ("--steps", "6")] {
        if !extra.contains(&key) {
            args.extend_from_slice(&[key, default]);
        }
    }
    args.extend_from_slice(extra);
    let out = dsmpc(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Shards of different studies are refused with the field that differs, by name.
#[test]
fn merge_names_what_differs_between_shards() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("merge_diff");
    let a = base.join("a");
    shard_run(&a, "0/2", &[]);
    let cases: [(&[&str], &str); 4] = [
        (&["--seed", "5"], "differ in seed (0 vs 5)"),
        (&["--controller", "dsrmpc"], "differ in controllers"),
        (&["--steps", "7"], "differ in steps (6 vs 7)"),
        (&["--runs", "12"], "differ in total realizations (10 vs 12)"),
    ];
    for (i, (extra, needle)) in cases.iter().enumerate() {
        let b = base.join(format!("b{i}"));
        shard_run(&b, "1/2", extra);
        let out = dsmpc(&[
            "merge",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--out",
            base.join(format!("m{i}")).to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

/// An output directory with files in it is refused before any work, by `run` and `merge`
/// alike, unless --force; --force replaces the outputs of the earlier run and nothing else.
#[test]
fn a_non_empty_output_directory_needs_force() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("force");
    let _ = std::fs::remove_dir_all(&base);
    let out = base.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("fig1.svg"), "stale").unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec![
            "run", "--runs", "200000", "--steps", "40", "--quiet", "--out",
        ];
        args.push(out.to_str().unwrap());
        args.extend_from_slice(extra);
        dsmpc(&args)
    };
    let t0 = std::time::Instant::now();
    let o = run(&[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("not empty") && err.contains("--force"),
        "{err}"
    );
    assert!(
        err.contains("fig1.svg") && err.contains("notes.txt"),
        "{err}"
    );
    // Refused before the 200 000 realizations (a generous bound: the study takes ~1 min).
    assert!(t0.elapsed().as_secs() < 20, "{:?}", t0.elapsed());
    assert_eq!(
        std::fs::read_to_string(out.join("fig1.svg")).unwrap(),
        "stale"
    );
    let o = dsmpc(&[
        "run",
        "--runs",
        "4",
        "--steps",
        "5",
        "--quiet",
        "--force",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_ne!(
        std::fs::read_to_string(out.join("fig1.svg")).unwrap(),
        "stale"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    assert!(out.join("summary.json").is_file() && out.join("accumulators.json").is_file());
    // merge: the default --out of an earlier merge is not overwritten silently.
    let s0 = base.join("s0");
    let s1 = base.join("s1");
    shard_run(&s0, "0/2", &[]);
    shard_run(&s1, "1/2", &[]);
    let m = base.join("merged");
    for (attempt, expect) in [(0, Some(0)), (1, Some(2))] {
        let o = dsmpc(&[
            "merge",
            s0.to_str().unwrap(),
            s1.to_str().unwrap(),
            "--quiet",
            "--out",
            m.to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.code(),
            expect,
            "attempt {attempt}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let o = dsmpc(&[
        "merge",
        s0.to_str().unwrap(),
        s1.to_str().unwrap(),
        "--quiet",
        "--force",
        "--out",
        m.to_str().unwrap(),
    ]);
    assert!(o.status.success());
}

/// Ctrl-C (SIGINT) stops a study: exit status 130, a message, and no output file at all
/// (a half-written summary.json could pass for a result).
#[cfg(unix)]
#[test]
fn interrupt_stops_the_study_without_output() {
    let out = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("interrupted");
    let _ = std::fs::remove_dir_all(&out);
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args([
            "run", "--runs", "5000000", "--keep", "0", "--quiet", "--out",
        ])
        .arg(&out)
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the study is running (the lock file exists once the output is checked).
    let t0 = std::time::Instant::now();
    while !out.join(".dsmpc.lock").exists() && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    let (_, err) = interrupt(child);
    assert!(
        err.contains("interrupted after") && err.contains("no output written"),
        "{err}"
    );
    for f in [
        "summary.json",
        "accumulators.json",
        "trajectories.csv",
        "fig1.svg",
    ] {
        assert!(!out.join(f).exists(), "{f}");
    }
}

/// Sends SIGINT (Ctrl-C) to `child` and returns its output and standard error, checking the
/// exit status 130.
#[cfg(unix)]
fn interrupt(child: std::process::Child) -> (std::process::Output, String) {
    let kill = std::process::Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(130), "{err}");
    (o, err)
}

/// `verify` stops on Ctrl-C as `run` does: exit 130 and no verdict on part of the realizations.
#[cfg(unix)]
#[test]
fn interrupt_stops_verify_without_a_verdict() {
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(["verify", "--runs", "5000000"])
        .stderr(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The handler is installed before the scenario is read; the study itself takes minutes.
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let (o, err) = interrupt(child);
    assert!(err.contains("interrupted after"), "{err}");
    assert!(
        o.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}

/// Help and messages a new user reads: negative counts, the controller names, what `run`
/// writes, and a table whose footnote explains every column.
#[test]
fn help_and_table_say_what_they_mean() {
    for args in [["bench", "--runs", "-5"], ["run", "--runs", "-5"]] {
        let o = dsmpc(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("must not be negative, got -5"), "{err}");
        assert!(!err.contains("unexpected argument"), "{err}");
    }
    let help = String::from_utf8_lossy(&dsmpc(&["run", "--help"]).stdout).to_string();
    for piece in [
        "accumulators.json",
        "fig1",
        "--force",
        "dsrmpc_first_step",
        "nominal",
    ] {
        assert!(help.contains(piece), "{piece}: {help}");
    }
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("table_out");
    let _ = std::fs::remove_dir_all(&dir);
    let o = dsmpc(&[
        "run",
        "--runs",
        "5",
        "--steps",
        "6",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let header = text.lines().nth(1).unwrap();
    // Every column title is separated from the next by at least two spaces.
    for title in ["u viol.", "infeas. QPs", "mean cost"] {
        let at = header.find(title).unwrap();
        assert!(header[..at].ends_with("  "), "{title}: {header}");
    }
    for note in [
        "'max viol.'",
        "'u viol.'",
        "'infeas. QPs'",
        "'mean cost'",
        "'p99 us'",
    ] {
        assert!(text.contains(note), "{note}: {text}");
    }
    assert!(
        text.contains(
            "wrote summary.json, accumulators.json, trajectories.csv, figures.json and fig1.svg"
        ),
        "{text}"
    );
}

/// `design --controller rtmpc` where E does not fit keeps the table of E against the
/// constraints (stderr) above its one-line error.
#[test]
fn a_failing_tube_design_keeps_its_table() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_tight_d.toml");
    let o = dsmpc(&["design", path, "--controller", "rtmpc"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("support of E along h = 2.0657"), "{err}");
    // The operating region's hard rows are named by the region.
    assert!(err.contains("the region's x1 <= 2.6: f = 2.6000"), "{err}");
    assert!(err.contains("<- no room"), "{err}");
    let last = err.lines().last().unwrap();
    assert!(
        last.starts_with("error: ")
            && last.contains("leaves no room")
            && last.contains("constraints.state[0]: f = 2.0000, support of E along h = 2.0657"),
        "{last}"
    );
    // No full-precision floats in the report.
    assert!(!err.contains("2.0657207"), "{err}");
}

/// Found in review: `--force` once removed the earlier outputs before anything was checked,
/// so a failing run (here a misspelt controller) lost them; a killed write's temporary file
/// blocked the directory. The earlier outputs must survive a failed run, and leftovers of an
/// interrupted write are cleared.
#[test]
fn a_failed_forced_run_keeps_the_earlier_outputs() {
    let out = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("force_keep");
    let _ = std::fs::remove_dir_all(&out);
    let o = dsmpc(&[
        "run",
        "--runs",
        "3",
        "--steps",
        "4",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let before = std::fs::read(out.join("summary.json")).unwrap();
    let o = dsmpc(&[
        "run",
        "--runs",
        "3",
        "--steps",
        "4",
        "--quiet",
        "--force",
        "--controller",
        "dsrmcp",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(out.join("summary.json")).unwrap(), before);
    assert!(out.join("fig1.svg").is_file() && out.join("trajectories.csv").is_file());
    // A temporary file left by a killed write neither blocks nor survives.
    std::fs::write(out.join(".summary.json.4242.0.tmp"), "half").unwrap();
    let o = dsmpc(&[
        "run",
        "--runs",
        "3",
        "--steps",
        "4",
        "--quiet",
        "--force",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.join(".summary.json.4242.0.tmp").exists());
}

/// Found in review: shard files whose realization ids are local (an older dsmpc) were glued
/// into one realization of twice the length. An id that is not the shard's own is refused,
/// and nothing is written.
#[test]
fn merge_refuses_realization_ids_of_another_shard() {
    let base = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("merge_ids");
    let (a, b) = (base.join("a"), base.join("b"));
    shard_run(&a, "0/2", &[]);
    shard_run(&b, "1/2", &[]);
    // Renumber shard 1's realizations 1, 3, 5, ... to 0, 1, 2, ... as an older version did.
    let csv = std::fs::read_to_string(b.join("trajectories.csv")).unwrap();
    let local: String = csv
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                return format!("{l}\n");
            }
            let mut f: Vec<String> = l.split(',').map(String::from).collect();
            let r: usize = f[1].parse().unwrap();
            f[1] = (r / 2).to_string();
            format!("{}\n", f.join(","))
        })
        .collect();
    std::fs::write(b.join("trajectories.csv"), local).unwrap();
    let m = base.join("m");
    let _ = std::fs::remove_dir_all(&m);
    let o = dsmpc(&[
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("does not belong to shard 1/2"), "{err}");
    assert!(
        !m.join("summary.json").exists(),
        "a refused merge wrote output"
    );
}

/// `dsmpc simulate` (issue 14, item 1): open-loop identification data from the true plant in
/// the layout of trajectories.csv, reproducible from the seed, an existing file refused
/// without --force, bad settings refused with exit 2 before anything is written.
#[test]
fn simulate_writes_identification_data() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("simulate");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("data.csv");
    let out_s = out.to_str().unwrap();
    let args = [
        "simulate", "--steps", "30", "--runs", "3", "--hold", "2", "--out", out_s,
    ];
    let o = dsmpc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "run,step,x1,x2,u1");
    assert_eq!(lines.len(), 1 + 3 * 31);
    assert!(
        lines[31].starts_with("0,30,") && lines[31].ends_with(','),
        "{}",
        lines[31]
    );
    assert!(lines[32].starts_with("1,0,2.5,2.8,"));
    // An existing file is kept unless --force; the same seed gives the same file.
    let o = dsmpc(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("exists; pass --force"));
    let mut forced = args.to_vec();
    forced.push("--force");
    assert!(dsmpc(&forced).status.success());
    assert_eq!(std::fs::read_to_string(&out).unwrap(), text);
    for (bad, why) in [
        (["--amplitude", "0"], "--amplitude: must lie in (0, 1]"),
        (["--hold", "0"], "--hold: must be at least 1"),
        (["--runs", "-2"], "must not be negative, got -2"),
    ] {
        let other = dir.join("other.csv");
        let mut a = vec!["simulate", "--out", other.to_str().unwrap()];
        a.extend(bad);
        let o = dsmpc(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(why), "{err}");
        assert!(!other.exists());
    }
}

/// `dsmpc simulate --closed-loop` then `dsmpc identify`: the fragment, the merged scenario
/// (which `design` loads and whose D is the identified one), the report and its figure; bad
/// data and poor excitation exit 2 with the line, column or direction named.
#[test]
fn identify_writes_a_fragment_a_scenario_and_a_report() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("identify");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let (data, frag, merged, report) = (p("data.csv"), p("id.toml"), p("merged.toml"), p("report"));
    let o = dsmpc(&[
        "simulate",
        "--closed-loop",
        "--amplitude",
        "0.2",
        "--hold",
        "5",
        "--steps",
        "2005",
        "--runs",
        "10",
        "--out",
        &data,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let args = [
        "identify",
        &data,
        "--skip",
        "5",
        "--offset-includes-zero",
        "--out",
        &frag,
        "--merged",
        &merged,
        "--report",
        &report,
    ];
    let o = dsmpc(&args);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("20000 transitions in 10 experiments"),
        "{stdout}"
    );
    assert!(
        stdout.contains("dA[1,1]") && stdout.contains("Ljung-Box"),
        "{stdout}"
    );
    let fragment = std::fs::read_to_string(&frag).unwrap();
    assert!(fragment.contains("[uncertainty.deterministic.from_mismatch]"));
    assert!(fragment.contains("delta_A_radius = [["));
    assert!(
        fragment.contains("from the model scenario's from_mismatch"),
        "{fragment}"
    );
    // Every key of the fragment belongs to a block of keys that a comment introduces, and each
    // such comment names its keys' origin (a fit, an interval, a region, a test, a bound).
    let lines: Vec<&str> = fragment.lines().collect();
    let mut keys = 0;
    for (k, line) in lines.iter().enumerate() {
        // The rows of a multi-line array (the residuals under `samples = [`) belong to its key.
        if line.starts_with('#')
            || line.starts_with('[')
            || line.starts_with(' ')
            || line.starts_with(']')
            || line.trim().is_empty()
        {
            continue;
        }
        keys += 1;
        let above = lines[..k]
            .iter()
            .rev()
            .find(|l| {
                !(l.contains(" = ") || l.starts_with(' ') || l.starts_with(']'))
                    || l.starts_with('#')
            })
            .unwrap();
        assert!(
            above.starts_with('#'),
            "no comment above `{line}`:\n{fragment}"
        );
    }
    assert!(keys >= 13, "{fragment}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/identify.json")).unwrap())
            .unwrap();
    let d_upper = json["d_upper"].as_array().unwrap()[0].as_f64().unwrap();
    for f in ["identify_residuals.svg", "identify_residuals.png"] {
        assert!(
            dir.join("report").join(f).metadata().unwrap().len() > 1000,
            "{f}"
        );
    }
    // The merged scenario designs, with the identified D.
    let o = dsmpc(&["design", &merged, "--json", "--controller", "dsrmpc"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let design: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = design.to_string();
    assert!(
        text.contains(&format!("{d_upper}")),
        "D upper {d_upper} not in the design"
    );
    // Outputs are kept unless --force.
    let o = dsmpc(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("exists; pass --force"));

    // Bad data: a non-number, named by line and column.
    let text = std::fs::read_to_string(&data).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[4] = lines[4].replacen(',', ",x", 2).replacen(",x", ",", 1);
    let bad = p("bad.csv");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let o = dsmpc(&["identify", &bad, "--out", &p("bad.toml")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("line 5"), "{err}");
    // A constant input: the offset absorbs it, so dB cannot be fitted.
    let flat: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 || l.ends_with(',') {
                l.to_string()
            } else {
                let (head, _) = l.rsplit_once(',').unwrap();
                format!("{head},0.25")
            }
        })
        .collect();
    let flat_path = p("flat.csv");
    std::fs::write(&flat_path, flat.join("\n")).unwrap();
    let o = dsmpc(&["identify", &flat_path, "--out", &p("flat.toml")]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cannot fit dB[1,1]: u1 does not vary in the data, so the offset absorbs it"),
        "{err}"
    );
    // A parameter that does not exist.
    let o = dsmpc(&[
        "identify",
        &data,
        "--fix",
        "dA[3,1]",
        "--out",
        &p("fix.toml"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--fix dA[3,1]: expected"), "{err}");
    // Fixing entries removes them from the fit.
    let o = dsmpc(&[
        "identify",
        &data,
        "--skip",
        "5",
        "--fix",
        "dA[1,2]",
        "--fix",
        "dB[2,1]",
        "--out",
        &p("fixed.toml"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(!out.contains("dA[1,2]") && !out.contains("dB[2,1]") && out.contains("dA[2,2]"));
}

/// Reviewer's finding: the empirical distribution writes every residual, and a merged scenario
/// over the 16 MiB a scenario file may have was written although no command would load it.
/// Now nothing is written and the message says why.
#[test]
fn identify_refuses_a_scenario_too_large_to_load() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("identify_large");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let data = p("data.csv");
    let o = dsmpc(&[
        "simulate",
        "--closed-loop",
        "--amplitude",
        "0.2",
        "--steps",
        "20005",
        "--runs",
        "20",
        "--out",
        &data,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (out, merged) = (p("id.toml"), p("merged.toml"));
    let o = dsmpc(&[
        "identify",
        &data,
        "--skip",
        "5",
        "--distribution",
        "empirical",
        "--out",
        &out,
        "--merged",
        &merged,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("more than the 16777216 a scenario file may have"),
        "{err}"
    );
    assert!(err.contains("writes all 400000 residuals"), "{err}");
    assert!(!std::path::Path::new(&out).exists() && !std::path::Path::new(&merged).exists());
}

/// Issue 24, #4: a controller named twice printed its row twice and keyed summary.json once;
/// it is refused, as `simulation.controllers` refuses duplicates.
#[test]
fn a_controller_named_twice_is_refused() {
    let o = dsmpc(&[
        "run",
        "--controller",
        "dsrmpc",
        "--controller",
        "dsrmpc",
        "--runs",
        "1",
        "--quiet",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--controller: \"dsrmpc\" is given more than once; name each controller once"),
        "{err}"
    );
}

/// Issue 25 #3: a controller named by --controller that cannot be run stops the run with exit
/// status 3 (naming it and the reason, with the --allow-skip hint); with --allow-skip the others
/// run and the skip is said on stderr even under --quiet; the default list skips with the same
/// warning.
#[test]
fn a_named_controller_that_cannot_run_is_an_error_unless_allowed() {
    let tmp = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("skips_loud");
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_tight_d.toml");
    let out = tmp.to_str().unwrap();
    let base = [
        "run", path, "--runs", "2", "--steps", "5", "--quiet", "--force", "--out", out,
    ];
    let named = ["--controller", "dsrmpc", "--controller", "rtmpc"];
    let o = dsmpc(&[&base[..], &named[..]].concat());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains(
            "error: rtmpc asked for by name but not run: robust tube MPC is not applicable"
        ),
        "{err}"
    );
    assert!(err.contains("--allow-skip"), "{err}");
    let o = dsmpc(&[&base[..], &named[..], &["--allow-skip"][..]].concat());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("warning: rtmpc was not run: "), "{err}");
    let o = dsmpc(&base);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("warning: rtmpc was not run: "), "{err}");
    // Issue 25 #13: the directory's lock is gone when the command ends.
    assert!(!tmp.join(".dsmpc.lock").exists(), "the lock file was left");
}
