//! `ridegym optimize --robust FILE.toml`: runs the robust study its file describes (the format:
//! `ridegym_study::robust_file`).

use ridegym_study::robust::{RobustResult, RobustStudy, run_robust};
use ridegym_study::robust_file::study_of_text;
use ridegym_study::write_robust_report;

/// Runs `study` with a progress bar on stderr (none when `quiet`).
pub fn run_with_progress(study: &RobustStudy, quiet: bool) -> Result<RobustResult, String> {
    super::optimize::with_simulation_bar(
        "robust simulations",
        study.simulation_count(),
        quiet,
        |progress| run_robust(study, progress),
    )
}

/// Runs `ridegym optimize --robust FILE`: prints the tables (or JSON), writes the report
/// into `out` if given.
pub fn run(
    path: &std::path::Path,
    threads: Option<usize>,
    out: Option<&std::path::Path>,
    json: bool,
    quiet: bool,
) -> Result<(), String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read robust study file {}: {e}", path.display()))?;
    let study = study_of_text(&text, threads).map_err(|e| format!("{}: {e}", path.display()))?;
    let result = run_with_progress(&study, quiet)?;
    if let Some(dir) = out {
        let files =
            write_robust_report(dir, &result, study.surrogate_terms).map_err(|e| e.to_string())?;
        if !json {
            eprintln!("wrote {} files to {}", files.len(), dir.display());
        }
    }
    if json {
        let text = serde_json::to_string_pretty(&result).map_err(|e| e.to_string())?;
        println!("{text}");
    } else {
        print!("{}", result.to_markdown(study.surrogate_terms));
    }
    Ok(())
}
