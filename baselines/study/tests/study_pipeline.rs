//! The whole suspension study on a small configuration (12 samples, a 3-level factorial, a
//! two-bump road, 2 ms step), so that it runs in seconds; the full study (1040 simulations)
//! is the benchmark's job.

use ridegym_core::road::{BumpSeries, Road, RoadConfig};
use ridegym_optim::doe::paper_factors;
use ridegym_study::{
    StudyError, StudyResult, SuspensionStudy, ZLimit, grid_search_surrogate, run_study,
    write_study_report,
};

/// Two of the paper's bumps (60 mm x 400 mm, 10 m apart) and 6 m of run-out.
fn short_road() -> Road {
    Road::from_config(&RoadConfig {
        series: Some(BumpSeries {
            count: 2,
            height_m: 0.060,
            width_m: 0.400,
            spacing_m: 10.0,
            first_bump_x_m: 15.0,
        }),
        bumps: Vec::new(),
        end_x_m: Some(31.0),
        ..RoadConfig::flat()
    })
    .expect("valid road")
}

fn small_study(threads: usize) -> SuspensionStudy {
    SuspensionStudy {
        n_samples: 12,
        // 2 ms keeps RK4 stable on the stiff tyre (omega h ~ 0.45 << 2.8) at half the cost.
        physics_step_s: 2e-3,
        road: short_road(),
        full_factorial_levels: 3,
        threads: Some(threads),
        n_starts: 3,
        ..SuspensionStudy::default()
    }
}

fn run(threads: usize) -> StudyResult {
    run_study(&small_study(threads), &|_, _| {}).expect("small study runs")
}

fn without_timings(r: &StudyResult) -> serde_json::Value {
    let mut r = r.clone();
    r.timings = Default::default();
    serde_json::to_value(&r).expect("serialisable")
}

#[test]
fn small_study_is_identical_on_one_and_two_threads() {
    let one = run(1);
    let two = run(2);
    // Bit-identical: each simulation is a pure function of its point and results are
    // collected in input order.
    assert_eq!(without_timings(&one), without_timings(&two));
    assert_eq!(one.samples.len(), 12);
    assert_eq!(one.full_factorial_true.len(), 27);
    // 12 samples + initial + 27 grid + up to 2 optima per limit (2 limits).
    assert!(one.timings.simulations >= 40 && one.timings.simulations <= 44);
}

#[test]
fn small_study_optima_are_in_bounds_feasible_and_match_the_surrogate_grid() {
    let r = run(2);
    let bounds = &r.factors;
    assert_eq!(r.scenarios.len(), 2, "the paper's limit and one extra");
    for sc in &r.scenarios {
        let Some(best) = &sc.nlpql.best else {
            // An infeasible limit must say so, not return a point.
            assert!(sc.nlpql.message.contains("no NLPQL run ended feasible"));
            continue;
        };
        for (x, f) in best.x.iter().zip(bounds) {
            assert!(x.is_finite() && *x >= f.lower - 1e-9 && *x <= f.upper + 1e-9);
        }
        // Predicted z_c within the limit (NLPQL's feasibility tolerance is 1e-9 of the
        // scaled constraint, i.e. 1e-9 * limit in metres).
        assert!(best.predicted_constraint <= sc.z_limit_m * (1.0 + 1e-8));
        // NLPQL's continuous optimum can be no worse than the best point of a fine grid of the
        // same surrogate (to the grid's own feasibility: grid points are feasible exactly).
        let fine =
            grid_search_surrogate(r.objective_model(), r.constraint_model(), sc.z_limit_m, 41)
                .expect("grid search")
                .expect("the NLPQL point is feasible, so some grid point near it is likely too");
        assert!(best.predicted_objective <= fine.predicted_objective + 1e-9);
        // And the fine grid's best is within one fine step (bounds / 40) of NLPQL's point.
        for k in 0..3 {
            let step = bounds[k].range() / 40.0;
            assert!(
                (best.x[k] - fine.x[k]).abs() <= step * (1.0 + 1e-9),
                "factor {k}: NLPQL {} vs fine grid {}",
                best.x[k],
                fine.x[k]
            );
        }
        let checked = sc.nlpql_checked.as_ref().expect("optimum simulated");
        assert!(checked.simulated.mean_accel_peak.is_finite());
    }
}

#[test]
fn small_study_design_is_latin_over_its_levels() {
    let r = run(2);
    for (j, f) in r.factors.iter().enumerate() {
        let mut col: Vec<f64> = r.samples.iter().map(|s| s.x[j]).collect();
        col.sort_by(f64::total_cmp);
        let levels = f.level_values().expect("discrete");
        assert_eq!(levels.len(), 12);
        for (a, b) in col.iter().zip(&levels) {
            assert!((a - b).abs() < 1e-9 * f.upper, "{a} vs level {b}");
        }
    }
}

