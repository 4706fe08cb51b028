//! Server benchmark: env steps per second of `ridegym/SpeedBumps-v0` through `ridegym serve`
//! over loopback at N = 1, 16, 64 against the same backend stepped in-process, in the same
//! run, and the round trip of a 1-env step. Run: `cargo bench -p ridegym-benchmarks --bench
//! server`. (A plain harness: throughput over alternating rounds, round trips as medians,
//! see `ridegym::server::bench`.)

use std::sync::Arc;
use std::time::Duration;

use ridegym::server::protocol::Settings;
use ridegym::server::ridegym_backend::{RideGymFactory, SPEED_BUMPS_ENV_ID};

fn main() {
    let secs: f64 = std::env::var("RIDEGYM_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2.0);
    let report = ridegym::server::bench::bench_loopback(
        Arc::new(RideGymFactory),
        SPEED_BUMPS_ENV_ID,
        &Settings::default(),
        &[1, 16, 64],
        Duration::from_secs_f64(secs),
    )
    .expect("benchmark runs");
    println!("| N | in-process env steps/s | remote env steps/s | remote / in-process |");
    println!("|---|---|---|---|");
    for r in &report.rows {
        println!(
            "| {} | {:.0} | {:.0} | {:.3} |",
            r.num_envs,
            r.in_process_steps_per_s,
            r.remote_steps_per_s,
            r.remote_steps_per_s / r.in_process_steps_per_s
        );
    }
    println!(
        "ping round trip {:.1} us; 1-env step round trip {:.1} us, of which physics (in-process step) {:.1} us: overhead {:.1} us",
        report.ping_rtt_us,
        report.step_rtt_us,
        report.step_in_process_us,
        report.step_rtt_us - report.step_in_process_us
    );
}
