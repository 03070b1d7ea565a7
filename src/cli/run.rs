//! `dsmpc run [SCENARIO] [--controller NAME] [--runs N] [--steps T] [--seed S] [--out DIR] [--quiet]`.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use dsmpc::qp::QpBackend;
use dsmpc::report::{checksum_hex, part_summary, ShardFiles, StudyPart, ACCUMULATORS_FILE};
use dsmpc::report::{
    figure_frame, fill_runs, fill_statistics, kept_runs, summary_table, write_atomic_bytes,
    write_figure_files, write_trajectories_csv, FigureData,
};
use dsmpc::sim::MonteCarloOptions;
use dsmpc::study::Study;

/// Arguments of `dsmpc run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted.
    pub scenario: Option<PathBuf>,
    #[arg(long = "controller", value_name = "NAME", help = super::CONTROLLER_HELP)]
    pub controllers: Vec<String>,
    /// Number of realizations (overrides simulation.runs).
    #[arg(long, allow_negative_numbers = true, value_parser = super::count)]
    pub runs: Option<usize>,
    /// Steps per realization (overrides simulation.steps).
    #[arg(long, allow_negative_numbers = true, value_parser = super::count)]
    pub steps: Option<usize>,
    /// Base seed (overrides simulation.seed).
    #[arg(long, allow_negative_numbers = true, value_parser = super::whole_number)]
    pub seed: Option<u64>,
    /// Output directory: summary.json (the statistics), accumulators.json (what `dsmpc merge`
    /// adds up), trajectories.csv (the kept realizations) and the figures fig1, violation and
    /// phase (.svg and .png). Must be empty or new, unless --force.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Replace the outputs of an earlier run in --out (other files there are left alone).
    #[arg(long)]
    pub force: bool,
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
    #[arg(long, default_value_t = 1000, allow_negative_numbers = true, value_parser = super::count)]
    pub keep: usize,
    /// Run the other controllers when one named by --controller cannot be run on the scenario
    /// (its reason is printed on stderr); without it the run stops with exit status 3.
    #[arg(long)]
    pub allow_skip: bool,
}

/// An invalid command-line value `key`, as the scenario's errors word it.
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
    match dsmpc::sim::check_shard(i, n, runs) {
        Ok(()) => Ok((i, n)),
        // The library's words for the form are (I, N); the command line's are I/N.
        Err(dsmpc::sim::ShardError::Index { .. }) => Err(bad()),
        Err(e) => Err(invalid("--shard", e.to_string())),
    }
}

/// The file beside summary.json with the figures' frame (everything but the realizations and
/// statistics), from which `merge` draws the merged study's figures.
pub(crate) const FIGURES_FILE: &str = "figures.json";

