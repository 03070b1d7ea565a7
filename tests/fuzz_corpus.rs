//! The fuzz target's body over its corpus (and over byte-level mutations of it), on the stable
//! toolchain: no input may panic. `cargo fuzz run scenario` (nightly) explores further; see
//! docs/fuzzing.md.

#[test]
fn corpus_never_panics() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/corpus/scenario");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).expect("corpus directory") {
        let path = entry.expect("entry").path();
        let data = std::fs::read(&path).expect("read");
        dsmpc::fuzz::scenario_and_design(&data);
        n += 1;
        // Entries found by the fuzzer are replayed as they are; the hand-written ones
        // (`*.toml`) are also mutated deterministically: truncations and single-byte changes.
        if path.extension().map(|e| e != "toml").unwrap_or(true) {
            continue;
        }
        for cut in [data.len() / 3, data.len() / 2, data.len().saturating_sub(7)] {
            dsmpc::fuzz::scenario_and_design(&data[..cut]);
        }
        let mut m = data.clone();
        for i in (0..m.len()).step_by(211) {
            let old = m[i];
            for b in [b'[', b']', b'-', b'9', b'"', b'\n', 0xff] {
                m[i] = b;
                dsmpc::fuzz::scenario_and_design(&m);
            }
            m[i] = old;
        }
    }
    assert!(n >= 10, "corpus has {n} entries");
}
