//! `ridegym optimize`: the paper's suspension optimisation (sections 3-4, Algorithm 1) on
//! ridegym's vehicle: optimal Latin hypercube, simulations, response surfaces, NLPQL and the
//! full-factorial checks; prints our Tables 3-5 beside the paper's (or JSON), and optionally
//! saves the optimum for `ridegym evaluate --suspension-file` and writes the report files.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ridegym_core::sim::Integrator;
use ridegym_study::{
    PAPER_Z_LIMIT_M, StudyResult, SuspensionStudy, ZLimit, run_study, write_study_report,
};
use serde::Serialize;

/// Options of `ridegym optimize`.
#[derive(Args, Debug, Clone)]
pub struct OptimizeArgs {
    /// Seed of the optimal Latin hypercube.
    #[arg(long, default_value_t = 2024)]
    pub seed: u64,
    /// Samples of the Latin hypercube (each factor on as many levels; the paper: 40).
    #[arg(long, default_value_t = 40)]
    pub samples: usize,
    /// Levels per factor of the full factorials (the paper: 10, i.e. 1000 points).
    #[arg(long, default_value_t = 10)]
    pub levels: usize,
    /// Simulation threads (default: one per CPU). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Initial speed, km/h (the paper: 25).
    #[arg(long, default_value_t = 25.0)]
    pub speed_kmh: f64,
    /// Integration step, ms.
    #[arg(long, default_value_t = 1.0)]
    pub step_ms: f64,
    /// Integrator: rk4 or heun (the episode setting `integrator`).
    #[arg(long, default_value = super::DEFAULT_INTEGRATOR, value_parser = super::parse_integrator)]
    pub integrator: Integrator,
    /// Displacement limit of the constraint z_c <= limit, m (the paper: 0.05 + 0.003).
    #[arg(long, default_value_t = PAPER_Z_LIMIT_M, allow_negative_numbers = true)]
    pub z_limit: f64,
    /// Extra limits as fractions of the initial suspension's z_c (repeatable; default 0.85,
    /// a limit that binds on our model). `--extra-z-limit-rel 0` for none.
    #[arg(long, default_values_t = vec![0.85])]
    pub extra_z_limit_rel: Vec<f64>,
    /// Skip the full factorial on the true simulation (levels^3 runs).
    #[arg(long)]
    pub no_true_factorial: bool,
    /// Vehicle: a TOML vehicle file, or a built-in name (paper, paper-realistic-tyre).
    #[arg(long, default_value = "paper")]
    pub vehicle: String,
    /// Road: a TOML road file (default: the paper's five bumps).
    #[arg(long)]
    pub road: Option<PathBuf>,
    /// Print the whole result as JSON instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Write the optimum (NLPQL, the paper's limit, checked by simulation) as JSON
    /// {k_f, c_f, c_r, mean_peak, z_c} to this file.
    #[arg(long)]
    pub save: Option<PathBuf>,
    /// Write the report (study.md, study.json, CSVs, surface PNGs) into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Run the robust study described by this TOML file instead (scenario distributions,
    /// sample counts, statistic, seeds; see docs/robust-optimisation.md). Only --threads,
    /// --out, --json and --quiet apply to it.
    #[arg(long, value_name = "FILE.toml")]
    pub robust: Option<PathBuf>,
}

/// The optimum as `--save` writes it and `ridegym evaluate --suspension-file` reads it.
#[derive(Debug, Clone, Serialize)]
struct SavedOptimum {
    /// Front torsion-bar stiffness, N m/rad.
    k_f: f64,
    /// Front damper coefficient, N s/m.
    c_f: f64,
    /// Rear damper coefficient, N s/m.
    c_r: f64,
    /// Simulated mean acceleration peak at the optimum, m/s^2.
    mean_peak: f64,
    /// Simulated mean displacement peak at the optimum, m.
    z_c: f64,
}

/// The study these options describe (validated).
pub fn study_of(args: &OptimizeArgs) -> Result<SuspensionStudy, String> {
    let extra: Vec<ZLimit> = args
        .extra_z_limit_rel
        .iter()
        .filter(|&&f| f != 0.0)
        .map(|&f| ZLimit::RelativeToInitial(f))
        .collect();
    let study = SuspensionStudy {
        seed: args.seed,
        n_samples: args.samples,
        speed_kmh: args.speed_kmh,
        physics_step_s: args.step_ms * 1e-3,
        integrator: args.integrator,
        vehicle: super::load_vehicle(&args.vehicle)?,
        road: super::load_road(&args.road)?,
        full_factorial_levels: args.levels,
        true_full_factorial: !args.no_true_factorial,
        threads: args.threads,
        z_limit: ZLimit::Absolute(args.z_limit),
        extra_z_limits: extra,
        ..SuspensionStudy::default()
    };
    study.validate().map_err(|e| e.to_string())?;
    Ok(study)
}

/// Runs `study` with a progress bar on stderr (none when `quiet`).
pub fn run_with_progress(study: &SuspensionStudy, quiet: bool) -> Result<StudyResult, String> {
    with_simulation_bar("simulations", 0, quiet, |progress| {
        run_study(study, progress)
    })
}

/// Runs `run(progress)` with a bar of its simulations on stderr (hidden when `quiet`); the
/// deterministic and the robust study share it.
pub fn with_simulation_bar<T>(
    label: &str,
    total: usize,
    quiet: bool,
    run: impl FnOnce(&(dyn Fn(usize, usize) + Sync)) -> Result<T, ridegym_study::StudyError>,
) -> Result<T, String> {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::new(total as u64);
        b.set_style(
            ProgressStyle::with_template(&format!(
                "{{spinner}} {label} {{pos}}/{{len}} [{{bar:40}}] {{elapsed_precise}} (eta {{eta}})"
            ))
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
        );
        b.enable_steady_tick(Duration::from_millis(200));
        b
    };
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let result = run(&progress);
    bar.finish_and_clear();
    result.map_err(|e| e.to_string())
}

/// Runs `ridegym optimize`.
pub fn run(args: &OptimizeArgs) -> Result<(), String> {
    if let Some(file) = &args.robust {
        return super::robust::run(
            file,
            args.threads,
            args.out.as_deref(),
            args.json,
            args.quiet,
        );
    }
    let study = study_of(args)?;
    let result = run_with_progress(&study, args.quiet)?;

    if let Some(dir) = &args.out {
        let files = write_study_report(dir, &result).map_err(|e| e.to_string())?;
        if !args.json {
            eprintln!("wrote {} files to {}", files.len(), dir.display());
        }
    }
    if let Some(path) = &args.save {
        let best = result.optimum().ok_or_else(|| {
            format!(
                "no feasible NLPQL optimum for z_c <= {} m: nothing to save",
                args.z_limit
            )
        })?;
        let saved = SavedOptimum {
            k_f: best.x[0],
            c_f: best.x[1],
            c_r: best.x[2],
            mean_peak: best.simulated.mean_accel_peak,
            z_c: best.simulated.mean_displacement_peak,
        };
        let text = serde_json::to_string_pretty(&saved).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n")
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    if args.json {
        let text = serde_json::to_string_pretty(&result).map_err(|e| e.to_string())?;
        println!("{text}");
    } else {
        print!("{}", result.to_markdown());
    }
    Ok(())
}

impl Default for OptimizeArgs {
    /// The command line's defaults (as `ridegym optimize` with no flags).
    fn default() -> Self {
        #[derive(clap::Parser)]
        struct Wrapper {
            #[command(flatten)]
            args: OptimizeArgs,
        }
        <Wrapper as clap::Parser>::parse_from(["optimize"]).args
    }
}
