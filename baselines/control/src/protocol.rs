//! The paper's evaluation protocol (section 4.2, Tables 6 and 7): methods A-D at 25 and
//! 45 km/h on the paper's road, with the real env (physics step 1 ms, control period 100 ms).
//!
//! | method | driver | suspension |
//! |---|---|---|
//! | A | constant (no controller) | initial (4901 N m/rad, 4400, 7400 N s/m) |
//! | B | LQR | initial |
//! | C | PID | optimal |
//! | D | LQR | optimal |
//!
//! "Optimal" is the paper's NLPQL result (4607, 4270, 5800; Table 5) unless another is given
//! (e.g. ours from the optimiser). Peaks are the env's per-bump peaks of |a_z| at the CG
//! (`ridegym_core::comfort::BumpPeakTracker`); the change against A is
//! `100 (X - A) / A` (%), negative for a reduction.

use rayon::prelude::*;
use ridegym_core::env::{EpisodeSettings, EpisodeSummary};
use serde::{Deserialize, Serialize};

use crate::policy::{
    ConstantSpeed, LqrSettings, LqrSpeed, PidSettings, PidSpeed, Policy, PolicyError, TraceRow,
    run_episode_traced,
};

/// Suspension parameters `(k_f, c_f, c_r)`: front torsion-bar stiffness (N m/rad), front and
/// rear damper coefficients (N s/m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Suspension {
    /// Front torsion-bar stiffness (N m/rad).
    pub k_f: f64,
    /// Front damper coefficient (N s/m).
    pub c_f: f64,
    /// Rear damper coefficient (N s/m).
    pub c_r: f64,
}

impl Suspension {
    /// The paper's initial suspension (Table 5).
    pub const INITIAL: Suspension = Suspension {
        k_f: 4901.0,
        c_f: 4400.0,
        c_r: 7400.0,
    };
    /// The paper's NLPQL optimum (Table 5).
    pub const PAPER_OPTIMUM: Suspension = Suspension {
        k_f: 4607.0,
        c_f: 4270.0,
        c_r: 5800.0,
    };

    /// Parses `"kf,cf,cr"` (three numbers separated by commas).
    pub fn parse(text: &str) -> Result<Self, PolicyError> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        let bad = || PolicyError::Invalid {
            name: "suspension".into(),
            value: text.into(),
            allowed: "k_f,c_f,c_r: three finite numbers (N m/rad, N s/m, N s/m)".into(),
        };
        if parts.len() != 3 {
            return Err(bad());
        }
        let v: Vec<f64> = parts
            .iter()
            .map(|p| p.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(bad)?;
        let s = Suspension {
            k_f: v[0],
            c_f: v[1],
            c_r: v[2],
        };
        s.apply(&EpisodeSettings::default()).validate()?;
        Ok(s)
    }

    /// Reads a JSON file with the fields `k_f`, `c_f`, `c_r` (other fields are ignored, so the
    /// optimiser's result file can carry more).
    pub fn from_json_str(text: &str) -> Result<Self, PolicyError> {
        #[derive(Deserialize)]
        struct File {
            k_f: f64,
            c_f: f64,
            c_r: f64,
        }
        let f: File = serde_json::from_str(text).map_err(|e| PolicyError::Invalid {
            name: "suspension file".into(),
            value: e.to_string(),
            allowed: "JSON with numeric fields k_f, c_f, c_r".into(),
        })?;
        let s = Suspension {
            k_f: f.k_f,
            c_f: f.c_f,
            c_r: f.c_r,
        };
        s.apply(&EpisodeSettings::default()).validate()?;
        Ok(s)
    }

    /// `base` with this suspension.
    pub fn apply(&self, base: &EpisodeSettings) -> EpisodeSettings {
        let mut s = base.clone();
        s.k_f = Some(self.k_f);
        s.c_f = Some(self.c_f);
        s.c_r = Some(self.c_r);
        s
    }
}

/// The four methods of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Method {
    /// Constant driver, initial suspension.
    A,
    /// LQR, initial suspension.
    B,
    /// PID, optimal suspension.
    C,
    /// LQR, optimal suspension.
    D,
}

impl Method {
    /// All four, in order.
    pub const ALL: [Method; 4] = [Method::A, Method::B, Method::C, Method::D];

