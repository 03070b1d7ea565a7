//! The body of the fuzz target `fuzz/fuzz_targets/scenario.rs`, shared with the corpus test
//! (`tests/fuzz_corpus.rs`) so that the stable toolchain checks the corpus too.

use crate::controller::{ControllerKind, TrackingDesign};
use crate::scenario::Scenario;

/// Parses `data` as a scenario and, when it is valid and small, designs DS-RMPC. Errors are
/// expected; a panic is a bug. Large problems are skipped so that each input is fast.
pub fn scenario_and_design(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(s) = Scenario::from_toml_str(text, "fuzz") else {
        return;
    };
    let pr = &s.problem;
    if pr.model.n_states() > 4
        || pr.model.n_inputs() > 3
        || pr.controller.horizon > 20
        || pr.controller.terminal.terminal_horizon > 20
        || pr.controller.terminal.max_n_star > 200
        || pr.constraints.h.nrows() > 12
        || pr.constraints.g.nrows() > 12
    {
        return;
    }
    let mut st = pr.clone();
    // Keep the scenario sampling cheap: the fuzzer is after panics, not accuracy.
    st.controller.tightening.samples = Some(200);
    st.controller.tightening.max_samples = 10_000;
    let _ = TrackingDesign::new(&st, ControllerKind::Dsrmpc);
}
