//! `dsmpc run [SCENARIO] [--controller NAME] [--runs N] [--steps T] [--seed S] [--out DIR] [--quiet]`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use dsmpc::qp::QpBackend;
use dsmpc::report::{part_summary, StudyPart, ACCUMULATORS_FILE};
use dsmpc::report::{summary_table, write_figures, write_trajectories_csv};
use dsmpc::sim::MonteCarloOptions;
use dsmpc::study::{controllers_for, persistent_switch_step, run_study_observed};

/// Arguments of `dsmpc run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted.
    pub scenario: Option<PathBuf>,
    /// Controllers to run (repeatable); all when omitted.
    #[arg(long = "controller", value_name = "NAME")]
    pub controllers: Vec<String>,
    /// Number of realizations (overrides simulation.runs).
    #[arg(long)]
    pub runs: Option<usize>,
    /// Steps per realization (overrides simulation.steps).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Base seed (overrides simulation.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// No progress bar and no table.
    #[arg(long)]
    pub quiet: bool,
    /// QP backend: `active-set` (the project's solver, default) or `clarabel`.
    #[arg(long, default_value = "active-set")]
    pub solver: String,
    /// Run only shard I of N (realizations r with r mod N = I), e.g. `--shard 0/4`; merge the
    /// shards' output directories with `dsmpc merge`.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Realizations kept whole for trajectories.csv and the figures (the statistics use all).
    #[arg(long, default_value_t = 1000)]
    pub keep: usize,
}

fn invalid(key: &str, reason: String) -> anyhow::Error {
    dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
        key: key.into(),
        reason,
    })
    .into()
}

/// Parses `I/N` with I < N.
/// `I/N` with 0 ≤ I < N ≤ runs (every shard gets a realization; N ≤ `MAX_RUNS` follows).
fn parse_shard(s: &str, runs: usize) -> anyhow::Result<(usize, usize)> {
    let bad = || {
        invalid(
            "--shard",
            format!("expected I/N with 0 <= I < N, got \"{s}\""),
        )
    };
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let i: usize = i.trim().parse().map_err(|_| bad())?;
    let n: usize = n.trim().parse().map_err(|_| bad())?;
    if n == 0 || i >= n {
        return Err(bad());
    }
    if n > runs {
        return Err(invalid(
            "--shard",
            format!(
                "N = {n} shards exceed the {runs} realizations: shard {runs} would be empty (N <= runs)"
            ),
        ));
    }
    Ok((i, n))
}

/// Runs the subcommand.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let mut scenario = super::load_scenario(&args.scenario)?;
    if let Some(r) = args.runs {
        scenario.simulation.runs = r;
    }
    if let Some(t) = args.steps {
        scenario.simulation.steps = t;
    }
    if let Some(s) = args.seed {
        scenario.simulation.seed = s;
    }
    scenario
        .check_simulation(
            (
                if args.runs.is_some() {
                    "--runs"
                } else {
                    "simulation.runs"
                },
                if args.steps.is_some() {
                    "--steps"
                } else {
                    "simulation.steps"
                },
            ),
            args.keep,
        )
        .map_err(dsmpc::Error::from)?;
    let names = args.controllers.clone();
    let runs = scenario.simulation.runs;
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(runs as u64), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} realizations ({eta} left)")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    };
    let backend = QpBackend::from_name(&args.solver).ok_or_else(|| {
        dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
            key: "--solver".into(),
            reason: format!(
                "unknown solver \"{}\"; expected \"active-set\" or \"clarabel\"",
                args.solver
            ),
        })
    })?;
    let shard = match &args.shard {
        Some(s) => Some(parse_shard(s, runs)?),
        None => None,
    };
    let options = MonteCarloOptions {
        keep: args.keep,
        shard,
    };
    let _lock = super::lock_output_dir(&args.out, "--out")?;
    let design_progress =
        super::progress::DesignProgress::start(&controllers_for(&scenario, &names)?, args.quiet);
    let study = run_study_observed(
        &scenario,
        &names,
        backend,
        &options,
        &|| bar.inc(1),
        &|k, s| design_progress.done(k, s),
    );
    design_progress.finish();
    let study = study?;
    bar.finish_and_clear();
    let part = StudyPart {
        scenario: scenario.name.clone(),
        runs,
        steps: scenario.simulation.steps,
        seed: scenario.simulation.seed,
        epsilon: scenario.problem.constraints.eps_x.clone(),
        shard: shard.unwrap_or((0, 1)),
        controllers: study.result.accumulators.iter().cloned().collect(),
        skipped: study
            .skipped
            .iter()
            .map(|s| (s.kind.name().to_string(), s.reason.clone()))
            .collect(),
        fingerprint: dsmpc::report::scenario_fingerprint(&scenario),
    };
    // The robust and DS-RMPC guarantees assume d_k ∈ D: say so when the true plant left it.
    for (name, st) in &study.statistics {
        let worst = st.d_outside_rate.iter().copied().fold(0.0, f64::max);
        if worst > 0.0 {
            let k = st
                .d_outside_rate
                .iter()
                .position(|&r| r == worst)
                .unwrap_or(0);
            eprintln!(
                "warning: {name}: the true mismatch d_k left D in up to {:.1} % of the realizations (first at step {}, largest excursion {}); guarantees that assume d_k ∈ D are conditional here (summary.json: d_outside_rate, d_max_excursion)",
                100.0 * worst,
                st.d_outside_rate.iter().position(|&r| r > 0.0).unwrap_or(k),
                dsmpc::display::Num(st.d_max_excursion)
            );
        }
    }
    let order: Vec<String> = study.statistics.iter().map(|(n, _)| n.clone()).collect();
    let summary = part_summary(&part, &order);
    let ap = args.out.join(ACCUMULATORS_FILE);
    std::fs::write(&ap, serde_json::to_string(&part)?)
        .with_context(|| format!("writing {}", ap.display()))?;
    let sp = args.out.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("writing {}", sp.display()))?;
    let tp = args.out.join("trajectories.csv");
    write_trajectories_csv(&tp, &study.result)
        .with_context(|| format!("writing {}", tp.display()))?;
    // Figures of an earlier run must not pass for this one's.
    for f in [
        "fig1.svg",
        "violation.svg",
        "phase.svg",
        "fig1.png",
        "violation.png",
        "phase.png",
    ] {
        let p = args.out.join(f);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    let figures = match write_figures(&args.out, &scenario, &study) {
        Ok(paths) => paths
            .iter()
            .filter_map(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
            .collect::<Vec<_>>()
            .join(", "),
        // A diverging closed loop has nothing to draw; its numbers are in the summary
        // (diverged_runs, values_not_summed), which is complete.
        Err(dsmpc::report::plots::PlotError::Invalid(why)) => {
            eprintln!("warning: no figures written: {why}");
            "no figures".to_string()
        }
        Err(e) => {
            return Err(anyhow::Error::new(e)
                .context(format!("writing the figures into {}", args.out.display())))
        }
    };
    if !args.quiet {
        let mut text = format!(
            "scenario {}: {} realizations x {} steps, seed {}\n",
            scenario.name, runs, scenario.simulation.steps, scenario.simulation.seed
        );
        text.push_str(&summary_table(
            &study.statistics,
            runs,
            persistent_switch_step(&scenario),
        ));
        for s in &study.skipped {
            text.push_str(&format!("{} was not run: {}\n", s.kind.name(), s.reason));
        }
        text.push_str(&format!(
            "wrote {}, {} and {figures} in {}\n",
            sp.display(),
            tp.display(),
            args.out.display()
        ));
        super::out(&text)?;
    }
    Ok(())
}
