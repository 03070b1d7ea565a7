//! The scenario fragment `dsmpc identify` writes: `[uncertainty.*]` tables
//! with a comment on the origin of every number, and their merge into a scenario.

use std::fmt::Write as _;

use super::{ClusterBy, Identification, IdentifyError, OffsetModel, SupportShape};
use crate::display::OneLine;
use crate::uncertainty::{StochasticKind, TighteningSource};

/// Where the data and the model came from, for the fragment's header.
#[derive(Debug, Clone)]
pub struct FragmentSource {
    /// The data file.
    pub data: String,
    /// The model's scenario name.
    pub scenario: String,
    /// Where the operating region came from, in words.
    pub region: String,
}

// Shortest round-trip decimal: the fragment reproduces the fit bit for bit.
fn num(v: f64) -> String {
    let s = format!("{v:?}");
    s
}

fn vector(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
    )
}

fn rows(m: &[Vec<f64>]) -> String {
    format!(
        "[{}]",
        m.iter().map(|r| vector(r)).collect::<Vec<_>>().join(", ")
    )
}

/// The fragment: `[uncertainty.deterministic.from_mismatch]` and `[uncertainty.stochastic]`
/// as TOML, commented.
pub fn fragment_toml(id: &Identification, source: &FragmentSource) -> String {
    let r = &id.report;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "# D and W identified by `dsmpc identify` from {} ({} transitions in {} experiments{})",
        OneLine(&source.data),
        r.transitions,
        r.experiments,
        if r.skipped > 0 {
            format!(", the first {} of each skipped", r.skipped)
        } else {
            String::new()
        }
    );
    let _ = writeln!(
        t,
        "# against the model (A, B) of scenario \"{}\". These tables replace a scenario's [uncertainty]",
        OneLine(&source.scenario)
    );
    let _ = writeln!(
        t,
        "# tables (`dsmpc identify --merged` writes the whole scenario)."
    );
    let _ = writeln!(t);
    mismatch_fit(&mut t, id);
    offsets_and_region(&mut t, id, source);
    let _ = writeln!(t);
    w_residuals(&mut t, id);
    let blocks = w_law(&mut t, id);
    w_support(&mut t, id, blocks);
    t
}

/// The `from_mismatch` table's head and the fitted ΔA, ΔB with their radii.
fn mismatch_fit(t: &mut String, id: &Identification) {
    let r = &id.report;
    let s = &r.settings;
    let _ = writeln!(t, "[uncertainty.deterministic.from_mismatch]");
    let _ = writeln!(
        t,
        "# d = dA x + dB u + p, fitted by least squares to the residuals r_k = x_(k+1) - A x_k - B u_k"
    );
    let _ = writeln!(
        t,
        "# (row by row, regressors scaled to unit RMS, ridge {}). The radii are the half-widths of the",
        crate::display::Num(s.ridge)
    );
    let dofs = r
        .interval_dof
        .iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let errors = match r.cluster_by {
        ClusterBy::Realization => format!(
            "cluster-robust (CR1) standard errors, {} clusters by realization of w",
            r.clusters
        ),
        ClusterBy::Draw => format!(
            "cluster-robust (CR1) standard errors, {} clusters by draw of w (realization, step)",
            r.clusters
        ),
        ClusterBy::Independent => "classical standard errors, rows independent".to_string(),
    };
    let _ = writeln!(
        t,
        "# {} % confidence intervals: {errors};",
        num(100.0 * s.confidence)
    );
    let _ = writeln!(t, "# Student t with {dofs} degrees of freedom per row.");
    let _ = writeln!(
        t,
        "# D takes every parameter anywhere in its interval. Entries fixed at 0 by the settings have"
    );
    let _ = writeln!(
        t,
        "# radius 0. All {} intervals that enter D (slopes and offsets) hold together, and D holds the",
        r.intervals_in_d
    );
    let _ = writeln!(
        t,
        "# true d of the experiments over the region, with probability >= 1 - {} x (1 - {}) = {:.4}",
        r.intervals_in_d,
        num(s.confidence),
        r.joint_confidence
    );
    let _ = writeln!(
        t,
        "# (Bonferroni; asymptotically, for d of the fitted form)."
    );
    let _ = writeln!(t, "delta_A = {}", rows(&r.delta_a));
    let _ = writeln!(t, "delta_A_radius = {}", rows(&r.delta_a_radius));
    let _ = writeln!(t, "delta_B = {}", rows(&r.delta_b));
    let _ = writeln!(t, "delta_B_radius = {}", rows(&r.delta_b_radius));
}

