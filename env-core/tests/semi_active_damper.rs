//! The continuously variable damper (`ridegym_core::vehicle::damper`): the passive special
//! case c_min = c_max bit for bit, the coefficient map through the physics, and the lag's step
//! response against an independent integration of its ODE.

use ridegym_core::road::Road;
use ridegym_core::sim::{Integrator, SimSettings, Simulation};
use ridegym_core::vehicle::{DamperLag, SemiActiveDamperConfig, VehicleConfig};

fn sim(cfg: &VehicleConfig, integrator: Integrator) -> Simulation {
    let s = SimSettings {
        initial_speed_m_per_s: 25.0 / 3.6,
        integrator,
        ..SimSettings::default()
    };
    Simulation::new(cfg, &Road::paper_default(), &s).expect("vehicle assembles")
}

fn with_range(c: [f64; 2], c_r: [f64; 2], lag_s: f64) -> VehicleConfig {
    let mut cfg = VehicleConfig::paper_default();
    let table = |c: [f64; 2]| SemiActiveDamperConfig {
        c_min_n_s_per_m: c[0],
        c_max_n_s_per_m: c[1],
        rebound_to_compression: 1.0,
        lag_time_constant_s: lag_s,
    };
    cfg.front.semi_active_damper = Some(table(c));
    cfg.rear.semi_active_damper = Some(table(c_r));
    cfg
}

/// A deterministic command sequence in [0, 1] (a cheap LCG), one per corner.
fn commands(k: u64) -> [f64; 4] {
    [0u64, 1, 2, 3].map(|i| {
        let x = (k * 4 + i)
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 11) as f64 / (1u64 << 53) as f64
    })
}

