//! The study's report: markdown tables in the format of the paper's Tables 3-5 beside the
//! paper's values, CSV files of the samples and of the true full factorial, and PNG maps of
//! the quadratic response surfaces like the paper's Figure 5.
//!
//! The PNGs carry no text (no font is needed): axes, ranges and the colour scale are given in
//! the markdown caption, and the surface data of each map is written as CSV beside it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use super::{CheckedPoint, PAPER_TABLE4, PAPER_TABLE5, StudyError, StudyResult};
use ridegym_optim::rsm::RsmModel;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.digits$}"))
}

fn io_err(path: &Path, e: impl ToString) -> StudyError {
    StudyError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Grid resolution of the Figure-5 maps (cells per axis).
const MAP_CELLS: usize = 60;

/// c_f at which the Figure-5 maps are drawn: the paper-limit NLPQL optimum's, else the
/// initial one (N s/m).
fn map_c_f(result: &StudyResult) -> f64 {
    result
        .optimum()
        .map(|p| p.x[1])
        .unwrap_or(result.initial.x[1])
}

/// Values of `model` over k_f (columns, increasing) x c_r (rows, increasing) at `c_f`.
fn surface(model: &RsmModel, c_f: f64) -> Vec<Vec<f64>> {
    let f = model.factors();
    let axis = |k: usize, i: usize| f[k].lower + f[k].range() * i as f64 / (MAP_CELLS - 1) as f64;
    (0..MAP_CELLS)
        .map(|r| {
            (0..MAP_CELLS)
                .map(|c| {
                    model
                        .predict(&[axis(0, c), c_f, axis(2, r)])
                        .unwrap_or(f64::NAN)
                })
                .collect()
        })
        .collect()
}

/// The viridis colour for `t` in [0, 1] (plotters' colour map); NaN gives the low end.
fn colour(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    ViridisRGB::get_color(t)
}

/// Draws one map: the surface as coloured cells (k_f to the right, c_r upwards), cells where
/// `infeasible` is true darkened, a white ring at `marker` (k_f, c_r), a colour bar at the
/// right (low at the bottom).
fn draw_map(
    path: &Path,
    title: &str,
    values: &[Vec<f64>],
    infeasible: Option<&[Vec<bool>]>,
    marker: Option<(f64, f64)>,
    model: &RsmModel,
) -> Result<(f64, f64), StudyError> {
    let (lo, hi) = values
        .iter()
        .flatten()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let span = if hi > lo { hi - lo } else { 1.0 };
    let cell = 7i32;
    let margin = 70i32;
    let side = cell * MAP_CELLS as i32;
    let (w, h) = ((side + 2 * margin + 90) as u32, (side + 2 * margin) as u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    let e = |e: DrawingAreaErrorKind<_>| io_err(path, e);
    root.fill(&WHITE).map_err(e)?;
    let family = crate::report::plot_font_family().map_err(|m| io_err(path, m))?;
    let f = model.factors();
    let label = |text: String, x: i32, y: i32, size: i32| {
        Text::new(text, (x, y), (family, size).into_font())
    };
    root.draw(&label(title.to_owned(), margin, 20, 18))
        .map_err(e)?;
    root.draw(&label(
        format!("{:.0}", f[0].lower),
        margin - 10,
        margin + side + 8,
        13,
    ))
    .map_err(e)?;
    root.draw(&label(
        format!("{:.0}", f[0].upper),
        margin + side - 30,
        margin + side + 8,
        13,
    ))
    .map_err(e)?;
    root.draw(&label(
        "k_f (N m/rad)".into(),
        margin + side / 2 - 40,
        margin + side + 28,
        14,
    ))
    .map_err(e)?;
    root.draw(&label(
        format!("{:.0}", f[2].lower),
        8,
        margin + side - 14,
        13,
    ))
    .map_err(e)?;
    root.draw(&label(format!("{:.0}", f[2].upper), 8, margin, 13))
        .map_err(e)?;
    root.draw(&label("c_r".into(), 8, margin + side / 2 - 20, 14))
        .map_err(e)?;
    root.draw(&label("(N s/m)".into(), 8, margin + side / 2, 12))
        .map_err(e)?;
    for (r, row) in values.iter().enumerate() {
        for (c, &v) in row.iter().enumerate() {
            let mut col = colour((v - lo) / span);
            if infeasible.is_some_and(|m| m[r][c]) {
                col = RGBColor(col.0 / 3, col.1 / 3, col.2 / 3);
            }
            let x0 = margin + c as i32 * cell;
            let y0 = margin + side - (r as i32 + 1) * cell;
            root.draw(&Rectangle::new(
                [(x0, y0), (x0 + cell, y0 + cell)],
                col.filled(),
            ))
            .map_err(e)?;
        }
    }
    root.draw(&Rectangle::new(
        [(margin, margin), (margin + side, margin + side)],
        BLACK.stroke_width(1),
    ))
    .map_err(e)?;
    let bar_x = 2 * margin + side;
    for k in 0..side {
        let t = k as f64 / (side - 1) as f64;
        let y = margin + side - k - 1;
        root.draw(&Rectangle::new(
            [(bar_x, y), (bar_x + 20, y + 1)],
            colour(t).filled(),
        ))
        .map_err(e)?;
    }
    root.draw(&label(format!("{hi:.2}"), bar_x + 26, margin, 13))
        .map_err(e)?;
    root.draw(&label(
        format!("{lo:.2}"),
        bar_x + 26,
        margin + side - 14,
        13,
    ))
    .map_err(e)?;
    if let Some((kf, cr)) = marker {
        let f = model.factors();
        let px = margin + (f[0].to_unit(kf) * side as f64).round() as i32;
        let py = margin + side - (f[2].to_unit(cr) * side as f64).round() as i32;
        root.draw(&Circle::new((px, py), 6, WHITE.stroke_width(3)))
            .map_err(e)?;
        root.draw(&Circle::new((px, py), 8, BLACK.stroke_width(1)))
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok((lo, hi))
}

fn write_file(path: &Path, text: &str) -> Result<(), StudyError> {
    std::fs::write(path, text).map_err(|e| io_err(path, e))
}

fn row5(label: &str, p: &CheckedPoint, limit: Option<f64>) -> String {
    let ok = |z: f64| match limit {
        Some(l) if z <= l => " (ok)",
        Some(_) => " (violates)",
        None => "",
    };
    format!(
        "| {label} | {:.0} | {:.0} | {:.0} | {:.3} | {:.4} | {:.3} | {:.4}{} |\n",
        p.x[0],
        p.x[1],
        p.x[2],
        p.predicted_mean_peak,
        p.predicted_z_c,
        p.simulated.mean_accel_peak,
        p.simulated.mean_displacement_peak,
        ok(p.simulated.mean_displacement_peak)
    )
}

impl StudyResult {
    /// The report in markdown: our Tables 3, 4 and 5 beside the paper's, with notes on what
    /// differs and why.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let f = &self.factors;
        let _ = writeln!(
            s,
            "## Suspension optimisation (paper sections 3-4, Algorithm 1)\n\n\
             {} samples of an optimal Latin hypercube (seed {}, ESE on phi_{}: \
             phi_p {:.4} -> {:.4}), {} levels per factor over Table 2's ranges \
             (k_f {}-{} N m/rad, c_f {}-{} N s/m, c_r {}-{} N s/m); each simulated with the \
             constant-speed driver at {} km/h, {} step {} ms, over {} bumps. Design metrics: \
             minimum distance {:.4}, phi_p {:.4}, largest |column correlation| {:.4}, centred \
             L2 discrepancy {:.5}.\n",
            self.samples.len(),
            self.seed,
            self.design_metrics.p,
            self.ese.initial_phi_p,
            self.ese.final_phi_p,
            self.samples.len(),
            f[0].lower,
            f[0].upper,
            f[1].lower,
            f[1].upper,
            f[2].lower,
            f[2].upper,
            self.speed_kmh,
            self.integrator.name(),
            self.physics_step_s * 1e3,
            self.n_bumps,
            self.design_metrics.min_distance,
            self.design_metrics.phi_p,
            self.design_metrics.max_abs_column_correlation,
            self.design_metrics.centred_l2_discrepancy,
        );

        // Table 3.
        s.push_str(
            "### Table 3: experimental design matrix (first 10 runs and the last)\n\n\
             | Run | k_f (N m/rad) | c_f (N s/m) | c_r (N s/m) | mean accel. peak (m/s^2) | \
             z_c (m) |\n|---|---|---|---|---|---|\n",
        );
        let n = self.samples.len();
        for (i, smp) in self.samples.iter().enumerate() {
            if i < 10 || i + 1 == n {
                if i == 10.min(n - 1) && i + 1 == n && n > 11 {
                    s.push_str("| ... | | | | | |\n");
                }
                let _ = writeln!(
                    s,
                    "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.4} |",
                    i + 1,
                    smp.x[0],
                    smp.x[1],
                    smp.x[2],
                    smp.response.mean_accel_peak,
                    smp.response.mean_displacement_peak
                );
            }
        }
        s.push_str("\nSummary of all responses over the samples (paper's Table 3 runs: mean peak 20.68-21.12 m/s^2, z_c 0.042-0.050 m):\n\n\
                    | Response | min | mean | max |\n|---|---|---|---|\n");
        for (r, name) in self.response_names.iter().enumerate() {
            let v: Vec<f64> = self
                .samples
                .iter()
                .map(|x| x.response.responses()[r])
                .collect();
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
                    (l.min(x), h.max(x))
                });
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let d = if r == self.z_c_index() { 4 } else { 3 };
            let _ = writeln!(s, "| {name} | {lo:.d$} | {mean:.d$} | {hi:.d$} |");
        }

        // Table 4.
        s.push_str(
            "\n### Table 4: RSM statistics, all terms (ours beside the paper's)\n\n\
             | Response | linear R2 | linear R2adj | quadratic R2 | quadratic R2adj | \
             paper linear R2 / R2adj | paper quadratic R2 / R2adj |\n\
             |---|---|---|---|---|---|---|\n",
        );
        for (r, fit) in self.fits.iter().enumerate() {
            let paper = if self.n_bumps == 5 {
                PAPER_TABLE4.get(r).map(|p| {
                    (
                        p.0.to_string(),
                        format!("{:.3} / {:.3}", p.1, p.2),
                        format!("{:.3} / {:.3}", p.3, p.4),
                    )
                })
            } else {
                None
            };
            let (label, pl, pq) = paper.unwrap_or((fit.response.clone(), "-".into(), "-".into()));
            let _ = writeln!(
                s,
                "| {label} | {} | {} | {} | {} | {pl} | {pq} |",
                opt(fit.linear.diagnostics.r2, 3),
                opt(fit.linear.diagnostics.r2_adj, 3),
                opt(fit.quadratic.diagnostics.r2, 3),
                opt(fit.quadratic.diagnostics.r2_adj, 3),
            );
        }
        s.push_str(
            "\nDiagnostics of every surface (two-at-a-time: terms chosen by two-at-a-time \
             replacement on PRESS; PRESS in response units squared, RMSE in response units; \
             pred R2 = 1 - PRESS / W_T, the leave-one-out R2):\n\n\
             | Response | model | terms | R2 | R2adj | PRESS | pred R2 | RMSE | max err |\n\
             |---|---|---|---|---|---|---|---|---|\n",
        );
        for fit in &self.fits {
            for (name, m) in [
                ("linear", &fit.linear),
                ("linear, two-at-a-time", &fit.linear_selected),
                ("quadratic", &fit.quadratic),
                ("quadratic, two-at-a-time", &fit.quadratic_selected),
            ] {
                let d = &m.diagnostics;
                let _ = writeln!(
                    s,
                    "| {} | {name} | {} | {} | {} | {} | {} | {:.3e} | {:.3e} |",
                    fit.response,
                    d.terms,
                    opt(d.r2, 4),
                    opt(d.r2_adj, 4),
                    d.press.map_or_else(|| "-".into(), |p| format!("{p:.3e}")),
                    opt(d.r2_pred, 4),
                    d.rmse,
                    d.max_abs_error
                );
            }
        }
        let _ = writeln!(
            s,
            "\nSurrogates used for the optimisation ({:?}, scaled factors in [-1, 1]):\n\n\
             - mean peak (m/s^2) = {}\n- z_c (m) = {}\n",
            self.surrogate_terms,
            self.objective_model().equation(),
            self.constraint_model().equation()
        );

        // Table 5.
        s.push_str(
            "### Table 5: suspension parameters before and after the optimisation\n\n\
             Paper's values (its model; its z_c and peaks at the optima are not given in \
             Table 5):\n\n\
             | Method | k_f (N m/rad) | c_f (N s/m) | c_r (N s/m) |\n|---|---|---|---|\n",
        );
        for (m, a, b, c) in PAPER_TABLE5 {
            let _ = writeln!(s, "| {m} | {a:.0} | {b:.0} | {c:.0} |");
        }
        for sc in &self.scenarios {
            let _ = writeln!(
                s,
                "\nOurs, {} ({:.4} m); \"true\" = simulated at that point:\n\n\
                 | Method | k_f | c_f | c_r | predicted mean peak | predicted z_c | true mean \
                 peak | true z_c |\n|---|---|---|---|---|---|---|---|",
                sc.limit.label(),
                sc.z_limit_m
            );
            s.push_str(&row5(
                "Initial parameters",
                &self.initial,
                Some(sc.z_limit_m),
            ));
            match &sc.nlpql_checked {
                Some(p) => s.push_str(&row5("NLPQL (surrogate)", p, Some(sc.z_limit_m))),
                None => s.push_str("| NLPQL (surrogate) | no feasible optimum | | | | | | |\n"),
            }
            let l = self.full_factorial_levels;
            match &sc.grid_surrogate {
                Some(p) => s.push_str(&row5(
                    &format!("Full factorial {l}^3 (surrogate)"),
                    p,
                    Some(sc.z_limit_m),
                )),
                None => {
                    let _ = writeln!(
                        s,
                        "| Full factorial {l}^3 (surrogate) | no feasible grid point | | | | | | |"
                    );
                }
            }
            match &sc.grid_true {
                Some(p) => s.push_str(&row5(
                    &format!("Full factorial {l}^3 (true simulation)"),
                    p,
                    Some(sc.z_limit_m),
                )),
                None if self.full_factorial_true.is_empty() => {}
                None => {
                    let _ = writeln!(
                        s,
                        "| Full factorial {l}^3 (true simulation) | no feasible grid point | | | | | | |"
                    );
                }
            }
            let _ = writeln!(
                s,
                "\nNLPQL: {}; starts: {} (the {} best samples and the centre), statuses: {}.",
                sc.nlpql.message,
                sc.nlpql.runs.len(),
                sc.nlpql.runs.len().saturating_sub(1),
                sc.nlpql
                    .runs
                    .iter()
                    .map(|r| r
                        .status
                        .map_or_else(|| "error".to_string(), |s| format!("{s:?}")))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            if !sc.nlpql.constraint_active {
                let zmax = self
                    .samples
                    .iter()
                    .map(|x| x.response.mean_displacement_peak)
                    .fold(f64::NEG_INFINITY, f64::max);
                let _ = writeln!(
                    s,
                    "The displacement constraint is inactive at this optimum: the largest z_c \
                     over all samples is {zmax:.4} m (limit {:.4} m).",
                    sc.z_limit_m
                );
            }
        }
        if let Some(best) = self.optimum() {
            let f0 = self.initial.simulated.mean_accel_peak;
            let f1 = best.simulated.mean_accel_peak;
            let _ = writeln!(
                s,
                "\nTrue mean peak at the NLPQL optimum for the paper's limit: {f1:.3} m/s^2 \
                 against {f0:.3} m/s^2 initially ({:+.1} %).",
                100.0 * (f1 - f0) / f0
            );
        }
        let _ = writeln!(
            s,
            "\nFigure 5 analogue: `surface_*.png`, the quadratic surfaces (the optimisation's \
             surrogates) of each acceleration response over k_f (horizontal, {:.0} to {:.0} \
             N m/rad) and c_r (vertical, {:.0} to {:.0} N s/m) at c_f = {:.0} N s/m, colour \
             from dark blue (lowest) to yellow (highest) with the scale bar at the right; on the \
             mean-peak map the cells where the predicted z_c exceeds the paper's limit are \
             darkened and the ring marks the NLPQL optimum. Ranges per map are in \
             `surfaces.csv` and below.",
            f[0].lower,
            f[0].upper,
            f[2].lower,
            f[2].upper,
            map_c_f(self)
        );
        let _ = writeln!(
            s,
            "\nTimings: design {:.2} s, samples {:.1} s, fits {:.2} s, optimisation {:.3} s, \
             checks {:.1} s, total {:.1} s ({} simulations).",
            self.timings.design_s,
            self.timings.samples_s,
            self.timings.fits_s,
            self.timings.optimisation_s,
            self.timings.checks_s,
            self.timings.total_s,
            self.timings.simulations
        );
        s
    }

    /// The samples as CSV: run, k_f, c_f, c_r, every response (units in the header).
    pub fn samples_csv(&self) -> String {
        records_csv(
            &self.response_names,
            self.samples.iter().map(|r| (&r.x, &r.response)),
        )
    }
}

fn records_csv<'a>(
    names: &[String],
    rows: impl Iterator<Item = (&'a Vec<f64>, &'a super::TrueResponse)>,
) -> String {
    let mut header: Vec<String> = ["run", "k_f_n_m_per_rad", "c_f_n_s_per_m", "c_r_n_s_per_m"]
        .map(String::from)
        .to_vec();
    for (i, name) in names.iter().enumerate() {
        let unit = if i + 1 == names.len() {
            "m"
        } else {
            "m_per_s2"
        };
        header.push(format!("{}_{unit}", name.replace(' ', "_")));
    }
    let mut w = csv::Writer::from_writer(Vec::new());
    let record_err = "CSV into memory cannot fail";
    w.write_record(&header).expect(record_err);
    for (i, (x, r)) in rows.enumerate() {
        let mut rec = vec![
            (i + 1).to_string(),
            x[0].to_string(),
            x[1].to_string(),
            x[2].to_string(),
        ];
        rec.extend(r.responses().into_iter().map(|v| v.to_string()));
        w.write_record(&rec).expect(record_err);
    }
    csv_text(w)
}

