//! The typed errors of ridegym-core. Every fallible public function returns [`CoreError`].

use thiserror::Error;

/// An error of the physics core. Bad user input names the field and its allowed range.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CoreError {
    /// A setting or a file value is out of its allowed range (or not finite).
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    InvalidValue {
        /// Dotted path of the field, e.g. `front.torsion_bar_stiffness`.
        field: String,
        /// The offending value as text.
        value: String,
        /// The allowed range or set, as text.
        allowed: String,
    },
    /// An action is not finite, or a batch of actions has the wrong length.
    #[error("invalid action: {value} (allowed: {allowed})")]
    InvalidAction {
        /// The offending action (or batch length) as text.
        value: String,
        /// What is allowed, as text.
        allowed: String,
    },
    /// `step` was called after the episode ended, before `reset`.
    #[error("step called after the episode ended: reset() before stepping again")]
    EpisodeEnded,
    /// A TOML file could not be parsed (unknown field, wrong type, syntax).
    #[error("could not parse {what}: {message}")]
    Parse {
        /// Which file kind: `vehicle file`, `road file`.
        what: String,
        /// The parser's message, which names the field and line.
        message: String,
    },
    /// A model is inconsistent (topology, constraints) in a way the user can fix.
    #[error("invalid model: {0}")]
    Model(String),
    /// The position constraints could not be solved (Newton-Raphson did not converge).
    #[error(
        "loop-closure constraints did not converge: residual {residual:e} after {iterations} iterations"
    )]
    ConstraintsNotConverged {
        /// Constraint residual norm at the last iteration (m or m^2).
        residual: f64,
        /// Iterations done.
        iterations: usize,
    },
    /// The mass matrix or the constraint Jacobian became singular.
    #[error("singular system: {0}")]
    Singular(String),
    /// The state became non-finite: the simulation cannot go on.
    #[error("non-finite state at t = {time} s: {what}")]
    NonFinite {
        /// Simulated time (s).
        time: f64,
        /// Which quantity was non-finite.
        what: String,
    },
}

/// Who is at fault for a [`CoreError`], the one classification every front end maps onto its
/// own error types (Python's exception tree, the server's error codes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A setting, option or input file is unknown, mistyped or out of range.
    InvalidSetting,
    /// An action is not finite or has the wrong length.
    InvalidAction,
    /// A call out of order (a step after the episode ended).
    Usage,
    /// The simulation could not be built or go on.
    Simulation,
}

impl CoreError {
    /// The kind of this error (see [`ErrorKind`]).
    pub fn kind(&self) -> ErrorKind {
        match self {
            CoreError::InvalidValue { .. } | CoreError::Parse { .. } | CoreError::Model(_) => {
                ErrorKind::InvalidSetting
            }
            CoreError::InvalidAction { .. } => ErrorKind::InvalidAction,
            CoreError::EpisodeEnded => ErrorKind::Usage,
            CoreError::ConstraintsNotConverged { .. }
            | CoreError::Singular(_)
            | CoreError::NonFinite { .. } => ErrorKind::Simulation,
        }
    }

    /// Builds an [`CoreError::InvalidValue`].
    pub fn invalid(
        field: impl Into<String>,
        value: impl ToString,
        allowed: impl Into<String>,
    ) -> Self {
        CoreError::InvalidValue {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

/// Checks that `value` is finite and within `[lo, hi]`, else an [`CoreError::InvalidValue`]
/// naming `field`.
pub fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<f64, CoreError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(value)
    } else {
        Err(CoreError::invalid(
            field,
            value,
            format!("finite, in [{lo}, {hi}]"),
        ))
    }
}
