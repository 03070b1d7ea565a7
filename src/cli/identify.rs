//! `dsmpc identify DATA.csv --model SCENARIO --out FRAGMENT.toml`: D and W from data.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use dsmpc::display::{Num, SigNums, SigRows};
use nalgebra::DVector;

use dsmpc::identify::{
    fragment_toml, identify as identify_sets, merge_fragment, ClusterBy, DistributionChoice,
    FragmentSource, IdentifySettings, OffsetModel, SupportShape,
};
use dsmpc::scenario::DEFAULT_SCENARIO;
use dsmpc::sets::BoxSet;
use dsmpc::sim::read_identification_csv;
use dsmpc::study::{identification_region, RegionSource};

/// Arguments of `dsmpc identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// The data: CSV with a header `run,step,x1..xn,u1..um` (as `dsmpc simulate` writes it);
    /// `trajectories.csv` of `dsmpc run` is read as it is.
    pub data: PathBuf,
    /// The scenario whose model (A, B) the data are compared with; the embedded DC-DC
    /// scenario when omitted.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The fragment written: `[uncertainty.deterministic.from_mismatch]` and
    /// `[uncertainty.stochastic]`, every number commented.
    #[arg(long, default_value = "identified.toml")]
    pub out: PathBuf,
    /// Also write the model scenario with its [uncertainty] tables replaced by the fragment.
    #[arg(long)]
    pub merged: Option<PathBuf>,
    /// Write the report into this directory: identify.json and the figure
    /// identify_residuals.svg/.png.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
    /// Transitions dropped at the start of each experiment (a transient, a regime change).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = super::count)]
    pub skip: usize,
    /// How the persistent disturbance p is fitted.
    #[arg(long, value_enum, default_value = "constant")]
    pub offsets: OffsetModel,
    /// Include 0 in p's range (an offset that is sometimes absent).
    #[arg(long)]
    pub offset_includes_zero: bool,
    /// Fix a parameter at 0 instead of fitting it (repeatable): dA[i,j], dB[i,j] or p[i],
    /// 1-based as in the report.
    #[arg(long = "fix", value_name = "PARAM")]
    pub fix: Vec<String>,
    /// Ridge weight (>= 0) on dA and dB, relative to unit-RMS regressors.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub ridge: f64,
    /// Confidence level of each parameter's interval; D is widened by the intervals.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.999)]
    pub confidence: f64,
    /// How the rows are clustered for the standard errors: by realization (the controllers of
    /// one realization of `dsmpc run` share its w), by draw of w, or independent.
    #[arg(long, value_enum, default_value = "realization")]
    pub clusters: ClusterBy,
    /// W's support shape.
    #[arg(long, value_enum, default_value = "box")]
    pub support: SupportShape,
    /// Widen W's support beyond the residuals by this fraction.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub support_margin: f64,
    /// The scenario approach's confidence parameter beta for W's support.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1e-6)]
    pub support_beta: f64,
    /// W's distribution.
    #[arg(long, value_enum, default_value = "auto")]
    pub distribution: DistributionChoice,
    /// Where the designed controller's tubes come from: `blocks` (from the residuals in time
    /// order, a promise for the true law with confidence 1 - beta) or `distribution` (from the
    /// fitted law, an assumption).
    #[arg(long, value_enum, default_value = "blocks")]
    pub tightening: dsmpc::uncertainty::TighteningSource,
    /// Lags of the whiteness test (0: min(20, N/10)).
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = super::count)]
    pub lags: usize,
    /// Where the operating region comes from (the box D bounds d over).
    #[arg(long, value_enum, default_value = "scenario")]
    pub region: RegionSource,
    /// The region's state bounds, overriding --region: comma-separated lower bounds.
    #[arg(long, allow_hyphen_values = true, requires = "state_upper")]
    pub state_lower: Option<String>,
    /// Comma-separated upper bounds of the states.
    #[arg(long, allow_hyphen_values = true, requires = "state_lower")]
    pub state_upper: Option<String>,
    /// The region's input bounds: comma-separated lower bounds.
    #[arg(long, allow_hyphen_values = true, requires = "input_upper")]
    pub input_lower: Option<String>,
    /// Comma-separated upper bounds of the inputs.
    #[arg(long, allow_hyphen_values = true, requires = "input_lower")]
    pub input_upper: Option<String>,
}

