//! `ridegym simulate`: one episode under a built-in policy (default: constant drive torque,
//! the paper's method A) and its metrics, through `ridegym_control::batch::simulate_watched`,
//! the runner of the Python `ridegym.simulate`; optionally its time series (`--out`) and a
//! rendered video (`--video`, see [`super::video`]).

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use ridegym_control::batch::{EpisodeResult, POLICY_NAMES, PolicySpec, simulate_watched};
use ridegym_core::env::{Env, EpisodeSettings};
use ridegym_core::sim::{Integrator, Outputs};

/// Flags of `ridegym simulate`.
#[derive(Args)]
pub struct SimulateArgs {
    /// Initial speed, km/h (the paper: 25 and 45).
    #[arg(long, default_value_t = 25.0)]
    speed_kmh: f64,
    /// Front torsion-bar stiffness k_f, N m/rad (default: the vehicle file's, 4901).
    #[arg(long)]
    kf: Option<f64>,
    /// Front damper coefficient c_f per side, N s/m (default: the vehicle file's, 4400).
    #[arg(long)]
    cf: Option<f64>,
    /// Rear damper coefficient c_r per side, N s/m (default: the vehicle file's, 7400).
    #[arg(long)]
    cr: Option<f64>,
    /// Vehicle: a TOML vehicle file, or a built-in name (paper, paper-realistic-tyre).
    #[arg(long, default_value = "paper")]
    vehicle: String,
    /// The driver: constant, pid, lqr, or one of the paper's methods A-D (driver and
    /// suspension; then --kf, --cf, --cr are refused).
    #[arg(long, default_value = "constant")]
    policy: String,
    /// Any episode setting as KEY=VALUE, the value in JSON (`--set n_bumps=3 --set
    /// bump_height_range_m=[0.04,0.08]`); the keys of `gym.make`'s settings.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// The env's seed (draws the randomised settings).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Integration step, ms.
    #[arg(long, default_value_t = 1.0)]
    step_ms: f64,
    /// Integrator: rk4 or heun (the episode setting `integrator`).
    #[arg(long, default_value = super::DEFAULT_INTEGRATOR, value_parser = super::parse_integrator)]
    integrator: Integrator,
    /// Simulated-time limit, s.
    #[arg(long, default_value_t = 60.0)]
    time_limit_s: f64,
    /// Write the time series (every step) to this CSV file; columns carry their units.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a rendered video of the episode: an animated GIF, or an MP4 if the path ends in
    /// .mp4 and ffmpeg is on PATH (else a GIF beside it, with a message).
    #[arg(long, value_name = "PATH")]
    video: Option<PathBuf>,
    /// Frames per second of simulated time in the video (GIF: 1 to 100).
    #[arg(long, default_value_t = 20.0)]
    video_fps: f64,
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    json: bool,
}

impl SimulateArgs {
    /// The episode settings these flags describe (refusals name the flag or the key).
    fn settings(&self) -> Result<EpisodeSettings, String> {
        let mut map = serde_json::Map::new();
        let mut put = |key: &str, v: serde_json::Value| map.insert(key.to_string(), v);
        put("initial_speed_kmh", self.speed_kmh.into());
        put("physics_step_s", (self.step_ms * 1e-3).into());
        put("time_limit_s", self.time_limit_s.into());
        put(
            "integrator",
            serde_json::to_value(self.integrator).map_err(|e| e.to_string())?,
        );
        for (key, v) in [("k_f", self.kf), ("c_f", self.cf), ("c_r", self.cr)] {
            if let Some(v) = v {
                put(key, v.into());
            }
        }
        if self.vehicle != "paper" {
            let cfg = super::load_vehicle(&self.vehicle).map_err(|e| format!("--vehicle: {e}"))?;
            put("vehicle_toml", cfg.to_toml_string().into());
        }
        for kv in &self.set {
            let (key, value) = kv
                .split_once('=')
                .ok_or_else(|| format!("--set {kv}: expected KEY=VALUE"))?;
            // A bare word that is not JSON (`reward_measure=rms`) is taken as a string.
            let value = serde_json::from_str(value)
                .unwrap_or_else(|_| serde_json::Value::String(value.to_string()));
            put(key.trim(), value);
        }
        EpisodeSettings::from_map(&map).map_err(|e| e.to_string())
    }
}