fn state_bits(s: &Simulation) -> Vec<u64> {
    s.state().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn passive_is_c_min_equal_c_max_bit_for_bit() {
    // The commanded path (lag, stage times, coefficient written into the element every
    // evaluation) with c_min = c_max must be the passive vehicle exactly, under any commands.
    for integrator in [Integrator::Rk4, Integrator::Heun2] {
        let passive_cfg = VehicleConfig::paper_default();
        let mut passive = sim(&passive_cfg, integrator);
        let cfg = with_range([4400.0, 4400.0], [7400.0, 7400.0], 0.015);
        let mut active = sim(&cfg, integrator);
        active.enable_semi_active_dampers([0.3; 4]).unwrap();
        assert_eq!(state_bits(&passive), state_bits(&active));
        // 2.5 s at 25 km/h: the first two bumps.
        let mut peak: f64 = 0.0;
        for step in 0..2500u64 {
            if step % 10 == 0 {
                active.command_dampers(commands(step));
            }
            passive.step(0.0).unwrap();
            active.step(0.0).unwrap();
            peak = peak.max(passive.outputs().cg_accel_z.abs());
        }
        assert!(peak > 2.0, "the run reached the bumps: peak {peak}");
        assert_eq!(
            state_bits(&passive),
            state_bits(&active),
            "{integrator:?}: c_min = c_max differs from passive"
        );
        // And after a reset, again.
        active.reset();
        passive.reset();
        for _ in 0..300 {
            passive.step(0.0).unwrap();
            active.step(0.0).unwrap();
        }
        assert_eq!(state_bits(&passive), state_bits(&active));
    }
}

#[test]
fn settled_command_is_the_passive_vehicle_with_that_coefficient() {
    // c = c_min + u (c_max - c_min): a settled command u must run exactly as the passive
    // vehicle whose damper_n_s_per_m is that coefficient (the same element, the same float).
    let cfg = with_range([1000.0, 12000.0], [1500.0, 20000.0], 0.015);
    for u in [0.0, 0.37, 1.0] {
        let mut active = sim(&cfg, Integrator::Heun2);
        active.enable_semi_active_dampers([u; 4]).unwrap();
        let mut passive_cfg = VehicleConfig::paper_default();
        passive_cfg.front.damper_n_s_per_m = 1000.0 + u * (12000.0 - 1000.0);
        passive_cfg.rear.damper_n_s_per_m = 1500.0 + u * (20000.0 - 1500.0);
        let mut passive = sim(&passive_cfg, Integrator::Heun2);
        for _ in 0..2000 {
            passive.step(0.0).unwrap();
            active.step(0.0).unwrap();
        }
        assert_eq!(state_bits(&passive), state_bits(&active), "u = {u}");
    }
}

#[test]
fn lag_step_response_matches_its_ode_integrated_finely() {
    // Independent reference: tau u' = u_cmd - u integrated by RK4 at tau / 2000 across a
    // sequence of command changes. RK4's error at that step is ~ (1/2000)^4 per unit time:
    // 1e-12 is far above it and far below any visible lag error.
    let tau = 0.015;
    let changes = [(0.0, 0.2), (0.004, 1.0), (0.031, 0.0), (0.05, 0.6)];
    let mut lag = DamperLag::settled(tau, 0.5, 0.0);
    let h = tau / 2000.0;
    let mut u = 0.5;
    let mut t = 0.0;
    let mut next = 0;
    let mut cmd = 0.5;
    let mut worst: f64 = 0.0;
    while t < 0.09 {
        if next < changes.len() && t >= changes[next].0 - 1e-15 {
            cmd = changes[next].1;
            lag.command(cmd, t);
            next += 1;
        }
        let f = |u: f64| (cmd - u) / tau;
        let k1 = f(u);
        let k2 = f(u + 0.5 * h * k1);
        let k3 = f(u + 0.5 * h * k2);
        let k4 = f(u + h * k3);
        u += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        t += h;
        worst = worst.max((lag.effective(t) - u).abs());
    }
    assert!(worst < 1e-12, "largest difference {worst}");
    // The textbook step response: 63.2% of the step after one time constant (1e-12: the
    // rounding of t - t_k = 1.015 - 1.0, amplified by 1 / tau).
    let mut step = DamperLag::settled(tau, 0.0, 1.0);
    step.command(1.0, 1.0);
    assert!((step.effective(1.0 + tau) - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    assert!((step.effective(1.0 + 3.0 * tau) - 0.950_212_931_632_136).abs() < 1e-12);
    // A zero lag follows at once.
    let mut none = DamperLag::settled(0.0, 0.0, 0.0);
    none.command(0.8, 0.1);
    assert_eq!(none.effective(0.1), 0.8);
}

#[test]
fn rebound_coefficient_is_the_ratio_times_compression() {
    let cfg = SemiActiveDamperConfig {
        c_min_n_s_per_m: 1000.0,
        c_max_n_s_per_m: 5000.0,
        rebound_to_compression: 2.5,
        lag_time_constant_s: 0.0,
    };
    assert_eq!(cfg.coefficient(0.5, -0.1), 3000.0); // compression
    assert_eq!(cfg.coefficient(0.5, 0.1), 7500.0); // rebound
    assert_eq!(cfg.command_of(3000.0), 0.5);
}

#[test]
fn semi_active_table_errors_name_the_key() {
    let mut cfg = with_range([1000.0, 12000.0], [1500.0, 20000.0], 0.015);
    let e = cfg
        .set("front.semi_active_damper.c_max_n_s_per_m", 500.0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("front.semi_active_damper.c_max_n_s_per_m"),
        "{e}"
    );
    let e = cfg
        .set("rear.semi_active_damper.lag_time_constant_s", 1.0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("rear.semi_active_damper.lag_time_constant_s"),
        "{e}"
    );
    // A vehicle without the tables cannot be commanded, and says which table is missing.
    let mut bare = VehicleConfig::paper_default();
    bare.front.semi_active_damper = None;
    let mut s = sim(&bare, Integrator::Heun2);
    let e = s
        .enable_semi_active_dampers([0.5; 4])
        .unwrap_err()
        .to_string();
    assert!(e.contains("front.semi_active_damper"), "{e}");
}
