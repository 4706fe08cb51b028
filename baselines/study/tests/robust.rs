//! The robust study: the pipeline on cases with a known answer (a scenario distribution
//! collapsed onto the nominal point is the deterministic study; a Pareto front of quadratics
//! known in closed form), its error paths, and the front's monotonicity on the vehicle.
//! Sample counts are the smallest the surfaces accept, to keep CI short.

use ridegym_core::road::{BumpSeries, RoadConfig};
use ridegym_core::sim::Integrator;
use ridegym_optim::doe::{EseOptions, full_factorial, paper_factors};
use ridegym_optim::rsm::{RsmModel, quadratic_terms};
use ridegym_study::pareto::{epsilon_sweep, is_monotone};
use ridegym_study::robust::{
    DETERMINISTIC, INITIAL, PAPER, ROBUST, RobustSimulation, RobustStudy, Statistic, Wave,
    run_robust, run_robust_with,
};
use ridegym_study::scenarios::{Interval, ScenarioSpace};
use ridegym_study::{StudyError, SuspensionStudy, ZLimit, run_study};

/// A short ESE run: the design's quality is not what these tests check.
fn quick_ese() -> EseOptions {
    EseOptions {
        outer_iterations: 5,
        ..EseOptions::default()
    }
}

/// The smallest robust study: 11 designs, 2 bumps instead of 5 (half the simulated time).
fn small(space: ScenarioSpace, scenarios: usize, pareto: usize) -> RobustStudy {
    RobustStudy {
        n_designs: 11,
        space,
        n_scenarios: scenarios,
        n_holdout: 3,
        pareto_points: pareto,
        road: RoadConfig {
            series: Some(BumpSeries {
                count: 2,
                height_m: 0.06,
                width_m: 0.4,
                spacing_m: 10.0,
                first_bump_x_m: 15.0,
            }),
            ..RoadConfig::flat()
        },
        ese: quick_ese(),
        bootstrap_resamples: 200,
        ..RobustStudy::default()
    }
}

// With every range collapsed onto the nominal scenario (empty, 25 km/h, 0.06 m, the file's
// tyres) the robust study is the paper's deterministic study: its optimum must be the one
// `run_study` (the deterministic pipeline, its own code path) finds on the same design, seed,
// integrator and limit, bit for bit, and the robust and deterministic optima coincide.
#[test]
fn collapsed_scenarios_reproduce_the_deterministic_optimum() {
    let robust = small(ScenarioSpace::nominal(), 1, 0);
    let r = run_robust(&robust, &|_, _| {}).expect("robust study");
    let det = SuspensionStudy {
        seed: robust.design_seed,
        n_samples: robust.n_designs,
        integrator: Integrator::Heun2,
        road: ridegym_core::road::Road::from_config(&robust.road).unwrap(),
        true_full_factorial: false,
        full_factorial_levels: 2,
        z_limit: ZLimit::RelativeToInitial(0.85),
        extra_z_limits: Vec::new(),
        ese: quick_ese(),
        ..SuspensionStudy::default()
    };
    let d = run_study(&det, &|_, _| {}).expect("deterministic study");
    let expected = d.optimum().expect("deterministic optimum").x.clone();
    let rob = r.point(ROBUST).expect("robust optimum");
    assert_eq!(rob.x, expected);
    assert_eq!(r.point(DETERMINISTIC).unwrap().x, expected);
    // One scenario: its statistic is its value, so the robust limit is the deterministic one.
    assert_eq!(r.robust_z_limit_m, r.nominal_z_limit_m);
    assert_eq!(r.robust_z_limit_m, d.scenarios[0].z_limit_m);
    // The held-out set is the nominal scenario again: no loss, an interval of zero width.
    let loss = r
        .losses
        .iter()
        .find(|l| l.against == DETERMINISTIC)
        .unwrap();
    assert_eq!(
        (loss.difference, loss.ci_low, loss.ci_high),
        (0.0, 0.0, 0.0)
    );
    // The simulated initial point equals the deterministic study's.
    let init = r.point(INITIAL).unwrap();
    assert_eq!(init.training.mean_peak, d.initial.simulated.mean_accel_peak);
}

// On the vehicle with uncertain speed and payload: the front's predicted objective never
// rises as the displacement limit grows, the verified points are all there, every simulated
// statistic is finite, and the study ran the simulations it announced.
#[test]
fn robust_pareto_front_is_monotone_and_the_points_are_verified() {
    let space = ScenarioSpace {
        payload_kg: Interval::new(0.0, 1000.0),
        speed_kmh: Interval::new(20.0, 40.0),
        ..ScenarioSpace::nominal()
    };
    let mut study = small(space, 2, 3);
    study.statistic = Statistic::Quantile(0.9);
    // Under uncertainty the suspension moves the quantile of z_c over a narrow band only; 0.95
    // of the initial suspension's is inside the box's reach (0.85, the deterministic study's
    // binding limit, need not be).
    study.z_limit = ZLimit::RelativeToInitial(0.95);
    let r = run_robust(&study, &|_, _| {}).expect("robust study");
    assert_eq!(r.pareto.len(), 3);
    assert!(is_monotone(&r.pareto, 1e-9), "{:#?}", r.pareto);
    for label in [INITIAL, PAPER, DETERMINISTIC, ROBUST] {
        let p = r.point(label).unwrap_or_else(|| panic!("{label} missing"));
        assert!(p.holdout.mean_peak.is_finite() && p.holdout.z_c.is_finite());
        assert_eq!(p.holdout_mean_peaks.len(), 3);
    }
    for p in &r.pareto {
        let s = p.simulated.as_ref().expect("simulated front point");
        assert!(s.mean_peak.is_finite() && s.z_c.is_finite());
    }
    assert_eq!(r.simulations, study.simulation_count());

    // The same study with its waves sent through JSON (what a Ray task of `ridegym.robust`
    // receives) and simulated there in chunks of 7 on a one-thread pool: every field but the
    // wall time and the pool size equals the rayon run's, bit for bit (serde_json writes the
    // shortest round-trip form and, with `float_roundtrip`, reads it back exactly).
    let shared = serde_json::to_string(&study.simulation()).expect("simulation to JSON");
    let remote: RobustSimulation = serde_json::from_str(&shared).expect("simulation from JSON");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let mut waves = 0;
    let mut chunked = run_robust_with(&study, &mut |wave| {
        waves += 1;
        let mut out = Vec::new();
        for tasks in wave.tasks.chunks(7) {
            let chunk = Wave {
                scenarios: wave.scenarios.clone(),
                tasks: tasks.to_vec(),
            };
            let text = serde_json::to_string(&chunk).expect("wave to JSON");
            let back: Wave = serde_json::from_str(&text).expect("wave from JSON");
            for r in pool.install(|| remote.simulate_wave(&back)) {
                out.push(r?);
            }
        }
        Ok(out)
    })
    .expect("robust study, evaluated by chunks");
    assert_eq!(waves, 2);
    chunked.wall_time_s = r.wall_time_s;
    chunked.threads = r.threads;
    assert_eq!(chunked, r);
}

