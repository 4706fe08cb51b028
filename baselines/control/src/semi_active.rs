//! Damping policies for `ridegym/SemiActive-v0`: observation -> normalised damping action
//! per corner, the classical semi-active baselines, and the runner that drives a
//! [`SemiActiveEnv`] with them.
//!
//! Every policy reads only the env's observation (`ridegym_core::env::semi_active`'s fields,
//! unscaled here with its scales) and, at the start of an episode, the settings (for the
//! vehicle file's damper ranges). Per corner, with v_b the body's vertical velocity above the
//! corner and L' the damper's extension rate (m/s), the wheel's vertical velocity is estimated
//! as `v_w = v_b - L'` (the dampers are near vertical). The laws, in the textbook forms
//! (Karnopp 1974 for skyhook; Valasek 1997 for groundhook; Ahmadian 2004 for the hybrid):
//! - [`Passive`]: a constant command (the passive damper anywhere in the range).
//! - [`Skyhook::OnOff`]: c_max when v_b L' > 0 (the damper can push the body towards rest),
//!   else c_min.
//! - [`Skyhook::Continuous`]: the coefficient that makes the damper force the sky damper's,
//!   `c = c_sky v_b / L'` when v_b L' > 0, else c_min, clipped to [c_min, c_max].
//! - [`Groundhook`]: `c = c_gnd (-v_w) / L'` when -v_w L' > 0, else c_min, clipped.
//! - [`Hybrid`]: `c = G (alpha s_sky + (1 - alpha) s_gnd) / L'` with s_sky = v_b where
//!   v_b L' > 0 (else 0) and s_gnd = -v_w where -v_w L' > 0 (else 0), clipped.
//!
//! A rebound/compression ratio other than 1 scales the coefficient the valve gives in
//! rebound; the laws command the compression coefficient and ignore it.
//!
//! The clipped-optimal LQR on the linearised vehicle, with its Kalman observer, is
//! [`crate::semi_active_lqr::ClippedLqr`].

use ridegym_core::env::semi_active::{OBSERVATION_FIELDS, command_ratios, damper_ranges, scale};
use ridegym_core::env::{EpisodeSummary, SemiActiveEnv, SemiActiveSettings};
use ridegym_core::vehicle::SemiActiveDamperConfig;
use serde::{Deserialize, Serialize};

use crate::policy::PolicyError;

/// First index of the body vertical velocities in the observation.
const OBS_BODY_VEL: usize = 0;
/// First index of the damper extension rates in the observation.
const OBS_TRAVEL_RATE: usize = 12;

/// A damping policy: observation -> normalised damping action, written into `action` (one
/// component per corner or per axle, as the settings say; the speed component, if any, 0).
pub trait DampingPolicy: Send + Sync {
    /// A short name for tables.
    fn name(&self) -> String;
    /// Called at the start of every episode with its settings, before the first act.
    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError>;
    /// The action for `obs`, into `action`.
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), PolicyError>;
}