/// p's range, the new-run statement and the operating region D bounds d over.
fn offsets_and_region(t: &mut String, id: &Identification, source: &FragmentSource) {
    let r = &id.report;
    let s = &r.settings;
    let offsets = match s.offsets {
        _ if r.offsets.is_empty() => "no offset fitted (p = 0)".to_string(),
        OffsetModel::None => "no offset fitted (p = 0)".to_string(),
        OffsetModel::Constant => {
            let o = &r.offsets[0];
            format!(
                "one constant offset p = {} ± {}",
                vector(&o.estimate),
                vector(&o.half_width)
            )
        }
        OffsetModel::PerRun => format!(
            "the hull of the {} experiments' offset intervals",
            r.offsets.len()
        ),
    };
    let _ = writeln!(
        t,
        "# p's range: {offsets}{}.",
        if s.offset_includes_zero {
            ", and 0 (offset_includes_zero)"
        } else {
            ""
        }
    );
    if let Some(nr) = &r.new_run {
        let _ = writeln!(
            t,
            "# A new run: if its offset and the experiments' are exchangeable, its p leaves the range of the"
        );
        let _ = writeln!(
            t,
            "# {} experiments' true offsets with probability <= 2 x {} / ({} + 1) = {:.4} (its rank among",
            nr.experiments, nr.components, nr.experiments, nr.outside_range
        );
        let _ = writeln!(
            t,
            "# {} exchangeable values is uniform); so D holds a new run's d with probability >= 1 - {} x",
            nr.experiments + 1,
            r.intervals_in_d
        );
        let _ = writeln!(
            t,
            "# (1 - {}) - {:.4} = {:.4}.",
            num(s.confidence),
            nr.outside_range,
            nr.d_confidence
        );
    }
    let _ = writeln!(t, "persistent_lower = {}", vector(&r.persistent_lower));
    let _ = writeln!(t, "persistent_upper = {}", vector(&r.persistent_upper));
    let _ = writeln!(
        t,
        "# The operating region D bounds d over: {}. {:.2} % of the transitions lie outside it.",
        OneLine(&source.region),
        100.0 * r.outside_region
    );
    let _ = writeln!(t, "state_lower = {}", vector(&r.state_lower));
    let _ = writeln!(t, "state_upper = {}", vector(&r.state_upper));
    let _ = writeln!(t, "input_lower = {}", vector(&r.input_lower));
    let _ = writeln!(t, "input_upper = {}", vector(&r.input_upper));
    let _ = writeln!(
        t,
        "# By interval arithmetic: D = {} (lower) .. {} (upper); `dsmpc design` prints it.",
        vector(&r.d_lower),
        vector(&r.d_upper)
    );
}

/// The `stochastic` table's head: the residuals W is fitted to.
fn w_residuals(t: &mut String, id: &Identification) {
    let r = &id.report;
    let w = &r.w;
    let _ = writeln!(t, "[uncertainty.stochastic]");
    let _ = writeln!(
        t,
        "# W: the residuals e_k = r_k - d_k after the fit, centred (mean {}; {}).",
        vector(&r.residuals.mean),
        match (
            r.residuals.mean_fitted_away.iter().all(|b| *b),
            r.realizations < r.experiments,
        ) {
            (true, false) => "zero by the fitted offset",
            (true, true) =>
                "of one experiment per realization; over all rows zero by the fitted offset",
            (false, _) => "see the report's zero-mean test",
        }
    );
    if r.realizations < r.experiments {
        let _ = writeln!(
            t,
            "# The {} experiments share {} realizations of w (the controllers of one realization saw the",
            r.experiments, r.realizations
        );
        let _ = writeln!(
            t,
            "# same w): the {} residuals of one experiment per realization (the first) are the independent",
            r.independent_transitions
        );
        let _ = writeln!(
            t,
            "# draws of w that the statistics below, the support's scenario count and the samples use."
        );
    }
    let _ = writeln!(
        t,
        "# Residual covariance {}; E[ww'] of the distribution below {} (largest relative",
        rows(&r.residuals.covariance),
        rows(&w.second_moment)
    );
    let _ = writeln!(
        t,
        "# difference on the diagonal {:.2} %). Distribution: {}.",
        100.0 * w.second_moment_error,
        w.reason
    );
}