    /// The letter.
    pub fn letter(self) -> &'static str {
        match self {
            Method::A => "A",
            Method::B => "B",
            Method::C => "C",
            Method::D => "D",
        }
    }

    /// A one-line description.
    pub fn description(self) -> &'static str {
        match self {
            Method::A => "no controller (constant cruise torque), initial suspension",
            Method::B => "LQR optimal controller, initial suspension",
            Method::C => "PID speed controller, optimal suspension",
            Method::D => "LQR optimal controller, optimal suspension",
        }
    }

    /// Whether the method uses the optimal suspension.
    pub fn optimal_suspension(self) -> bool {
        matches!(self, Method::C | Method::D)
    }

    /// A fresh policy of the method's driver.
    pub fn policy(self) -> Result<Box<dyn Policy>, PolicyError> {
        Ok(match self {
            Method::A => Box::new(ConstantSpeed),
            Method::B | Method::D => Box::new(LqrSpeed::new(LqrSettings::default())?),
            Method::C => Box::new(PidSpeed::new(PidSettings::default())?),
        })
    }
}

/// The protocol's inputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProtocolConfig {
    /// Initial speeds (km/h). The paper: 25 and 45.
    pub speeds_kmh: Vec<f64>,
    /// Suspension of methods A and B.
    pub initial: Suspension,
    /// Suspension of methods C and D.
    pub optimal: Suspension,
    /// Where the optimal suspension came from (for the report).
    pub optimal_source: String,
    /// The episode settings apart from speed and suspension (default: the paper's road,
    /// physics step 1 ms, control period 100 ms).
    pub base: EpisodeSettings,
    /// Keep the physics-step traces (for the report's CSV files and plots).
    pub keep_traces: bool,
}

impl Default for ProtocolConfig {
    fn default() -> Self {
        Self {
            speeds_kmh: vec![25.0, 45.0],
            initial: Suspension::INITIAL,
            optimal: Suspension::PAPER_OPTIMUM,
            optimal_source: "the paper's NLPQL result (Table 5)".into(),
            base: EpisodeSettings::default(),
            keep_traces: false,
        }
    }
}

/// One method at one speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodRun {
    /// The method.
    pub method: Method,
    /// Initial speed (km/h).
    pub speed_kmh: f64,
    /// The suspension used.
    pub suspension: Suspension,
    /// Peak |a_z| per bump (m/s^2).
    pub peaks_m_per_s2: Vec<f64>,
    /// Their mean (m/s^2).
    pub mean_peak_m_per_s2: f64,
    /// Mean displacement peak (m).
    pub mean_displacement_peak_m: f64,
    /// Traverse time, first bump to the road's end (s); `None` if not completed.
    pub traverse_time_s: Option<f64>,
    /// Final speed (km/h).
    pub final_speed_kmh: f64,
    /// Lowest speed of the run (km/h).
    pub min_speed_kmh: f64,
    /// Whether the run reached the road's end without error.
    pub completed: bool,
    /// The physics-step trace, if kept.
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
}

/// The paper's published table for one speed; `None` cells are illegible in our copy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperTable {
    /// Table number in the paper.
    pub table: u32,
    /// Speed (km/h).
    pub speed_kmh: f64,
    /// Peaks 1-5 then the mean (m/s^2), per method A-D.
    pub values: [[Option<f64>; 6]; 4],
    /// The published change against A (%, negative = reduction), per method A-D, per row.
    pub changes_pct: [[Option<f64>; 6]; 4],
    /// Notes on the transcription.
    pub note: String,
}

