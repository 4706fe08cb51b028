//! `ridegym bench`: the product's headless benchmark for small machines. Medians of `--repeats`
//! runs of: one derivative evaluation, one physics step with each integrator, the paper's
//! 25 km/h run with each (wall time, real-time factor) and with Heun on the obstacle physics
//! schedule (its wall time and its evaluations against the fixed schedule's), and the vector
//! env's env steps/s at
//! 1 and `--threads` threads; then the server against the same backend in-process (alternating
//! rounds, `ridegym::server::bench`) and the suspension study's wall time (once: it is the
//! study `reproduce` runs). The states and loops are `ridegym_core::bench`'s, the ones the
//! criterion benches time. A Markdown table on stdout; `--json` writes the figures,
//! `--compare` prints the ratios against an earlier JSON (a figure the older run lacks shows
//! `-`).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ridegym_core::bench::{
    EvaluationFixture, paper_run_simulation, paper_run_simulation_scheduled, run_paper_road,
    simulation_on_first_bump, vec_env_loop_s,
};
use ridegym_core::env::{EnvVersion, EpisodeSettings};
use ridegym_core::sim::{Integrator, PhysicsSchedule};
use serde::{Deserialize, Serialize};

use super::optimize::{OptimizeArgs, run_with_progress, study_of};
use ridegym::server::bench::bench_loopback;
use ridegym::server::protocol::Settings;
use ridegym::server::ridegym_backend::{RideGymFactory, SPEED_BUMPS_ENV_ID};

/// Options of `ridegym bench`.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Repeats of every measurement (the figures are their medians), at least 1.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Threads of the vector env's second measurement (default: one per CPU).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Vector-env sizes (sub-envs), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = vec![1, 16, 64])]
    pub num_envs: Vec<usize>,
    /// Control steps (0.1 s each) per vector-env measurement. The default covers a whole
    /// default SpeedBumps-v1 episode (73 steps at the constant action, then auto-reset): a
    /// window from the reset alone would time only the run-in, which is cheaper than the
    /// bumps (fewer Newton-Raphson iterations, and all double steps under `obstacle`).
    #[arg(long, default_value_t = 80)]
    pub vec_steps: usize,
    /// The vector env's integrator: rk4 or heun (SpeedBumps-v1's default settings otherwise).
    #[arg(long, default_value = super::DEFAULT_INTEGRATOR, value_parser = super::parse_integrator)]
    pub integrator: Integrator,
    /// The vector env's physics schedule: fixed or obstacle (the setting `physics_schedule`;
    /// obstacle only with --integrator heun).
    #[arg(long, default_value = "fixed", value_parser = super::parse_physics_schedule)]
    pub physics_schedule: PhysicsSchedule,
    /// Write the figures as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print the ratios of this run's figures to those of an earlier `--json` file.
    #[arg(long)]
    pub compare: Option<PathBuf>,
    /// Seconds of each server measurement (in-process and remote alternate within it); 0
    /// skips the server.
    #[arg(long, default_value_t = 2.0)]
    pub server_seconds: f64,
    /// Skip the suspension study's time (about a minute on 2 idle cores).
    #[arg(long)]
    pub no_study: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// One integrator's figures.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IntegratorFigures {
    /// The integrator (the `integrator` setting's value).
    pub integrator: String,
    /// One 1 ms step on the first bump, us.
    pub step_us: f64,
    /// The whole 25 km/h run over the five bumps, wall time, s.
    pub run_25kmh_wall_s: f64,
    /// Its real-time factor: simulated s / wall s.
    pub run_25kmh_real_time_factor: f64,
}

/// The 25 km/h run with Heun on the obstacle physics schedule.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObstacleScheduleFigure {
    /// Wall time of the run, s.
    pub run_25kmh_wall_s: f64,
    /// Its real-time factor: simulated s / wall s.
    pub run_25kmh_real_time_factor: f64,
    /// Derivative evaluations of the run (a count: the same on every machine).
    pub evaluations: u64,
    /// Those of the same run on the fixed schedule.
    pub fixed_schedule_evaluations: u64,
}

