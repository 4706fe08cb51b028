//! The study's surrogate optimisation on response surfaces fitted to known quadratics (no
//! simulation): NLPQL against grid searches of the same surrogate, infeasible limits, and the
//! fit errors for bad samples.

use nalgebra::DMatrix;
use ridegym_optim::OptimError;
use ridegym_optim::doe::{EseOptions, paper_factors};
use ridegym_study::{
    StudyError, SuspensionStudy, fit_response_surfaces, grid_search_surrogate, optimize_surrogate,
};

/// Scaled factor s in [-1, 1] of Table 2's ranges.
fn s(x: &[f64]) -> [f64; 3] {
    let f = paper_factors();
    [0, 1, 2].map(|k| (2.0 * x[k] - f[k].lower - f[k].upper) / f[k].range())
}

/// A mean-peak-like objective (m/s^2) with its unconstrained minimum inside the box at
/// s = (-0.3, 0.2, -0.5), and an interaction term.
fn objective(x: &[f64]) -> f64 {
    let [a, b, c] = s(x);
    16.0 + 0.8 * (a + 0.3).powi(2)
        + 0.5 * (b - 0.2).powi(2)
        + 1.2 * (c + 0.5).powi(2)
        + 0.2 * (a + 0.3) * (c + 0.5)
}

/// A z_c-like constraint response (m), increasing in k_f and c_r.
fn displacement(x: &[f64]) -> f64 {
    let [a, _, c] = s(x);
    0.030 + 0.003 * a + 0.004 * c + 0.0005 * a * a
}

/// Fits the quadratic surfaces of both responses on the study's 40-sample optimal LHS. The
/// responses are quadratics, so the full quadratic fit reproduces them (to rounding).
fn surrogates() -> (ridegym_optim::rsm::RsmModel, ridegym_optim::rsm::RsmModel) {
    let study = SuspensionStudy {
        ese: EseOptions {
            outer_iterations: 10,
            ..EseOptions::default()
        },
        ..SuspensionStudy::default()
    };
    let design = study.design().expect("design").design;
    let rows = design.rows();
    let y1: Vec<f64> = rows.iter().map(|r| objective(r)).collect();
    let y2: Vec<f64> = rows.iter().map(|r| displacement(r)).collect();
    let fits = fit_response_surfaces(
        design.factors(),
        design.points(),
        &["mean peak".into(), "mean displacement".into()],
        &[y1, y2],
    )
    .expect("fits");
    (
        fits[0].quadratic.model.clone(),
        fits[1].quadratic.model.clone(),
    )
}

fn starts() -> Vec<Vec<f64>> {
    vec![
        vec![4850.0, 4400.0, 7400.0],
        vec![4400.0, 3400.0, 5800.0],
        vec![5300.0, 5400.0, 9000.0],
    ]
}

/// Checks NLPQL against a `levels`-level grid of the same surrogates: NLPQL's point is no
/// worse than the grid's best (it optimises over a superset of the grid) and lies within one
/// grid step of it in every factor (the problem is convex, so the grid's best is a neighbour
/// of the continuous optimum).
fn check_against_grid(z_limit: f64, levels: usize) -> (Vec<f64>, bool) {
    let (f, z) = surrogates();
    let opt = optimize_surrogate(&f, &z, z_limit, &starts()).expect("solve");
    let best = opt.best.clone().expect("feasible problem");
    let grid = grid_search_surrogate(&f, &z, z_limit, levels)
        .expect("grid")
        .expect("feasible grid point");
    assert!(best.predicted_objective <= grid.predicted_objective + 1e-9);
    for (k, fac) in paper_factors().iter().enumerate() {
        let step = fac.range() / (levels - 1) as f64;
        assert!(
            (best.x[k] - grid.x[k]).abs() <= step * (1.0 + 1e-9),
            "levels {levels}, factor {k}: NLPQL {} vs grid {}",
            best.x[k],
            grid.x[k]
        );
    }
    assert!(best.predicted_constraint <= z_limit * (1.0 + 1e-8));
    (best.x, opt.constraint_active)
}

