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
    /// Controllers asked for by name cannot be run on this scenario (robust tube MPC whose
    /// tube leaves no room, an OCP infeasible at x0, …): a study that silently left them out
    /// would answer another question. Allowed, with the reasons reported in
    /// [`crate::study::Study::skipped`], by [`crate::sim::MonteCarloOptions::allow_skip`].
    #[error("{} asked for by name but not run: {}", .controllers.join(", "), .reasons.join("; "))]
    NotRun {
        /// The controllers' names.
        controllers: Vec<String>,
        /// Why, one per controller.
        reasons: Vec<String>,
    },
    /// The study's shard does not split it ([`crate::sim::check_shard`]).
    #[error("shard: {0}")]
    Shard(#[from] crate::sim::ShardError),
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
        matches!(self, Self::Scenario(_) | Self::Design(_) | Self::Shard(_))
    }
}

/// An error for a program's `main`: `fn main() -> Result<(), dsmpc::Report>` lets `?` take any
/// error, and when `main` returns one the process prints its message and every cause below
/// it (`Display` of each [`std::error::Error::source`]), one per line, instead of the `Debug`
/// form of the error enum (`TighteningEmpties { set: … }`) that a `main` returning
/// `Result<(), dsmpc::Error>` prints. The binary itself uses anyhow; this is the library's
/// dependency-free equivalent for users' programs.
pub struct Report(Box<dyn std::error::Error + Send + Sync + 'static>);

impl Report {
    /// The error this report wraps.
    pub fn error(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        &*self.0
    }
}

impl<E: std::error::Error + Send + Sync + 'static> From<E> for Report {
    fn from(e: E) -> Self {
        Self(Box::new(e))
    }
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(c) = cause {
            write!(f, "\n  caused by: {c}")?;
            cause = c.source();
        }
        Ok(())
    }
}

/// The same as `Display`: what `main` prints for a returned error.
impl std::fmt::Debug for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        std::fmt::Display::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: a returned error prints its message and causes, not the enum's Debug.
    #[test]
    fn report_prints_the_chain_not_the_enum() {
        let io = std::io::Error::other("disk on fire");
        #[derive(Debug, thiserror::Error)]
        #[error("reading the scenario")]
        struct Outer(#[source] std::io::Error);
        let r = Report::from(Outer(io));
        assert_eq!(
            format!("{r:?}"),
            "reading the scenario\n  caused by: disk on fire"
        );
        let e: Report = Error::Interrupted { done: 1, total: 2 }.into();
        assert_eq!(
            format!("{e:?}"),
            "interrupted after 1 of 2 realizations; no output written"
        );
    }
}
