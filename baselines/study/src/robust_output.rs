//! The robust study's report: markdown tables (setup, surrogate fits, the verified optima,
//! the held-out loss, the Pareto front), CSVs of the design statistics, the scenarios and the
//! front, and `pareto.png`, the front with the initial suspension, the paper's optimum, the
//! deterministic and the robust optima placed on it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;

use super::StudyError;
use super::robust::{DETERMINISTIC, PAPER, ROBUST, RobustResult};
use super::scenarios::Scenario;
use super::{ResponseFits, SurrogateTerms};

fn io_err(path: &Path, e: impl ToString) -> StudyError {
    StudyError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.4}"))
}

fn fit_row(md: &mut String, f: &ResponseFits, terms: SurrogateTerms) {
    let s = match terms {
        SurrogateTerms::TwoAtATime => &f.quadratic_selected,
        SurrogateTerms::Full => &f.quadratic,
    };
    let d = &s.diagnostics;
    let _ = writeln!(
        md,
        "| {} | {} | {} | {} | {} | {:.3e} |",
        f.response,
        d.terms,
        opt(d.r2),
        opt(d.r2_adj),
        opt(d.r2_pred),
        d.rmse
    );
}

impl RobustResult {
    /// The report's tables in Markdown.
    pub fn to_markdown(&self, terms: SurrogateTerms) -> String {
        let mut md = String::new();
        let stat = self.statistic.label();
        let _ = writeln!(md, "## Robust optimisation ({stat} over the scenarios)\n");
        let _ = writeln!(
            md,
            "{} designs x {} training scenarios (common random numbers), {} held-out scenarios; \
             {} simulations in {:.1} s on {} threads.\n",
            self.designs.len(),
            self.scenarios.len(),
            self.holdout.len(),
            self.simulations,
            self.wall_time_s,
            self.threads
        );
        let range = |f: fn(&Scenario) -> f64| {
            let v: Vec<f64> = self.scenarios.iter().map(f).collect();
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            format!("{lo:.3} - {hi:.3}")
        };
        md.push_str("| Uncertain quantity | training range sampled |\n|---|---|\n");
        let _ = writeln!(md, "| payload (kg) | {} |", range(|s| s.payload_kg));
        let _ = writeln!(md, "| speed (km/h) | {} |", range(|s| s.speed_kmh));
        let _ = writeln!(md, "| bump height (m) | {} |", range(|s| s.bump_height_m));
        let _ = writeln!(
            md,
            "| tyre stiffness factor | {} |\n",
            range(|s| s.tyre_stiffness_factor)
        );

        md.push_str(
            "### Surrogates (quadratic RSM over the design)\n\n\
             | Response | terms | R2 | R2adj | predicted R2 (Q2) | RMSE |\n|---|---|---|---|---|---|\n",
        );
        for f in self.robust_fits.iter().chain(&self.nominal_fits) {
            fit_row(&mut md, f, terms);
        }
        let _ = writeln!(
            md,
            "\nRobust limit: {stat} z_c <= {:.4} m; deterministic limit: nominal z_c <= {:.4} m. \
             Robust NLPQL: {}. Deterministic NLPQL: {}.\n",
            self.robust_z_limit_m,
            self.nominal_z_limit_m,
            self.robust_nlpql.message,
            self.nominal_nlpql.message
        );

        md.push_str("### Verified points (true simulations)\n\n");
        let _ = writeln!(
            md,
            "| Point | k_f (N m/rad) | c_f (N s/m) | c_r (N s/m) | predicted {stat} peak | \
             training {stat} peak (m/s^2) | held-out {stat} peak (m/s^2) | held-out mean peak \
             (m/s^2) | held-out {stat} z_c (m) | within limit |"
        );
        md.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
        for p in &self.verified {
            let _ = writeln!(
                md,
                "| {} | {:.0} | {:.0} | {:.0} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {} |",
                p.label,
                p.x[0],
                p.x[1],
                p.x[2],
                p.predicted.0,
                p.training.mean_peak,
                p.holdout.mean_peak,
                p.holdout.expected_mean_peak,
                p.holdout.z_c,
                if p.holdout_feasible { "yes" } else { "no" }
            );
        }
        md.push_str("\n### Held-out loss against the robust optimum\n\n");
        let _ = writeln!(
            md,
            "| Point | {stat} peak - robust's (m/s^2) | % of robust's | CI low | CI high |\n|---|---|---|---|---|"
        );
        for l in &self.losses {
            let _ = writeln!(
                md,
                "| {} | {:+.4} | {:+.2} % | {:+.4} | {:+.4} |",
                l.against, l.difference, l.percent, l.ci_low, l.ci_high
            );
        }
        if let Some(l) = self.losses.first() {
            let _ = writeln!(
                md,
                "\nConfidence intervals: {:.0} %, paired percentile bootstrap over the held-out \
                 scenarios (both points resampled on the same scenarios).",
                100.0 * l.confidence
            );
        }
        if !self.pareto.is_empty() {
            md.push_str(
                "\n### Pareto front (epsilon-constraint sweep of the displacement limit)\n\n",
            );
            let _ = writeln!(
                md,
                "| limit (m) | k_f | c_f | c_r | predicted {stat} peak | predicted {stat} z_c | \
                 simulated {stat} peak | simulated {stat} z_c | active |\n|---|---|---|---|---|---|---|---|---|"
            );
            for p in &self.pareto {
                let (x, sim) = (p.x.as_ref(), p.simulated.as_ref());
                let _ = writeln!(
                    md,
                    "| {:.4} | {} | {} | {} | {:.4} | {:.4} | {} | {} | {} |",
                    p.z_limit_m,
                    x.map_or("-".into(), |x| format!("{:.0}", x[0])),
                    x.map_or("-".into(), |x| format!("{:.0}", x[1])),
                    x.map_or("-".into(), |x| format!("{:.0}", x[2])),
                    p.predicted_mean_peak,
                    p.predicted_z_c,
                    opt(sim.map(|s| s.mean_peak)),
                    opt(sim.map(|s| s.z_c)),
                    if p.constraint_active { "yes" } else { "no" }
                );
            }
            md.push_str(
                "\n`pareto.png`: the front (line: surrogate, dots: simulated on the training \
                 scenarios) with the verified points on their training statistics.\n",
            );
        }
        md
    }