#[test]
fn nlpql_matches_a_fine_grid_with_an_inactive_constraint() {
    // At the interior minimum z_c = 0.030 + 0.003(-0.3) + 0.004(-0.5) + ... ~ 0.0271 m < 0.053.
    let (x, active) = check_against_grid(0.053, 81);
    assert!(!active);
    // The closed-form minimiser of the objective (which the fit reproduces): s = (-0.3, 0.2,
    // -0.5). 1e-4 in s is far above NLPQL's KKT tolerance and far below a grid step.
    let sx = s(&x);
    for (got, want) in sx.iter().zip([-0.3, 0.2, -0.5]) {
        assert!((got - want).abs() < 1e-4, "{sx:?}");
    }
}

#[test]
fn nlpql_matches_a_fine_grid_with_a_binding_constraint() {
    // 0.025 m cuts off the interior minimum (z_c ~ 0.0271 m there).
    let (_, active) = check_against_grid(0.025, 81);
    assert!(active, "the 0.025 m limit must bind");
}

#[test]
fn full_factorial_on_surrogate_agrees_with_nlpql_within_one_grid_step() {
    // The paper's 10-level factorial: steps 100 N m/rad, 222 N s/m, 356 N s/m.
    check_against_grid(0.053, 10);
    check_against_grid(0.025, 10);
}

#[test]
fn infeasible_limit_gives_no_optimum_and_says_so() {
    let (f, z) = surrogates();
    // The smallest z_c in the box is about 0.030 - 0.003 - 0.004 = 0.023 m.
    let opt = optimize_surrogate(&f, &z, 0.015, &starts()).expect("solve");
    assert!(opt.best.is_none());
    assert!(
        opt.message.contains("no NLPQL run ended feasible"),
        "{}",
        opt.message
    );
    for r in &opt.runs {
        assert!(!r.feasible);
        if let Some(x) = &r.x {
            assert!(x.iter().all(|v| v.is_finite()), "never a NaN point");
        }
    }
    assert_eq!(
        grid_search_surrogate(&f, &z, 0.015, 10).expect("grid"),
        None
    );
}

#[test]
fn bad_limits_and_starts_are_typed_errors() {
    let (f, z) = surrogates();
    for limit in [0.0, -1.0, f64::NAN] {
        assert!(matches!(
            optimize_surrogate(&f, &z, limit, &starts()),
            Err(StudyError::InvalidOption { .. })
        ));
    }
    assert!(matches!(
        optimize_surrogate(&f, &z, 0.05, &[]),
        Err(StudyError::InvalidOption { .. })
    ));
    assert!(matches!(
        optimize_surrogate(&f, &z, 0.05, &[vec![1.0, 2.0]]),
        Err(StudyError::InvalidOption { .. })
    ));
}

#[test]
fn rank_deficient_samples_give_a_typed_fit_error() {
    // Every sample at the same c_f: the c_f column is a multiple of the intercept's.
    let x = DMatrix::from_fn(20, 3, |i, j| match j {
        0 => 4400.0 + 45.0 * i as f64,
        1 => 4400.0,
        _ => 5800.0 + 160.0 * ((i * 7) % 20) as f64,
    });
    let y: Vec<f64> = (0..20).map(|i| i as f64).collect();
    let e = fit_response_surfaces(&paper_factors(), &x, &["mean peak".into()], &[y])
        .expect_err("rank deficient");
    match e {
        StudyError::Fit {
            response, source, ..
        } => {
            assert_eq!(response, "mean peak");
            assert!(
                matches!(*source, OptimError::RankDeficient { .. }),
                "{source:?}"
            );
        }
        other => panic!("expected a Fit error, got {other:?}"),
    }
}

#[test]
fn too_few_samples_for_the_terms_is_a_typed_fit_error() {
    let x = DMatrix::from_fn(6, 3, |i, j| {
        let f = &paper_factors()[j];
        f.lower + f.range() * ((i * (j + 1)) % 6) as f64 / 5.0
    });
    let y = vec![1.0, 2.0, 0.5, 3.0, 2.5, 1.5];
    let e = fit_response_surfaces(&paper_factors(), &x, &["peak 1".into()], &[y])
        .expect_err("6 samples, 10 quadratic terms");
    match e {
        StudyError::Fit { model, source, .. } => {
            assert_eq!(model, "quadratic");
            assert_eq!(
                *source,
                OptimError::Underdetermined {
                    samples: 6,
                    terms: 10
                }
            );
        }
        other => panic!("expected a Fit error, got {other:?}"),
    }
}
