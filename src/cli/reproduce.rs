//! `ridegym reproduce`: runs what exists of the paper's study (now: Tables 6 and 7) and writes
//! the report folder.

use std::path::PathBuf;

use clap::Args;
use ridegym_baselines::protocol::{explain_differences, run_protocol};
use ridegym_baselines::report::write_report;

use super::evaluate::ProtocolArgs;

/// `ridegym reproduce` options.
#[derive(Args, Debug, Clone)]
pub struct ReproduceArgs {
    /// The report folder (created if needed).
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// Protocol options.
    #[command(flatten)]
    pub protocol: ProtocolArgs,
}

/// Runs the protocol, writes the report and prints where it is.
pub fn run(args: &ReproduceArgs) -> Result<(), String> {
    let config = args.protocol.config(true)?;
    let result = run_protocol(&config).map_err(|e| e.to_string())?;
    let path = write_report(&args.out, &result, &explain_differences(&result))
        .map_err(|e| e.to_string())?;
    println!("{}", result.to_markdown());
    println!("report written to {}", path.display());
    Ok(())
}