    fn designs_csv(&self) -> Result<String, csv::Error> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record([
            "k_f_n_m_per_rad",
            "c_f_n_s_per_m",
            "c_r_n_s_per_m",
            "stat_mean_peak_m_per_s2",
            "stat_z_c_m",
            "expected_mean_peak_m_per_s2",
            "nominal_mean_peak_m_per_s2",
            "nominal_z_c_m",
        ])?;
        for ((x, s), n) in self
            .designs
            .iter()
            .zip(&self.design_stats)
            .zip(&self.design_nominal)
        {
            w.write_record(
                [
                    x[0],
                    x[1],
                    x[2],
                    s.mean_peak,
                    s.z_c,
                    s.expected_mean_peak,
                    n.0,
                    n.1,
                ]
                .iter()
                .map(f64::to_string),
            )?;
        }
        into_text(w)
    }

    fn scenarios_csv(&self) -> Result<String, csv::Error> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.write_record([
            "set",
            "payload_kg",
            "speed_kmh",
            "bump_height_m",
            "tyre_stiffness_factor",
        ])?;
        for (set, list) in [("training", &self.scenarios), ("holdout", &self.holdout)] {
            for s in list.iter() {
                w.write_record([
                    set.to_string(),
                    s.payload_kg.to_string(),
                    s.speed_kmh.to_string(),
                    s.bump_height_m.to_string(),
                    s.tyre_stiffness_factor.to_string(),
                ])?;
            }
        }
        into_text(w)
    }
}

