//! `dsmpc merge` checks every shard's trajectories.csv and figures.json against what its
//! accumulators.json records about them (issue 24, #3): each altered input found by the hostile
//! tester is refused with exit 2 and a message naming the shard's directory and the file, and
//! nothing is written.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::dsmpc;

/// The settings of every shard here: 2 shards of 6 realizations of 30 steps (31 rows each),
/// two controllers, so that a run takes well under a second.
const STUDY: &[&str] = &[
    "--runs",
    "6",
    "--steps",
    "30",
    "--controller",
    "dsrmpc",
    "--controller",
    "nominal",
    "--quiet",
];

fn base() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("merge_verify")
}

/// `run --shard I/2` into `dir` with the study's settings and `extra`.
fn shard(dir: &Path, i: usize, extra: &[&str]) {
    let _ = std::fs::remove_dir_all(dir);
    let s = format!("{i}/2");
    let mut args = vec!["run", "--shard", &s, "--out", dir.to_str().unwrap()];
    args.extend_from_slice(STUDY);
    args.extend_from_slice(extra);
    let out = dsmpc(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The two pristine shards, run once for all tests of this file (the tests copy them).
fn pristine() -> &'static (PathBuf, PathBuf) {
    static SHARDS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    SHARDS.get_or_init(|| {
        let (a, b) = (base().join("pristine0"), base().join("pristine1"));
        shard(&a, 0, &[]);
        shard(&b, 1, &[]);
        (a, b)
    })
}

/// Fresh copies of the pristine shards for the test `name`: (its directory, shard 0, shard 1).
fn copies(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let (a, b) = pristine();
    let dir = base().join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let (s0, s1) = (dir.join("shard0"), dir.join("shard1"));
    for (from, to) in [(a, &s0), (b, &s1)] {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            if e.file_type().unwrap().is_file() {
                std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
    }
    (dir, s0, s1)
}

/// `merge DIRS --out DIR/merged`: asserts that it was refused with exit 2 on one line naming
/// `shard`'s directory and `file`, and that nothing was written; returns the message.
fn refused(dir: &Path, dirs: &[&Path], shard: &Path, file: &str) -> String {
    let out_dir = dir.join("merged");
    let mut args = vec!["merge".to_string()];
    args.extend(dirs.iter().map(|d| d.to_str().unwrap().to_string()));
    args.extend(["--out".into(), out_dir.to_str().unwrap().into()]);
    let out = dsmpc(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    let named = format!("shard {}, {file}:", shard.display());
    assert!(err.contains(&named), "expected \"{named}\" in: {err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for f in [
        "summary.json",
        "accumulators.json",
        "trajectories.csv",
        "fig1.svg",
    ] {
        assert!(!out_dir.join(f).exists(), "a refused merge wrote {f}");
    }
    // Not even the directory: the shards are checked before --out is created.
    assert!(
        !out_dir.exists(),
        "a refused merge created {}",
        out_dir.display()
    );
    err
}

/// The untouched shards merge, the merged directory merges again on its own (its
/// accumulators.json records the merged files) to the same bytes, and an unsplit run of the
/// study records the same checksums as the merge.
#[test]
fn pristine_shards_and_their_merge_verify() {
    let (dir, s0, s1) = copies("pristine");
    let m = dir.join("m");
    let out = dsmpc(&[
        "merge",
        s0.to_str().unwrap(),
        s1.to_str().unwrap(),
        "--quiet",
        "--out",
        m.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m2 = dir.join("m2");
    let out = dsmpc(&[
        "merge",
        m.to_str().unwrap(),
        "--quiet",
        "--out",
        m2.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "accumulators.json",
        "trajectories.csv",
        "figures.json",
        "fig1.svg",
    ] {
        assert!(
            std::fs::read(m.join(f)).unwrap() == std::fs::read(m2.join(f)).unwrap(),
            "{f} of the merge of the merge differs"
        );
    }
    let whole = dir.join("whole");
    let mut args = vec!["run", "--out", whole.to_str().unwrap()];
    args.extend_from_slice(STUDY);
    let out = dsmpc(&args);
    assert!(out.status.success());
    let files = |d: &Path| -> serde_json::Value {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("accumulators.json")).unwrap())
                .unwrap();
        v["files"].clone()
    };
    assert_eq!(files(&m), files(&whole));
    assert_eq!(files(&m)["trajectories"]["kept"]["nominal"][5]["rows"], 31);
}

/// `head -n -50 trajectories.csv`: the last realization dropped and the one before it cut to
/// 12 of its 31 rows.
#[test]
fn a_truncated_trajectories_csv_is_refused() {
    let (dir, s0, s1) = copies("truncated");
    let p = s0.join("trajectories.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let kept: String = lines[..lines.len() - 50]
        .iter()
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&p, kept).unwrap();
    let err = refused(&dir, &[&s0, &s1], &s0, "trajectories.csv");
    assert!(
        err.contains("has 12 rows, accumulators.json records 31"),
        "{err}"
    );
}

/// A shard without its trajectories.csv would silently drop realizations 1, 3, 5.
#[test]
fn a_missing_trajectories_csv_is_refused() {
    let (dir, s0, s1) = copies("missing");
    std::fs::remove_file(s1.join("trajectories.csv")).unwrap();
    let err = refused(&dir, &[&s0, &s1], &s1, "trajectories.csv");
    assert!(err.contains("missing"), "{err}");
}

/// The trajectories.csv of the same shard run with --seed 7: the same ids and row counts,
/// other values.
#[test]
fn trajectories_of_another_seed_are_refused() {
    let (dir, s0, s1) = copies("seed7");
    let other = dir.join("seed7");
    shard(&other, 1, &["--seed", "7"]);
    std::fs::copy(other.join("trajectories.csv"), s1.join("trajectories.csv")).unwrap();
    let err = refused(&dir, &[&s0, &s1], &s1, "trajectories.csv");
    assert!(err.contains("differ from those run wrote"), "{err}");
}

/// One x value overwritten with 999.
#[test]
fn an_overwritten_state_value_is_refused() {
    let (dir, s0, s1) = copies("x999");
    let p = s1.join("trajectories.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let x1 = header.iter().position(|h| *h == "x1").unwrap();
    let edited: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 5 {
                let mut f: Vec<&str> = l.split(',').collect();
                f[x1] = "999";
                format!("{}\n", f.join(","))
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    assert_ne!(edited, text);
    std::fs::write(&p, edited).unwrap();
    let err = refused(&dir, &[&s0, &s1], &s1, "trajectories.csv");
    assert!(err.contains("realization 1 of dsrmpc"), "{err}");
}

/// Shards run with different --keep (each consistent in itself) would merge into a set of
/// kept realizations no unsplit run has.
#[test]
fn shards_with_different_keep_are_refused() {
    let (dir, s0, _) = copies("keep");
    let k = dir.join("keep3");
    shard(&k, 1, &["--keep", "3"]);
    let err = refused(&dir, &[&s0, &k], &k, "accumulators.json");
    assert!(
        err.contains("--keep 3") && err.contains("--keep 1000"),
        "{err}"
    );
}

/// A figure title changed in figures.json would reach fig1.svg.
#[test]
fn a_changed_figure_title_is_refused() {
    let (dir, s0, s1) = copies("title");
    let p = s0.join("figures.json");
    let text = std::fs::read_to_string(&p).unwrap();
    let edited = text.replacen("\"title\":\"dcdc\"", "\"title\":\"tampered\"", 1);
    assert_ne!(edited, text, "figures.json has no title \"dcdc\"");
    std::fs::write(&p, edited).unwrap();
    let err = refused(&dir, &[&s0, &s1], &s0, "figures.json");
    assert!(err.contains("differs from the one run wrote"), "{err}");
}

/// A corrupt figures.json in shard 1 (not only in shard 0) is refused: every shard's frame is
/// checked alike.
#[test]
fn a_corrupt_figures_json_in_shard_one_is_refused() {
    let (dir, s0, s1) = copies("corrupt_figures");
    let p = s1.join("figures.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, &text[..text.len() / 2]).unwrap();
    refused(&dir, &[&s0, &s1], &s1, "figures.json");
}