/// The paper's Table 6 (25 km/h) or 7 (45 km/h).
///
/// Table 7 is transcribed as printed (its C third peak, 26.44 against 24.49, is printed as
/// "down 7.95 %", which is an increase of 7.96 %; kept as printed, sign corrected). Table 6 is
/// garbled in our copy of the paper (the columns are interleaved): the first three rows and
/// the means are unambiguous; in the fourth row three values 9.73 (-37.78 %), 8.54 (-45.42 %),
/// 8.52 (-45.42 %) appear for B, C, D; we read B = 9.73, C = 8.52 (C's printed mean, 11.33,
/// then recomputes), D = 8.54; D's fifth peak is missing. Means as printed (B's printed mean
/// 10.87 does not recompute from its peaks, 10.80).
pub fn paper_table(speed_kmh: f64) -> Option<PaperTable> {
    let s = Some;
    if (speed_kmh - 25.0).abs() < 1e-9 {
        Some(PaperTable {
            table: 6,
            speed_kmh: 25.0,
            values: [
                [s(14.60), s(15.72), s(15.68), s(15.65), s(15.24), s(15.38)],
                [s(13.56), s(13.44), s(9.73), s(9.73), s(7.53), s(10.87)],
                [s(13.39), s(14.10), s(11.75), s(8.52), s(8.92), s(11.33)],
                [s(13.92), s(13.36), s(10.44), s(8.54), None, s(10.64)],
            ],
            changes_pct: [
                [None; 6],
                [
                    s(-7.09),
                    s(-14.49),
                    s(-37.93),
                    s(-37.78),
                    s(-50.55),
                    s(-29.28),
                ],
                [
                    s(-8.29),
                    s(-10.31),
                    s(-25.04),
                    s(-45.42),
                    s(-41.45),
                    s(-26.33),
                ],
                [s(-4.61), s(-14.99), s(-33.43), s(-45.42), None, s(-30.82)],
            ],
            note: "Table 6 is garbled in our copy: fourth-row B/C/D assignment uncertain, D's \
                   fifth peak missing; B's printed mean does not recompute from its peaks."
                .into(),
        })
    } else if (speed_kmh - 45.0).abs() < 1e-9 {
        Some(PaperTable {
            table: 7,
            speed_kmh: 45.0,
            values: [
                [s(17.93), s(21.48), s(24.49), s(22.00), s(22.58), s(21.70)],
                [s(18.46), s(19.63), s(23.85), s(22.34), s(20.38), s(20.93)],
                [s(17.20), s(19.54), s(26.44), s(20.72), s(21.94), s(21.17)],
                [s(17.51), s(18.59), s(24.58), s(21.55), s(20.10), s(20.47)],
            ],
            changes_pct: [
                [None; 6],
                [s(2.92), s(-8.62), s(-2.63), s(1.53), s(-9.75), s(-3.54)],
                [s(-4.11), s(-9.00), s(7.95), s(-5.80), s(-2.84), s(-2.43)],
                [s(-2.35), s(-13.44), s(0.37), s(-2.03), s(-11.00), s(-5.67)],
            ],
            note: "Table 7 as printed; C's third peak is printed with a down arrow though \
                   26.44 > 24.49 (shown here as +7.95 %)."
                .into(),
        })
    } else {
        None
    }
}

/// `100 (value - reference) / reference` (%); `None` if the reference is not positive.
pub fn percent_change(value: f64, reference: f64) -> Option<f64> {
    (reference > 0.0 && value.is_finite()).then(|| 100.0 * (value - reference) / reference)
}

/// The four methods at one speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedTable {
    /// Initial speed (km/h).
    pub speed_kmh: f64,
    /// Runs of A, B, C, D in order.
    pub runs: Vec<MethodRun>,
    /// Change against A (%) per method, peaks then mean (A's row is all zeros).
    pub changes_pct: Vec<Vec<f64>>,
    /// The paper's table for this speed, if any.
    pub paper: Option<PaperTable>,
}

impl SpeedTable {
    /// The run of a method.
    pub fn run(&self, method: Method) -> Option<&MethodRun> {
        self.runs.iter().find(|r| r.method == method)
    }

    /// Peaks then mean of a run (m/s^2).
    fn row(run: &MethodRun) -> Vec<f64> {
        let mut v = run.peaks_m_per_s2.clone();
        v.push(run.mean_peak_m_per_s2);
        v
    }

