//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod corpus;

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
