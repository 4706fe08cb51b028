//! A learned speed policy: the forward pass of an MLP exported by `ridegym-rl export`
//! (`ridegym-mlp-1` JSON, see `ridegym/rl/policy.py`), so the learned row of the protocol's
//! tables runs without Python, torch or training.
//!
//! The document holds the deterministic actor of a stable-baselines3 PPO, SAC or TD3 MLP
//! policy: dense layers (`weight` is `out x in`) with their activations, the observation
//! normalisation it was trained with (VecNormalize's `clip((obs - mean) / sqrt(var + eps))`)
//! and the output map (`clip` to the action bounds for PPO, `tanh` for SAC). The weights are
//! float32 values written as decimals; both this forward pass and the Python one
//! (`MlpForward`) compute in float64 on the same decimals, so they agree to summation order.

use nalgebra::{DMatrix, DVector};
use ridegym_core::env::{Env, EpisodeSettings, EpisodeSummary};
use serde::Deserialize;

use crate::policy::{Policy, PolicyError};

/// The format tag of the exported document.
pub const MLP_FORMAT: &str = "ridegym-mlp-1";

/// The pretrained PPO policy shipped with the Python package (`ridegym.rl.pretrained()`).
pub const PRETRAINED_PPO_JSON: &str =
    include_str!("../../../py-bindings/python/ridegym/rl/weights/ppo.json");

#[derive(Debug, Deserialize)]
struct LayerDoc {
    weight: Vec<Vec<f64>>,
    bias: Vec<f64>,
    activation: String,
}

#[derive(Debug, Deserialize)]
struct NormDoc {
    mean: Vec<f64>,
    var: Vec<f64>,
    clip: f64,
    epsilon: f64,
}

#[derive(Debug, Deserialize)]
struct MlpDoc {
    format: String,
    env_id: String,
    obs_fields: Vec<String>,
    obs_norm: Option<NormDoc>,
    layers: Vec<LayerDoc>,
    output: String,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
}

/// An activation of a dense layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// None.
    Identity,
    /// `tanh`.
    Tanh,
    /// `max(0, x)`.
    Relu,
}

impl Activation {
    fn parse(name: &str) -> Result<Self, PolicyError> {
        match name {
            "identity" => Ok(Self::Identity),
            "tanh" => Ok(Self::Tanh),
            "relu" => Ok(Self::Relu),
            other => Err(bad("layers.activation", other, "identity, tanh, relu")),
        }
    }

    fn apply(self, x: f64) -> f64 {
        match self {
            Self::Identity => x,
            Self::Tanh => x.tanh(),
            Self::Relu => x.max(0.0),
        }
    }
}

fn bad(name: &str, value: impl std::fmt::Display, allowed: &str) -> PolicyError {
    PolicyError::Invalid {
        name: format!("mlp.{name}"),
        value: value.to_string(),
        allowed: allowed.to_string(),
    }
}

/// An exported MLP speed policy.
#[derive(Debug, Clone)]
pub struct MlpPolicy {
    name: String,
    /// The env id it was trained on (e.g. `ridegym/SpeedBumps-v1`).
    pub env_id: String,
    /// The observation fields it reads, in order.
    pub obs_fields: Vec<String>,
    norm: Option<(DVector<f64>, DVector<f64>, f64)>,
    layers: Vec<(DMatrix<f64>, DVector<f64>, Activation)>,
    tanh_output: bool,
    low: f64,
    high: f64,
}

impl MlpPolicy {
    /// Parses a `ridegym-mlp-1` document; `name` is its label in tables.
    pub fn from_json_str(text: &str, name: &str) -> Result<Self, PolicyError> {
        let doc: MlpDoc =
            serde_json::from_str(text).map_err(|e| bad("json", e, "a ridegym-mlp-1 document"))?;
        if doc.format != MLP_FORMAT {
            return Err(bad("format", &doc.format, MLP_FORMAT));
        }
        let mut inputs = doc.obs_fields.len();
        let norm = match doc.obs_norm {
            None => None,
            Some(n) => {
                if n.mean.len() != inputs || n.var.len() != inputs {
                    return Err(bad("obs_norm", n.mean.len(), "one mean and var per field"));
                }
                let std = n
                    .var
                    .iter()
                    .map(|v| (v + n.epsilon).sqrt())
                    .collect::<Vec<_>>();
                Some((DVector::from_vec(n.mean), DVector::from_vec(std), n.clip))
            }
        };
        let mut layers = Vec::with_capacity(doc.layers.len());
        for (i, l) in doc.layers.into_iter().enumerate() {
            let rows = l.weight.len();
            if rows == 0 || l.bias.len() != rows || l.weight.iter().any(|r| r.len() != inputs) {
                return Err(bad(
                    &format!("layers[{i}]"),
                    format!("{rows} rows"),
                    &format!("weight {rows} x {inputs} and bias {rows}"),
                ));
            }
            let w = DMatrix::from_fn(rows, inputs, |r, c| l.weight[r][c]);
            layers.push((
                w,
                DVector::from_vec(l.bias),
                Activation::parse(&l.activation)?,
            ));
            inputs = rows;
        }
        if inputs != 1 || doc.action_low.len() != 1 || doc.action_high.len() != 1 {
            return Err(bad("layers", inputs, "one output (the normalised action)"));
        }
        let tanh_output = match doc.output.as_str() {
            "clip" | "identity" => false,
            "tanh" => true,
            other => return Err(bad("output", other, "clip, identity, tanh")),
        };
        Ok(Self {
            name: name.to_string(),
            env_id: doc.env_id,
            obs_fields: doc.obs_fields,
            norm,
            layers,
            tanh_output,
            low: doc.action_low[0],
            high: doc.action_high[0],
        })
    }

