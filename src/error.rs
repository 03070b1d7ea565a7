//! The crate-level error: any of the typed errors of the modules.

use thiserror::Error;

use crate::controller::ControllerError;
use crate::design::DesignError;
use crate::scenario::ScenarioError;

/// Any error of the library.
#[derive(Debug, Error, Clone, PartialEq)]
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
}

impl Error {
    /// Whether the error is the user's input (exit status 2 in the CLI) rather than a failure
    /// at run time.
    pub fn is_invalid_input(&self) -> bool {
        matches!(self, Self::Scenario(_) | Self::Design(_))
    }
}