/// One vector-env measurement.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct VecEnvFigure {
    /// Sub-envs.
    pub num_envs: usize,
    /// Threads.
    pub threads: usize,
    /// Env steps (control steps x sub-envs) per second of wall time.
    pub env_steps_per_s: f64,
}

/// The server against the same backend in-process, one vector size.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ServerFigure {
    /// Sub-envs.
    pub num_envs: usize,
    /// Env steps per second calling the backend in-process.
    pub in_process_env_steps_per_s: f64,
    /// Env steps per second through `ridegym serve` over loopback TCP.
    pub remote_env_steps_per_s: f64,
}

/// The suspension study of `reproduce` (LHS, RSM, NLPQL, the true full factorial), run once.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyFigure {
    /// Wall time of the whole study, s.
    pub wall_s: f64,
    /// Simulations it ran.
    pub simulations: usize,
    /// Simulation threads.
    pub threads: usize,
}

/// Everything `ridegym bench` measured (the `--json` file).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchReport {
    /// When the run started, s since the Unix epoch (UTC).
    pub unix_time_s: u64,
    /// The 1-minute load average at the start (Linux `/proc/loadavg`; `None` elsewhere).
    pub load_average_1min: Option<f64>,
    /// CPUs available to the process.
    pub cpus: usize,
    /// Repeats per figure (each figure is their median).
    pub repeats: usize,
    /// Simulated time of the 25 km/h run, s.
    pub run_25kmh_simulated_s: f64,
    /// One derivative evaluation of the 16-DOF vehicle on the first bump, us.
    pub derivative_evaluation_us: f64,
    /// Per integrator: RK4, then Heun.
    pub integrators: Vec<IntegratorFigures>,
    /// Heun's 25 km/h run on the obstacle schedule (`None` in files of older runs).
    #[serde(default)]
    pub heun_obstacle_schedule: Option<ObstacleScheduleFigure>,
    /// The vector env's integrator.
    pub vec_env_integrator: String,
    /// The vector env's physics schedule (`fixed` in files of older runs).
    #[serde(default = "fixed_schedule")]
    pub vec_env_physics_schedule: String,
    /// The vector env, each size at 1 and at `threads` threads.
    pub vec_env: Vec<VecEnvFigure>,
    /// The server (SpeedBumps-v0's defaults) against in-process, per size (empty if skipped;
    /// `default` so that JSON files of older runs still load for `--compare`).
    #[serde(default)]
    pub server: Vec<ServerFigure>,
    /// Median round trip of a 1-env step through the server, us.
    #[serde(default)]
    pub server_step_round_trip_us: Option<f64>,
    /// Median in-process 1-env step (the physics of that round trip), us.
    #[serde(default)]
    pub server_step_in_process_us: Option<f64>,
    /// The study's time (`None` if skipped).
    #[serde(default)]
    pub study: Option<StudyFigure>,
}

fn fixed_schedule() -> String {
    PhysicsSchedule::Fixed.setting_name().to_owned()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Median over `repeats` of `once()` (each a measured time or rate).
fn median_of(
    repeats: usize,
    bar: &ProgressBar,
    mut once: impl FnMut() -> Result<f64, String>,
) -> Result<f64, String> {
    let mut v = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        v.push(once()?);
        bar.inc(1);
    }
    Ok(median(v))
}

/// Wall time per call of `f`, us, over a batch of `n` calls.
fn per_call_us(
    n: usize,
    mut f: impl FnMut() -> Result<(), ridegym_core::CoreError>,
) -> Result<f64, String> {
    let t0 = Instant::now();
    for _ in 0..n {
        f().map_err(|e| e.to_string())?;
    }
    Ok(t0.elapsed().as_secs_f64() * 1e6 / n as f64)
}

