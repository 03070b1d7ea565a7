//! `dsmpc run [SCENARIO] [--controller NAME] [--runs N] [--steps T] [--seed S] [--out DIR] [--quiet]`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use dsmpc::qp::QpBackend;
use dsmpc::report::{summary_json, summary_table, write_figures, write_trajectories_csv};
use dsmpc::study::{persistent_switch_step, run_study_with};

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
}

/// Runs the subcommand.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let mut scenario = super::load_scenario(&args.scenario)?;
    if let Some(r) = args.runs {
        if r == 0 {
            return Err(dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
                key: "--runs".into(),
                reason: "must be at least 1".into(),
            })
            .into());
        }
        scenario.simulation.runs = r;
    }
    if let Some(t) = args.steps {
        if t == 0 {
            return Err(dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
                key: "--steps".into(),
                reason: "must be at least 1".into(),
            })
            .into());
        }
        scenario.simulation.steps = t;
    }
    if let Some(s) = args.seed {
        scenario.simulation.seed = s;
    }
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
    let study = run_study_with(&scenario, &names, backend, &|| bar.inc(1))?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the output directory {}", args.out.display()))?;
    let eps = scenario.problem.constraints.eps_x.clone();
    let mut summary = summary_json(
        &scenario.name,
        runs,
        scenario.simulation.steps,
        scenario.simulation.seed,
        &study.statistics,
        &eps,
    );
    if !study.skipped.is_empty() {
        let mut sk = serde_json::Map::new();
        for s in &study.skipped {
            sk.insert(
                s.kind.name().into(),
                serde_json::Value::from(s.reason.clone()),
            );
        }
        summary["skipped"] = serde_json::Value::Object(sk);
    }
    let sp = args.out.join("summary.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("writing {}", sp.display()))?;
    let tp = args.out.join("trajectories.csv");
    write_trajectories_csv(&tp, &study.result)
        .with_context(|| format!("writing {}", tp.display()))?;
    write_figures(&args.out, &scenario, &study)
        .with_context(|| format!("writing the figures into {}", args.out.display()))?;
    if !args.quiet {
        println!(
            "scenario {}: {} realizations x {} steps, seed {}",
            scenario.name, runs, scenario.simulation.steps, scenario.simulation.seed
        );
        print!(
            "{}",
            summary_table(&study.statistics, runs, persistent_switch_step(&scenario))
        );
        for s in &study.skipped {
            println!("{} was not run: {}", s.kind.name(), s.reason);
        }
        println!(
            "wrote {}, {} and fig1.svg, violation.svg, phase.svg in {}",
            sp.display(),
            tp.display(),
            args.out.display()
        );
    }
    Ok(())
}