    /// The table in the layout of the paper's Tables 6 and 7 (Markdown): one row per peak and
    /// the mean, one column per method, "value (change vs A %)", then the paper's value.
    pub fn to_markdown(&self) -> String {
        let mut out = String::new();
        let title = match &self.paper {
            Some(p) => format!(
                "Peaks of vertical acceleration, m/s^2, at {} km/h (ours; the paper's Table {} in brackets)\n\n",
                self.speed_kmh, p.table
            ),
            None => format!(
                "Peaks of vertical acceleration, m/s^2, at {} km/h (ours)\n\n",
                self.speed_kmh
            ),
        };
        out.push_str(&title);
        out.push_str("| | A | B | C | D |\n|---|---|---|---|---|\n");
        let n = self.runs.first().map_or(0, |r| r.peaks_m_per_s2.len());
        let rows: Vec<Vec<f64>> = self.runs.iter().map(Self::row).collect();
        for i in 0..=n {
            let label = if i == n {
                "Mean value".to_string()
            } else {
                format!("Peak {}", i + 1)
            };
            out.push_str(&format!("| {label} |"));
            for (m, row) in rows.iter().enumerate() {
                let v = row.get(i).copied().unwrap_or(f64::NAN);
                let mut cell = if m == 0 {
                    format!("{v:.2}")
                } else {
                    format!("{v:.2} ({:+.2}%)", self.changes_pct[m][i])
                };
                if let Some(p) = &self.paper {
                    let pi = if i == n { 5 } else { i };
                    if pi < 6 && (i == n || i < 5) {
                        let pv = p.values[m][pi];
                        let pc = p.changes_pct[m][pi];
                        let text = match (pv, pc, m) {
                            (Some(v), _, 0) => format!("{v:.2}"),
                            (Some(v), Some(c), _) => format!("{v:.2} ({c:+.2}%)"),
                            (Some(v), None, _) => format!("{v:.2}"),
                            (None, _, _) => "n/a".into(),
                        };
                        cell.push_str(&format!(" [{text}]"));
                    }
                }
                out.push_str(&format!(" {cell} |"));
            }
            out.push('\n');
        }
        out.push_str("\nEvery run:\n\n| method | k_f, c_f, c_r | traverse time (s) | final speed (km/h) | min speed (km/h) | mean displacement peak (mm) | completed |\n|---|---|---|---|---|---|---|\n");
        for r in &self.runs {
            out.push_str(&format!(
                "| {} | {:.0}, {:.0}, {:.0} | {} | {:.2} | {:.2} | {:.1} | {} |\n",
                r.method.letter(),
                r.suspension.k_f,
                r.suspension.c_f,
                r.suspension.c_r,
                r.traverse_time_s
                    .map_or("n/a".to_string(), |t| format!("{t:.3}")),
                r.final_speed_kmh,
                r.min_speed_kmh,
                1e3 * r.mean_displacement_peak_m,
                r.completed
            ));
        }
        if let Some(p) = &self.paper {
            out.push_str(&format!("\nNote on the paper's table: {}\n", p.note));
        }
        out
    }
}

/// The whole protocol's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProtocolResult {
    /// The inputs.
    pub config: ProtocolConfig,
    /// The vehicle's name and tyre radial stiffness (N/m), for the report.
    pub vehicle: String,
    /// One table per speed.
    pub tables: Vec<SpeedTable>,
}

impl ProtocolResult {
    /// Every table, Markdown.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "Vehicle: {}. Integrator {}, step {} ms. Initial suspension {:.0}/{:.0}/{:.0}; optimal suspension {:.0}/{:.0}/{:.0} ({}).\n\n",
            self.vehicle,
            self.config.base.integrator.name(),
            self.config.base.physics_step_s * 1e3,
            self.config.initial.k_f,
            self.config.initial.c_f,
            self.config.initial.c_r,
            self.config.optimal.k_f,
            self.config.optimal.c_f,
            self.config.optimal.c_r,
            self.config.optimal_source
        );
        for m in Method::ALL {
            out.push_str(&format!("- {}: {}\n", m.letter(), m.description()));
        }
        out.push('\n');
        for t in &self.tables {
            out.push_str(&t.to_markdown());
            out.push('\n');
        }
        out
    }
}

fn method_run(
    method: Method,
    speed_kmh: f64,
    suspension: Suspension,
    summary: &EpisodeSummary,
    trace: Vec<TraceRow>,
    keep: bool,
) -> MethodRun {
    let min_speed = trace
        .iter()
        .map(|r| r.speed_m_per_s)
        .fold(f64::INFINITY, f64::min);
    MethodRun {
        method,
        speed_kmh,
        suspension,
        peaks_m_per_s2: summary.bump_accel_peaks_m_per_s2.clone(),
        mean_peak_m_per_s2: summary.mean_bump_accel_peak_m_per_s2,
        mean_displacement_peak_m: summary.mean_bump_displacement_peak_m,
        traverse_time_s: summary.traverse_time_s,
        final_speed_kmh: summary.final_speed_m_per_s * 3.6,
        min_speed_kmh: min_speed * 3.6,
        completed: summary.traverse_time_s.is_some() && summary.error.is_none(),
        trace: if keep { trace } else { Vec::new() },
    }
}

