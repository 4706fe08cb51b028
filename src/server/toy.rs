//! A deterministic toy environment backend (`ridegym/Toy-v0`) for tests and benchmarks of
//! the server, independent of the vehicle physics.
//!
//! Each sub-environment is a point mass on a line: position x (m), speed v (m/s), commanded
//! acceleration a = 2 * clip(action, -1, 1) m/s^2, time step 0.1 s (semi-implicit Euler:
//! v += a dt, x += v dt). It starts at x0 drawn in [0, 1) m from the seed, terminates when
//! x >= target (default 5 m), truncates after `max_steps` (default 200). Reward per step is
//! -0.1 * |target - x| - 0.01 * a^2. Observation: [x, v, target - x, steps / max_steps].
//! NEXT_STEP autoreset: the step after a finished one resets that env, returns its first
//! observation with reward 0 and ignores its action; `reset_ended` instead resets the
//! finished envs at once (same first observation). At episode end the infos carry
//! `episode_return` (float32) and `episode_length` (int64) with their `_` masks.
//! `set_settings` takes effect when the env's next episode starts.
//! Setting `spin_ns` burns that much CPU per env step, to stand in for physics in benchmarks.

use std::time::{Duration, Instant};

use rayon::prelude::*;

use super::backend::{BackendError, BackendFactory, EnvBackend, Spaces, StepBuffers};
use super::protocol::{Infos, NdArray, Settings};

/// The toy env id.
pub const TOY_ENV_ID: &str = "ridegym/Toy-v0";

const DT: f32 = 0.1;
const OBS_DIM: usize = 4;

/// Makes toy vector envs.
#[derive(Debug, Clone, Copy, Default)]
pub struct ToyFactory;

/// Settings of one toy sub-environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToySettings {
    /// Goal position, m, > 0.
    pub target: f32,
    /// Time limit in steps, >= 1.
    pub max_steps: u32,
    /// CPU time burnt per step, ns (benchmarks only).
    pub spin_ns: u64,
}

impl Default for ToySettings {
    fn default() -> Self {
        Self {
            target: 5.0,
            max_steps: 200,
            spin_ns: 0,
        }
    }
}

impl ToySettings {
    /// Parses a settings map (keys not given take their defaults), refusing unknown keys
    /// and out-of-range values.
    pub fn from_map(map: &Settings) -> Result<Self, BackendError> {
        Self::default().merged(map)
    }

    /// These settings with the keys of `map` replaced.
    pub fn merged(self, map: &Settings) -> Result<Self, BackendError> {
        let mut s = self;
        for (key, value) in &map.0 {
            match key.as_str() {
                "target" => {
                    let t = value
                        .as_f64()
                        .filter(|t| t.is_finite() && *t > 0.0 && *t < 1e6);
                    s.target = t.ok_or_else(|| {
                        BackendError::bad_settings(format!(
                            "target must be a number in (0, 1e6) m, got {value}"
                        ))
                    })? as f32;
                }
                "max_steps" => {
                    let m = value
                        .as_u64()
                        .filter(|m| (1..=1_000_000).contains(m))
                        .ok_or_else(|| {
                            BackendError::bad_settings(format!(
                                "max_steps must be an integer in 1..=1000000, got {value}"
                            ))
                        })?;
                    s.max_steps = m as u32;
                }
                "spin_ns" => {
                    s.spin_ns =
                        value
                            .as_u64()
                            .filter(|n| *n <= 1_000_000_000)
                            .ok_or_else(|| {
                                BackendError::bad_settings(format!(
                                    "spin_ns must be an integer in 0..=1e9, got {value}"
                                ))
                            })?;
                }
                other => {
                    return Err(BackendError::bad_settings(format!(
                        "unknown setting {other:?}; allowed: target, max_steps, spin_ns"
                    )));
                }
            }
        }
        Ok(s)
    }
}

#[derive(Debug, Clone)]
struct Sub {
    settings: ToySettings,
    // Set by `set_settings`; becomes `settings` when the next episode starts.
    next_settings: Option<ToySettings>,
    x: f32,
    v: f32,
    steps: u32,
    ret: f32,
    needs_reset: bool,
    rng: u64,
}

fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Sub {
    fn start(&mut self) {
        if let Some(s) = self.next_settings.take() {
            self.settings = s;
        }
        // Top 24 bits give an exactly representable f32 in [0, 1).
        self.x = (splitmix64(&mut self.rng) >> 40) as f32 / (1u64 << 24) as f32;
        self.v = 0.0;
        self.steps = 0;
        self.ret = 0.0;
        self.needs_reset = false;
    }

    fn obs(&self, out: &mut [f32]) {
        out[0] = self.x;
        out[1] = self.v;
        out[2] = self.settings.target - self.x;
        out[3] = self.steps as f32 / self.settings.max_steps as f32;
    }
}

/// A toy vector env (see the module docs).
#[derive(Debug, Clone)]
pub struct ToyVecEnv {
    subs: Vec<Sub>,
    // Episode-end values of the last step, per env (None = not finished in that step).
    finished: Vec<Option<(f32, i64)>>,
}

impl ToyVecEnv {
    /// `settings` has one map per env.
    pub fn new(settings: &[Settings]) -> Result<Self, BackendError> {
        if settings.is_empty() {
            return Err(BackendError::invalid("num_envs must be at least 1"));
        }
        let subs = settings
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let settings = ToySettings::from_map(m)
                    .map_err(|e| BackendError::bad_settings(format!("env {i}: {e}")))?;
                Ok(Sub {
                    settings,
                    next_settings: None,
                    x: 0.0,
                    v: 0.0,
                    steps: 0,
                    ret: 0.0,
                    needs_reset: true,
                    rng: i as u64,
                })
            })
            .collect::<Result<Vec<_>, BackendError>>()?;
        let n = subs.len();
        Ok(Self {
            subs,
            finished: vec![None; n],
        })
    }

    fn infos(&self) -> Infos {
        let mut infos = Infos::new();
        if self.finished.iter().any(Option::is_some) {
            let n = self.finished.len() as u64;
            let ret: Vec<f32> = self
                .finished
                .iter()
                .map(|f| f.map_or(0.0, |f| f.0))
                .collect();
            let len: Vec<i64> = self.finished.iter().map(|f| f.map_or(0, |f| f.1)).collect();
            let mask: Vec<bool> = self.finished.iter().map(Option::is_some).collect();
            infos.insert("episode_return".into(), NdArray::from_f32(vec![n], &ret));
            infos.insert("_episode_return".into(), NdArray::from_bool(vec![n], &mask));
            infos.insert("episode_length".into(), NdArray::from_i64(vec![n], &len));
            infos.insert("_episode_length".into(), NdArray::from_bool(vec![n], &mask));
        }
        infos
    }
}

fn step_one(
    sub: &mut Sub,
    a: f32,
    obs: &mut [f32],
    r: &mut f32,
    te: &mut bool,
    tr: &mut bool,
    fin: &mut Option<(f32, i64)>,
) {
    *fin = None;
    if sub.needs_reset {
        sub.start();
        sub.obs(obs);
        *r = 0.0;
        *te = false;
        *tr = false;
        return;
    }
    spin(sub.settings.spin_ns);
    let acc = 2.0 * a.clamp(-1.0, 1.0);
    sub.v += acc * DT;
    sub.x += sub.v * DT;
    sub.steps += 1;
    let reward = -0.1 * (sub.settings.target - sub.x).abs() - 0.01 * acc * acc;
    sub.ret += reward;
    *r = reward;
    *te = sub.x >= sub.settings.target;
    *tr = !*te && sub.steps >= sub.settings.max_steps;
    if *te || *tr {
        sub.needs_reset = true;
        *fin = Some((sub.ret, i64::from(sub.steps)));
    }
    sub.obs(obs);
}

fn spin(ns: u64) {
    if ns > 0 {
        let start = Instant::now();
        let d = Duration::from_nanos(ns);
        while start.elapsed() < d {
            std::hint::spin_loop();
        }
    }
}

impl EnvBackend for ToyVecEnv {
    fn num_envs(&self) -> usize {
        self.subs.len()
    }