fn numbers(flag: &str, text: &str, len: usize) -> anyhow::Result<DVector<f64>> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| {
            let t = t.trim();
            match t.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(x),
                _ => Err(anyhow::anyhow!("--{flag}: `{t}` is not a finite number")),
            }
        })
        .collect::<anyhow::Result<_>>()?;
    if v.len() != len {
        anyhow::bail!(
            "--{flag}: expected {len} comma-separated numbers, found {}",
            v.len()
        );
    }
    Ok(DVector::from_vec(v))
}

fn region_box(flag: &str, lo: &str, hi: &str, len: usize) -> anyhow::Result<BoxSet> {
    let (l, h) = (
        numbers(&format!("{flag}-lower"), lo, len)?,
        numbers(&format!("{flag}-upper"), hi, len)?,
    );
    BoxSet::new(l, h).with_context(|| format!("--{flag}-lower/--{flag}-upper"))
}

/// Parses `dA[i,j]`, `dB[i,j]`, `p[i]` (1-based) into the flags to clear.
fn apply_fix(s: &mut IdentifySettings, fix: &[String], n: usize, m: usize) -> anyhow::Result<()> {
    let mut fa = vec![vec![true; n]; n];
    let mut fb = vec![vec![true; m]; n];
    let mut fp = vec![true; n];
    for f in fix {
        let t = f.trim().replace(' ', "");
        let bad = || {
            anyhow::anyhow!(
                "--fix {f}: expected dA[i,j] (i, j in 1..={n}), dB[i,j] (i in 1..={n}, j in 1..={m}) or p[i]"
            )
        };
        let (name, rest) = t.split_once('[').ok_or_else(bad)?;
        let idx: Vec<usize> = rest
            .strip_suffix(']')
            .ok_or_else(bad)?
            .split(',')
            .map(|v| v.parse::<usize>().map_err(|_| bad()))
            .collect::<anyhow::Result<_>>()?;
        match (name, idx.as_slice()) {
            ("dA", [i, j]) if (1..=n).contains(i) && (1..=n).contains(j) => {
                fa[i - 1][j - 1] = false
            }
            ("dB", [i, j]) if (1..=n).contains(i) && (1..=m).contains(j) => {
                fb[i - 1][j - 1] = false
            }
            ("p", [i]) if (1..=n).contains(i) => fp[i - 1] = false,
            _ => return Err(bad()),
        }
    }
    if !fix.is_empty() {
        s.free_delta_a = Some(fa);
        s.free_delta_b = Some(fb);
        s.free_offsets = Some(fp);
    }
    Ok(())
}

/// The files `identify --report DIR` writes.
const REPORT_FILES: [&str; 3] = [
    "identify.json",
    "identify_residuals.svg",
    "identify_residuals.png",
];