fn write_trace(path: &PathBuf, trace: &[Outputs]) -> Result<(), String> {
    let f = std::fs::File::create(path)
        .map_err(|e| format!("cannot create {}: {e}", path.display()))?;
    let mut w = std::io::BufWriter::new(f);
    let io = |e: std::io::Error| e.to_string();
    writeln!(
        w,
        "time_s,x_m,speed_m_per_s,accel_x_m_per_s2,cg_accel_z_m_per_s2,cg_disp_z_m,cg_vel_z_m_per_s,pitch_rad,pitch_rate_rad_per_s,seat_accel_z_m_per_s2,front_axle_x_m,rear_axle_x_m,travel_fl_m,travel_fr_m,travel_rl_m,travel_rr_m,load_fl_n,load_fr_n,load_rl_n,load_rr_n,a_cmd_m_per_s2"
    )
    .map_err(io)?;
    for o in trace {
        let t = o.suspension_travel;
        let l = o.tyre_load;
        writeln!(
            w,
            "{:.4},{:.6},{:.6},{:.6},{:.6},{:.7},{:.6},{:.7},{:.6},{:.6},{:.6},{:.6},{:.7},{:.7},{:.7},{:.7},{:.2},{:.2},{:.2},{:.2},{:.4}",
            o.time, o.x, o.speed, o.accel_x, o.cg_accel_z, o.cg_disp_z, o.cg_vel_z, o.pitch, o.pitch_rate, o.seat_accel_z,
            o.front_axle_x, o.rear_axle_x, t[0], t[1], t[2], t[3], l[0], l[1], l[2], l[3], o.a_cmd
        )
        .map_err(io)?;
    }
    w.flush().map_err(io)
}

fn print_summary(r: &EpisodeResult, settings: &EpisodeSettings, vehicle: &str) {
    println!(
        "ridegym simulate: vehicle '{vehicle}', {:.1} km/h, policy {}, seed {}, integrator {}, step {} ms",
        r.initial_speed_kmh,
        r.policy,
        r.seed,
        settings.integrator.name(),
        settings.physics_step_s * 1e3
    );
    let suspension = |v: Option<f64>| v.map_or("the vehicle's".to_string(), |x| x.to_string());
    println!(
        "  k_f = {} N m/rad, c_f = {} N s/m, c_r = {} N s/m",
        suspension(settings.k_f),
        suspension(settings.c_f),
        suspension(settings.c_r)
    );
    println!("  bump   accel peak (m/s^2)   displacement peak (m)");
    for (i, (a, d)) in r
        .bump_accel_peaks_m_per_s2
        .iter()
        .zip(&r.bump_displacement_peaks_m)
        .enumerate()
    {
        println!("  {:>4}   {:>18.3}   {:>21.4}", i + 1, a, d);
    }
    println!(
        "  mean   {:>18.3}   {:>21.4}",
        r.mean_bump_accel_peak_m_per_s2, r.mean_bump_displacement_peak_m
    );
    let traverse = r
        .traverse_time_s
        .map_or("not reached".to_string(), |t| format!("{t:.3} s"));
    println!(
        "  traverse time {traverse}, final speed {:.2} km/h, completed: {}",
        r.final_speed_m_per_s * 3.6,
        r.completed
    );
    println!(
        "  ISO 2631-1 (CG):   a_w = {:.3} m/s^2, VDV = {:.3} m/s^1.75, crest factor = {:.2}",
        r.weighted_rms_m_per_s2, r.vdv_m_per_s1_75, r.crest_factor
    );
    println!(
        "  ISO 2631-1 (seat): a_w = {:.3} m/s^2, VDV = {:.3} m/s^1.75, crest factor = {:.2}",
        r.seat_weighted_rms_m_per_s2, r.seat_vdv_m_per_s1_75, r.seat_crest_factor
    );
    println!(
        "  max constraint residual {:.1e}, min tyre load {:.0} N",
        r.max_constraint_residual, r.min_tyre_load_n
    );
    if let Some(e) = &r.error {
        println!("  simulation error: {e}");
    }
}

/// Runs `ridegym simulate`.
pub fn run(a: &SimulateArgs) -> Result<(), String> {
    let settings = a.settings()?;
    let policy = PolicySpec::parse(&a.policy, None)
        .map_err(|e| format!("--policy: {e} (allowed: {POLICY_NAMES})"))?;
    let mut trace = Vec::new();
    let keep = a.out.is_some();
    let mut video = match &a.video {
        Some(p) => {
            let (v, note) =
                super::video::VideoRecorder::create(p, a.video_fps, settings.physics_step_s)?;
            if let Some(n) = note {
                eprintln!("{n}");
            }
            Some(v)
        }
        None => None,
    };
    let result = simulate_watched(&settings, &policy, a.seed, &mut |env: &Env| {
        if keep {
            trace.push(*env.simulation().outputs());
        }
        if let Some(v) = &mut video {
            v.observe(env);
        }
    })
    .map_err(|e| e.to_string())?;
    if let Some(p) = &a.out {
        write_trace(p, &trace)?;
    }
    if let Some(v) = video {
        let (path, frames) = v.finish()?;
        // On stderr, so that --json output stays one JSON document.
        eprintln!("video: {} frames to {}", frames, path.display());
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&result).map_err(|e| e.to_string())?
        );
    } else {
        print_summary(&result, &settings, &a.vehicle);
    }
    Ok(())
}
