//! The spread of a robust study's statistics between scenario sets of the same size: the
//! initial suspension on `SETS` seeded Latin hypercubes of `N` scenarios each (the study's own
//! distributions), its 0.9 quantiles of z_c and of the mean peak per set. Tells the sampling
//! spread of a quantile from a bias between the training and the held-out sets
//! (docs/robust-optimisation.md, "the train/held-out gap").
//!
//! `cargo run --release -p ridegym-study --example quantile_spread -- examples/robust-20k.toml 300 12`

use ridegym_study::robust::{Wave, quantile};
use ridegym_study::robust_file::study_of_text;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map_or("examples/robust-20k.toml", String::as_str);
    let n: usize = args
        .get(2)
        .map_or(Ok(300), |s| s.parse())
        .map_err(|e| format!("N: {e}"))?;
    let sets: u64 = args
        .get(3)
        .map_or(Ok(12), |s| s.parse())
        .map_err(|e| format!("SETS: {e}"))?;
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let study = study_of_text(&text, None)?;
    let sim = study.simulation();
    let x = study.initial_point();
    println!("seed,n,q90_z_c_m,q90_mean_peak_m_per_s2,mean_z_c_m,q90_speed_kmh,q90_bump_height_m");
    for seed in 1..=sets {
        let scenarios = study.space.sample(n, seed).map_err(|e| e.to_string())?;
        let speeds: Vec<f64> = scenarios.iter().map(|s| s.speed_kmh).collect();
        let heights: Vec<f64> = scenarios.iter().map(|s| s.bump_height_m).collect();
        let wave = Wave {
            scenarios,
            tasks: (0..n).map(|k| (x.clone(), k)).collect(),
        };
        let mut z = Vec::with_capacity(n);
        let mut peak = Vec::with_capacity(n);
        for r in sim.simulate_wave(&wave) {
            let r = r.map_err(|e| e.to_string())?;
            z.push(r.mean_displacement_peak);
            peak.push(r.mean_accel_peak);
        }
        println!(
            "{seed},{n},{:.5},{:.3},{:.5},{:.2},{:.4}",
            quantile(&z, 0.9),
            quantile(&peak, 0.9),
            z.iter().sum::<f64>() / n as f64,
            quantile(&speeds, 0.9),
            quantile(&heights, 0.9),
        );
    }
    Ok(())
}