/// The law of w, or the blocks tightening from the residuals; true for blocks.
fn w_law(t: &mut String, id: &Identification) -> bool {
    let r = &id.report;
    let w = &r.w;
    let blocks = id.w.tightening() == TighteningSource::Blocks;
    if blocks {
        let _ = writeln!(
            t,
            "# The fitted law above ({}) is an assumption that no confidence statement covers. The",
            w.distribution
        );
        let _ = writeln!(
            t,
            "# tubes come from the residuals themselves instead (tightening = \"blocks\"): step i's eta_w is"
        );
        let _ = writeln!(
            t,
            "# an order statistic of sums over disjoint blocks of i residuals, an upper bound of the true"
        );
        let _ = writeln!(
            t,
            "# quantile with confidence 1 - beta (controller.tightening.beta) per row and step, for any law"
        );
        let _ = writeln!(
            t,
            "# of independent w ({} residuals: step i has floor({}/i) blocks; docs/method.md, \"Tightening",
            w.samples, w.samples
        );
        let _ = writeln!(
            t,
            "# from data\"). `dsmpc identify --tightening distribution` writes the fitted law instead."
        );
        if r.realizations < r.experiments {
            let _ = writeln!(
                t,
                "# The samples are the residuals of one experiment per realization: the experiments of one"
            );
            let _ = writeln!(
                t,
                "# realization repeat its w, which the blocks would count as independent draws."
            );
        }
        let _ = writeln!(t, "distribution = \"empirical\"");
        let _ = writeln!(t, "tightening = \"blocks\"");
    } else {
        let _ = writeln!(
            t,
            "# The tubes assume that w has exactly this law: an assumption that no confidence statement"
        );
        let _ = writeln!(
            t,
            "# covers (the default --tightening blocks computes them from the residuals instead)."
        );
        let _ = writeln!(t, "distribution = \"{}\"", w.distribution);
    }
    if let (false, Some(cov)) = (blocks, &w.gaussian_covariance) {
        let _ = writeln!(
            t,
            "# The Gaussian before truncation: sd per component {} matched so that its truncation to W",
            vector(
                &w.matched_sigma
                    .iter()
                    .map(|v| v.unwrap_or(f64::NAN))
                    .collect::<Vec<_>>()
            )
        );
        let _ = writeln!(
            t,
            "# has the residuals' variance; correlations are the residuals'."
        );
        let _ = writeln!(t, "covariance = {}", rows(cov));
    }
    blocks
}

/// W's support with its scenario-approach bound, and the samples of an empirical w.
fn w_support(t: &mut String, id: &Identification, blocks: bool) {
    let r = &id.report;
    let w = &r.w;
    let support = match w.support {
        SupportShape::Box => "the symmetric box of the residuals' largest magnitudes".to_string(),
        SupportShape::Polytope => format!(
            "the symmetric polytope of {} template directions pushed out to the residuals",
            w.decisions
        ),
    };
    let _ = writeln!(
        t,
        "# Support: {support}, widened by {} %. Scenario approach ({} samples, {} decision",
        num(100.0 * w.margin),
        w.samples,
        w.decisions
    );
    let _ = writeln!(
        t,
        "# variables): with confidence 1 - {}, P[w outside W] <= {:.3e}. `outside_probability` carries",
        num(w.beta),
        w.violation_level
    );
    let _ = writeln!(
        t,
        "# this bound into the promises that need w in W (robust tube MPC's constraints, recursive"
    );
    let _ = writeln!(
        t,
        "# feasibility): `dsmpc verify` and `dsmpc design` state them with probability >= 1 - T x"
    );
    let _ = writeln!(
        t,
        "# outside_probability per run of T steps (union bound over the steps)."
    );
    let _ = writeln!(t, "outside_probability = {}", num(w.violation_level));
    match w.support {
        SupportShape::Box => {
            let lo: Vec<f64> = w.half_widths.iter().map(|c| -c).collect();
            let _ = writeln!(t, "lower = {}", vector(&lo));
            let _ = writeln!(t, "upper = {}", vector(&w.half_widths));
        }
        SupportShape::Polytope => {
            let _ = writeln!(t, "H = {}", rows(&w.polytope_h));
            let _ = writeln!(t, "h = {}", vector(&w.polytope_rhs));
        }
    }
    if let StochasticKind::Empirical { samples } = id.w.kind() {
        let _ = writeln!(
            t,
            "{}",
            if blocks {
                "# The centred residuals in time order, one per row (the simulator draws w from them uniformly)."
            } else {
                "# The centred residuals, one per row: w is drawn from them uniformly (resampling)."
            }
        );
        let _ = writeln!(t, "samples = [");
        for k in 0..samples.ncols() {
            let row: Vec<f64> = samples.column(k).iter().copied().collect();
            let _ = writeln!(t, "  {},", vector(&row));
        }
        let _ = writeln!(t, "]");
    }
}

