//! `dsmpc simulate [SCENARIO] --excitation prbs|gaussian [--closed-loop] --steps T --runs R
//! --out data.csv`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use dsmpc::sets::HPolytope;
use dsmpc::sim::{
    simulate_closed_loop, simulate_open_loop, write_identification_csv, ExcitationError,
    ExcitationField, ExcitationKind, ExcitationSettings,
};

/// Arguments of `dsmpc simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Scenario file (TOML); the embedded DC-DC scenario when omitted. The data come from its
    /// true plant ([plant]) with its W, from simulation.x0.
    pub scenario: Option<PathBuf>,
    /// The excitation signal.
    #[arg(long, value_enum, default_value = "prbs")]
    pub excitation: ExcitationKind,
    /// Amplitude as a fraction in (0, 1] of each input's half-range in U.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.5)]
    pub amplitude: f64,
    /// Closed loop: u = sat(K x + dither) with the scenario's feedback gain K (controller.Q,
    /// controller.R, controller.feedback) and the excitation as the dither around 0. Keeps the
    /// states near the operating point where the open loop would leave it.
    #[arg(long)]
    pub closed_loop: bool,
    /// Steps each input value is held.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true, value_parser = super::count)]
    pub hold: usize,
    /// Steps per experiment.
    #[arg(long, default_value_t = 200, allow_negative_numbers = true, value_parser = super::count)]
    pub steps: usize,
    /// Number of experiments.
    #[arg(long, default_value_t = 10, allow_negative_numbers = true, value_parser = super::count)]
    pub runs: usize,
    /// Seed (experiment r uses the stream r of this seed); the scenario's when omitted.
    #[arg(long, allow_negative_numbers = true, value_parser = super::whole_number)]
    pub seed: Option<u64>,
    /// The CSV file written: `run,step,x1..xn,u1..um` (the layout of trajectories.csv).
    #[arg(long, default_value = "data.csv")]
    pub out: PathBuf,
    /// Replace an existing --out file.
    #[arg(long)]
    pub force: bool,
}

/// Runs the subcommand.
pub fn simulate(args: SimulateArgs) -> anyhow::Result<()> {
    // Checked and locked before any work, as `run` locks its directory.
    let _lock = super::output::claim_file(&args.out, "--out", args.force)?;
    if let Some(sc) = &args.scenario {
        super::output::refuse_overlaps(&[("SCENARIO", sc)], &[("--out", &args.out)])?;
    }
    let scenario = super::load_scenario(&args.scenario)?;
    let c = &scenario.problem.constraints;
    let u_box = HPolytope::new(c.g.clone(), c.g_rhs.clone())
        .and_then(|p| p.bounding_box())
        .context("the bounding box of the input set U")?;
    let excitation = ExcitationSettings {
        kind: args.excitation,
        amplitude: args.amplitude,
        hold: args.hold,
    };
    let seed = args.seed.unwrap_or(scenario.simulation.seed);
    let sizes = (args.steps, args.runs, seed);
    let (pl, w, x0) = (
        &scenario.plant,
        scenario.plant.noise_or(&scenario.problem.w),
        &scenario.simulation.x0,
    );
    let data = if args.closed_loop {
        let fb = dsmpc::design::feedback_design(&scenario.problem)
            .context("the feedback gain of the closed-loop experiments")?;
        simulate_closed_loop(pl, w, &u_box, x0, &fb.k, &excitation, sizes).map_err(flags)?
    } else {
        simulate_open_loop(pl, w, &u_box, x0, &excitation, sizes).map_err(flags)?
    };
    dsmpc::report::write_atomic(&args.out, |w| write_identification_csv(w, &data))
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "wrote {}: {} {} experiments of {} steps of scenario {} ({} excitation, amplitude {}, hold {}, seed {seed})",
        dsmpc::display::OneLine(&args.out.display().to_string()),
        args.runs,
        if args.closed_loop { "closed-loop (dithered feedback)" } else { "open-loop" },
        args.steps,
        scenario.name,
        args.excitation.name(),
        dsmpc::display::Num(args.amplitude),
        args.hold
    );
    Ok(())
}

/// An experiment setting's error in the command line's words: the setting named by its flag.
fn flags(e: ExcitationError) -> anyhow::Error {
    match e {
        ExcitationError::Settings { field, reason } => {
            let flag = match field {
                ExcitationField::Amplitude => "--amplitude",
                ExcitationField::Hold => "--hold",
                ExcitationField::Steps => "--steps",
                ExcitationField::Runs => "--runs",
            };
            dsmpc::Error::from(dsmpc::scenario::ScenarioError::Invalid {
                key: flag.into(),
                reason,
            })
            .into()
        }
        other => other.into(),
    }
}
