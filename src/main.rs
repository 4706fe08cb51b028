//! The `ridegym` command line: simulate the vehicle over the speed bumps and print the paper's
//! metrics.
#![warn(missing_docs)]

use std::process::ExitCode;

mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "ridegym",
    version,
    about = "Vehicle-vibration environments on a semi-recursive multibody vehicle over speed bumps"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Drive the vehicle over the road at constant drive torque (the paper's method A) and
    /// print the paper's metrics: acceleration peak per bump, their mean, the mean displacement
    /// peak, traverse time, and ISO 2631-1 comfort metrics.
    Simulate(cli::simulate::SimulateArgs),
    /// Run the paper's protocol: methods A (constant), B (LQR), C (PID, optimal suspension),
    /// D (LQR, optimal suspension) at 25 and 45 km/h; tables in the format of its Tables 6
    /// and 7 beside its published numbers, with every run's traverse time and final speed.
    Evaluate(cli::evaluate::EvaluateArgs),
    /// Reproduce the paper's study (what exists of it: Tables 6 and 7) and write a report
    /// folder: report.md, CSV time series, PNG plots.
    Reproduce(cli::reproduce::ReproduceArgs),
    /// The paper's suspension optimisation on our model: optimal Latin hypercube, linear and
    /// quadratic response surfaces, NLPQL, and the 10 x 10 x 10 full-factorial check.
    Optimize(cli::optimize::OptimizeArgs),
    /// Serve vector environments over ZeroMQ + msgpack (see PROTOCOL.md): many clients, each
    /// with its own environments, stepped on the rayon pool. Stops cleanly on SIGINT/SIGTERM.
    Serve(cli::serve::ServeArgs),
    /// A short headless benchmark: derivative evaluation, physics step and the 25 km/h run per
    /// integrator, vector-env env steps/s at 1 and N threads (medians; --json, --compare).
    Bench(cli::bench::BenchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match &cli.command {
        Command::Simulate(a) => cli::simulate::run(a),
        Command::Evaluate(a) => cli::evaluate::run(a),
        Command::Reproduce(a) => cli::reproduce::run(a),
        Command::Optimize(a) => cli::optimize::run(a),
        Command::Serve(a) => cli::serve::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
