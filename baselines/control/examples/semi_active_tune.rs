//! Tunes the semi-active baselines by grid search and measures them against passive dampers,
//! writing the record to `baselines/control/tuning/semi_active.json`.
//!
//! `cargo run --release -p ridegym-control --example semi_active_tune [-- --quick] [-- --threads N] [-- --only NAME]`
//!
//! `--only NAME` tunes that controller alone (a name of the table, e.g. `lqr`) and merges its
//! rows into the existing record, replacing its old ones.
//!
//! Protocol (sized to the shared 2-core machine):
//! - ISO 8608 class C, 110 m, 45 km/h constant speed, SemiActive-v0 defaults (10 ms control,
//!   Heun at 1 ms, the vehicle file's 15 ms lag). Each controller's gains are tuned on road
//!   seeds 0-1 (mean Wk RMS, m/s^2) and reported on the held-out seeds 100-103.
//! - The paper's road (five arcs) at 25 km/h, metric the mean bump peak of |a_z| (m/s^2): one
//!   road, so the tuning road is the report road there (said so in the record).
//! - Passive baselines: a grid over (c_f, c_r) in the damper range (the passive dampers tuned
//!   for the metric on that road); the paper's initial (4400, 7400) and NLPQL (4270, 5800)
//!   dampers (Table 5).
//! - Lag: each controller evaluated again with `lag_time_constant_s = 0`, retuned there.
//! - LQR (clipped optimal, `ridegym_control::semi_active_lqr`): a grid over its three Bryson
//!   limits (force, suspension travel, tyre deflection), 5 x 3 x 3 = 45 points.

use rayon::prelude::*;
use ridegym_control::semi_active::{
    DampingPolicy, Groundhook, Hybrid, Passive, Skyhook, SkyhookPolicy, run_damping_episode,
};
use ridegym_control::semi_active_lqr::{ClippedLqr, LqrLimits};
use ridegym_core::env::{SemiActiveEnv, SemiActiveSettings};
use serde_json::{Map, Value, json};

/// Road seeds the gains are tuned on, and held-out ones they are reported on.
const TUNE_SEEDS: [u64; 2] = [0, 1];
const HELD_OUT_SEEDS: [u64; 4] = [100, 101, 102, 103];
/// Length of the ISO road, m (8 s at 45 km/h, after the 10 m fade-in).
const ISO_LENGTH_M: f64 = 110.0;

#[derive(Clone, Copy, PartialEq)]
enum Road {
    IsoC45,
    Bumps25,
}

fn settings(road: Road, lag_s: f64) -> SemiActiveSettings {
    let mut m = Map::new();
    let mut vehicle = Map::new();
    for axle in ["front", "rear"] {
        vehicle.insert(
            format!("{axle}.semi_active_damper.lag_time_constant_s"),
            json!(lag_s),
        );
    }
    m.insert("vehicle".into(), Value::Object(vehicle));
    if road == Road::Bumps25 {
        m.insert("road".into(), json!("bumps"));
        m.insert("initial_speed_kmh".into(), json!(25.0));
    } else {
        m.insert("road_length_m".into(), json!(ISO_LENGTH_M));
    }
    SemiActiveSettings::from_map(&m).expect("valid settings")
}

/// A policy's description and constructor.
#[derive(Clone, Debug)]
enum Spec {
    Passive([f64; 2]),
    SkyOnOff,
    Sky([f64; 2]),
    Ground([f64; 2]),
    Hybrid([f64; 2], f64),
    /// Clipped LQR: (F_max N, s_max m, t_max m).
    Lqr([f64; 3]),
}