/// `scenario` (a TOML text) with its `uncertainty` tables replaced by `fragment`: the scenario
/// is parsed as a TOML document (so multi-line arrays, dotted keys and quoted headers are
/// understood), its `uncertainty` key removed with everything under it, and the fragment
/// appended; the rest keeps its layout and comments.
pub fn merge_fragment(scenario: &str, fragment: &str) -> Result<String, IdentifyError> {
    let mut doc = scenario
        .parse::<toml_edit::DocumentMut>()
        .map_err(IdentifyError::Merge)?;
    doc.remove("uncertainty");
    let mut out = doc.to_string();
    if !out.ends_with('\n') {
        out.push('\n');
    }
    out.push('\n');
    out.push_str(fragment);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::{Scenario, DEFAULT_SCENARIO};

    const FRAGMENT: &str = "[uncertainty.deterministic]\nlower = [-0.05, -0.05]\nupper = [0.05, \
        0.05]\n\n[uncertainty.stochastic]\ndistribution = \"uniform\"\nlower = [-0.1, -0.1]\nupper \
        = [0.1, 0.1]\n";

    /// Reviewer's finding: a line-based merge broke on multi-line arrays, dotted keys and
    /// quoted headers. As a TOML document each of them merges, and the result loads with the
    /// fragment's sets.
    #[test]
    fn the_merge_understands_every_toml_layout() {
        let start = DEFAULT_SCENARIO
            .find("[uncertainty.deterministic]")
            .unwrap();
        let end = DEFAULT_SCENARIO.find("[[constraints.state]]").unwrap();
        let (head, tail) = (&DEFAULT_SCENARIO[..start], &DEFAULT_SCENARIO[end..]);
        let layouts = [
            "[uncertainty.stochastic]\ndistribution = \"truncated_gaussian\"\ncovariance = [\n  [0.2, 0.0],\n  [0.0, 0.2],\n]\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\n\n",
            "[\"uncertainty\".stochastic]\ndistribution = \"uniform\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\n[\"uncertainty\".deterministic]\nlower = [0.0, 0.0]\nupper = [0.0, 0.0]\n\n",
        ];
        for (k, middle) in layouts.iter().enumerate() {
            let text = format!("{head}{middle}{tail}");
            Scenario::from_toml_str(&text, "layout").unwrap();
            let merged = merge_fragment(&text, FRAGMENT).unwrap();
            let sc = Scenario::from_toml_str(&merged, "merged")
                .unwrap_or_else(|e| panic!("{k}: {e}\n{merged}"));
            assert_eq!(
                sc.problem.d_set.bounding_box().unwrap().upper()[0],
                0.05,
                "{k}"
            );
            // The rest is kept as written, comments included.
            assert!(merged.contains("# P[x1 <= 2] >= 0.8"), "{k}");
        }
        // Dotted keys at the top level, before any table.
        let dotted = format!(
            "uncertainty.stochastic.distribution = \"uniform\"\nuncertainty.stochastic.lower = [-0.1, -0.1]\nuncertainty.stochastic.upper = [0.1, 0.1]\n{head}{tail}"
        );
        Scenario::from_toml_str(&dotted, "dotted").unwrap();
        let merged = merge_fragment(&dotted, FRAGMENT).unwrap();
        Scenario::from_toml_str(&merged, "merged").unwrap();
        assert!(matches!(
            merge_fragment("a = [", FRAGMENT),
            Err(IdentifyError::Merge(_))
        ));
    }
}
