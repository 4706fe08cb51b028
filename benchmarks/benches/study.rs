//! Suspension-study benchmarks.
//!
//! - `study/nlpql_solve_surrogate` (criterion): one NLPQL solve, from the centre of the box, of
//!   the paper's problem on quadratic surrogates (mean peak and z_c fitted by RSM on the
//!   40-sample optimal LHS of quadratics shaped like our model's responses), analytic
//!   gradients.
//! - The whole study (40 LHS simulations + initial point + fits + NLPQL + 1000 true
//!   simulations + the optima), timed once on 1 thread and once on 2 threads by a plain timer:
//!   one study takes minutes, far too long for criterion's repeated sampling. Set
//!   `RIDEGYM_BENCH_STUDY=skip` to skip it, or `small` for a 12-sample, 3-level version.
//!
//! Run with `cargo bench -p ridegym-benchmarks --bench study`.

use std::hint::black_box;
use std::time::Instant;

use criterion::Criterion;
use ridegym_optim::doe::{EseOptions, paper_factors};
use ridegym_study::{SuspensionStudy, fit_response_surfaces, optimize_surrogate, run_study};

fn s(x: &[f64]) -> [f64; 3] {
    let f = paper_factors();
    [0, 1, 2].map(|k| (2.0 * x[k] - f[k].lower - f[k].upper) / f[k].range())
}

fn nlpql(c: &mut Criterion) {
    let study = SuspensionStudy {
        ese: EseOptions {
            outer_iterations: 10,
            ..EseOptions::default()
        },
        ..SuspensionStudy::default()
    };
    let design = study.design().expect("design").design;
    let rows = design.rows();
    // Shaped like our model's 25 km/h responses: mean peak 14-18 m/s^2 rising mostly with
    // c_r; z_c 0.025-0.034 m rising with k_f and c_r.
    let peak: Vec<f64> = rows
        .iter()
        .map(|x| {
            let [a, b, c] = s(x);
            16.3 - 0.05 * a - 0.12 * b + 2.0 * c + 0.1 * c * c + 0.05 * a * c
        })
        .collect();
    let zc: Vec<f64> = rows
        .iter()
        .map(|x| {
            let [a, _, c] = s(x);
            0.0297 + 0.0009 * a + 0.0035 * c - 0.0002 * c * c
        })
        .collect();
    let fits = fit_response_surfaces(
        design.factors(),
        design.points(),
        &["mean peak".into(), "mean displacement".into()],
        &[peak, zc],
    )
    .expect("fits");
    let (f, z) = (&fits[0].quadratic.model, &fits[1].quadratic.model);
    let start = vec![vec![4850.0, 4400.0, 7400.0]];
    let mut g = c.benchmark_group("study");
    for (name, limit) in [("paper_limit", 0.053), ("binding_limit", 0.026)] {
        g.bench_function(format!("nlpql_solve_surrogate_{name}"), |b| {
            b.iter(|| black_box(optimize_surrogate(f, z, black_box(limit), &start).expect("ok")))
        });
    }
    g.finish();
}

fn whole_study() {
    let mode = std::env::var("RIDEGYM_BENCH_STUDY").unwrap_or_else(|_| "full".into());
    if mode == "skip" {
        return;
    }
    let base = if mode == "small" {
        SuspensionStudy {
            n_samples: 12,
            full_factorial_levels: 3,
            n_starts: 3,
            ..SuspensionStudy::default()
        }
    } else {
        SuspensionStudy::default()
    };
    for threads in [1, 2] {
        let study = SuspensionStudy {
            threads: Some(threads),
            ..base.clone()
        };
        let t = Instant::now();
        let r = run_study(&study, &|_, _| {}).expect("study");
        let wall = t.elapsed().as_secs_f64();
        println!(
            "study/whole ({mode}) threads={threads}: {wall:.1} s wall, {} simulations \
             ({:.3} s each per thread); design {:.2} s, samples {:.1} s, fits {:.2} s, \
             optimisation {:.3} s, checks {:.1} s",
            r.timings.simulations,
            wall * threads as f64 / r.timings.simulations as f64,
            r.timings.design_s,
            r.timings.samples_s,
            r.timings.fits_s,
            r.timings.optimisation_s,
            r.timings.checks_s
        );
    }
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    nlpql(&mut c);
    c.final_summary();
    whole_study();
}