/// Runs the subcommand.
pub fn identify(args: IdentifyArgs) -> anyhow::Result<()> {
    let _locks = claim_outputs(&args)?;
    // The model may lack [uncertainty]: identification makes it. The text is
    // read once, so the merged scenario is the file that was loaded.
    let (model_text, source) = match &args.model {
        Some(p) => (
            dsmpc::scenario::Scenario::read_text(p).map_err(dsmpc::Error::from)?,
            p.display().to_string(),
        ),
        None => (DEFAULT_SCENARIO.to_string(), "the embedded scenario".into()),
    };
    let scenario = dsmpc::scenario::Scenario::from_model_toml_str(&model_text, &source)
        .map_err(dsmpc::Error::from)?;
    let (a, b) = (scenario.problem.model.a(), scenario.problem.model.b());
    let (n, m) = (a.nrows(), b.ncols());
    let mut settings = settings_of(&args);
    apply_fix(&mut settings, &args.fix, n, m)?;

    // The region: flags, else --region (the scenario's from_mismatch by default), else the
    // data; one rule with Python (dsmpc::study::identification_region).
    let states = match (&args.state_lower, &args.state_upper) {
        (Some(l), Some(h)) => Some((
            region_box("state", l, h, n)?,
            "--state-lower/--state-upper".to_string(),
        )),
        _ => None,
    };
    let inputs = match (&args.input_lower, &args.input_upper) {
        (Some(l), Some(h)) => Some((
            region_box("input", l, h, m)?,
            "--input-lower/--input-upper".to_string(),
        )),
        _ => None,
    };
    let text = dsmpc::sim::read_data_file(&args.data)?;
    let data = read_identification_csv(&text, n, m, n + m + 2)
        .with_context(|| format!("{}", args.data.display()))?;
    let source = args.region;
    let (region, region_text) =
        identification_region(&scenario, source, states, inputs, &data, &settings)?;
    let id = identify_sets(a, b, &data, &settings, region.as_ref())?;
    let source = FragmentSource {
        data: args.data.display().to_string(),
        scenario: scenario.name.clone(),
        region: region_text,
    };
    let fragment = fragment_toml(&id, &source);
    let merged = match &args.merged {
        Some(p) => {
            let merged = merge_fragment(&model_text, &fragment)?;
            // The merged scenario must load: a check of the fragment as much as of the merge.
            dsmpc::scenario::Scenario::from_toml_str(&merged, &p.display().to_string())
                .context("the merged scenario does not load")?;
            Some((p, merged))
        }
        None => None,
    };
    check_sizes(&id, &fragment, merged.as_ref().map(|(_, m)| m.as_str()))?;
    dsmpc::report::write_atomic(&args.out, |w| w.write_all(fragment.as_bytes()))
        .with_context(|| format!("writing {}", args.out.display()))?;
    let mut written = vec![args.out.display().to_string()];
    if let Some((p, merged)) = &merged {
        dsmpc::report::write_atomic(p, |w| w.write_all(merged.as_bytes()))
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p.display().to_string());
    }
    if let Some(dir) = &args.report {
        write_report(dir, &id, &scenario.name, n, &mut written)?;
    }
    super::out(&summary_text(&id, &source))?;
    eprintln!("wrote {}", dsmpc::display::OneLine(&written.join(", ")));
    Ok(())
}

/// Claims (checks and locks) every output before any work, and refuses one that is an input
/// or another output; the locks are held while they live.
fn claim_outputs(args: &IdentifyArgs) -> anyhow::Result<Vec<super::output::OutputLock>> {
    let mut outputs: Vec<(&str, PathBuf)> = vec![("--out", args.out.clone())];
    if let Some(p) = &args.merged {
        outputs.push(("--merged", p.clone()));
    }
    if let Some(d) = &args.report {
        super::output::prepare_dir(d, "--report")?;
        for f in REPORT_FILES {
            outputs.push(("--report", d.join(f)));
        }
    }
    let mut inputs: Vec<(&str, &std::path::Path)> = vec![("DATA", &args.data)];
    if let Some(p) = &args.model {
        inputs.push(("--model", p));
    }
    let borrowed: Vec<(&str, &std::path::Path)> =
        outputs.iter().map(|(o, p)| (*o, p.as_path())).collect();
    super::output::refuse_overlaps(&inputs, &borrowed)?;
    outputs
        .iter()
        .map(|(o, p)| super::output::claim_file(p, o, args.force))
        .collect::<anyhow::Result<Vec<_>>>()
}

/// The identification settings the flags name (--fix applied separately).
fn settings_of(args: &IdentifyArgs) -> IdentifySettings {
    IdentifySettings {
        offsets: args.offsets,
        offset_includes_zero: args.offset_includes_zero,
        ridge: args.ridge,
        confidence: args.confidence,
        clusters: args.clusters,
        skip: args.skip,
        support: args.support,
        support_margin: args.support_margin,
        support_beta: args.support_beta,
        distribution: args.distribution,
        whiteness_lags: args.lags,
        tightening: args.tightening,
        ..Default::default()
    }
}

/// Refuses, before anything is written, a scenario text the other commands would refuse to
/// read.
fn check_sizes(
    id: &dsmpc::identify::Identification,
    fragment: &str,
    merged: Option<&str>,
) -> anyhow::Result<()> {
    // A file the other commands refuse to read is no output (the empirical distribution
    // writes every residual).
    let limit = dsmpc::scenario::MAX_SCENARIO_BYTES;
    for (what, len) in [("--out", fragment.len())]
        .into_iter()
        .chain(merged.map(|m| ("--merged", m.len())))
    {
        if len as u64 > limit {
            anyhow::bail!(
                "{what}: the scenario text would be {len} bytes, more than the {limit} a scenario file may have{}",
                if id.report.w.distribution == "empirical" {
                    format!(
                        " (the empirical distribution writes all {} residuals; choose --distribution uniform or truncated-gaussian, or identify from fewer data)",
                        id.report.w.samples
                    )
                } else if matches!(id.w.kind(), dsmpc::uncertainty::StochasticKind::Empirical { .. }) {
                    format!(
                        " (the tightening from data writes all {} residuals; identify from fewer data, or use --tightening distribution for the fitted law, an assumption)",
                        id.report.w.samples
                    )
                } else {
                    String::new()
                }
            );
        }
    }
    Ok(())
}