/// Writes the figures, and names the files written for the closing line. Data that cannot be
/// drawn (a diverging closed loop) is a warning, not a failure: its numbers are in the
/// summary (diverged_runs, values_not_summed), which is complete.
pub(crate) fn figures_written(
    dir: &std::path::Path,
    data: &FigureData,
) -> anyhow::Result<(String, Vec<String>)> {
    match write_figure_files(dir, data) {
        Ok(paths) => {
            let names: Vec<String> = paths
                .iter()
                .filter_map(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
                .collect();
            Ok((names.join(", "), names))
        }
        Err(dsmpc::report::PlotError::Invalid(why)) => {
            eprintln!("warning: no figures written: {why}");
            Ok(("no figures".to_string(), Vec::new()))
        }
        Err(e) => {
            Err(anyhow::Error::new(e)
                .context(format!("writing the figures into {}", dir.display())))
        }
    }
}

/// The time left, once the rate is known. indicatif's `{eta}` extrapolates from the first
/// realizations, which include the threads' warm-up, and said "26m left" for a 1 s study; the
/// estimate is shown after 1 s and 1 % of the realizations (at least 2).
fn eta_left(state: &indicatif::ProgressState, w: &mut dyn std::fmt::Write) {
    let text = eta_text(
        state.elapsed(),
        state.pos(),
        state.len().unwrap_or(0),
        state.eta(),
    );
    let _ = w.write_str(&text);
}

/// The text of [`eta_left`] after `elapsed` with `pos` of `len` realizations done, given the
/// extrapolated `eta`.
fn eta_text(elapsed: std::time::Duration, pos: u64, len: u64, eta: std::time::Duration) -> String {
    if elapsed.as_secs_f64() < 1.0 || pos < (len / 100).max(2) {
        "estimating time left".to_string()
    } else {
        format!("{} left", indicatif::HumanDuration(eta))
    }
}

/// The line above the table: the scenario and what the table covers (a shard says which
/// share of which study it is).
pub(crate) fn study_header(part: &StudyPart) -> String {
    let what = if part.shard.1 > 1 {
        format!(
            "shard {}/{}: {} of the study's {} realizations",
            part.shard.0,
            part.shard.1,
            part.realizations(),
            part.runs
        )
    } else {
        format!("{} realizations", part.runs)
    };
    format!(
        "scenario {}: {what} x {} steps, seed {}\n",
        part.scenario, part.steps, part.seed
    )
}

/// Runs the subcommand.
pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let scenario = super::load_scenario(&args.scenario)?
        .with_overrides(
            &dsmpc::scenario::StudyOverrides {
                runs: args.runs,
                steps: args.steps,
                seed: args.seed,
            },
            args.keep,
            &super::flag,
        )
        .map_err(dsmpc::Error::from)?;
    super::warn_unreachable_setpoints(&scenario);
    let names = args.controllers.clone();
    let runs = scenario.simulation.runs;
    let bar = progress_bar(args.quiet, runs);
    let backend = solver_backend(&args.solver)?;
    let shard = match &args.shard {
        Some(s) => Some(parse_shard(s, runs)?),
        None => None,
    };
    let options = MonteCarloOptions {
        keep: args.keep,
        shard,
        cancel: Some(super::interrupt_flag()),
        allow_skip: args.allow_skip,
    };
    let _lock = super::lock_output_dir(&args.out, "--out", args.force)?;
    refuse_scenario_among_outputs(&args)?;
    let kinds = match super::parse_controllers(&names)? {
        named if named.is_empty() => scenario.controllers.clone(),
        named => named,
    };
    let design_progress = super::progress::DesignProgress::start(&kinds, args.quiet);
    let tick = || bar.inc(1);
    let designed = |k, s| design_progress.done(k, s);
    let mut builder = Study::builder(&scenario)
        .backend(backend)
        .options(options)
        .progress(&tick)
        .observer(&designed);
    if !names.is_empty() {
        builder = builder.controllers(&kinds);
    }
    let study = builder.run();
    design_progress.finish();
    let study = study.inspect_err(|e| super::explain_tube_failure(&scenario, &kinds, e))?;
    bar.finish_and_clear();
    let part = dsmpc::report::study_part(&scenario, &study, shard.unwrap_or((0, 1)));
    warn_assumptions_failed(&study);
    let (part, figures) = write_outputs(&args, &scenario, &study, part)?;
    // A setpoint a controller cannot reach after its tightening: said once per controller.
    for u in dsmpc::study::untrackable_setpoints(&scenario, &study.designs) {
        eprintln!("warning: {}", dsmpc::display::OneLine(&u.to_string()));
    }
    // A controller left out changes what the study answers: said on stderr, --quiet or not.
    for s in &study.skipped {
        eprintln!("warning: {} was not run: {}", s.kind.name(), s.explained());
    }
    if !args.quiet {
        let mut text = study_header(&part);
        text.push_str(&summary_table(
            &study.statistics,
            part.realizations(),
            part.switch_step,
        ));
        text.push_str(&format!(
            "wrote summary.json, {ACCUMULATORS_FILE}, trajectories.csv, {FIGURES_FILE} and {figures} in {}\n",
            args.out.display()
        ));
        super::out(&text)?;
    }
    Ok(())
}

/// The progress bar of the realizations: hidden with --quiet or when stderr is no terminal.
fn progress_bar(quiet: bool, runs: usize) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(runs as u64), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} realizations ({left})")
                .map(|s| s.with_key("left", eta_left))
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    }
}

/// Refuses a scenario file that is one of the outputs in --out, which the run would overwrite.
fn refuse_scenario_among_outputs(args: &RunArgs) -> anyhow::Result<()> {
    if let Some(sc) = &args.scenario {
        let outs: Vec<PathBuf> = super::OUTPUT_FILES
            .iter()
            .map(|f| args.out.join(f))
            .collect();
        let outs: Vec<(&str, &std::path::Path)> =
            outs.iter().map(|p| ("--out", p.as_path())).collect();
        super::output::refuse_overlaps(&[("SCENARIO", sc)], &outs)?;
    }
    Ok(())
}

/// The QP backend named by --solver.
fn solver_backend(solver: &str) -> anyhow::Result<QpBackend> {
    Ok(QpBackend::from_name(solver).ok_or_else(|| {
        dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
            key: "--solver".into(),
            reason: format!(
                "unknown solver \"{}\"; expected \"active-set\" or \"clarabel\"",
                solver
            ),
        })
    })?)
}

