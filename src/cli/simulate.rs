//! `ridegym simulate`: one run at constant drive torque (the paper's method A) and its metrics.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;
use ridegym_core::sim::{Integrator, Outputs, RunSummary, SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;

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
    /// Road: a TOML road file (default: the paper's five 60 mm x 400 mm bumps, 10 m apart).
    #[arg(long)]
    road: Option<PathBuf>,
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
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    json: bool,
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

fn print_summary(s: &RunSummary, cfg: &VehicleConfig, speed_kmh: f64) {
    println!(
        "ridegym simulate: vehicle '{}', {:.1} km/h, constant drive torque (method A)",
        cfg.name, speed_kmh
    );
    println!(
        "  k_f = {} N m/rad, c_f = {} N s/m, c_r = {} N s/m, tyre {} kN/m",
        cfg.front.torsion_bar_stiffness_n_m_per_rad,
        cfg.front.damper_n_s_per_m,
        cfg.rear.damper_n_s_per_m,
        cfg.tyre.radial_stiffness_n_per_m / 1e3
    );
    println!("  bump   accel peak (m/s^2)   displacement peak (m)");
    for (i, (a, d)) in s.accel_peaks.iter().zip(&s.displacement_peaks).enumerate() {
        println!("  {:>4}   {:>18.3}   {:>21.4}", i + 1, a, d);
    }
    println!(
        "  mean   {:>18.3}   {:>21.4}",
        s.mean_accel_peak, s.mean_displacement_peak
    );
    println!(
        "  traverse time {:.3} s, final speed {:.2} km/h, completed: {}",
        s.traverse_time_s,
        s.final_speed_m_per_s * 3.6,
        s.completed
    );
    println!(
        "  ISO 2631-1 (CG):   a_w = {:.3} m/s^2, VDV = {:.3} m/s^1.75, crest factor = {:.2}",
        s.comfort.weighted_rms, s.comfort.vdv, s.comfort.crest_factor
    );
    println!(
        "  ISO 2631-1 (seat): a_w = {:.3} m/s^2, VDV = {:.3} m/s^1.75, crest factor = {:.2}",
        s.seat_comfort.weighted_rms, s.seat_comfort.vdv, s.seat_comfort.crest_factor
    );
    println!(
        "  max constraint residual {:.1e}, min tyre load {:.0} N",
        s.max_constraint_residual, s.min_tyre_load_n
    );
}

/// Runs `ridegym simulate`.
pub fn run(a: &SimulateArgs) -> Result<(), String> {
    let mut cfg = super::load_vehicle(&a.vehicle)?;
    for (path, v, flag) in [
        ("front.torsion_bar_stiffness_n_m_per_rad", a.kf, "--kf"),
        ("front.damper_n_s_per_m", a.cf, "--cf"),
        ("rear.damper_n_s_per_m", a.cr, "--cr"),
    ] {
        if let Some(v) = v {
            cfg.set(path, v).map_err(|e| format!("{flag}: {e}"))?;
        }
    }
    let road = super::load_road(&a.road)?;
    let settings = SimSettings {
        physics_step_s: a.step_ms * 1e-3,
        initial_speed_m_per_s: a.speed_kmh / 3.6,
        integrator: a.integrator,
        ..SimSettings::default()
    };
    if !(a.speed_kmh.is_finite() && (0.0..=144.0).contains(&a.speed_kmh)) {
        return Err(format!("--speed-kmh: {} (allowed: 0 to 144)", a.speed_kmh));
    }
    let mut sim = Simulation::new(&cfg, &road, &settings).map_err(|e| e.to_string())?;
    let trace_every = if a.out.is_some() { 1 } else { 0 };
    let result = sim
        .run(|_| 0.0, 0.1, a.time_limit_s, trace_every)
        .map_err(|e| e.to_string())?;
    if let Some(p) = &a.out {
        write_trace(p, &result.trace)?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&result.summary).map_err(|e| e.to_string())?
        );
    } else {
        print_summary(&result.summary, &cfg, a.speed_kmh);
    }
    Ok(())
}