/// Writes identify.json and the residual figure into `dir` (--report), adding them to
/// `written`.
fn write_report(
    dir: &std::path::Path,
    id: &dsmpc::identify::Identification,
    title: &str,
    n: usize,
    written: &mut Vec<String>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = serde_json::to_string_pretty(&id.report)?;
    let jp = dir.join("identify.json");
    dsmpc::report::write_atomic(&jp, |w| w.write_all(json.as_bytes()))
        .with_context(|| format!("writing {}", jp.display()))?;
    written.push(jp.display().to_string());
    #[cfg(feature = "figures")]
    {
        use dsmpc::report::plots::{write_residual_figure, ResidualFigure, ResidualPanel};
        let r = &id.report;
        let fig = ResidualFigure {
            title: title.to_string(),
            distribution: r.w.distribution.clone(),
            // A noise-free component has no extent in W and nothing to draw.
            panels: (0..n)
                .filter(|i| !r.w.noise_free.contains(i))
                .map(|i| ResidualPanel {
                    name: format!("x{}", i + 1),
                    samples: id
                        .residuals
                        .column(i)
                        .iter()
                        .map(|v| v - r.residuals.mean[i])
                        .collect(),
                    half_width: r.w.half_widths[i],
                    sigma: r.w.matched_sigma[i]
                        .filter(|_| r.w.distribution == "truncated_gaussian"),
                })
                .collect(),
        };
        for p in write_residual_figure(dir, &fig)? {
            written.push(p.display().to_string());
        }
    }
    Ok(())
}

/// The summary's fitted parameters with their intervals, p's range and the joint confidence.
fn mismatch_summary(s: &mut String, r: &dsmpc::identify::IdentificationReport) {
    let _ = writeln!(
        s,
        "\nmismatch d = dA x + dB u + p ({} % intervals; {}):",
        100.0 * r.settings.confidence,
        standard_errors_text(r)
    );
    for p in &r.parameters {
        let _ = writeln!(
            s,
            "  {:<14} {:>12} ± {:<10} (se {:.2e}, classical {:.2e})",
            p.name,
            format!("{:.6}", Num(p.estimate)),
            format!("{:.6}", Num(p.half_width)),
            p.std_error,
            p.classical_std_error
        );
    }
    let _ = writeln!(
        s,
        "  p range        {} .. {}",
        SigNums(&r.persistent_lower, 5),
        SigNums(&r.persistent_upper, 5)
    );
    let _ = writeln!(
        s,
        "  jointly: all {} intervals that enter D hold with probability >= 1 - {} x (1 - {}) = {:.4} (Bonferroni)",
        r.intervals_in_d,
        r.intervals_in_d,
        dsmpc::display::Num(r.settings.confidence),
        r.joint_confidence
    );
    if let Some(nr) = &r.new_run {
        let _ = writeln!(
            s,
            "  a new run (offsets exchangeable across runs): its p leaves the range of the {} \
                experiments' offsets with probability <= 2 x {} / ({} + 1) = {:.4}; D holds its d \
                with probability >= {:.4}",
            nr.experiments, nr.components, nr.experiments, nr.outside_range, nr.d_confidence
        );
    }
}

/// The summary's operating region and D.
fn region_summary(
    s: &mut String,
    r: &dsmpc::identify::IdentificationReport,
    source: &FragmentSource,
) {
    let _ = writeln!(
        s,
        "\nregion ({}): states {} .. {}, inputs {} .. {}",
        source.region,
        SigNums(&r.state_lower, 5),
        SigNums(&r.state_upper, 5),
        SigNums(&r.input_lower, 5),
        SigNums(&r.input_upper, 5)
    );
    let _ = writeln!(
        s,
        "  the merged scenario's OCP keeps x_k in this region (its rows are hard rows tightened for \
            D + W, docs/method.md): a region as small as the data's box can leave no room for them; \
            widen it with --state-lower/--state-upper (D grows with it)"
    );
    let _ = writeln!(
        s,
        "D = {} .. {}",
        SigNums(&r.d_lower, 4),
        SigNums(&r.d_upper, 4)
    );
}