/// Scaled factor in [-1, 1] of Table 2's range `k`.
fn scaled(x: &[f64], k: usize) -> f64 {
    let f = paper_factors();
    (2.0 * x[k] - f[k].lower - f[k].upper) / f[k].range()
}

// A front known in closed form: objective s1^2 + s2^2 + s3^2, displacement 2 - s1 (scaled
// factors). For a limit eps in [1, 2] the optimum is s1 = 2 - eps, s2 = s3 = 0, objective
// (2 - eps)^2; the sweep runs from the least displacement (1, at s1 = 1) to the unconstrained
// optimum's (2). Both are quadratics, fitted exactly on a 3-level factorial; 1e-6 is NLPQL's
// optimality tolerance on an O(1) objective.
#[test]
fn epsilon_sweep_follows_a_closed_form_front() {
    let factors = paper_factors();
    let grid = full_factorial(&factors, &[3, 3, 3]).unwrap();
    let rows = grid.rows();
    let obj: Vec<f64> = rows
        .iter()
        .map(|x| (0..3).map(|k| scaled(x, k).powi(2)).sum())
        .collect();
    let con: Vec<f64> = rows.iter().map(|x| 2.0 - scaled(x, 0)).collect();
    let terms = quadratic_terms(3);
    let f = RsmModel::fit(&factors, grid.points(), &obj, &terms).unwrap();
    let z = RsmModel::fit(&factors, grid.points(), &con, &terms).unwrap();
    let mid: Vec<f64> = factors.iter().map(|f| 0.5 * (f.lower + f.upper)).collect();
    let front = epsilon_sweep(&f, &z, 5, &[mid]).unwrap();
    assert_eq!(front.len(), 5);
    for (k, p) in front.iter().enumerate() {
        let eps = 1.0 + (k + 1) as f64 / 5.0;
        assert!((p.z_limit_m - eps).abs() < 1e-6, "{p:?}");
        assert!(
            (p.predicted_mean_peak - (2.0 - eps).powi(2)).abs() < 1e-6,
            "{p:?}"
        );
    }
    assert!(is_monotone(&front, 0.0));
}

// Bad options name the option, its value and the allowed range.
#[test]
fn bad_robust_options_name_the_key_value_and_range() {
    let check = |study: RobustStudy, key: &str| {
        let e = study.validate().unwrap_err();
        let StudyError::InvalidOption { name, .. } = &e else {
            panic!("{e:?}")
        };
        assert_eq!(name, key, "{e}");
    };
    let d = RobustStudy::default;
    check(
        RobustStudy {
            n_designs: 10,
            ..d()
        },
        "design.samples",
    );
    check(
        RobustStudy {
            n_scenarios: 0,
            ..d()
        },
        "scenarios.count",
    );
    check(
        RobustStudy {
            n_holdout: 1,
            ..d()
        },
        "holdout.count",
    );
    check(
        RobustStudy {
            holdout_seed: 1,
            scenario_seed: 1,
            ..d()
        },
        "holdout.seed",
    );
    check(
        RobustStudy {
            statistic: Statistic::Quantile(-0.1),
            ..d()
        },
        "quantile",
    );
    check(
        RobustStudy {
            z_limit: ZLimit::RelativeToInitial(f64::NAN),
            ..d()
        },
        "z_limit_rel",
    );
    check(
        RobustStudy {
            pareto_points: 1,
            ..d()
        },
        "pareto.points",
    );
    check(
        RobustStudy {
            space: ScenarioSpace {
                bump_height_m: Interval::new(0.04, 0.5),
                ..ScenarioSpace::default()
            },
            ..d()
        },
        "scenarios.bump_height_m.max",
    );
    check(
        RobustStudy {
            confidence: 1.0,
            ..d()
        },
        "bootstrap.confidence",
    );
    // A payload the vehicle cannot take is refused up front, naming the scenarios.
    let mut heavy = d();
    heavy.space.payload_kg = Interval::new(0.0, 5000.0);
    heavy.bed.load_centre_behind_front_axle_m = 9.0;
    let e = heavy.validate().unwrap_err().to_string();
    assert!(e.contains("scenarios") && e.contains("payload"), "{e}");
}
