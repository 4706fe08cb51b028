//! `ridegym evaluate`: the paper's protocol (methods A-D at 25 and 45 km/h) as tables in the
//! format of its Tables 6 and 7, beside its published numbers.

use std::path::PathBuf;

use clap::Args;
use ridegym_control::learned::{LearnedRun, learned_markdown, run_learned_all};
use ridegym_control::mlp::MlpPolicy;
use ridegym_control::protocol::{ProtocolConfig, ProtocolResult, Suspension, run_protocol};
use ridegym_core::env::EpisodeSettings;
use ridegym_core::sim::Integrator;

/// Options shared by `evaluate` and `reproduce`.
#[derive(Args, Debug, Clone)]
pub struct ProtocolArgs {
    /// Initial speeds, km/h, comma-separated (the paper: 25 and 45).
    #[arg(long, value_delimiter = ',', default_values_t = [25.0, 45.0])]
    pub speeds_kmh: Vec<f64>,
    /// The optimal suspension of methods C and D as `k_f,c_f,c_r` (N m/rad, N s/m, N s/m);
    /// default: the paper's NLPQL result 4607,4270,5800.
    #[arg(long, conflicts_with = "suspension_file")]
    pub suspension: Option<String>,
    /// The optimal suspension from a JSON file with fields k_f, c_f, c_r (as written by
    /// `ridegym optimize`).
    #[arg(long)]
    pub suspension_file: Option<PathBuf>,
    /// Vehicle: a built-in name (paper, paper-realistic-tyre) or a TOML vehicle file.
    #[arg(long, default_value = "paper")]
    pub vehicle: String,
    /// Add the learned row: the pretrained PPO policy shipped with the Python package
    /// (`ridegym.rl.pretrained()`), run on the initial suspension beside method A.
    #[arg(long)]
    pub rl: bool,
    /// Integrator: rk4 or heun (the episode setting `integrator`).
    #[arg(long, default_value = super::DEFAULT_INTEGRATOR, value_parser = super::parse_integrator)]
    pub integrator: Integrator,
}

impl ProtocolArgs {
    /// The protocol configuration these options describe.
    pub fn config(&self, keep_traces: bool) -> Result<ProtocolConfig, String> {
        let mut config = ProtocolConfig {
            keep_traces,
            ..ProtocolConfig::default()
        };
        if self.speeds_kmh.is_empty() {
            return Err("--speeds-kmh: at least one speed".into());
        }
        config.speeds_kmh = self.speeds_kmh.clone();
        if let Some(s) = &self.suspension {
            config.optimal = Suspension::parse(s).map_err(|e| format!("--suspension: {e}"))?;
            config.optimal_source = format!("--suspension {s}");
        }
        if let Some(p) = &self.suspension_file {
            let text = std::fs::read_to_string(p)
                .map_err(|e| format!("--suspension-file {}: {e}", p.display()))?;
            config.optimal = Suspension::from_json_str(&text)
                .map_err(|e| format!("--suspension-file {}: {e}", p.display()))?;
            config.optimal_source = format!("file {}", p.display());
        }
        let mut base = EpisodeSettings {
            integrator: self.integrator,
            ..EpisodeSettings::default()
        };
        if self.vehicle != "paper" {
            let cfg = super::load_vehicle(&self.vehicle).map_err(|e| format!("--vehicle: {e}"))?;
            base.vehicle_toml = Some(cfg.to_toml_string());
        }
        for v in &config.speeds_kmh {
            let mut s = base.clone();
            s.initial_speed_kmh = *v;
            s.validate().map_err(|e| format!("--speeds-kmh {v}: {e}"))?;
        }
        config.base = base;
        Ok(config)
    }
}

/// `ridegym evaluate` options.
#[derive(Args, Debug, Clone)]
pub struct EvaluateArgs {
    /// Protocol options.
    #[command(flatten)]
    pub protocol: ProtocolArgs,
    /// Print the result as JSON (tables, every run's peaks, traverse time, final speed).
    #[arg(long)]
    pub json: bool,
}

/// Runs the protocol and prints its tables.
pub fn run(args: &EvaluateArgs) -> Result<(), String> {
    let config = args.protocol.config(false)?;
    let result: ProtocolResult = run_protocol(&config).map_err(|e| e.to_string())?;
    let learned = if args.protocol.rl {
        Some(learned_runs(&result)?)
    } else {
        None
    };
    if args.json {
        let text = match &learned {
            None => serde_json::to_string_pretty(&result),
            Some(l) => serde_json::to_string_pretty(&serde_json::json!({
                "protocol": result,
                "learned": l,
            })),
        };
        println!("{}", text.map_err(|e| e.to_string())?);
    } else {
        println!("{}", result.to_markdown());
        if let Some(l) = &learned {
            println!("{}", learned_markdown(&result, l));
        }
    }
    Ok(())
}

/// The pretrained policy's runs at the protocol's speeds (`--rl`).
pub fn learned_runs(result: &ProtocolResult) -> Result<Vec<LearnedRun>, String> {
    let policy = MlpPolicy::pretrained().map_err(|e| format!("--rl: {e}"))?;
    run_learned_all(result, &policy).map_err(|e| format!("--rl: {e}"))
}