/// The summary's W: support, distribution, tubes, moments and the residuals' tests.
fn w_summary(s: &mut String, r: &dsmpc::identify::IdentificationReport) {
    let w = &r.w;
    let _ = writeln!(
        s,
        "\nW: {} support, half-widths {}; P[w outside W] <= {:.3e} with confidence 1 - {:e} ({} independent residuals)",
        match w.support {
            SupportShape::Box => "box",
            SupportShape::Polytope => "polytope",
        },
        SigNums(&w.half_widths, 5),
        w.violation_level,
        w.beta,
        w.samples
    );
    let _ = writeln!(
        s,
        "   written as outside_probability: the robust promises (every w in W) hold with probability >= 1 - T x {:.3e} per run of T steps",
        w.violation_level
    );
    let _ = writeln!(s, "   distribution {} ({})", w.distribution, w.reason);
    let _ = writeln!(
        s,
        "   tubes: {}",
        match r.settings.tightening {
            dsmpc::uncertainty::TighteningSource::Blocks => format!(
                "from the {} residuals in disjoint blocks (tightening = \"blocks\"): chance constraints for the true law with confidence 1 - beta; the fitted {} is reported, an assumption",
                w.samples, w.distribution
            ),
            dsmpc::uncertainty::TighteningSource::Distribution => format!(
                "from the fitted {} (--tightening distribution): an assumption about w's law, no confidence statement",
                w.distribution
            ),
        }
    );
    let _ = writeln!(
        s,
        "   residual covariance {}",
        SigRows(&r.residuals.covariance, 4)
    );
    let _ = writeln!(s, "   E[ww'] identified   {}", SigRows(&w.second_moment, 4));
    for (i, t) in r.residuals.whiteness.iter().enumerate() {
        if t.autocorrelation.is_empty() {
            let _ = writeln!(
                s,
                "   x{}: mean {:.2e} (se {:.1e}), whiteness not tested (no power: too few consecutive transitions, see the warnings)",
                i + 1,
                r.residuals.mean[i],
                r.residuals.mean_std_error[i]
            );
            continue;
        }
        let _ = writeln!(
            s,
            "   x{}: mean {:.2e} (se {:.1e}), Ljung-Box Q = {:.1} (critical {:.1}): {}",
            i + 1,
            r.residuals.mean[i],
            r.residuals.mean_std_error[i],
            t.ljung_box,
            t.critical,
            if t.white { "white" } else { "NOT white" }
        );
    }
}

/// How the standard errors were computed, in words.
fn standard_errors_text(r: &dsmpc::identify::IdentificationReport) -> String {
    match r.cluster_by {
        ClusterBy::Realization => format!(
            "cluster-robust standard errors, {} clusters by realization, t with {} degrees of freedom",
            r.clusters,
            r.clusters.saturating_sub(1)
        ),
        ClusterBy::Draw => format!(
            "cluster-robust standard errors, {} clusters by draw of w (realization, step), t with {} degrees of freedom",
            r.clusters,
            r.clusters.saturating_sub(1)
        ),
        ClusterBy::Independent => "classical standard errors, rows independent".to_string(),
    }
}

/// The summary `dsmpc identify` prints: the fit, the region, D, W and the warnings.
fn summary_text(id: &dsmpc::identify::Identification, source: &FragmentSource) -> String {
    let r = &id.report;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "identified from {}: {} transitions in {} experiments (skipped {} each), model of {}",
        source.data, r.transitions, r.experiments, r.skipped, source.scenario
    );
    if r.realizations < r.experiments {
        let _ = writeln!(
            s,
            "  the experiments share {} realizations of w: {} transitions of one experiment per realization are the independent draws",
            r.realizations, r.independent_transitions
        );
    }
    mismatch_summary(&mut s, r);
    region_summary(&mut s, r, source);
    w_summary(&mut s, r);
    let _ = writeln!(
        s,
        "\ndata outside the region {:.2} %, fitted d outside D {:.2} %, residuals outside D + W {:.2} %",
        100.0 * r.outside_region,
        100.0 * r.implied_d_outside,
        100.0 * r.residual_outside
    );
    for w in &r.warnings {
        let _ = writeln!(s, "warning: {w}");
    }
    s
}