fn invalid(name: &str, value: impl std::fmt::Display, allowed: &str) -> PolicyError {
    PolicyError::Invalid {
        name: name.to_string(),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// The corner quantities the laws read, unscaled from the observation.
#[derive(Debug, Clone, Copy)]
struct Corner {
    /// Body vertical velocity above the corner, m/s.
    v_body: f64,
    /// Damper extension rate, m/s.
    rate: f64,
}

/// Refuses an observation shorter than SemiActive-v0's or with a non-finite field.
pub(crate) fn check_observation(obs: &[f32]) -> Result<(), PolicyError> {
    if obs.len() < OBSERVATION_FIELDS.len() {
        return Err(invalid(
            "observation",
            format!("{} fields", obs.len()),
            "SemiActive-v0's observation (at least 23 fields)",
        ));
    }
    if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
        return Err(invalid(&format!("observation[{i}]"), obs[i], "finite"));
    }
    Ok(())
}

fn corners(obs: &[f32]) -> Result<[Corner; 4], PolicyError> {
    check_observation(obs)?;
    Ok([0, 1, 2, 3].map(|i| Corner {
        v_body: f64::from(obs[OBS_BODY_VEL + i]) * scale::BODY_VEL_M_PER_S,
        rate: f64::from(obs[OBS_TRAVEL_RATE + i]) * scale::TRAVEL_RATE_M_PER_S,
    }))
}

/// The ranges per corner (FL, FR, RL, RR) of the settings' vehicle.
pub(crate) fn ranges(
    settings: &SemiActiveSettings,
) -> Result<[SemiActiveDamperConfig; 4], PolicyError> {
    let v = settings.episode.vehicle_config()?;
    Ok(damper_ranges(&v)?)
}

/// Writes the normalised commands `u` (FL, FR, RL, RR, in [0, 1]) as the action through the
/// settings' `damper_command_map` (its inverse, with each corner's c_max / c_min from
/// `ranges`): per axle, the mean of the two corners' commands.
pub(crate) fn write_action(
    settings: &SemiActiveSettings,
    ranges: &[SemiActiveDamperConfig; 4],
    u: [f64; 4],
    action: &mut [f32],
) {
    let map = settings.damper_command_map;
    let ratio = command_ratios(ranges);
    let a = |u: f64, corner: usize| map.action(u, ratio[corner]) as f32;
    action.fill(0.0);
    match settings.damper_components() {
        4 => {
            for i in 0..4 {
                action[i] = a(u[i], i);
            }
        }
        _ => {
            action[0] = a(0.5 * (u[0] + u[1]), 0);
            action[1] = a(0.5 * (u[2] + u[3]), 2);
        }
    }
}

/// The normalised command of a wanted coefficient `c` (N s/m), clipped to the range.
fn command(range: &SemiActiveDamperConfig, c: f64) -> f64 {
    range.command_of(c)
}

/// A constant normalised command per axle (front, rear) in [0, 1].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Passive {
    /// Front command in [0, 1].
    pub front: f64,
    /// Rear command in [0, 1].
    pub rear: f64,
    #[serde(skip)]
    state: LawState,
}

impl Passive {
    /// Constant commands (front, rear), each in [0, 1].
    pub fn new(front: f64, rear: f64) -> Result<Self, PolicyError> {
        for (name, u) in [("front", front), ("rear", rear)] {
            if !(0.0..=1.0).contains(&u) {
                return Err(invalid(name, u, "a normalised command in [0, 1]"));
            }
        }
        Ok(Passive {
            front,
            rear,
            state: LawState::default(),
        })
    }

    /// The commands whose coefficients are `c_front`, `c_rear` (N s/m) in the default vehicle's
    /// range (clipped).
    pub fn of_coefficients(
        settings: &SemiActiveSettings,
        c_front: f64,
        c_rear: f64,
    ) -> Result<Self, PolicyError> {
        let r = ranges(settings)?;
        Self::new(r[0].command_of(c_front), r[2].command_of(c_rear))
    }
}

impl DampingPolicy for Passive {
    fn name(&self) -> String {
        format!("passive({:.3},{:.3})", self.front, self.rear)
    }
    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError> {
        self.state.reset(settings)
    }
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), PolicyError> {
        let (f, r) = (self.front, self.rear);
        self.state
            .act(obs, action, |i, _, _| if i < 2 { f } else { r })
    }
}

/// Skyhook control (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Skyhook {
    /// c_max when v_b L' > 0, else c_min.
    OnOff,
    /// `c = c_sky v_b / L'` when v_b L' > 0 (else c_min), clipped; c_sky per axle (front,
    /// rear), N s/m.
    Continuous {
        /// Sky-damper coefficients (front, rear), N s/m.
        c_sky: [f64; 2],
    },
}

/// A law's state: the settings and ranges of the running episode.
#[derive(Debug, Clone, Default)]
struct LawState {
    settings: Option<SemiActiveSettings>,
    ranges: Option<[SemiActiveDamperConfig; 4]>,
}

impl LawState {
    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError> {
        self.ranges = Some(ranges(settings)?);
        self.settings = Some(settings.clone());
        Ok(())
    }

    /// Runs `law(corner index, corner, range) -> normalised command` on every corner.
    fn act(
        &self,
        obs: &[f32],
        action: &mut [f32],
        law: impl Fn(usize, Corner, &SemiActiveDamperConfig) -> f64,
    ) -> Result<(), PolicyError> {
        let (Some(s), Some(r)) = (&self.settings, &self.ranges) else {
            return Err(invalid("policy", "not reset", "reset(settings) before act"));
        };
        let c = corners(obs)?;
        let u = [0, 1, 2, 3].map(|i| law(i, c[i], &r[i]));
        write_action(s, r, u, action);
        Ok(())
    }
}