/// Warns, on stderr, where the study left what the guarantees assume: d_k ∈ D, (x_k, u_k) in
/// the operating region D was derived over, and w_k ∈ W.
fn warn_assumptions_failed(study: &Study) {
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
                "warning: {name}: the true mismatch d_k left D in up to {:.1} % of the realizations \
                    (first at step {}, largest excursion {}); guarantees that assume d_k ∈ D are \
                    conditional here (summary.json: d_outside_rate, d_max_excursion)",
                100.0 * worst,
                st.d_outside_rate.iter().position(|&r| r > 0.0).unwrap_or(k),
                dsmpc::display::Num(st.d_max_excursion)
            );
        }
    }
    // D holds only over the region it was derived over.
    for (name, st) in &study.statistics {
        let worst = st.region_outside_rate.iter().copied().fold(0.0, f64::max);
        if worst > 0.0 {
            eprintln!(
                "warning: {name}: (x_k, u_k) left the operating region D was derived over in up to \
                    {:.1} % of the realizations per step (first at step {}, largest excursion {}); \
                    D does not bound the mismatch there, so guarantees that assume d_k ∈ D are \
                    conditional (summary.json: region_outside_rate, region_max_excursion)",
                100.0 * worst,
                st.region_outside_rate.iter().position(|&r| r > 0.0).unwrap_or(0),
                dsmpc::display::Num(st.region_max_excursion)
            );
        }
    }
    // Likewise w_k ∈ W, which can fail only when the plant draws its own noise.
    if let Some((name, st)) = study.statistics.first() {
        let worst = st.w_outside_rate.iter().copied().fold(0.0, f64::max);
        if worst > 0.0 {
            eprintln!(
                "warning: the plant's noise ([plant.noise]) left the model's W in up to {:.1} % of \
                    the realizations per step (largest excursion {}); guarantees that assume w_k ∈ \
                    W are conditional here (summary.json: w_outside_rate, w_max_excursion; first \
                    controller {name})",
                100.0 * worst,
                dsmpc::display::Num(st.w_max_excursion)
            );
        }
    }
}

/// Writes summary.json, trajectories.csv, figures.json, accumulators.json and the figures into
/// --out and removes the stale outputs of an earlier run; returns the part with its files'
/// record and the figures' names for the closing line.
fn write_outputs(
    args: &RunArgs,
    scenario: &dsmpc::scenario::Scenario,
    study: &Study,
    part: StudyPart,
) -> anyhow::Result<(StudyPart, String)> {
    let order: Vec<String> = study.statistics.iter().map(|(n, _)| n.clone()).collect();
    let summary = part_summary(&part, &order);
    let sp = args.out.join("summary.json");
    write_atomic_bytes(&sp, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("writing {}", sp.display()))?;
    let tp = args.out.join("trajectories.csv");
    let trajectories = write_trajectories_csv(&tp, &study.result)
        .with_context(|| format!("writing {}", tp.display()))?;
    // The part of the figures that does not depend on the realizations, for `merge`.
    let frame = figure_frame(scenario, &study.designs);
    let frame_text = serde_json::to_string(&frame)?;
    let fp = args.out.join(FIGURES_FILE);
    write_atomic_bytes(&fp, frame_text.as_bytes())
        .with_context(|| format!("writing {}", fp.display()))?;
    // accumulators.json last: it records the checksums of the bytes just written, which
    // `merge` checks the files against. A run interrupted before this point leaves an earlier
    // run's record beside new files, which `merge` then refuses instead of mixing them.
    let mut part = part;
    part.files = Some(ShardFiles {
        keep: args.keep,
        trajectories,
        figures: checksum_hex(frame_text.as_bytes()),
    });
    let ap = args.out.join(ACCUMULATORS_FILE);
    write_atomic_bytes(&ap, serde_json::to_string(&part)?.as_bytes())
        .with_context(|| format!("writing {}", ap.display()))?;
    let mut data = frame;
    fill_statistics(&mut data, &study.statistics, part.realizations());
    fill_runs(&mut data, &kept_runs(&study.result));
    let (figures, figure_files) = figures_written(&args.out, &data)?;
    let mut written = vec![
        "summary.json",
        ACCUMULATORS_FILE,
        "trajectories.csv",
        FIGURES_FILE,
    ];
    written.extend(figure_files.iter().map(String::as_str));
    super::remove_stale_outputs(&args.out, &written)?;
    Ok((part, figures))
}

#[cfg(test)]
mod tests {
    use super::eta_text;
    use std::time::Duration;

    #[test]
    fn time_left_waits_for_one_second_and_one_percent() {
        let eta = Duration::from_secs(1560);
        let early = "estimating time left";
        // The first realizations of a 1 s study: "26 minutes" would be the warm-up talking.
        assert_eq!(eta_text(Duration::from_millis(200), 500, 1000, eta), early);
        // One second, but fewer than 1 % of 100 000 realizations.
        assert_eq!(eta_text(Duration::from_secs(2), 999, 100_000, eta), early);
        // At least two realizations, however small the study.
        assert_eq!(eta_text(Duration::from_secs(5), 1, 10, eta), early);
        assert_eq!(
            eta_text(Duration::from_secs(2), 1000, 100_000, eta),
            "26 minutes left"
        );
    }
}