fn into_text(w: csv::Writer<Vec<u8>>) -> Result<String, csv::Error> {
    let bytes = w.into_inner().map_err(|e| e.into_error())?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// Draws the front: predicted (line) and simulated (dots), and the verified points.
fn draw_pareto(path: &Path, r: &RobustResult) -> Result<(), StudyError> {
    let e = |e: DrawingAreaErrorKind<_>| io_err(path, e);
    let family = crate::report::plot_font_family().map_err(|m| io_err(path, m))?;
    let predicted: Vec<(f64, f64)> = r
        .pareto
        .iter()
        .filter(|p| p.x.is_some())
        .map(|p| (p.predicted_z_c, p.predicted_mean_peak))
        .collect();
    let simulated: Vec<(f64, f64)> = r
        .pareto
        .iter()
        .filter_map(|p| p.simulated.as_ref().map(|s| (s.z_c, s.mean_peak)))
        .collect();
    let marked: Vec<(String, (f64, f64))> = r
        .verified
        .iter()
        .map(|p| (p.label.clone(), (p.training.z_c, p.training.mean_peak)))
        .collect();
    let all: Vec<(f64, f64)> = predicted
        .iter()
        .chain(&simulated)
        .copied()
        .chain(marked.iter().map(|m| m.1))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    let bounds = |f: fn(&(f64, f64)) -> f64| {
        let lo = all.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = all.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let pad = 0.08 * (hi - lo).max(1e-6);
        (lo - pad)..(hi + pad)
    };
    if all.is_empty() {
        return Err(io_err(path, "nothing to plot"));
    }
    let root = BitMapBackend::new(path, (900, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let stat = r.statistic.label();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Pareto front: {stat} of the mean peak vs {stat} of z_c"),
            (family, 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(bounds(|p| p.0), bounds(|p| p.1))
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(format!("{stat} mean displacement peak z_c (m)"))
        .y_desc(format!("{stat} mean acceleration peak (m/s^2)"))
        .label_style((family, 14))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(LineSeries::new(predicted.clone(), BLUE.stroke_width(2)))
        .map_err(e)?
        .label("front (surrogate)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(simulated.iter().map(|&p| Circle::new(p, 4, BLUE.filled())))
        .map_err(e)?
        .label("front (simulated)")
        .legend(|(x, y)| Circle::new((x + 8, y), 4, BLUE.filled()));
    let colour = |label: &str| match label {
        ROBUST => RGBColor(214, 39, 40),
        DETERMINISTIC => RGBColor(44, 160, 44),
        PAPER => RGBColor(148, 103, 189),
        _ => RGBColor(0, 0, 0),
    };
    for (label, p) in &marked {
        let c = colour(label);
        chart
            .draw_series(std::iter::once(TriangleMarker::new(*p, 8, c.filled())))
            .map_err(e)?
            .label(label.clone())
            .legend(move |(x, y)| TriangleMarker::new((x + 8, y), 6, c.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((family, 14))
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// Writes the robust report into `dir` (created if missing): `robust.md`, `robust.json`,
/// `robust_designs.csv`, `robust_scenarios.csv` and `pareto.png` (when the front was
/// computed). Returns the files written.
pub fn write_robust_report(
    dir: &Path,
    result: &RobustResult,
    terms: SurrogateTerms,
) -> Result<Vec<PathBuf>, StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let mut files = Vec::new();
    let mut write = |name: &str, text: &str| -> Result<(), StudyError> {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| io_err(&p, e))?;
        files.push(p);
        Ok(())
    };
    write("robust.md", &result.to_markdown(terms))?;
    let json = serde_json::to_string_pretty(result).map_err(|e| io_err(dir, e))?;
    write("robust.json", &json)?;
    write(
        "robust_designs.csv",
        &result.designs_csv().map_err(|e| io_err(dir, e))?,
    )?;
    write(
        "robust_scenarios.csv",
        &result.scenarios_csv().map_err(|e| io_err(dir, e))?,
    )?;
    if !result.pareto.is_empty() {
        let p = dir.join("pareto.png");
        draw_pareto(&p, result)?;
        files.push(p);
    }
    Ok(files)
}
