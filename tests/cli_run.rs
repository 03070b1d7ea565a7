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
    assert_eq!(c["violation_rate"].as_array().unwrap().len(), 2);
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
    let out = dsmpc(&args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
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
