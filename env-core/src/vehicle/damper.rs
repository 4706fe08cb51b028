//! Continuously variable (semi-active) dampers: the vehicle file's range and lag per axle
//! ([`SemiActiveDamperConfig`]) and the commanded coefficient's first-order lag
//! ([`DamperLag`]).
//!
//! Model, per damper: a normalised command u in [0, 1] asks for the compression coefficient
//! `c = c_min + u (c_max - c_min)` (N s/m); in rebound (extension) the coefficient is
//! `rebound_to_compression x c`. The valve follows the command through a first-order lag
//! `tau u_eff' = u_cmd - u_eff`, u_cmd held between commands. The force along the damper is
//! `c(u_eff, sign of L') x L'` (tension-positive, L the top-to-bottom mount length), as the
//! passive element's `c L'`.
//!
//! Integration of the lag: the lag is linear and its input piecewise constant, so its exact
//! solution `u_eff(t) = u_cmd + (u_eff(t_k) - u_cmd) exp(-(t - t_k) / tau)` is evaluated at each
//! Runge-Kutta stage's own time ([`DamperLag::effective`]). This is what carrying u_eff in the
//! integrated state would approximate, without its error; and since u_eff is continuous in t
//! (for tau > 0) the first-same-as-last reuse of the previous step's evaluation stays valid
//! when a command changes. With tau = 0 the coefficient jumps; the simulation then drops the
//! reused evaluation (`VehicleModel::command_dampers` says when).
//!
//! The passive vehicle is the special case c_min = c_max (and a ratio of 1): the coefficient is
//! then `c_min + u x 0 = c_min` exactly, whatever the command and lag, and the run equals the
//! passive vehicle with `damper_n_s_per_m = c_min` bit for bit (tests/semi_active_damper.rs).

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, check_range};

/// Largest damper coefficient accepted anywhere in the vehicle file, N s/m.
pub const DAMPER_COEFFICIENT_MAX: f64 = 1.0e5;
/// Allowed range of `lag_time_constant_s`, s.
pub const LAG_TIME_CONSTANT_RANGE_S: [f64; 2] = [0.0, 0.2];
/// Allowed range of `rebound_to_compression`.
pub const REBOUND_RATIO_RANGE: [f64; 2] = [0.1, 10.0];

fn one() -> f64 {
    1.0
}

/// One axle's continuously variable dampers (`[front.semi_active_damper]`,
/// `[rear.semi_active_damper]` in the vehicle file). Used only when the dampers are commanded
/// (the SemiActive env); passive runs use `damper_n_s_per_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemiActiveDamperConfig {
    /// Compression coefficient at command 0 (valve fully open), N s/m.
    pub c_min_n_s_per_m: f64,
    /// Compression coefficient at command 1 (valve closed), N s/m; at least c_min.
    pub c_max_n_s_per_m: f64,
    /// Rebound (extension) coefficient over compression coefficient, at every command
    /// (default 1: symmetric).
    #[serde(default = "one")]
    pub rebound_to_compression: f64,
    /// Time constant of the valve's first-order lag, s (0: the coefficient follows at once).
    pub lag_time_constant_s: f64,
}

impl SemiActiveDamperConfig {
    /// Checks every field; `prefix` is the table's dotted path for the error's key.
    pub fn validate(&self, prefix: &str) -> Result<(), CoreError> {
        check_range(
            &format!("{prefix}.c_min_n_s_per_m"),
            self.c_min_n_s_per_m,
            0.0,
            DAMPER_COEFFICIENT_MAX,
        )?;
        check_range(
            &format!("{prefix}.c_max_n_s_per_m"),
            self.c_max_n_s_per_m,
            self.c_min_n_s_per_m,
            DAMPER_COEFFICIENT_MAX,
        )?;
        check_range(
            &format!("{prefix}.rebound_to_compression"),
            self.rebound_to_compression,
            REBOUND_RATIO_RANGE[0],
            REBOUND_RATIO_RANGE[1],
        )?;
        check_range(
            &format!("{prefix}.lag_time_constant_s"),
            self.lag_time_constant_s,
            LAG_TIME_CONSTANT_RANGE_S[0],
            LAG_TIME_CONSTANT_RANGE_S[1],
        )?;
        Ok(())
    }

    /// The coefficient (N s/m) at the effective normalised command `u_eff` and the damper's
    /// length rate `rate` (m/s, extension positive: rebound).
    pub fn coefficient(&self, u_eff: f64, rate: f64) -> f64 {
        let c = self.c_min_n_s_per_m + u_eff * (self.c_max_n_s_per_m - self.c_min_n_s_per_m);
        if rate > 0.0 && self.rebound_to_compression != 1.0 {
            c * self.rebound_to_compression
        } else {
            c
        }
    }

    /// The normalised command whose compression coefficient is `c` (N s/m), clamped to [0, 1]
    /// (0 when c_min = c_max).
    pub fn command_of(&self, c: f64) -> f64 {
        let span = self.c_max_n_s_per_m - self.c_min_n_s_per_m;
        if span > 0.0 {
            ((c - self.c_min_n_s_per_m) / span).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// The first-order lag of one damper's normalised command (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DamperLag {
    /// Time constant, s.
    tau: f64,
    /// The command held since `t_k`.
    u_cmd: f64,
    /// The effective command at `t_k`.
    u_k: f64,
    /// Time of the last command, s.
    t_k: f64,
}

impl DamperLag {
    /// A lag of time constant `tau` (s), settled at `u` at time `t` (s).
    pub fn settled(tau: f64, u: f64, t: f64) -> Self {
        DamperLag {
            tau,
            u_cmd: u,
            u_k: u,
            t_k: t,
        }
    }

    /// The effective command at time `t` (s, not before the last command): the lag's exact
    /// solution under the held command.
    pub fn effective(&self, t: f64) -> f64 {
        if self.tau <= 0.0 {
            self.u_cmd
        } else if self.u_k == self.u_cmd {
            // Settled: no exp, and exactly u_cmd.
            self.u_cmd
        } else {
            self.u_cmd + (self.u_k - self.u_cmd) * (-(t - self.t_k) / self.tau).exp()
        }
    }

    /// Commands `u` from time `t` (s) on. The effective command is continuous at `t` unless
    /// tau = 0.
    pub fn command(&mut self, u: f64, t: f64) {
        self.u_k = self.effective(t);
        self.u_cmd = u;
        self.t_k = t;
    }

    /// The command being followed.
    pub fn commanded(&self) -> f64 {
        self.u_cmd
    }
}
