//! `summary.json`, the summary table and `trajectories.csv`.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use serde_json::{json, Map, Value};

use super::checksum::HashingWriter;
use super::shards::{KeptChecksum, TrajectoryChecksums};
use crate::sim::{ControllerStatistics, MonteCarloResult};

/// `summary.json`: `{"scenario", "runs", "steps", "seed", "controllers": {name: stats}}`.
pub fn summary_json(
    scenario: &str,
    runs: usize,
    steps: usize,
    seed: u64,
    stats: &[(String, ControllerStatistics)],
    epsilon: &[f64],
) -> Value {
    let mut ctrls = Map::new();
    for (name, s) in stats {
        ctrls.insert(name.clone(), serde_json::to_value(s).unwrap_or(Value::Null));
    }
    json!({
        "scenario": scenario,
        "runs": runs,
        "steps": steps,
        "seed": seed,
        "epsilon": epsilon,
        "controllers": Value::Object(ctrls),
    })
}

/// Mean over steps `from..` of a per-step series.
fn mean_from(v: &[f64], from: usize) -> f64 {
    let tail = &v[from.min(v.len())..];
    if tail.is_empty() {
        return f64::NAN;
    }
    tail.iter().sum::<f64>() / tail.len() as f64
}

/// The "viol. after" cell: the mean per-step violation rate from the step the persistent
/// disturbance starts, and from k >= 1 like the other rates (x_0 is given, not a result; issue
/// 24, #8). Without a persistent disturbance within the steps there is no "after": a dash, not
/// `NaN%`.
fn after_cell(any: &[f64], switch_step: Option<usize>) -> String {
    switch_step
        .map(|k| k.max(1))
        .filter(|&k| k < any.len())
        .map(|k| format!("{:.1}%", 100.0 * mean_from(any, k)))
        .unwrap_or_else(|| "-".into())
}

/// The summary table printed by `dsmpc run`.
pub fn summary_table(
    stats: &[(String, ControllerStatistics)],
    runs: usize,
    switch_step: Option<usize>,
) -> String {
    let mut s = String::new();
    // The name column fits the longest name (dsrmpc_first_step), 9 for the default four.
    let w = stats.iter().map(|(n, _)| n.len()).max().unwrap_or(0).max(9);
    let _ = writeln!(
        s,
        "{:<w$} {:>10} {:>12} {:>12} {:>11} {:>14} {:>9} {:>12} {:>11} {:>10} {:>10}",
        "controller",
        "max viol.",
        "viol. k>=1",
        "viol. after",
        "ever k<=8",
        "offset (last)",
        "u viol.",
        "infeas. QPs",
        "mean cost",
        "median us",
        "p99 us"
    );
    for (name, st) in stats {
        let any = &st.violation_rate_any;
        let max_v = any.iter().skip(1).copied().fold(0.0f64, f64::max);
        let after = after_cell(any, switch_step);
        let offset = st
            .mean_output_offset
            .iter()
            .map(|v| format!("{v:+.4}"))
            .collect::<Vec<_>>()
            .join(",");
        let _ = writeln!(
            s,
            "{:<w$} {:>9.1}% {:>11.1}% {:>12} {:>10.1}% {:>14} {:>9} {:>12} {:>11.3} {:>10.1} {:>10.1}",
            name,
            100.0 * max_v,
            100.0 * mean_from(any, 1),
            after,
            100.0
                * st
                    .violated_by_step
                    .get(8)
                    .or(st.violated_by_step.last())
                    .copied()
                    .unwrap_or(0.0),
            offset,
            st.input_violations,
            st.infeasible_steps,
            st.mean_cost,
            st.solve_time_us.median,
            st.solve_time_us.p99
        );
    }
    let tail = stats.first().map(|(_, s)| s.tail_steps).unwrap_or(0);
    for line in [
        format!("({runs} realizations. A violation is a step at which any state chance constraint is broken;"),
        "'max viol.' = the largest per-step violation rate over k >= 1 (k = 0 is the given x0);".into(),
        "'viol. k>=1' and 'viol. after' = the per-step rate averaged over k >= 1 and from the step the persistent disturbance starts;".into(),
        "'ever k<=8' = realizations violating at least once in steps 1..8;".into(),
        format!("'offset (last)' = mean output minus setpoint over the last {tail} steps;"),
        "'u viol.' = (realization, step) pairs whose input broke a hard input constraint (must be 0);".into(),
        "'infeas. QPs' = (realization, step) pairs whose QP was infeasible or failed, so the fallback policy chose the input;".into(),
        "'mean cost' = mean over realizations of the sum over k < T of |x_k - x_s|^2_Q + |u_k - u_s|^2_R, (x_s, u_s) the steady state of the setpoint;".into(),
        "'median us', 'p99 us' = controller step time in microseconds.)".into(),
    ] {
        let _ = writeln!(s, "{line}");
    }
    s
}