/// The text of a CSV writer into memory.
fn csv_text(w: csv::Writer<Vec<u8>>) -> String {
    let bytes = w.into_inner().expect("flushing into memory cannot fail");
    String::from_utf8(bytes).expect("CSV of UTF-8 fields is UTF-8")
}

/// Writes the report into `dir` (created if missing): `study.md` (the tables),
/// `study.json` (the whole result), `samples.csv`, `full_factorial_true.csv` (if run),
/// `surface_<response>.png` for each acceleration response and `surfaces.csv` (their data).
/// Returns the files written.
pub fn write_study_report(dir: &Path, result: &StudyResult) -> Result<Vec<PathBuf>, StudyError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let mut files = Vec::new();
    let mut md = result.to_markdown();
    let json = serde_json::to_string_pretty(result).map_err(|e| io_err(dir, e))?;
    let p = dir.join("study.json");
    write_file(&p, &json)?;
    files.push(p);
    let p = dir.join("samples.csv");
    write_file(&p, &result.samples_csv())?;
    files.push(p);
    if !result.full_factorial_true.is_empty() {
        let p = dir.join("full_factorial_true.csv");
        let csv = records_csv(
            &result.response_names,
            result
                .full_factorial_true
                .iter()
                .map(|r| (&r.x, &r.response)),
        );
        write_file(&p, &csv)?;
        files.push(p);
    }

    // Figure 5 analogue.
    let c_f = map_c_f(result);
    let z_limit = result.scenarios.first().map(|s| s.z_limit_m);
    let zc = surface(result.constraint_model(), c_f);
    let marker = result.optimum().map(|p| (p.x[0], p.x[2]));
    let mut csv = csv::Writer::from_writer(Vec::new());
    csv.write_record([
        "response",
        "k_f_n_m_per_rad",
        "c_f_n_s_per_m",
        "c_r_n_s_per_m",
        "predicted",
    ])
    .map_err(|e| io_err(dir, e))?;
    md.push_str("\n| Map | response | min | max |\n|---|---|---|---|\n");
    for r in 0..=result.mean_peak_index() {
        let model = result.fits[r].surrogate(result.surrogate_terms);
        let values = surface(model, c_f);
        let is_mean = r == result.mean_peak_index();
        let mask: Option<Vec<Vec<bool>>> = (is_mean)
            .then(|| {
                z_limit.map(|l| {
                    zc.iter()
                        .map(|row| row.iter().map(|&z| z > l).collect())
                        .collect()
                })
            })
            .flatten();
        let name = result.response_names[r].replace(' ', "_");
        let p = dir.join(format!("surface_{name}.png"));
        let title = format!("{} (m/s^2), c_f = {c_f:.0} N s/m", result.response_names[r]);
        let (lo, hi) = draw_map(
            &p,
            &title,
            &values,
            mask.as_deref(),
            if is_mean { marker } else { None },
            model,
        )?;
        let _ = writeln!(
            md,
            "| `surface_{name}.png` | {} (m/s^2) | {lo:.3} | {hi:.3} |",
            result.response_names[r]
        );
        files.push(p);
        let f = model.factors();
        for (ri, row) in values.iter().enumerate() {
            for (ci, v) in row.iter().enumerate() {
                let kf = f[0].lower + f[0].range() * ci as f64 / (MAP_CELLS - 1) as f64;
                let cr = f[2].lower + f[2].range() * ri as f64 / (MAP_CELLS - 1) as f64;
                csv.write_record([
                    result.response_names[r].clone(),
                    kf.to_string(),
                    c_f.to_string(),
                    cr.to_string(),
                    v.to_string(),
                ])
                .map_err(|e| io_err(dir, e))?;
            }
        }
    }
    let p = dir.join("surfaces.csv");
    write_file(&p, &csv_text(csv))?;
    files.push(p);
    let p = dir.join("study.md");
    write_file(&p, &md)?;
    files.push(p);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TrueResponse;

    // The hand-written CSV put response names in unquoted: a name with a comma or a quote
    // shifted every column after it. Read back by the csv crate's reader, each field is whole.
    #[test]
    fn csv_escapes_a_response_name_with_a_comma_and_a_quote() {
        let names = vec![
            "peak, bump \"1\"".to_string(),
            "mean peak".to_string(),
            "z_c".to_string(),
        ];
        let x = vec![4901.0, 4400.0, 7400.0];
        let response = TrueResponse {
            accel_peaks: vec![1.5],
            mean_accel_peak: 1.5,
            displacement_peaks: vec![0.03],
            mean_displacement_peak: 0.03,
        };
        let text = records_csv(&names, std::iter::once((&x, &response)));
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
        assert_eq!(
            header,
            [
                "run",
                "k_f_n_m_per_rad",
                "c_f_n_s_per_m",
                "c_r_n_s_per_m",
                "peak,_bump_\"1\"_m_per_s2",
                "mean_peak_m_per_s2",
                "z_c_m"
            ]
        );
        let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
        assert_eq!(rows.len(), 1);
        assert_eq!(
            rows[0].iter().collect::<Vec<_>>(),
            ["1", "4901", "4400", "7400", "1.5", "1.5", "0.03"]
        );
    }

    // The map colours are plotters' viridis: its ends (68, 1, 84) and (254, 232, 37), and NaN at
    // the low end rather than a panic or an arbitrary colour.
    #[test]
    fn map_colours_are_viridis_with_nan_at_the_low_end() {
        assert_eq!(colour(0.0), RGBColor(68, 1, 84));
        assert_eq!(colour(1.0), RGBColor(254, 232, 37));
        assert_eq!(colour(f64::NAN), colour(0.0));
        assert_eq!(colour(2.0), colour(1.0));
    }
}
