//! The learned row of the protocol's tables (`ridegym reproduce --rl`, `ridegym evaluate
//! --rl`): the pretrained policy ([`MlpPolicy::pretrained`]) drives each protocol speed on the
//! initial suspension, like method A, and its peaks are set beside A's. No training: the
//! weights ship with the package.

use ridegym_core::env::{Env, EnvVersion, EpisodeSettings};
use serde::Serialize;

use crate::mlp::{MlpPolicy, run_mlp_episode};
use crate::policy::{Policy, PolicyError};
use crate::protocol::{Method, ProtocolConfig, ProtocolResult, percent_change};

/// One run of the learned policy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LearnedRun {
    /// The policy's label.
    pub policy: String,
    /// The env id it was trained on.
    pub env_id: String,
    /// Initial speed (km/h).
    pub speed_kmh: f64,
    /// Peak |a_z| per bump (m/s^2).
    pub peaks_m_per_s2: Vec<f64>,
    /// Their mean (m/s^2).
    pub mean_peak_m_per_s2: f64,
    /// Traverse time (s); `None` if the road was not finished.
    pub traverse_time_s: Option<f64>,
    /// Final speed (km/h).
    pub final_speed_kmh: f64,
}

/// The episode settings of `env_id` over the protocol's `base` (road, vehicle, suspension and
/// speed stay the protocol's; the version selects the action map, reward and observation).
pub fn settings_for_env_id(
    env_id: &str,
    base: &EpisodeSettings,
) -> Result<EpisodeSettings, PolicyError> {
    match env_id {
        "ridegym/SpeedBumps-v0" => Ok(base.clone()),
        "ridegym/SpeedBumps-v1" => Ok(with_version_fields(base, EnvVersion::V1)),
        other => Err(PolicyError::Invalid {
            name: "mlp.env_id".into(),
            value: other.into(),
            allowed: "ridegym/SpeedBumps-v0 or ridegym/SpeedBumps-v1".into(),
        }),
    }
}

/// `base` with the fields that `version` gives other defaults (env version, action limits,
/// speed floor, reward measure; see [`EpisodeSettings::defaults_for`]): the physics, road and
/// suspension stay `base`'s, so the learned row drives the same episode as method A.
pub fn with_version_fields(base: &EpisodeSettings, version: EnvVersion) -> EpisodeSettings {
    let v = EpisodeSettings::defaults_for(version);
    EpisodeSettings {
        env_version: v.env_version,
        a_brake_max_m_per_s2: v.a_brake_max_m_per_s2,
        a_drive_max_m_per_s2: v.a_drive_max_m_per_s2,
        min_speed_kmh: v.min_speed_kmh,
        reward_measure: v.reward_measure,
        ..base.clone()
    }
}

/// Runs `policy` at `speed_kmh` on the protocol's initial suspension (seed 0; the protocol's
/// settings draw nothing).
pub fn run_learned(
    config: &ProtocolConfig,
    policy: &MlpPolicy,
    speed_kmh: f64,
) -> Result<LearnedRun, PolicyError> {
    let mut settings = settings_for_env_id(&policy.env_id, &config.initial.apply(&config.base))?;
    settings.initial_speed_kmh = speed_kmh;
    settings.initial_speed_range_kmh = None;
    let mut env = Env::new(settings, 0)?;
    let s = run_mlp_episode(&mut env, policy)?;
    Ok(LearnedRun {
        policy: policy.name().to_string(),
        env_id: policy.env_id.clone(),
        speed_kmh,
        peaks_m_per_s2: s.bump_accel_peaks_m_per_s2.clone(),
        mean_peak_m_per_s2: s.mean_bump_accel_peak_m_per_s2,
        traverse_time_s: s.traverse_time_s,
        final_speed_kmh: s.final_speed_m_per_s * 3.6,
    })
}

/// The learned policy at every speed of `result`'s protocol.
pub fn run_learned_all(
    result: &ProtocolResult,
    policy: &MlpPolicy,
) -> Result<Vec<LearnedRun>, PolicyError> {
    result
        .tables
        .iter()
        .map(|t| run_learned(&result.config, policy, t.speed_kmh))
        .collect()
}

fn time_cell(t: Option<f64>) -> String {
    t.map_or("not finished".to_string(), |t| format!("{t:.3}"))
}

/// The learned column beside method A, one table per speed (Markdown), in the layout of the
/// paper's Tables 6 and 7 ("value (change vs A %)").
pub fn learned_markdown(result: &ProtocolResult, runs: &[LearnedRun]) -> String {
    let mut out = String::from(
        "Learned policy (the pretrained PPO of `ridegym.rl.pretrained()`, no training), initial \
         suspension, beside method A:\n\n",
    );
    for run in runs {
        let Some(a) = result
            .tables
            .iter()
            .find(|t| t.speed_kmh == run.speed_kmh)
            .and_then(|t| t.run(Method::A))
        else {
            continue;
        };
        out.push_str(&format!(
            "At {} km/h ({}, trained on {}):\n\n| | A | RL |\n|---|---|---|\n",
            run.speed_kmh, run.policy, run.env_id
        ));
        let mut rows: Vec<(String, f64, f64)> = a
            .peaks_m_per_s2
            .iter()
            .zip(&run.peaks_m_per_s2)
            .enumerate()
            .map(|(i, (x, y))| (format!("Peak {}", i + 1), *x, *y))
            .collect();
        rows.push((
            "Mean value".into(),
            a.mean_peak_m_per_s2,
            run.mean_peak_m_per_s2,
        ));
        for (label, x, y) in rows {
            let change = percent_change(y, x).map_or("n/a".into(), |c| format!("{c:+.2}%"));
            out.push_str(&format!("| {label} | {x:.2} | {y:.2} ({change}) |\n"));
        }
        out.push_str(&format!(
            "| Traverse time (s) | {} | {} |\n| Final speed (km/h) | {:.2} | {:.2} |\n\n",
            time_cell(a.traverse_time_s),
            time_cell(run.traverse_time_s),
            a.final_speed_kmh,
            run.final_speed_kmh
        ));
    }
    out
}
