//! A Monte Carlo study of one or more controllers on a scenario: the library entry point
//! behind `dsmpc run`.

use std::sync::Arc;

use crate::controller::{Controller, Dsrmpc, DsrmpcDesign};
use crate::error::Error;
use crate::plant::schedule_value;
use crate::scenario::{Scenario, ScenarioError};
use crate::sim::{monte_carlo, ControllerFactory, ControllerStatistics, MonteCarloResult};

/// Names of the controllers this build provides.
pub const CONTROLLER_NAMES: &[&str] = &["dsrmpc"];

/// Steps averaged at the end of the horizon for the reported mean output offset.
pub const OFFSET_TAIL_STEPS: usize = 10;

/// A designed controller, ready to be instantiated per realization.
#[derive(Debug, Clone)]
pub enum DesignedController {
    /// DS-RMPC.
    Dsrmpc(Arc<DsrmpcDesign>),
}

impl DesignedController {
    /// Designs the controller `name` for the scenario.
    pub fn design(name: &str, scenario: &Scenario) -> Result<Self, Error> {
        match name {
            "dsrmpc" => Ok(Self::Dsrmpc(Arc::new(DsrmpcDesign::new(
                &scenario.problem,
            )?))),
            other => Err(ScenarioError::Invalid {
                key: "--controller".into(),
                reason: format!(
                    "unknown controller \"{other}\"; available: {}",
                    CONTROLLER_NAMES.join(", ")
                ),
            }
            .into()),
        }
    }

    /// The controller's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Dsrmpc(_) => "dsrmpc",
        }
    }

    /// A factory of fresh instances.
    pub fn factory(&self) -> ControllerFactory {
        match self {
            Self::Dsrmpc(d) => {
                let d = d.clone();
                ControllerFactory {
                    name: "dsrmpc".into(),
                    make: Arc::new(move || {
                        Ok(Box::new(Dsrmpc::new(d.clone())?) as Box<dyn Controller>)
                    }),
                }
            }
        }
    }
}

/// The result of a study.
#[derive(Debug, Clone)]
pub struct Study {
    /// The designed controllers.
    pub controllers: Vec<DesignedController>,
    /// All realizations.
    pub result: MonteCarloResult,
    /// Statistics per controller, in the order of `controllers`.
    pub statistics: Vec<(String, ControllerStatistics)>,
}

/// The first step at which the plant's persistent disturbance is nonzero, if any.
pub fn persistent_switch_step(scenario: &Scenario) -> Option<usize> {
    let mut steps: Vec<usize> = scenario
        .plant
        .persistent
        .iter()
        .map(|e| e.from_step)
        .collect();
    steps.sort_unstable();
    steps.into_iter().find(|&k| {
        schedule_value(&scenario.plant.persistent, k)
            .map(|v| v.iter().any(|x| *x != 0.0))
            .unwrap_or(false)
    })
}

/// Designs the named controllers and runs the scenario's Monte Carlo study (with the
/// scenario's `runs`, `steps` and `seed`, which the caller may have overridden).
pub fn run_study(
    scenario: &Scenario,
    names: &[String],
    progress: &(dyn Fn() + Sync),
) -> Result<Study, Error> {
    let controllers: Vec<DesignedController> = names
        .iter()
        .map(|n| DesignedController::design(n, scenario))
        .collect::<Result<_, _>>()?;
    let factories: Vec<ControllerFactory> = controllers.iter().map(|c| c.factory()).collect();
    let pr = &scenario.problem;
    let result = monte_carlo(
        &factories,
        &scenario.plant,
        pr.model.c(),
        pr.model.d(),
        &pr.w,
        &scenario.simulation,
        progress,
    )?;
    let target = match controllers.first() {
        Some(DesignedController::Dsrmpc(d)) => d.target().clone(),
        None => crate::target::TargetCalculator::new(&pr.model, &pr.controller.r)
            .map_err(crate::design::DesignError::from)?,
    };
    let statistics = result
        .controllers
        .iter()
        .map(|(name, reals)| {
            (
                name.clone(),
                ControllerStatistics::compute(
                    reals,
                    &pr.constraints,
                    &pr.controller.q,
                    &pr.controller.r,
                    &target,
                    OFFSET_TAIL_STEPS,
                ),
            )
        })
        .collect();
    Ok(Study {
        controllers,
        result,
        statistics,
    })
}
