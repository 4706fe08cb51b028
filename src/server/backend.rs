//! What the server needs of an environment: [`BackendFactory`] makes [`EnvBackend`]s.
//!
//! The adaptor onto `ridegym_core::env::VecEnv` lives with the CLI; the server itself knows
//! only these traits, so tests drive it with the deterministic toy backend (`server::toy`,
//! behind the `testing` feature).

use std::fmt;

use super::protocol::{Infos, Settings};

/// Bounds of the single (per sub-environment) observation and action spaces, float32.
#[derive(Debug, Clone, PartialEq)]
pub struct Spaces {
    /// Lower bound of each observation element (may be -inf); its length is obs_dim.
    pub obs_low: Vec<f32>,
    /// Upper bound of each observation element (may be +inf).
    pub obs_high: Vec<f32>,
    /// Lower bound of each action element; its length is action_dim.
    pub action_low: Vec<f32>,
    /// Upper bound of each action element.
    pub action_high: Vec<f32>,
}

impl Spaces {
    /// Observation elements per sub-environment.
    pub fn obs_dim(&self) -> usize {
        self.obs_low.len()
    }

    /// Action elements per sub-environment.
    pub fn action_dim(&self) -> usize {
        self.action_low.len()
    }
}

/// Output buffers of one vector step, each sized for `num_envs` (obs: `num_envs * obs_dim`,
/// row-major).
pub struct StepBuffers<'a> {
    /// Next observations.
    pub obs: &'a mut [f32],
    /// Rewards.
    pub reward: &'a mut [f32],
    /// Episode terminated (goal reached or failure).
    pub terminated: &'a mut [bool],
    /// Episode truncated (time limit).
    pub truncated: &'a mut [bool],
}

/// Which kind of failure a backend reports; the server maps it to an error code.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendErrorKind {
    /// Unknown env id or a request value the backend refuses (`invalid_argument`).
    InvalidArgument,
    /// Episode settings refused (`bad_settings`).
    BadSettings,
    /// The environment failed (`env_error`).
    Env,
}

/// A backend failure with a message naming the problem.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackendError {
    /// Category.
    pub kind: BackendErrorKind,
    /// What went wrong.
    pub message: String,
}

impl BackendError {
    /// An `invalid_argument` failure.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self {
            kind: BackendErrorKind::InvalidArgument,
            message: message.into(),
        }
    }
    /// A `bad_settings` failure.
    pub fn bad_settings(message: impl Into<String>) -> Self {
        Self {
            kind: BackendErrorKind::BadSettings,
            message: message.into(),
        }
    }
    /// An `env_error` failure.
    pub fn env(message: impl Into<String>) -> Self {
        Self {
            kind: BackendErrorKind::Env,
            message: message.into(),
        }
    }
}

impl fmt::Display for BackendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for BackendError {}

/// A vector of `num_envs` sub-environments with NEXT_STEP autoreset, as the in-process
/// `VecEnv`. Runs on a rayon worker, never on the I/O thread.
pub trait EnvBackend: Send {
    /// Number of sub-environments.
    fn num_envs(&self) -> usize;
    /// Single observation and action spaces.
    fn spaces(&self) -> Spaces;
    /// Resets every sub-environment; `options`, when given, has exactly `num_envs` maps.
    /// Writes `num_envs * obs_dim` observations and returns the vector infos.
    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[Settings]>,
        obs_out: &mut [f32],
    ) -> Result<Infos, BackendError>;
    /// Steps every sub-environment with `actions` (`num_envs * action_dim`, finite, already
    /// checked by the server) and returns the vector infos (with `_name` masks).
    fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<Infos, BackendError>;
    /// Resets now the sub-environments whose episode ended in the last step and has not been
    /// autoreset yet, writing their first observations into their rows of `obs_out`
    /// (`num_envs * obs_dim`, holding the last observations); other rows are left alone. The
    /// next `step` then steps those envs instead of autoresetting them. Returns the vector
    /// infos (none for the current backends).
    fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<Infos, BackendError>;
    /// Changes the settings of sub-environment `index` (< `num_envs`, checked by the
    /// server) from its next episode: the keys of `settings` replace the env's current
    /// values, the others stay. A refusal (`bad_settings`) changes nothing.
    fn set_settings(&mut self, index: usize, settings: &Settings) -> Result<(), BackendError>;
}

/// Makes vector environments by id.
pub trait BackendFactory: Send + Sync + 'static {
    /// Ids accepted by [`BackendFactory::make`], advertised in the hello reply.
    fn env_ids(&self) -> Vec<String>;
    /// Makes `num_envs` sub-environments of `env_id`; `settings` has exactly `num_envs`
    /// maps (empty maps mean defaults).
    fn make(
        &self,
        env_id: &str,
        num_envs: usize,
        settings: &[Settings],
    ) -> Result<Box<dyn EnvBackend>, BackendError>;
}