#[test]
fn paper_design_uses_each_of_table2s_40_levels_once() {
    // 40 samples over the paper's factors: every column a permutation of Table 2's levels
    // `lower + k (upper - lower) / 39`, which include Table 3's values (e.g. k_f 5046.154,
    // c_f 3502.564, c_r 6866.667 in run 1).
    let study = SuspensionStudy::default();
    let design = study.design().expect("design").design;
    let table3_run1 = [5046.154, 3502.564, 6866.667];
    for (j, f) in paper_factors().iter().enumerate() {
        let levels = f.level_values().expect("40 levels");
        let mut col: Vec<f64> = design.rows().iter().map(|r| r[j]).collect();
        col.sort_by(f64::total_cmp);
        assert_eq!(col.len(), 40);
        for (a, b) in col.iter().zip(&levels) {
            assert!((a - b).abs() < 1e-9 * f.upper);
        }
        // Table 3 prints three decimals.
        assert!(levels.iter().any(|l| (l - table3_run1[j]).abs() < 5e-4));
    }
}

#[test]
fn report_files_are_written_with_tables_4_and_5() {
    let r = run(2);
    let dir = std::env::temp_dir().join(format!("ridegym-study-test-{}", std::process::id()));
    let files = write_study_report(&dir, &r).expect("report");
    let md = std::fs::read_to_string(dir.join("study.md")).expect("study.md");
    assert!(md.contains("### Table 4") && md.contains("### Table 5"));
    // The paper's Table 5 rows are printed beside ours.
    assert!(md.contains("| NLPQL method | 4607 | 4270 | 5800 |"));
    for name in [
        "samples.csv",
        "full_factorial_true.csv",
        "surfaces.csv",
        "study.json",
    ] {
        assert!(files.iter().any(|p| p.ends_with(name)), "{name} missing");
    }
    let pngs: Vec<_> = files
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    // Two peaks and the mean peak.
    assert_eq!(pngs.len(), 3);
    for p in pngs {
        let bytes = std::fs::read(p).expect("png");
        assert_eq!(&bytes[1..4], b"PNG");
    }
    let csv = std::fs::read_to_string(dir.join("samples.csv")).expect("csv");
    assert_eq!(csv.lines().count(), 13, "header + 12 samples");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_options_are_typed_errors() {
    let base = small_study(1);
    let check = |s: SuspensionStudy, what: &str| {
        let e = run_study(&s, &|_, _| {}).expect_err(what);
        assert!(!e.to_string().is_empty());
        e
    };
    let e = check(
        SuspensionStudy {
            n_samples: 10,
            ..base.clone()
        },
        "10 samples for 10 terms",
    );
    assert_eq!(
        e,
        StudyError::TooFewSamples {
            samples: 10,
            terms: 10,
            needed: 11
        }
    );
    for (s, name) in [
        (
            SuspensionStudy {
                threads: Some(0),
                ..base.clone()
            },
            "threads",
        ),
        (
            SuspensionStudy {
                full_factorial_levels: 1,
                ..base.clone()
            },
            "full_factorial_levels",
        ),
        (
            SuspensionStudy {
                speed_kmh: f64::NAN,
                ..base.clone()
            },
            "speed_kmh",
        ),
        (
            SuspensionStudy {
                z_limit: ZLimit::Absolute(-0.01),
                ..base.clone()
            },
            "z_limit",
        ),
        (
            SuspensionStudy {
                extra_z_limits: vec![ZLimit::RelativeToInitial(f64::INFINITY)],
                ..base.clone()
            },
            "extra_z_limits",
        ),
        (
            SuspensionStudy {
                road: Road::flat(50.0).expect("flat road"),
                ..base.clone()
            },
            "road",
        ),
        (
            SuspensionStudy {
                n_starts: 0,
                ..base.clone()
            },
            "n_starts",
        ),
    ] {
        match check(s, name) {
            StudyError::InvalidOption { name: got, .. } => assert_eq!(got, name),
            other => panic!("{name}: expected InvalidOption, got {other:?}"),
        }
    }
    // A negative damper bound is rejected by the vehicle's own validation, named by factor.
    let mut factors = paper_factors();
    factors[1].lower = -100.0;
    match check(
        SuspensionStudy {
            factors,
            ..base.clone()
        },
        "negative damping",
    ) {
        StudyError::InvalidOption { name, .. } => assert_eq!(name, "c_f"),
        other => panic!("expected InvalidOption for c_f, got {other:?}"),
    }
}
