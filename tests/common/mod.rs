//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod corpus;
pub mod delta;
pub mod mutation;

use std::path::PathBuf;
use std::process::Output;

use dsmpc::scenario::DEFAULT_SCENARIO;

/// The DC-DC scenario text with `from` replaced by `to` (which must occur exactly once).
pub fn dcdc_with(from: &str, to: &str) -> String {
    assert_eq!(
        DEFAULT_SCENARIO.matches(from).count(),
        1,
        "test setup: '{from}' must occur once in the scenario"
    );
    DEFAULT_SCENARIO.replacen(from, to, 1)
}

/// Writes `text` to a fresh file in the target directory and returns its path.
pub fn write_temp(name: &str, text: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("scenarios");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).expect("write temp scenario");
    p
}

/// Runs the `dsmpc` binary.
pub fn dsmpc(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(args)
        .output()
        .expect("run dsmpc")
}

/// Runs the `dsmpc` binary with `args` (stdout discarded) and returns its exit status and
/// stderr, or `None` if it did not end within `timeout` (it is then killed). A hang detector
/// for inputs that once ran without end, not a timing assertion.
pub fn dsmpc_within(
    args: &[&std::ffi::OsStr],
    timeout: std::time::Duration,
) -> Option<(Option<i32>, String)> {
    use std::io::Read;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run dsmpc");
    // Drain stderr on a thread so that a chatty child cannot block on a full pipe.
    let mut pipe = child.stderr.take().expect("stderr");
    let reader = std::thread::spawn(move || {
        let mut err = String::new();
        let _ = pipe.read_to_string(&mut err);
        err
    });
    let start = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            return Some((status.code(), reader.join().unwrap_or_default()));
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
