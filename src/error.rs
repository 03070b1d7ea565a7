//! The crate-level error: any of the typed errors of the modules.

use thiserror::Error;

use crate::controller::ControllerError;
use crate::design::DesignError;
use crate::scenario::ScenarioError;

/// Any error of the library.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum Error {
    /// The scenario was rejected.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The offline design failed.
    #[error(transparent)]
    Design(#[from] DesignError),
    /// A controller failed online.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The study was stopped (its [`crate::sim::CancelFlag`] was set, e.g. by Ctrl-C) after
    /// `done` of its `total` realizations; nothing of it is reported.
    #[error("interrupted after {done} of {total} realizations; no output written")]
    Interrupted {
        /// Realizations finished.
        done: usize,
        /// Realizations the study (or shard) had to run.
        total: usize,
    },
}

impl Error {
    /// Whether the error is the user's input (exit status 2 in the CLI) rather than a failure
    /// at run time.
    pub fn is_invalid_input(&self) -> bool {
        matches!(self, Self::Scenario(_) | Self::Design(_))
    }
}
