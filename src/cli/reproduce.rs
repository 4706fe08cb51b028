//! `ridegym reproduce`: re-runs the paper's whole study on our model and writes the report
//! folder: the suspension optimisation (Tables 3-5, Figure 5: optimal Latin hypercube, response
//! surfaces, NLPQL, full factorial), then the protocol (Tables 6 and 7: methods A-D at 25 and
//! 45 km/h) with our optimum as the "optimal suspension" of methods C and D.

use std::path::PathBuf;

use clap::Args;
use ridegym_control::learned::learned_markdown;
use ridegym_control::protocol::{Suspension, explain_differences, run_protocol};
use ridegym_study::report::{ReportSection, append_section, write_report};
use ridegym_study::write_study_report;

use super::evaluate::ProtocolArgs;
use super::optimize::{OptimizeArgs, run_with_progress, study_of};

/// `ridegym reproduce` options.
#[derive(Args, Debug, Clone)]
pub struct ReproduceArgs {
    /// The report folder (created if needed).
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// Skip the suspension optimisation (Tables 3-5); C and D then use the paper's optimum
    /// (or --suspension / --suspension-file).
    #[arg(long)]
    pub skip_optimizer: bool,
    /// Skip the full factorial on the true simulation (1000 of the study's 1045 runs).
    #[arg(long)]
    pub no_true_factorial: bool,
    /// Seed of the optimal Latin hypercube.
    #[arg(long, default_value_t = 2024)]
    pub seed: u64,
    /// Simulation threads of the optimisation (default: one per CPU). Results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Protocol options.
    #[command(flatten)]
    pub protocol: ProtocolArgs,
}

/// Runs the study, writes the report and prints where it is.
pub fn run(args: &ReproduceArgs) -> Result<(), String> {
    let mut config = args.protocol.config(true)?;
    let mut study_result = None;
    if !args.skip_optimizer {
        eprintln!("suspension optimisation (LHS, RSM, NLPQL, full factorial) ...");
        let opt = OptimizeArgs {
            seed: args.seed,
            threads: args.threads,
            no_true_factorial: args.no_true_factorial,
            vehicle: args.protocol.vehicle.clone(),
            integrator: args.protocol.integrator,
            quiet: args.quiet,
            ..OptimizeArgs::default()
        };
        let result = run_with_progress(&study_of(&opt)?, args.quiet)?;
        let user_chose =
            args.protocol.suspension.is_some() || args.protocol.suspension_file.is_some();
        if let (false, Some(best)) = (user_chose, result.optimum()) {
            config.optimal = Suspension {
                k_f: best.x[0],
                c_f: best.x[1],
                c_r: best.x[2],
            };
            config.optimal_source =
                "our NLPQL optimum (the suspension optimisation of this report)".into();
        }
        study_result = Some(result);
    }
    eprintln!("protocol (methods A-D) ...");
    let result = run_protocol(&config).map_err(|e| e.to_string())?;
    let path = write_report(&args.out, &result, &explain_differences(&result))
        .map_err(|e| e.to_string())?;
    let learned = if args.protocol.rl {
        let runs = super::evaluate::learned_runs(&result)?;
        let markdown = learned_markdown(&result, &runs);
        append_section(
            &args.out,
            ReportSection {
                title: "Learned policy (--rl)".into(),
                markdown: markdown.clone(),
                files: Vec::new(),
            },
        )
        .map_err(|e| e.to_string())?;
        Some(markdown)
    } else {
        None
    };
    if let Some(study) = &study_result {
        let files = write_study_report(&args.out, study).map_err(|e| e.to_string())?;
        let files = files
            .iter()
            .map(|f| {
                f.strip_prefix(&args.out)
                    .unwrap_or(f)
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        append_section(
            &args.out,
            ReportSection {
                title: "Suspension optimisation (the paper's Tables 3-5, Figure 5)".into(),
                // The section brings its own heading.
                markdown: strip_heading(&study.to_markdown()),
                files,
            },
        )
        .map_err(|e| e.to_string())?;
        print!("{}", study.to_markdown());
    }
    println!("{}", result.to_markdown());
    if let Some(m) = &learned {
        println!("{m}");
    }
    println!("report written to {}", path.display());
    Ok(())
}

/// `md` without a leading `## ` heading line.
fn strip_heading(md: &str) -> String {
    match md.strip_prefix("## ") {
        Some(rest) => rest
            .split_once('\n')
            .map(|(_, body)| body.trim_start().to_owned())
            .unwrap_or_default(),
        None => md.to_owned(),
    }
}