    /// The pretrained PPO policy shipped with the Python package.
    pub fn pretrained() -> Result<Self, PolicyError> {
        Self::from_json_str(PRETRAINED_PPO_JSON, "rl-ppo")
    }

    /// The number of observation fields it reads.
    pub fn obs_dim(&self) -> usize {
        self.obs_fields.len()
    }

    /// The action (in the bounds) for a raw observation.
    pub fn forward(&self, obs: &[f32]) -> Result<f64, PolicyError> {
        if obs.len() != self.obs_dim() {
            return Err(bad(
                "observation",
                format!("{} fields", obs.len()),
                &format!("{} fields ({})", self.obs_dim(), self.env_id),
            ));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(bad(
                &format!("observation.{}", self.obs_fields[i]),
                obs[i],
                "finite",
            ));
        }
        let mut h = DVector::from_iterator(obs.len(), obs.iter().map(|&v| f64::from(v)));
        if let Some((mean, std, clip)) = &self.norm {
            h = (h - mean).component_div(std).map(|v| v.clamp(-clip, *clip));
        }
        for (w, b, act) in &self.layers {
            h = (w * h + b).map(|v| act.apply(v));
        }
        let a = if self.tanh_output { h[0].tanh() } else { h[0] };
        Ok(a.clamp(self.low, self.high))
    }
}

/// Resets `env` (its own settings), runs one episode with `policy` on the env's observation rows
/// (of whatever version the env is: the policy checks their length) and returns the summary.
pub fn run_mlp_episode(env: &mut Env, policy: &MlpPolicy) -> Result<EpisodeSummary, PolicyError> {
    env.reset(None, None)?;
    let budget = env.episode_settings().max_control_steps() + 1;
    for _ in 0..budget {
        let action = policy.forward(env.observation())? as f32;
        let r = env.step(action)?;
        if r.terminated || r.truncated {
            return env.summary().cloned().ok_or(PolicyError::NotEnded(budget));
        }
    }
    Err(PolicyError::NotEnded(budget))
}

impl Policy for MlpPolicy {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, _settings: &EpisodeSettings) -> Result<(), PolicyError> {
        Ok(())
    }

    fn act(&mut self, obs: &[f32; ridegym_core::env::OBS_DIM]) -> Result<f32, PolicyError> {
        Ok(self.forward(obs)? as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = r#"{"format":"ridegym-mlp-1","env_id":"x","obs_fields":["a","b"],
        "obs_norm":{"mean":[1.0,0.0],"var":[4.0,1.0],"clip":10.0,"epsilon":0.0},
        "layers":[{"weight":[[1.0,2.0],[0.5,-1.0]],"bias":[0.0,0.1],"activation":"tanh"},
                  {"weight":[[2.0,-3.0]],"bias":[0.25],"activation":"identity"}],
        "output":"clip","action_low":[-1.0],"action_high":[1.0]}"#;

    /// The forward pass by hand: obs (3, 1) normalises to (1, 1); layer 1 gives tanh(1 + 2)
    /// and tanh(0.5 - 1 + 0.1); layer 2 combines them to 3.38, clipped to the bound 1.
    #[test]
    fn forward_matches_a_hand_computation() {
        let p = MlpPolicy::from_json_str(TINY, "tiny").unwrap();
        let h1 = [3.0f64.tanh(), (-0.4f64).tanh()];
        let want = 2.0 * h1[0] - 3.0 * h1[1] + 0.25;
        let got = p.forward(&[3.0, 1.0]).unwrap();
        assert!(
            (got - want.clamp(-1.0, 1.0)).abs() < 1e-15,
            "{got} vs {want}"
        );
        // obs (1, 0) normalises to 0: the output is 2 tanh(0) - 3 tanh(0.1) + 0.25.
        let want0 = -3.0 * 0.1f64.tanh() + 0.25;
        assert!((p.forward(&[1.0, 0.0]).unwrap() - want0).abs() < 1e-15);
        // The normalised input is clipped at 10: (1e6, -1e6) reads as (10, -10), layer 1
        // saturates at (-1, 1), and -2 - 3 + 0.25 clips to the lower bound.
        assert_eq!(p.forward(&[1e6, -1e6]).unwrap(), -1.0);
    }

    #[test]
    fn bad_documents_and_observations_are_refused_by_name() {
        let wrong = TINY.replace("ridegym-mlp-1", "other");
        assert!(
            MlpPolicy::from_json_str(&wrong, "t")
                .unwrap_err()
                .to_string()
                .contains("mlp.format")
        );
        let shape = TINY.replace("[[2.0,-3.0]]", "[[2.0]]");
        assert!(
            MlpPolicy::from_json_str(&shape, "t")
                .unwrap_err()
                .to_string()
                .contains("layers[1]")
        );
        let p = MlpPolicy::from_json_str(TINY, "t").unwrap();
        assert!(
            p.forward(&[1.0])
                .unwrap_err()
                .to_string()
                .contains("2 fields")
        );
        assert!(
            p.forward(&[f32::NAN, 0.0])
                .unwrap_err()
                .to_string()
                .contains("observation.a")
        );
    }

    #[test]
    fn the_shipped_policy_parses() {
        let p = MlpPolicy::pretrained().unwrap();
        assert!(p.obs_dim() > 0);
        assert!(p.forward(&vec![0.0; p.obs_dim()]).unwrap().abs() <= 1.0);
    }
}