fn load_average() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Measures everything (see the module docs).
pub fn measure(args: &BenchArgs) -> Result<BenchReport, String> {
    if args.repeats == 0 {
        return Err("--repeats: 0 (allowed: at least 1)".into());
    }
    if args.num_envs.contains(&0) {
        return Err("--num-envs: 0 (allowed: at least 1 sub-env per size)".into());
    }
    if args.vec_steps == 0 {
        return Err("--vec-steps: 0 (allowed: at least 1)".into());
    }
    if args.threads == Some(0) {
        return Err("--threads: 0 (allowed: at least 1, or unset for one per CPU)".into());
    }
    // Before anything is measured: the obstacle schedule needs Heun.
    args.physics_schedule
        .check_with(args.integrator)
        .map_err(|e| e.to_string())?;
    if !(args.server_seconds.is_finite() && (0.0..=600.0).contains(&args.server_seconds)) {
        return Err(format!(
            "--server-seconds: {} (allowed: 0 to skip, up to 600)",
            args.server_seconds
        ));
    }
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    let threads = args.threads.unwrap_or(cpus);
    let mut thread_counts = vec![1];
    if threads != 1 {
        thread_counts.push(threads);
    }
    let unix_time_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let load_average_1min = load_average();
    let integrators = [Integrator::Rk4, Integrator::Heun2];
    let measurements = 2 + 2 * integrators.len() + args.num_envs.len() * thread_counts.len();
    // The server and the study are measured once each, not per repeat.
    let once = usize::from(args.server_seconds > 0.0) + usize::from(!args.no_study);
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new((measurements * args.repeats + once) as u64);
        b.set_style(
            ProgressStyle::with_template("{spinner} bench {msg} [{bar:40}] {pos}/{len}")
                .map_err(|e| e.to_string())?
                .progress_chars("=> "),
        );
        b.enable_steady_tick(Duration::from_millis(200));
        b
    };
    let core = |e: ridegym_core::CoreError| e.to_string();

    bar.set_message("derivative evaluation");
    let mut fixture = EvaluationFixture::on_first_bump().map_err(core)?;
    let derivative_evaluation_us = median_of(args.repeats, &bar, || {
        per_call_us(2000, || fixture.evaluate())
    })?;

    let mut figures = Vec::new();
    let mut simulated = 0.0;
    for integrator in integrators {
        let name = integrator.setting_name().unwrap_or("?");
        bar.set_message(format!("{name} step"));
        let start = simulation_on_first_bump(integrator).map_err(core)?;
        let step_us = median_of(args.repeats, &bar, || {
            // 200 steps (0.2 s) from the bump's centre, from the same state each repeat.
            let mut sim = start.clone();
            per_call_us(200, || sim.step(0.0))
        })?;
        bar.set_message(format!("{name} 25 km/h run"));
        let mut sim = paper_run_simulation(integrator).map_err(core)?;
        let wall = median_of(args.repeats, &bar, || {
            let t0 = Instant::now();
            run_paper_road(&mut sim).map_err(core)?;
            Ok(t0.elapsed().as_secs_f64())
        })?;
        simulated = sim.outputs().time;
        figures.push(IntegratorFigures {
            integrator: name.into(),
            step_us,
            run_25kmh_wall_s: wall,
            run_25kmh_real_time_factor: simulated / wall,
        });
    }
    bar.set_message("heun 25 km/h run, obstacle schedule");
    let fixed_schedule_evaluations = {
        let mut sim = paper_run_simulation(Integrator::Heun2).map_err(core)?;
        run_paper_road(&mut sim).map_err(core)?;
        sim.evaluations()
    };
    let mut sim = paper_run_simulation_scheduled(Integrator::Heun2, PhysicsSchedule::Obstacle)
        .map_err(core)?;
    let wall = median_of(args.repeats, &bar, || {
        let t0 = Instant::now();
        run_paper_road(&mut sim).map_err(core)?;
        Ok(t0.elapsed().as_secs_f64())
    })?;
    let heun_obstacle_schedule = Some(ObstacleScheduleFigure {
        run_25kmh_wall_s: wall,
        run_25kmh_real_time_factor: sim.outputs().time / wall,
        evaluations: sim.evaluations(),
        fixed_schedule_evaluations,
    });

    let settings = EpisodeSettings {
        integrator: args.integrator,
        physics_schedule: args.physics_schedule,
        ..EpisodeSettings::defaults_for(EnvVersion::V1)
    };
    let mut vec_env = Vec::new();
    for &n in &args.num_envs {
        for &t in &thread_counts {
            bar.set_message(format!("vector env N = {n}, {t} thread(s)"));
            let rate = median_of(args.repeats, &bar, || {
                let s = vec_env_loop_s(&settings, n, args.vec_steps, t, 0.3, 0).map_err(core)?;
                Ok((n * args.vec_steps) as f64 / s.max(1e-12))
            })?;
            vec_env.push(VecEnvFigure {
                num_envs: n,
                threads: t,
                env_steps_per_s: rate,
            });
        }
    }
    let (mut server, mut server_step_round_trip_us, mut server_step_in_process_us) =
        (Vec::new(), None, None);
    if args.server_seconds > 0.0 {
        bar.set_message("server against in-process");
        let r = bench_loopback(
            Arc::new(RideGymFactory),
            SPEED_BUMPS_ENV_ID,
            &Settings::default(),
            &args.num_envs,
            Duration::from_secs_f64(args.server_seconds),
        )?;
        server = r
            .rows
            .iter()
            .map(|row| ServerFigure {
                num_envs: row.num_envs,
                in_process_env_steps_per_s: row.in_process_steps_per_s,
                remote_env_steps_per_s: row.remote_steps_per_s,
            })
            .collect();
        server_step_round_trip_us = Some(r.step_rtt_us);
        server_step_in_process_us = Some(r.step_in_process_us);
        bar.inc(1);
    }

    let study = if args.no_study {
        None
    } else {
        bar.set_message("suspension study (once)");
        let opt = OptimizeArgs {
            threads: Some(threads),
            quiet: true,
            ..OptimizeArgs::default()
        };
        let t0 = Instant::now();
        let result = run_with_progress(&study_of(&opt)?, true)?;
        bar.inc(1);
        Some(StudyFigure {
            wall_s: t0.elapsed().as_secs_f64(),
            simulations: result.timings.simulations,
            threads,
        })
    };
    bar.finish_and_clear();
    Ok(BenchReport {
        unix_time_s,
        load_average_1min,
        cpus,
        repeats: args.repeats,
        run_25kmh_simulated_s: simulated,
        derivative_evaluation_us,
        integrators: figures,
        heun_obstacle_schedule,
        vec_env_integrator: args.integrator.setting_name().unwrap_or("?").to_owned(),
        vec_env_physics_schedule: args.physics_schedule.setting_name().to_owned(),
        vec_env,
        server,
        server_step_round_trip_us,
        server_step_in_process_us,
        study,
    })
}

