//! Issue 24 #1, #2, #6, #19: one output-writing path for every command — only regular files
//! are replaced, each output is locked while a command writes it, an output is never one of
//! the command's inputs or another of its outputs, and any legal file name can be written.

mod common;

use std::path::{Path, PathBuf};

use common::dsmpc;

fn scratch(tag: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("outputs_{tag}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn code_and_err(args: &[&str]) -> (Option<i32>, String) {
    let o = dsmpc(args);
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

const SMALL: [&str; 4] = ["--steps", "3", "--runs", "1"];

#[cfg(unix)]
#[test]
fn only_regular_files_are_replaced_even_with_force() {
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};
    let dir = scratch("kinds");
    // A device node (the report's `--out /dev/full --force` replaced it as root).
    let (code, err) =
        code_and_err(&[&["simulate", "--out", "/dev/null", "--force"], &SMALL[..]].concat());
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("/dev/null is a device"), "{err}");
    assert!(std::fs::metadata("/dev/null")
        .unwrap()
        .file_type()
        .is_char_device());
    // A named pipe.
    let fifo = dir.join("pipe.csv");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(made.success());
    let (code, err) =
        code_and_err(&[&["simulate", "--out", s(&fifo), "--force"], &SMALL[..]].concat());
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("a named pipe"), "{err}");
    assert!(std::fs::symlink_metadata(&fifo)
        .unwrap()
        .file_type()
        .is_fifo());
    // A symlink: neither the link nor its target is replaced.
    let target = dir.join("target.csv");
    std::fs::write(&target, "mine\n").unwrap();
    let link = dir.join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let simulate: Vec<&str> = [&["simulate", "--out", s(&link), "--force"], &SMALL[..]].concat();
    let missing = dir.join("missing.csv");
    let identify = ["identify", s(&missing), "--out", s(&link), "--force"];
    for cmd in [&simulate[..], &identify[..]] {
        let (code, err) = code_and_err(cmd);
        assert_eq!(code, Some(2), "{cmd:?}: {err}");
        assert!(err.contains("a symbolic link"), "{cmd:?}: {err}");
    }
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "mine\n");
    // A read-only file is replaced with --force and stays read-only.
    let ro = dir.join("ro.csv");
    std::fs::write(&ro, "old\n").unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o444)).unwrap();
    let (code, err) =
        code_and_err(&[&["simulate", "--out", s(&ro), "--force"], &SMALL[..]].concat());
    assert_eq!(code, Some(0), "{err}");
    assert!(std::fs::read_to_string(&ro)
        .unwrap()
        .starts_with("run,step,"));
    assert_eq!(
        std::fs::metadata(&ro).unwrap().permissions().mode() & 0o777,
        0o444
    );
    // A symlink among a run directory's outputs.
    let out = dir.join("run_out");
    std::fs::create_dir_all(&out).unwrap();
    std::os::unix::fs::symlink(&target, out.join("summary.json")).unwrap();
    let (code, err) = code_and_err(&[
        "run",
        "--out",
        s(&out),
        "--force",
        "--runs",
        "2",
        "--steps",
        "3",
        "--quiet",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("summary.json is a symbolic link"), "{err}");
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "mine\n");
    // No temporary or lock file is left behind by any of these.
    let left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_file_being_written_is_locked_against_a_second_command() {
    let dir = scratch("race");
    let out = dir.join("race.csv");
    // The lock another `simulate --out race.csv` holds while it works.
    let lock = std::fs::File::create(dir.join(".race.csv.lock")).unwrap();
    lock.try_lock().unwrap();
    let (code, err) =
        code_and_err(&[&["simulate", "--out", s(&out), "--force"], &SMALL[..]].concat());
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("being written by another dsmpc command"),
        "{err}"
    );
    assert!(!out.exists());
    drop(lock);
    // The report's race: two commands at once, seeds 1 and 2. Each either writes the whole
    // file or is refused; the file holds exactly the data of one that said "wrote".
    let reference = |seed: &str| {
        let p = dir.join(format!("ref{seed}.csv"));
        let o = dsmpc(&[
            "simulate",
            "--out",
            s(&p),
            "--steps",
            "2000",
            "--runs",
            "30",
            "--seed",
            seed,
        ]);
        assert!(o.status.success());
        std::fs::read(&p).unwrap()
    };
    let (r1, r2) = (reference("1"), reference("2"));
    for _ in 0..3 {
        let spawn = |seed: &str| {
            std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
                .args([
                    "simulate",
                    "--out",
                    s(&out),
                    "--force",
                    "--steps",
                    "2000",
                    "--runs",
                    "30",
                    "--seed",
                    seed,
                ])
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn("1"), spawn("2"));
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let data = std::fs::read(&out).unwrap();
        let ok1 = a.status.success();
        let ok2 = b.status.success();
        assert!(ok1 || ok2);
        for (o, ok) in [(&a, ok1), (&b, ok2)] {
            if !ok {
                assert_eq!(o.status.code(), Some(2));
                assert!(String::from_utf8_lossy(&o.stderr).contains("another dsmpc command"));
            }
        }
        assert!(
            (ok1 && data == r1) || (ok2 && data == r2),
            "the file is not the whole output of a command that succeeded"
        );
    }
}