    fn spaces(&self) -> Spaces {
        Spaces {
            obs_low: vec![f32::NEG_INFINITY; OBS_DIM],
            obs_high: vec![f32::INFINITY; OBS_DIM],
            action_low: vec![-1.0],
            action_high: vec![1.0],
        }
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        options: Option<&[Settings]>,
        obs_out: &mut [f32],
    ) -> Result<Infos, BackendError> {
        if let Some(options) = options {
            let parsed = options
                .iter()
                .enumerate()
                .map(|(i, m)| {
                    ToySettings::from_map(m)
                        .map_err(|e| BackendError::bad_settings(format!("env {i}: {e}")))
                })
                .collect::<Result<Vec<_>, _>>()?;
            for (sub, s) in self.subs.iter_mut().zip(parsed) {
                sub.settings = s;
                sub.next_settings = None;
            }
        }
        for (i, (sub, out)) in self
            .subs
            .iter_mut()
            .zip(obs_out.chunks_exact_mut(OBS_DIM))
            .enumerate()
        {
            if let Some(seed) = seed {
                let mut s = seed ^ (i as u64).wrapping_mul(0xA24B_AED4_963E_E407);
                sub.rng = splitmix64(&mut s);
            }
            sub.start();
            sub.obs(out);
        }
        self.finished.iter_mut().for_each(|f| *f = None);
        Ok(Infos::new())
    }

    fn step(&mut self, actions: &[f32], out: StepBuffers<'_>) -> Result<Infos, BackendError> {
        let iter = self
            .subs
            .par_iter_mut()
            .zip(actions.par_iter())
            .zip(out.obs.par_chunks_exact_mut(OBS_DIM))
            .zip(out.reward.par_iter_mut())
            .zip(out.terminated.par_iter_mut())
            .zip(
                out.truncated
                    .par_iter_mut()
                    .zip(self.finished.par_iter_mut()),
            );
        // Splitting only pays when there is work to spread.
        iter.with_min_len(16)
            .for_each(|(((((sub, a), obs), r), te), (tr, fin))| {
                step_one(sub, *a, obs, r, te, tr, fin)
            });
        Ok(self.infos())
    }

    fn reset_ended(&mut self, obs_out: &mut [f32]) -> Result<Infos, BackendError> {
        if obs_out.len() != self.subs.len() * OBS_DIM {
            return Err(BackendError::invalid(format!(
                "obs_out has {} values for {} envs of {OBS_DIM}",
                obs_out.len(),
                self.subs.len()
            )));
        }
        // The same start as the NEXT_STEP autoreset would make (same random stream), only now.
        for (sub, out) in self.subs.iter_mut().zip(obs_out.chunks_exact_mut(OBS_DIM)) {
            if sub.needs_reset {
                sub.start();
                sub.obs(out);
            }
        }
        self.finished.iter_mut().for_each(|f| *f = None);
        Ok(Infos::new())
    }

    fn set_settings(&mut self, index: usize, settings: &Settings) -> Result<(), BackendError> {
        let n = self.subs.len();
        let sub = self.subs.get_mut(index).ok_or_else(|| {
            BackendError::invalid(format!("env_index {index} out of range 0..{n}"))
        })?;
        sub.next_settings = Some(sub.next_settings.unwrap_or(sub.settings).merged(settings)?);
        Ok(())
    }
}

impl BackendFactory for ToyFactory {
    fn env_ids(&self) -> Vec<String> {
        vec![TOY_ENV_ID.to_owned()]
    }

    fn make(
        &self,
        env_id: &str,
        num_envs: usize,
        settings: &[Settings],
    ) -> Result<Box<dyn EnvBackend>, BackendError> {
        if env_id != TOY_ENV_ID {
            return Err(BackendError::invalid(format!(
                "unknown env_id {env_id:?}; available: {TOY_ENV_ID}"
            )));
        }
        if settings.len() != num_envs {
            return Err(BackendError::invalid("one settings map per env expected"));
        }
        Ok(Box::new(ToyVecEnv::new(settings)?))
    }
}