/// Every figure with its name, in the order of the table (the keys `--compare` matches).
fn figures(r: &BenchReport) -> Vec<(String, f64, &'static str)> {
    let mut out = vec![(
        "derivative evaluation".to_owned(),
        r.derivative_evaluation_us,
        "us",
    )];
    for f in &r.integrators {
        let i = &f.integrator;
        out.push((format!("{i} step (1 ms)"), f.step_us, "us"));
        out.push((format!("{i} 25 km/h run"), f.run_25kmh_wall_s * 1e3, "ms"));
        out.push((
            format!("{i} 25 km/h real-time factor"),
            f.run_25kmh_real_time_factor,
            "x",
        ));
    }
    if let Some(o) = &r.heun_obstacle_schedule {
        out.push((
            "heun obstacle schedule 25 km/h run".to_owned(),
            o.run_25kmh_wall_s * 1e3,
            "ms",
        ));
        out.push((
            "heun obstacle schedule 25 km/h real-time factor".to_owned(),
            o.run_25kmh_real_time_factor,
            "x",
        ));
        out.push((
            "heun fixed / obstacle schedule evaluations".to_owned(),
            o.fixed_schedule_evaluations as f64 / o.evaluations.max(1) as f64,
            "",
        ));
    }
    // The schedule is named only when it is not the fixed one, so that older runs' labels
    // still match for --compare.
    let schedule = if r.vec_env_physics_schedule == fixed_schedule() {
        String::new()
    } else {
        format!(", {} schedule", r.vec_env_physics_schedule)
    };
    for v in &r.vec_env {
        out.push((
            format!(
                "vector env ({}{schedule}) N = {}, {} thread(s)",
                r.vec_env_integrator, v.num_envs, v.threads
            ),
            v.env_steps_per_s,
            "env steps/s",
        ));
    }
    for v in &r.server {
        let n = v.num_envs;
        out.push((
            format!("server (v0) N = {n}, in-process"),
            v.in_process_env_steps_per_s,
            "env steps/s",
        ));
        out.push((
            format!("server (v0) N = {n}, remote"),
            v.remote_env_steps_per_s,
            "env steps/s",
        ));
        out.push((
            format!("server (v0) N = {n}, remote / in-process"),
            v.remote_env_steps_per_s / v.in_process_env_steps_per_s,
            "",
        ));
    }
    if let (Some(rtt), Some(local)) = (r.server_step_round_trip_us, r.server_step_in_process_us) {
        out.push(("server 1-env step round trip".to_owned(), rtt, "us"));
        out.push(("of which the step in-process".to_owned(), local, "us"));
    }
    if let Some(st) = &r.study {
        out.push((
            format!(
                "suspension study ({} simulations, {} thread(s))",
                st.simulations, st.threads
            ),
            st.wall_s,
            "s",
        ));
    }
    out
}