/// The coefficient `wanted_force_per_rate = numerator / L'` where the sign condition holds,
/// else c_min: the clipped "match the ideal damper" law shared by skyhook, groundhook and
/// hybrid. `numerator` is the ideal damper's force over the coefficient unit (m/s x N s/m).
fn matched(range: &SemiActiveDamperConfig, numerator: f64, rate: f64) -> f64 {
    if numerator * rate > 0.0 {
        command(range, numerator / rate)
    } else {
        0.0
    }
}

/// Skyhook with its state.
#[derive(Debug, Clone)]
pub struct SkyhookPolicy {
    /// The law.
    pub law: Skyhook,
    state: LawState,
}

impl SkyhookPolicy {
    /// A skyhook policy; a continuous one's c_sky must be finite and >= 0.
    pub fn new(law: Skyhook) -> Result<Self, PolicyError> {
        if let Skyhook::Continuous { c_sky } = &law
            && c_sky.iter().any(|c| !(c.is_finite() && *c >= 0.0))
        {
            return Err(invalid("c_sky", format!("{c_sky:?}"), "finite, >= 0 N s/m"));
        }
        Ok(SkyhookPolicy {
            law,
            state: LawState::default(),
        })
    }
}

impl DampingPolicy for SkyhookPolicy {
    fn name(&self) -> String {
        match &self.law {
            Skyhook::OnOff => "skyhook-on-off".into(),
            Skyhook::Continuous { c_sky } => format!("skyhook({:.0},{:.0})", c_sky[0], c_sky[1]),
        }
    }
    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError> {
        self.state.reset(settings)
    }
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), PolicyError> {
        match &self.law {
            Skyhook::OnOff => {
                self.state.act(
                    obs,
                    action,
                    |_, c, _| {
                        if c.v_body * c.rate > 0.0 { 1.0 } else { 0.0 }
                    },
                )
            }
            Skyhook::Continuous { c_sky } => {
                let c_sky = *c_sky;
                self.state.act(obs, action, |i, c, r| {
                    matched(r, c_sky[i / 2] * c.v_body, c.rate)
                })
            }
        }
    }
}

/// Groundhook (continuous): `c = c_gnd (-v_w) / L'` where -v_w L' > 0.
#[derive(Debug, Clone)]
pub struct Groundhook {
    /// Ground-damper coefficients (front, rear), N s/m.
    pub c_gnd: [f64; 2],
    state: LawState,
}

impl Groundhook {
    /// A groundhook policy (c_gnd finite, >= 0).
    pub fn new(c_gnd: [f64; 2]) -> Result<Self, PolicyError> {
        if c_gnd.iter().any(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(invalid("c_gnd", format!("{c_gnd:?}"), "finite, >= 0 N s/m"));
        }
        Ok(Groundhook {
            c_gnd,
            state: LawState::default(),
        })
    }
}

impl DampingPolicy for Groundhook {
    fn name(&self) -> String {
        format!("groundhook({:.0},{:.0})", self.c_gnd[0], self.c_gnd[1])
    }
    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError> {
        self.state.reset(settings)
    }
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), PolicyError> {
        let g = self.c_gnd;
        self.state.act(obs, action, |i, c, r| {
            let v_wheel = c.v_body - c.rate;
            matched(r, -g[i / 2] * v_wheel, c.rate)
        })
    }
}

/// Hybrid skyhook-groundhook: `c = G (alpha s_sky + (1 - alpha) s_gnd) / L'`.
#[derive(Debug, Clone)]
pub struct Hybrid {
    /// Gain G (front, rear), N s/m.
    pub gain: [f64; 2],
    /// Skyhook share alpha in [0, 1].
    pub alpha: f64,
    state: LawState,
}

impl Hybrid {
    /// A hybrid policy (gains finite >= 0, alpha in [0, 1]).
    pub fn new(gain: [f64; 2], alpha: f64) -> Result<Self, PolicyError> {
        if gain.iter().any(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(invalid("gain", format!("{gain:?}"), "finite, >= 0 N s/m"));
        }
        if !(0.0..=1.0).contains(&alpha) {
            return Err(invalid("alpha", alpha, "in [0, 1]"));
        }
        Ok(Hybrid {
            gain,
            alpha,
            state: LawState::default(),
        })
    }
}