/// Runs one method at one speed (seed 0; the default settings draw nothing).
pub fn run_method(
    config: &ProtocolConfig,
    method: Method,
    speed_kmh: f64,
) -> Result<MethodRun, PolicyError> {
    let suspension = if method.optimal_suspension() {
        config.optimal
    } else {
        config.initial
    };
    let mut settings = suspension.apply(&config.base);
    settings.initial_speed_kmh = speed_kmh;
    settings.initial_speed_range_kmh = None;
    let mut policy = method.policy()?;
    let (summary, trace) = run_episode_traced(&settings, 0, policy.as_mut())?;
    Ok(method_run(
        method,
        speed_kmh,
        suspension,
        &summary,
        trace,
        config.keep_traces,
    ))
}

/// Runs the protocol (the runs in parallel on rayon's pool) and builds the tables.
pub fn run_protocol(config: &ProtocolConfig) -> Result<ProtocolResult, PolicyError> {
    config.base.validate()?;
    let vehicle = config.base.vehicle_config()?;
    let jobs: Vec<(f64, Method)> = config
        .speeds_kmh
        .iter()
        .flat_map(|&v| Method::ALL.into_iter().map(move |m| (v, m)))
        .collect();
    let runs: Vec<MethodRun> = jobs
        .par_iter()
        .map(|&(v, m)| run_method(config, m, v))
        .collect::<Result<_, _>>()?;
    let mut tables = Vec::new();
    for &v in &config.speeds_kmh {
        let runs: Vec<MethodRun> = runs.iter().filter(|r| r.speed_kmh == v).cloned().collect();
        tables.push(build_table(v, runs));
    }
    Ok(ProtocolResult {
        config: config.clone(),
        vehicle: format!(
            "{} (tyre radius {} m, radial stiffness {:.0} kN/m)",
            vehicle.name,
            vehicle.tyre.radius_m,
            vehicle.tyre.radial_stiffness_n_per_m / 1e3
        ),
        tables,
    })
}