/// The report as a Markdown table; with `old`, a column of this run's figure / the old one.
pub fn to_markdown(r: &BenchReport, old: Option<&BenchReport>) -> String {
    let load = r
        .load_average_1min
        .map_or("unknown".to_owned(), |l| format!("{l:.2}"));
    let mut s = format!(
        "ridegym bench: medians of {} repeats, {} CPUs, load average {load} at the start \
         (unix time {}); the 25 km/h run is {:.2} s simulated.\n\n",
        r.repeats, r.cpus, r.unix_time_s, r.run_25kmh_simulated_s
    );
    let old_figures = old.map(figures);
    if old.is_some() {
        s.push_str("| figure | value | unit | this / old |\n|---|---|---|---|\n");
    } else {
        s.push_str("| figure | value | unit |\n|---|---|---|\n");
    }
    for (name, value, unit) in figures(r) {
        let shown = if value >= 100.0 {
            format!("{value:.0}")
        } else {
            format!("{value:.2}")
        };
        match &old_figures {
            None => s.push_str(&format!("| {name} | {shown} | {unit} |\n")),
            Some(o) => {
                let ratio = o
                    .iter()
                    .find(|(n, _, _)| *n == name)
                    .map_or("-".to_owned(), |(_, v, _)| format!("{:.2}", value / v));
                s.push_str(&format!("| {name} | {shown} | {unit} | {ratio} |\n"));
            }
        }
    }
    s
}

/// Runs `ridegym bench`.
pub fn run(args: &BenchArgs) -> Result<(), String> {
    // Read the old run first, so that a bad --compare file fails before the measurements.
    let old = match &args.compare {
        None => None,
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| format!("--compare {}: {e}", p.display()))?;
            Some(serde_json::from_str::<BenchReport>(&text).map_err(|e| {
                format!("--compare {}: not a `ridegym bench` JSON: {e}", p.display())
            })?)
        }
    };
    let report = measure(args)?;
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        std::fs::write(p, text + "\n").map_err(|e| format!("--json {}: {e}", p.display()))?;
    }
    print!("{}", to_markdown(&report, old.as_ref()));
    Ok(())
}