impl Spec {
    fn make(&self, s: &SemiActiveSettings) -> Box<dyn DampingPolicy> {
        match self {
            Spec::Passive(c) => Box::new(Passive::of_coefficients(s, c[0], c[1]).unwrap()),
            Spec::SkyOnOff => Box::new(SkyhookPolicy::new(Skyhook::OnOff).unwrap()),
            Spec::Sky(c) => {
                Box::new(SkyhookPolicy::new(Skyhook::Continuous { c_sky: *c }).unwrap())
            }
            Spec::Ground(c) => Box::new(Groundhook::new(*c).unwrap()),
            Spec::Hybrid(g, a) => Box::new(Hybrid::new(*g, *a).unwrap()),
            Spec::Lqr(l) => Box::new(ClippedLqr::new(LqrLimits::new(l[0], l[1], l[2]).unwrap())),
        }
    }
    fn json(&self) -> Value {
        match self {
            Spec::Passive(c) => json!({"law": "passive", "c_f": c[0], "c_r": c[1]}),
            Spec::SkyOnOff => json!({"law": "skyhook-on-off"}),
            Spec::Sky(c) => json!({"law": "skyhook", "c_sky_f": c[0], "c_sky_r": c[1]}),
            Spec::Ground(c) => json!({"law": "groundhook", "c_gnd_f": c[0], "c_gnd_r": c[1]}),
            Spec::Hybrid(g, a) => {
                json!({"law": "hybrid", "gain_f": g[0], "gain_r": g[1], "alpha": a})
            }
            Spec::Lqr(l) => json!({
                "law": "lqr", "force_n": l[0], "travel_m": l[1], "tyre_deflection_m": l[2],
                "estimator": "steady-state Kalman on the observation",
            }),
        }
    }
}

/// The metric of one episode.
fn episode(s: &SemiActiveSettings, spec: &Spec, road: Road, seed: u64) -> f64 {
    let mut s = s.clone();
    if road == Road::IsoC45 {
        s.episode.road_seed = Some(seed);
    }
    let mut env = SemiActiveEnv::new(s.clone(), seed).expect("env");
    let mut p = spec.make(&s);
    let e = match run_damping_episode(&mut env, p.as_mut(), None) {
        Ok(e) => e,
        // A weight choice whose design fails is a grid point that loses, said so.
        Err(err) if matches!(spec, Spec::Lqr(_)) => {
            eprintln!("{spec:?}: design failed: {err}");
            return f64::INFINITY;
        }
        Err(err) => panic!("episode: {err}"),
    };
    assert!(e.summary.error.is_none(), "{:?}", e.summary.error);
    match road {
        Road::IsoC45 => e.summary.weighted_rms_m_per_s2,
        Road::Bumps25 => e.summary.mean_bump_accel_peak_m_per_s2,
    }
}

fn mean_over(s: &SemiActiveSettings, spec: &Spec, road: Road, seeds: &[u64]) -> f64 {
    let seeds: &[u64] = if road == Road::Bumps25 { &[0] } else { seeds };
    seeds
        .iter()
        .map(|&k| episode(s, spec, road, k))
        .sum::<f64>()
        / seeds.len() as f64
}

/// The best of `grid` on the tuning seeds: (spec, tuning metric, evaluations).
fn tune(s: &SemiActiveSettings, grid: Vec<Spec>, road: Road) -> (Spec, f64, usize) {
    let n = grid.len();
    let scored: Vec<(Spec, f64)> = grid
        .into_par_iter()
        .with_max_len(1)
        .map(|g| {
            let m = mean_over(s, &g, road, &TUNE_SEEDS);
            (g, m)
        })
        .collect();
    let (spec, m) = scored
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("non-empty grid");
    (spec, m, n)
}

fn geom(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| lo * (hi / lo).powf(i as f64 / (n - 1) as f64))
        .collect()
}