#[test]
fn outputs_are_neither_inputs_nor_each_other() {
    let dir = scratch("overlap");
    let data = dir.join("data.csv");
    let o = dsmpc(&[
        "simulate",
        "--out",
        s(&data),
        "--steps",
        "30",
        "--runs",
        "3",
    ]);
    assert!(o.status.success());
    let before = std::fs::read(&data).unwrap();
    let (code, err) = code_and_err(&["identify", s(&data), "--out", s(&data), "--force"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is the input DATA"), "{err}");
    assert_eq!(std::fs::read(&data).unwrap(), before);
    // Another spelling of the same file is the same file.
    let spelled = dir.join(".").join("data.csv");
    let (code, err) = code_and_err(&["identify", s(&data), "--out", s(&spelled), "--force"]);
    assert_eq!(code, Some(2), "{err}");
    let same = dir.join("same.toml");
    let (code, err) = code_and_err(&[
        "identify",
        s(&data),
        "--out",
        s(&same),
        "--merged",
        s(&same),
        "--force",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("also the output --out"), "{err}");
    assert!(!same.exists());
    let scenario = common::write_temp("outputs_overlap", dsmpc::scenario::DEFAULT_SCENARIO);
    let (code, err) = code_and_err(
        &[
            &["simulate", s(&scenario), "--out", s(&scenario), "--force"],
            &SMALL[..],
        ]
        .concat(),
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("is the input SCENARIO"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&scenario).unwrap(),
        dsmpc::scenario::DEFAULT_SCENARIO
    );
}

#[test]
fn bench_qpseq_files_are_not_overwritten_without_force() {
    let dir = scratch("qpseq");
    let args = ["bench", "--runs", "1", "--repeats", "1", "--qpseq", s(&dir)];
    let o = dsmpc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (code, err) = code_and_err(&args);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(".qpseq exists; pass --force"), "{err}");
    let o = dsmpc(&[&args[..], &["--force"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn any_legal_file_name_can_be_written() {
    let dir = scratch("names");
    // 254 bytes: legal, but `.NAME.tmp` would not be.
    let name = "a".repeat(254);
    let p = dir.join(&name);
    let (code, err) = code_and_err(&[&["simulate", "--out", s(&p)], &SMALL[..]].concat());
    assert_eq!(code, Some(0), "{err}");
    assert!(std::fs::read_to_string(&p)
        .unwrap()
        .starts_with("run,step,"));
    let wide = "é".repeat(127);
    let p = dir.join(&wide);
    let (code, err) = code_and_err(&[&["simulate", "--out", s(&p)], &SMALL[..]].concat());
    assert_eq!(code, Some(0), "{err}");
    let left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