/// The table of one speed from its runs (A first): the changes against A recomputed from the
/// peaks.
pub fn build_table(speed_kmh: f64, runs: Vec<MethodRun>) -> SpeedTable {
    let reference = runs.first().map(SpeedTable::row).unwrap_or_default();
    let changes_pct = runs
        .iter()
        .map(|r| {
            SpeedTable::row(r)
                .iter()
                .zip(&reference)
                .map(|(x, a)| percent_change(*x, *a).unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    SpeedTable {
        speed_kmh,
        runs,
        changes_pct,
        paper: paper_table(speed_kmh),
    }
}

/// The claims of the paper's section 4.2 checked on our result, and what explains the
/// differences, as Markdown with the figures of `result`. The mechanism paragraphs were written
/// from the control-step logs of the LQR on this model (see the baselines tests); the figures
/// are recomputed from `result`.
pub fn explain_differences(result: &ProtocolResult) -> String {
    let mut out = String::from("\n### The paper's claims on our model\n\n");
    let mean = |t: &SpeedTable, m: Method| t.run(m).map_or(f64::NAN, |r| r.mean_peak_m_per_s2);
    let t25 = result.tables.iter().find(|t| t.speed_kmh == 25.0);
    let t45 = result.tables.iter().find(|t| t.speed_kmh == 45.0);
    for t in &result.tables {
        let (a, b, c, d) = (
            mean(t, Method::A),
            mean(t, Method::B),
            mean(t, Method::C),
            mean(t, Method::D),
        );
        let pc = |x: f64| percent_change(x, a).unwrap_or(f64::NAN);
        out.push_str(&format!(
            "- {} km/h: B vs A {:+.2} % ({}), D vs B {:+.2} % ({}), C vs A {:+.2} %, D vs A {:+.2} %.\n",
            t.speed_kmh,
            pc(b),
            if b < a { "reduced, as in the paper" } else { "NOT reduced: the paper's claim does not hold on our model" },
            percent_change(d, b).unwrap_or(f64::NAN),
            if d <= b { "D at least as good as B, as in the paper" } else { "D worse than B" },
            pc(c),
            pc(d),
        ));
    }
    if let (Some(t25), Some(t45)) = (t25, t45) {
        let (a25, a45) = (mean(t25, Method::A), mean(t45, Method::A));
        let p = (a45 / a25).ln() / (45.0f64 / 25.0).ln();
        out.push_str(&format!(
            "\nSpeed sensitivity of the peaks on our model: the constant driver's mean peak goes \
             from {a25:.2} to {a45:.2} m/s^2 between 25 and 45 km/h, i.e. about v^{p:.2}. For a \
             speed controller to cut the mean peak by the paper's 29.3 % (method B at 25 km/h) \
             by speed alone, the vehicle would have to meet the bumps at about \
             {:.1} km/h, not at the \"nearly constant\" speed the paper reports.\n",
            25.0 * (1.0 - 0.2928f64).powf(1.0 / p)
        ));
    }
    out.push_str(
        "\nWhy the LQR (B, D) hardly changes the peaks here: (1) the peak of each bump is the \
         impact when the rear axle's tyre meets the arc (at a front-axle position 4.14 m past \
         the bump's start, see the trace plots), before the body responds; the paper's threshold rule \
         keeps the controller idle until the vibration amplitude exceeds the threshold \
         (7.1 mm), and on the approach to every bump the body is quiet (2-6 mm at 25 km/h), so nothing is \
         done before the impact; (2) the drive command is updated every 100 ms, in which the \
         wheel travels 0.69 m at 25 km/h (1.25 m at 45), more than the 0.57 m of the wheel \
         centre's path over the bump, so the mean slope the gain is scheduled on is about 0 at \
         the crossing and the LQR's vertical gains vanish (on the flat its gain is speed-only); \
         (3) after each impact the vibration exceeds the threshold and the LQR regulates the \
         speed back to the reference, so B ends the road faster than A (A loses speed to the \
         bumps and nothing restores it) and meets the later bumps faster, with slightly larger \
         peaks (a test checks that B's peaks follow from its rear-axle arrival speeds alone, \
         within 1.5 %). Note also that the constant cruise torque does not hold the speed \
         exactly on our model: A gains about 0.6 km/h on the 10 m run-in and then loses about \
         0.4 km/h per bump. The suspension (C, D) is what lowers the peaks on our model (C and D, with \
         different drivers, have nearly the same peaks). \
         The paper does not give its A, B, C matrices, its weights or its threshold, so the \
         paper's controller may have been more aggressive (e.g. braking before each bump); we \
         did not tune ours towards its table.\n",
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The typed paper tables recompute their own printed percentages from their printed
    /// values to the printing's rounding (values to 0.01 on ~15: 0.1 % of relative error),
    /// except where the transcription note says they do not.
    #[test]
    fn paper_tables_are_self_consistent() {
        for speed in [25.0, 45.0] {
            let t = paper_table(speed).unwrap();
            for m in 1..4 {
                for i in 0..6 {
                    let (Some(v), Some(a), Some(c)) =
                        (t.values[m][i], t.values[0][i], t.changes_pct[m][i])
                    else {
                        continue;
                    };
                    let ours = percent_change(v, a).unwrap();
                    // Known misprints: Table 6 D fourth (8.54 printed as -45.42 % equals
                    // 8.54's -45.43 %); Table 7 C third (arrow); B's 25 km/h mean.
                    assert!((ours - c).abs() < 0.2, "{speed} m={m} i={i}: {ours} vs {c}");
                }
            }
        }
        assert!(paper_table(30.0).is_none());
    }

    #[test]
    fn suspension_parsing() {
        assert_eq!(
            Suspension::parse("4607, 4270,5800").unwrap(),
            Suspension::PAPER_OPTIMUM
        );
        assert!(Suspension::parse("1,2").is_err());
        assert!(Suspension::parse("a,b,c").is_err());
        assert!(Suspension::parse("4607,4270,-1").is_err());
        let s = Suspension::from_json_str(r#"{"k_f": 4500, "c_f": 4000, "c_r": 6000, "extra": 1}"#)
            .unwrap();
        assert_eq!(s.k_f, 4500.0);
        assert!(Suspension::from_json_str(r#"{"k_f": 4500}"#).is_err());
    }
}