/// Writes `trajectories.csv` (atomically, see [`super::write_atomic`]): one row per
/// (controller, realization, step) with the state, input (empty at the last step), output and
/// setpoint, and whether the fallback acted. `run` is the global realization index r (for a
/// shard I/N, r ≡ I mod N), so the files of a study's shards never share an id. Returns the
/// checksums of what was written, for `accumulators.json`.
pub fn write_trajectories_csv(
    path: &Path,
    mc: &MonteCarloResult,
) -> std::io::Result<TrajectoryChecksums> {
    let mut sums = TrajectoryChecksums::default();
    super::write_atomic(path, |w| {
        sums = write_trajectories(w, mc)?;
        Ok(())
    })?;
    Ok(sums)
}

/// The contents of `trajectories.csv` (see [`write_trajectories_csv`]), and their checksums:
/// computed from the bytes as they pass to `w`, so that they are of exactly what was written.
pub fn write_trajectories(
    w: &mut impl Write,
    mc: &MonteCarloResult,
) -> std::io::Result<TrajectoryChecksums> {
    let mut sums = TrajectoryChecksums::default();
    let Some((_, first)) = mc.controllers.first() else {
        return Ok(sums);
    };
    let Some(r0) = first.first() else {
        return Ok(sums);
    };
    let mut w = HashingWriter::new(w);
    let (n, m, p) = (r0.states.nrows(), r0.inputs.nrows(), r0.outputs.nrows());
    let mut header = vec!["controller".to_string(), "run".into(), "step".into()];
    header.extend((1..=n).map(|i| format!("x{i}")));
    header.extend((1..=m).map(|i| format!("u{i}")));
    header.extend((1..=p).map(|i| format!("y{i}")));
    header.extend((1..=p).map(|i| format!("setpoint{i}")));
    header.push("fallback".into());
    writeln!(w, "{}", header.join(","))?;
    sums.header = w.take_hex();
    // Written value by value into the buffer: a row of Strings per step cost more than the
    // study itself (1000 kept realizations × 4 controllers × 41 steps).
    for (name, reals) in &mc.controllers {
        let kept = sums.kept.entry(name.clone()).or_default();
        for (j, r) in reals.iter().enumerate() {
            let run = mc.kept_runs.get(j).copied().unwrap_or(j);
            let t = r.states.ncols();
            for k in 0..t {
                write!(w, "{name},{run},{k}")?;
                for i in 0..n {
                    write!(w, ",{}", r.states[(i, k)])?;
                }
                for i in 0..m {
                    if k < r.inputs.ncols() {
                        write!(w, ",{}", r.inputs[(i, k)])?;
                    } else {
                        w.write_all(b",")?;
                    }
                }
                for i in 0..p {
                    write!(w, ",{}", r.outputs[(i, k)])?;
                }
                for i in 0..p {
                    write!(w, ",{}", r.setpoints[(i, k)])?;
                }
                let f = r.fallback.get(k).map(|f| if *f { ",1" } else { ",0" });
                w.write_all(f.unwrap_or(",").as_bytes())?;
                w.write_all(b"\n")?;
            }
            kept.push(KeptChecksum {
                run,
                rows: t,
                checksum: w.take_hex(),
            });
        }
    }
    w.flush()?;
    Ok(sums)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: a disturbance from step 0 does not count the given x_0 "after", and one
    /// that starts beyond the steps gives a dash, not `NaN%`.
    #[test]
    fn viol_after_starts_at_step_one_and_is_a_dash_beyond_the_steps() {
        // x_0 violates (the given state), no step after it does.
        let any = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(after_cell(&any, Some(0)), "0.0%");
        assert_eq!(after_cell(&[1.0, 0.5, 0.0, 0.0], Some(1)), "16.7%");
        assert_eq!(after_cell(&any, Some(4)), "-");
        assert_eq!(after_cell(&any, Some(40)), "-");
        assert_eq!(after_cell(&any, None), "-");
    }
}