impl DampingPolicy for Hybrid {
    fn name(&self) -> String {
        format!(
            "hybrid({:.0},{:.0},alpha={:.2})",
            self.gain[0], self.gain[1], self.alpha
        )
    }
    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError> {
        self.state.reset(settings)
    }
    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), PolicyError> {
        let (g, alpha) = (self.gain, self.alpha);
        self.state.act(obs, action, |i, c, r| {
            let v_wheel = c.v_body - c.rate;
            let s_sky = if c.v_body * c.rate > 0.0 {
                c.v_body
            } else {
                0.0
            };
            let s_gnd = if -v_wheel * c.rate > 0.0 {
                -v_wheel
            } else {
                0.0
            };
            matched(
                r,
                g[i / 2] * (alpha * s_sky + (1.0 - alpha) * s_gnd),
                c.rate,
            )
        })
    }
}

/// A finished episode under a damping policy: the env's summary and this env's return.
#[derive(Debug, Clone)]
pub struct DampingEpisode {
    /// SpeedBumps' summary (Wk RMS, bump peaks, times).
    pub summary: EpisodeSummary,
    /// The SemiActive-v0 return, -(Wk RMS / a_ref)^2 x episode time, s.
    pub episode_return: f64,
}

/// Runs one episode of `env` (reset with `seed`) under `policy`.
pub fn run_damping_episode(
    env: &mut SemiActiveEnv,
    policy: &mut dyn DampingPolicy,
    seed: Option<u64>,
) -> Result<DampingEpisode, PolicyError> {
    let mut obs = env.reset(seed, None)?.to_vec();
    policy.reset(env.episode_settings())?;
    let mut action = vec![0.0f32; env.action_dim()];
    // A generous budget: the time limit bounds the episode anyway.
    let budget = env.speed_bumps().episode_settings().max_control_steps() + 1;
    for _ in 0..budget {
        policy.act(&obs, &mut action)?;
        let r = env.step(&action)?;
        obs.copy_from_slice(env.observation());
        if r.terminated || r.truncated {
            let summary = env
                .summary()
                .cloned()
                .ok_or(PolicyError::NotEnded(budget))?;
            return Ok(DampingEpisode {
                summary,
                episode_return: env.episode_return(),
            });
        }
    }
    Err(PolicyError::NotEnded(budget))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ridegym_core::env::semi_active::CommandMap;

    /// `write_action` inverts the env's map: decoding its action as the env does
    /// (`CommandMap::command`) gives back the law's command, up to the f32 action (bound 1e-6:
    /// a few f32 ulps of a, times du/da <= ln(c_max / c_min) ~ 2.6).
    #[test]
    fn write_action_is_decoded_by_the_env_into_the_laws_command() {
        for map in ["linear", "log"] {
            for action in ["corner", "axle"] {
                let m: serde_json::Map<String, serde_json::Value> = serde_json::from_value(
                    serde_json::json!({"damper_command_map": map, "damper_action": action}),
                )
                .unwrap();
                let s = SemiActiveSettings::from_map(&m).unwrap();
                let r = ranges(&s).unwrap();
                let ratio = command_ratios(&r);
                let u = [0.0, 0.013, 0.5, 1.0];
                let mut a = vec![0.0f32; s.action_dim()];
                write_action(&s, &r, u, &mut a);
                let decode = |k: usize, corner: usize| {
                    s.damper_command_map.command(f64::from(a[k]), ratio[corner])
                };
                let got = if s.damper_components() == 4 {
                    [decode(0, 0), decode(1, 1), decode(2, 2), decode(3, 3)]
                } else {
                    [decode(0, 0), decode(0, 1), decode(1, 2), decode(1, 3)]
                };
                let want = if s.damper_components() == 4 {
                    u
                } else {
                    let (f, b) = (0.5 * (u[0] + u[1]), 0.5 * (u[2] + u[3]));
                    [f, f, b, b]
                };
                for i in 0..4 {
                    assert!(
                        (got[i] - want[i]).abs() <= 1e-6,
                        "{map} {action} corner {i}: {} vs {}",
                        got[i],
                        want[i]
                    );
                }
                assert_eq!(s.damper_command_map == CommandMap::Log, map == "log");
            }
        }
    }
}