fn grids(quick: bool) -> Vec<(&'static str, Vec<Spec>)> {
    let k = if quick { 3 } else { 6 };
    let pairs = |lo: f64, hi: f64, ratio: &[f64]| -> Vec<[f64; 2]> {
        let mut v = Vec::new();
        for f in geom(lo, hi, k) {
            for r in ratio {
                v.push([f, f * r]);
            }
        }
        v
    };
    let ratios: &[f64] = if quick { &[1.0, 1.7] } else { &[1.0, 1.7, 3.0] };
    let mut passive = Vec::new();
    for f in geom(1000.0, 12000.0, k + 1) {
        for r in geom(1500.0, 20000.0, k + 1) {
            passive.push(Spec::Passive([f, r]));
        }
    }
    let mut hybrid = Vec::new();
    for g in pairs(500.0, 40000.0, &ratios[..1]) {
        for a in [0.25, 0.5, 0.75] {
            hybrid.push(Spec::Hybrid(g, a));
        }
    }
    let mut lqr = Vec::new();
    let forces: &[f64] = if quick {
        &[1000.0, 4000.0]
    } else {
        &[500.0, 1000.0, 2000.0, 4000.0, 8000.0]
    };
    for &f in forces {
        for s in [0.02, 0.05, 0.2] {
            for t in [0.001, 0.003, 0.01] {
                lqr.push(Spec::Lqr([f, s, t]));
            }
        }
    }
    vec![
        ("passive (tuned)", passive),
        ("skyhook on/off", vec![Spec::SkyOnOff]),
        (
            "skyhook",
            pairs(500.0, 60000.0, ratios)
                .into_iter()
                .map(Spec::Sky)
                .collect(),
        ),
        (
            "groundhook",
            pairs(300.0, 30000.0, ratios)
                .into_iter()
                .map(Spec::Ground)
                .collect(),
        ),
        ("hybrid", hybrid),
        ("lqr", lqr),
    ]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let threads = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .and_then(|t| t.parse().ok())
        .unwrap_or(2);
    let only = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
        .cloned();
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .expect("pool");
    let started = std::time::Instant::now();
    let mut record = Vec::new();
    for road in [Road::IsoC45, Road::Bumps25] {
        let (road_name, metric) = match road {
            Road::IsoC45 => ("iso8608:C, 45 km/h", "mean Wk RMS of a_z, m/s^2"),
            Road::Bumps25 => ("paper's bumps, 25 km/h", "mean bump peak of |a_z|, m/s^2"),
        };
        for lag in [0.015, 0.0] {
            let s = settings(road, lag);
            let mut rows = Vec::new();
            let fixed: &[(&str, Spec)] = if only.is_some() {
                &[]
            } else {
                &[
                    (
                        "paper initial (4400, 7400)",
                        Spec::Passive([4400.0, 7400.0]),
                    ),
                    ("paper NLPQL (4270, 5800)", Spec::Passive([4270.0, 5800.0])),
                ]
            };
            for (name, spec) in fixed {
                let m = mean_over(&s, spec, road, &HELD_OUT_SEEDS);
                eprintln!("{road_name} lag {lag}: {name}: {m:.4}");
                rows.push(json!({"controller": name, "spec": spec.json(), "held_out": m}));
            }
            for (name, grid) in grids(quick) {
                if only.as_deref().is_some_and(|o| o != name) {
                    continue;
                }
                let (spec, tuned, n) = tune(&s, grid, road);
                let m = mean_over(&s, &spec, road, &HELD_OUT_SEEDS);
                eprintln!(
                    "{road_name} lag {lag}: {name}: {m:.4} (tuning {tuned:.4}, {n} points) {spec:?}"
                );
                rows.push(json!({
                    "controller": name, "spec": spec.json(), "grid_points": n,
                    "tuning": tuned, "held_out": m,
                }));
            }
            record.push(json!({
                "road": road_name, "metric": metric, "lag_time_constant_s": lag,
                "tuning_seeds": if road == Road::IsoC45 { json!(TUNE_SEEDS) } else { json!("the one road") },
                "held_out_seeds": if road == Road::IsoC45 { json!(HELD_OUT_SEEDS) } else { json!("the one road (= tuning)") },
                "rows": rows,
            }));
        }
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tuning/semi_active.json");
    if only.is_some() {
        merge_into(&path, record, started.elapsed().as_secs_f64());
        return;
    }
    let out = json!({
        "command": "cargo run --release -p ridegym-control --example semi_active_tune",
        "quick": quick,
        "threads": threads,
        "wall_time_s": started.elapsed().as_secs_f64(),
        "results": record,
    });
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, serde_json::to_string_pretty(&out).unwrap() + "\n").unwrap();
    eprintln!("wrote {}", path.display());
}

/// Replaces the rows of the controllers in `record` in the record at `path` (same road and
/// lag), keeping the others.
fn merge_into(path: &std::path::Path, record: Vec<Value>, wall_time_s: f64) {
    let text = std::fs::read_to_string(path).expect("an existing record to merge into");
    let mut old: Value = serde_json::from_str(&text).expect("a JSON record");
    let results = old["results"].as_array_mut().expect("results");
    for block in record {
        let same = |b: &Value| {
            b["road"] == block["road"] && b["lag_time_constant_s"] == block["lag_time_constant_s"]
        };
        let target = results
            .iter_mut()
            .find(|b| same(b))
            .expect("the same road and lag");
        let rows = target["rows"].as_array_mut().expect("rows");
        for row in block["rows"].as_array().expect("rows") {
            rows.retain(|r| r["controller"] != row["controller"]);
            rows.push(row.clone());
        }
    }
    let note = format!("merged by `--only` ({wall_time_s:.0} s)");
    old["merged"] = json!(note);
    std::fs::write(path, serde_json::to_string_pretty(&old).unwrap() + "\n").unwrap();
    eprintln!("merged into {}", path.display());
}
