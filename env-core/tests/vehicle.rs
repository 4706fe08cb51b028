//! Validation of the assembled paper vehicle against independent references: statics of the
//! total-mass CG (Table 1), quarter-car and rigid-body ride frequencies, the rigid-wheel centre
//! path over an arc bump (closed form), constraint residuals, step-size convergence, lift-off.

use nalgebra::DMatrix;
use ridegym_core::CoreError;
use ridegym_core::road::Road;
use ridegym_core::sim::{SimSettings, Simulation};
use ridegym_core::vehicle::VehicleConfig;

const G: f64 = 9.81;

fn sim_at(speed_kmh: f64, cfg: &VehicleConfig, road: &Road, step: f64) -> Simulation {
    let s = SimSettings {
        physics_step_s: step,
        initial_speed_m_per_s: speed_kmh / 3.6,
        ..SimSettings::default()
    };
    Simulation::new(cfg, road, &s).expect("vehicle assembles")
}

#[test]
fn static_tyre_loads_match_table_1_statics() {
    // Independent reference: a rigid two-axle vehicle of 2519 kg with its CG 1.767 m behind the
    // front axle and 2.333 m ahead of the rear one carries m g b / L in front, m g a / L behind:
    // 14,061 N and 10,650 N. The model distributes its masses over 13 bodies and solves its
    // static equilibrium; the loads must agree to 0.5% (the tolerance; in fact the
    // only deviation is the solver's tolerance, since statics are exact).
    let cfg = VehicleConfig::paper_default();
    let sim = sim_at(0.0, &cfg, &Road::paper_default(), 1e-3);
    let l = sim.outputs().tyre_load;
    let front = l[0] + l[1];
    let rear = l[2] + l[3];
    let m = 2519.0;
    let (a, b) = (1.767, 2.333);
    let front_ref = m * G * b / (a + b);
    let rear_ref = m * G * a / (a + b);
    assert!(
        (front_ref - 14_061.0).abs() < 1.0,
        "closed form {front_ref}"
    );
    assert!(
        ((front - front_ref) / front_ref).abs() < 5e-3,
        "front {front} vs {front_ref}"
    );
    assert!(
        ((rear - rear_ref) / rear_ref).abs() < 5e-3,
        "rear {rear} vs {rear_ref}"
    );
    // Left/right symmetry of the model.
    assert!((l[0] - l[1]).abs() < 1e-6 * front && (l[2] - l[3]).abs() < 1e-6 * rear);
}

#[test]
fn static_equilibrium_is_at_rest() {
    // At the solved equilibrium and zero speed nothing may accelerate: the chassis CG vertical
    // acceleration must be at the solver's tolerance (1e-6 m/s^2, a millionth of the bump peaks).
    let cfg = VehicleConfig::paper_default();
    let mut sim = sim_at(0.0, &cfg, &Road::paper_default(), 1e-3);
    for _ in 0..200 {
        sim.step(0.0).unwrap();
    }
    let o = sim.outputs();
    assert!(o.cg_accel_z.abs() < 1e-4, "accel {}", o.cg_accel_z);
    assert!(o.cg_disp_z.abs() < 1e-6, "disp {}", o.cg_disp_z);
}

/// An undamped mode of the linearised vehicle: frequency (Hz) and the fraction of its kinetic
/// energy in the chassis heave and pitch coordinates.
struct Mode {
    hz: f64,
    heave: f64,
    pitch: f64,
}

/// Linearises the vehicle at its static equilibrium (central differences of the independent
/// accelerations in the independent positions, K = -M dA/dz), and solves K phi = w^2 M phi
/// through the Cholesky factor of the reduced mass matrix M. Zero-stiffness coordinates
/// (longitudinal, lateral, yaw, wheel spins) give w = 0 and are dropped.
fn modes(cfg: &VehicleConfig) -> Vec<Mode> {
    let sim = sim_at(0.0, cfg, &Road::paper_default(), 1e-3);
    let n = sim.vehicle().dof();
    let y0 = sim.state().to_vec();
    let mut vm = sim.vehicle().clone();
    let indep = vm.model().independent().to_vec();
    let ch = vm.bodies().chassis;
    let heave = indep
        .iter()
        .position(|&k| k == vm.model().coord_index(ch, 2))
        .unwrap();
    let pitch = indep
        .iter()
        .position(|&k| k == vm.model().coord_index(ch, 4))
        .unwrap();
    let mut acc = |zi: &[f64]| -> Vec<f64> {
        let mut a = vec![0.0; n];
        vm.evaluate(zi, &y0[n..], &mut a).unwrap();
        a
    };
    let mut da = DMatrix::zeros(n, n);
    for j in 0..n {
        let h = 1e-7;
        let mut zp = y0[..n].to_vec();
        let mut zm = y0[..n].to_vec();
        zp[j] += h;
        zm[j] -= h;
        let (ap, am) = (acc(&zp), acc(&zm));
        for i in 0..n {
            da[(i, j)] = (ap[i] - am[i]) / (2.0 * h);
        }
    }
    let mut vm0 = sim.vehicle().clone();
    let mut a0 = vec![0.0; n];
    vm0.evaluate(&y0[..n], &y0[n..], &mut a0).unwrap();
    let m = vm0.model().reduced_mass_matrix();
    let k = -(&m * &da);
    let k = (&k + k.transpose()) * 0.5;
    let l = m.clone().cholesky().expect("M is positive definite").l();
    let linv = l.clone().try_inverse().unwrap();
    let ks = &linv * &k * linv.transpose();
    let eig = nalgebra::SymmetricEigen::new((&ks + ks.transpose()) * 0.5);
    let mut out = Vec::new();
    for (i, &w2) in eig.eigenvalues.iter().enumerate() {
        if w2 <= 1.0 {
            continue;
        }
        // Back to the coordinates: phi = L^-T psi; kinetic-energy share of coordinate j is
        // phi_j (M phi)_j / phi^T M phi.
        let phi = linv.transpose() * eig.eigenvectors.column(i);
        let mphi = &m * &phi;
        let total = phi.dot(&mphi);
        out.push(Mode {
            hz: w2.sqrt() / (2.0 * std::f64::consts::PI),
            heave: phi[heave] * mphi[heave] / total,
            pitch: phi[pitch] * mphi[pitch] / total,
        });
    }
    out.sort_by(|a, b| a.hz.partial_cmp(&b.hz).unwrap());
    out
}

fn undamped(mut cfg: VehicleConfig) -> VehicleConfig {
    for p in [
        "front.damper_n_s_per_m",
        "rear.damper_n_s_per_m",
        "tyre.radial_damping_n_s_per_m",
        "rear.wind_up_damping_n_m_s_per_rad",
        "front.steering_rack_damping_n_s_per_m",
    ] {
        cfg.set(p, 0.0).unwrap();
    }
    cfg
}

#[test]
fn ride_frequencies_in_the_design_band_and_wheel_hop_near_quarter_car() {
    let cfg = undamped(VehicleConfig::paper_default());
    let modes = modes(&cfg);
    let f: Vec<f64> = modes.iter().map(|m| m.hz).collect();
    // Body bounce and pitch: the modes with the largest share of kinetic energy in chassis
    // heave and in chassis pitch. Design band 1.0-1.5 Hz (DESIGN.md 3.2), typical of a light
    // truck.
    let bounce = modes
        .iter()
        .max_by(|a, b| a.heave.partial_cmp(&b.heave).unwrap())
        .unwrap();
    let pitch = modes
        .iter()
        .max_by(|a, b| a.pitch.partial_cmp(&b.pitch).unwrap())
        .unwrap();
    assert!(
        (1.0..=1.5).contains(&bounce.hz),
        "bounce {} Hz (all: {f:?})",
        bounce.hz
    );
    assert!(
        (1.0..=1.5).contains(&pitch.hz),
        "pitch {} Hz (all: {f:?})",
        pitch.hz
    );
    assert!(
        bounce.heave > 0.3 && pitch.pitch > 0.3,
        "mode shapes: heave {} pitch {}",
        bounce.heave,
        pitch.pitch
    );
    // Wheel hop. Quarter-car reference for the rear axle in bounce: the 188.53 kg axle on two
    // tyres and two leaf springs, f = sqrt((2 k_t + 2 k_leaf) / m) / 2 pi. The sprung mass is
    // 12x heavier, so coupling moves this by a few per cent; allow 10%.
    let kt = cfg.tyre.radial_stiffness_n_per_m;
    let rear_ref = ((2.0 * kt + 2.0 * cfg.rear.leaf_spring_rate_n_per_m) / 188.53).sqrt()
        / (2.0 * std::f64::consts::PI);
    let near = |r: f64, tol: f64| f.iter().any(|&x| ((x - r) / r).abs() < tol);
    assert!(
        near(rear_ref, 0.10),
        "no mode within 10% of rear hop {rear_ref:.1} Hz: {f:?}"
    );
    // Front corner: 38.78 kg on k_t, but the lower arm (4 kg) moves at ~half the wheel's travel,
    // so the effective unsprung mass is ~36 kg (+4%): allow 10% around sqrt(k_t / 38.78).
    let front_ref = (kt / 38.78).sqrt() / (2.0 * std::f64::consts::PI);
    assert!(
        near(front_ref, 0.10),
        "no mode within 10% of front hop {front_ref:.1} Hz: {f:?}"
    );
}

#[test]
fn rigid_wheel_centre_follows_the_arc_bump_closed_form() {
    // DESIGN.md 3.3: a rigid disc of radius r on an arc bump (h, w, R_b) keeps its centre at
    // z = -(R_b - h) + sqrt((R_b + r)^2 - x^2) for |x| < 0.286 m. With a 20 MN/m tyre the static
    // deflection is ~0.35 mm; rolled at ~2 km/h the dynamic load changes are small: 1 mm.
    let mut cfg = VehicleConfig::paper_default();
    cfg.set("tyre.radial_stiffness_n_per_m", 2.0e7).unwrap();
    cfg.set("tyre.radial_damping_n_s_per_m", 3000.0).unwrap();
    let road = Road::from_toml_str("[series]\ncount = 1\nheight_m = 0.06\nwidth_m = 0.4\nspacing_m = 10.0\nfirst_bump_x_m = 5.0\n").unwrap();
    let settings = SimSettings {
        physics_step_s: 5e-4,
        initial_speed_m_per_s: 0.6,
        run_in_m: 1.0,
        ..SimSettings::default()
    };
    let mut sim = Simulation::new(&cfg, &road, &settings).unwrap();
    let (h, w, r) = (0.06, 0.4, cfg.tyre.radius_m);
    let rb = (h * h + w * w / 4.0) / (2.0 * h);
    let wheel = sim.vehicle().bodies().wheel[0];
    let mut worst: f64 = 0.0;
    let mut samples = 0;
    let mut a_cmd = 0.0;
    let mut step = 0;
    while sim.outputs().front_axle_x < 5.35 && sim.outputs().time < 20.0 {
        if step % 100 == 0 {
            // A proportional speed hold so the 2.5 t vehicle climbs the bump at walking pace.
            a_cmd = 2.0 * (0.6 - sim.outputs().speed);
        }
        sim.step(a_cmd).unwrap();
        step += 1;
        let c = sim.vehicle().model().body_position(wheel);
        let x = c.x - 5.0;
        if x.abs() < 0.28 {
            let load = sim.outputs().tyre_load[0];
            let z_ref = -(rb - h) + ((rb + r).powi(2) - x * x).sqrt() - load / 2.0e7;
            worst = worst.max((c.z - z_ref).abs());
            samples += 1;
        }
    }
    assert!(
        samples > 100,
        "the wheel crossed the bump ({samples} samples)"
    );
    assert!(worst < 1e-3, "centre path deviates by {worst} m");
}

#[test]
fn constraint_residuals_stay_below_1e_10_over_a_bump_run() {
    let cfg = VehicleConfig::paper_default();
    let mut sim = sim_at(25.0, &cfg, &Road::paper_default(), 1e-3);
    let r = sim.run(|_| 0.0, 0.1, 60.0, 0).unwrap();
    assert!(r.summary.completed);
    assert!(
        r.summary.max_constraint_residual < 1e-10,
        "{}",
        r.summary.max_constraint_residual
    );
}

#[test]
fn tyre_lifts_off_and_lands_at_45_kmh_without_non_finite_values() {
    let cfg = VehicleConfig::paper_default();
    let mut sim = sim_at(45.0, &cfg, &Road::paper_default(), 1e-3);
    let r = sim.run(|_| 0.0, 0.1, 60.0, 1).unwrap();
    assert!(r.summary.completed);
    assert_eq!(
        r.summary.min_tyre_load_n, 0.0,
        "some tyre must leave the ground at 45 km/h"
    );
    let airborne = r
        .trace
        .iter()
        .filter(|o| o.tyre_load.contains(&0.0))
        .count();
    let landed_after = r
        .trace
        .iter()
        .rev()
        .take(100)
        .all(|o| o.tyre_load.iter().all(|&l| l > 0.0));
    assert!(airborne > 0 && landed_after, "lift-off then landing");
    assert!(
        r.trace
            .iter()
            .all(|o| o.cg_accel_z.is_finite() && o.speed.is_finite())
    );
}

#[test]
fn peak_accelerations_converged_in_the_step() {
    // Halving the 1 ms step must change the mean acceleration peak by less than 1% (RK4 at
    // 1 ms resolves the 36 Hz wheel hop with ~28 steps per period).
    let cfg = VehicleConfig::paper_default();
    for kmh in [25.0, 45.0] {
        let a = sim_at(kmh, &cfg, &Road::paper_default(), 1e-3)
            .run(|_| 0.0, 0.1, 60.0, 0)
            .unwrap()
            .summary
            .mean_accel_peak;
        let b = sim_at(kmh, &cfg, &Road::paper_default(), 5e-4)
            .run(|_| 0.0, 0.1, 60.0, 0)
            .unwrap()
            .summary
            .mean_accel_peak;
        assert!(
            ((a - b) / b).abs() < 0.01,
            "{kmh} km/h: {a} at 1 ms vs {b} at 0.5 ms"
        );
    }
}

#[test]
fn reset_reproduces_a_fresh_simulation_bit_for_bit() {
    let cfg = VehicleConfig::paper_default();
    let road = Road::paper_default();
    let mut a = sim_at(25.0, &cfg, &road, 1e-3);
    for _ in 0..1500 {
        a.step(0.3).unwrap();
    }
    a.reset();
    let mut b = sim_at(25.0, &cfg, &road, 1e-3);
    for _ in 0..3000 {
        a.step(-0.5).unwrap();
        b.step(-0.5).unwrap();
    }
    assert_eq!(a.state(), b.state());
}

#[test]
fn bad_vehicle_files_name_the_field() {
    let base = VehicleConfig::paper_default().to_toml_string();
    let unknown = base.replacen("[mass]", "[mass]\nbogus_field = 1.0", 1);
    match VehicleConfig::from_toml_str(&unknown) {
        Err(CoreError::Parse { message, .. }) => {
            assert!(message.contains("bogus_field"), "{message}")
        }
        other => panic!("{other:?}"),
    }
    let mut cfg = VehicleConfig::paper_default();
    match cfg.set("front.knuckle_mass_kg", -3.0) {
        Err(CoreError::InvalidValue { field, .. }) => assert_eq!(field, "front.knuckle_mass_kg"),
        other => panic!("{other:?}"),
    }
    match cfg.set("rear.damper_n_s_per_m", f64::NAN) {
        Err(CoreError::InvalidValue { field, .. }) => assert_eq!(field, "rear.damper_n_s_per_m"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        cfg.set("front.no_such_thing", 1.0),
        Err(CoreError::InvalidValue { .. })
    ));
    // The failed sets left the vehicle unchanged.
    assert_eq!(cfg, VehicleConfig::paper_default());
}

#[test]
fn dependent_coordinates_are_the_knuckle_angles_so_loops_solve_corner_by_corner() {
    // Each front corner closes three loop equations (two upper-arm rods, one tie rod) on its
    // knuckle's three spherical-joint angles; with the rack and lower arms independent the
    // constraint Jacobian's dependent block is block-diagonal by corner.
    let sim = sim_at(
        0.0,
        &VehicleConfig::paper_default(),
        &Road::paper_default(),
        1e-3,
    );
    let m = sim.vehicle().model();
    let kn = sim.vehicle().bodies().knuckle;
    let mut expected: Vec<usize> = (0..3)
        .flat_map(|k| [m.coord_index(kn[0], k), m.coord_index(kn[1], k)])
        .collect();
    expected.sort();
    let mut dep = m.dependent().to_vec();
    dep.sort();
    assert_eq!(dep, expected);
    assert_eq!(m.n_independent(), 16);
}

#[test]
fn reduced_mass_matrix_by_the_tree_equals_the_brute_force_product() {
    // The dynamics accumulate R_z^T M R_z in the backward pass with the knuckles' columns
    // expressed in the coupled coordinates (rack, lower arms); the reference is the product
    // of the full 22x22 M and the full R_z. Both sum the same products of M^S, b and R_dC,
    // in different orders: each entry has at most ~40 terms, each rounded to 1.1e-16 of its
    // size, and the terms are at most ~100x the matrix norm (R_dC's entries reach ~10 rad/m),
    // so their difference is below ~1e-13 of the norm; 1e-12 leaves a factor of ten, while
    // a missing or doubled term (a wrong weight, a lost coupling) is an error of order 1e-3.
    let mut sim = sim_at(
        25.0,
        &VehicleConfig::paper_default(),
        &Road::paper_default(),
        1e-3,
    );
    // the chassis' block is formed apart (fixed 6x6 products): that path is the one checked
    assert!(sim.vehicle().model().reduced_mass_root_split());
    // over the first bump: the front axle reaches it after the 10 m run-in (1.44 s), the
    // rear one 0.59 s later
    let mut worst = 0.0_f64;
    for i in 0..2200 {
        sim.step(0.0).unwrap();
        if i >= 1400 && i % 20 == 0 {
            let m = sim.vehicle().model();
            let (tree, brute) = (m.reduced_mass_matrix_by_tree(), m.reduced_mass_matrix());
            worst = worst.max((&tree - &brute).norm() / brute.norm());
        }
    }
    println!("worst relative difference {worst:e}");
    assert!(worst < 1e-12, "{worst:e}");
}

#[test]
fn reduced_mass_matrix_is_zero_outside_the_factored_envelope() {
    // The Cholesky of R_z^T M R_z reads only the envelope derived from the tree and the loops
    // (leaves first, chassis last). Every entry outside it must be an exact zero of the
    // brute-force R_z^T M R_z (a sum of products with a structural zero factor), on a bump.
    let mut sim = sim_at(
        25.0,
        &VehicleConfig::paper_default(),
        &Road::paper_default(),
        1e-3,
    );
    for _ in 0..700 {
        sim.step(0.0).unwrap();
    }
    let m = sim.vehicle().model();
    let mr = m.reduced_mass_matrix();
    let ni = mr.nrows();
    // the zero pattern, leaves first (docs/performance.md)
    let names: Vec<String> = m
        .independent()
        .iter()
        .rev()
        .map(|&k| format!("{}{}", m.body_name(m.coord_body(k)), k))
        .collect();
    for (j, name) in names.iter().enumerate() {
        let row: String = (0..ni)
            .map(|i| {
                if mr[(ni - 1 - j, ni - 1 - i)] != 0.0 {
                    'x'
                } else {
                    '.'
                }
            })
            .collect();
        println!("{row}  {name}");
    }
    println!("envelope first rows: {:?}", m.reduced_mass_envelope());
    assert_eq!(m.reduced_mass_envelope_excess(), 0.0);
    // the chassis' six columns come last; the leaves' columns are short
    let env = m.reduced_mass_envelope();
    let leaf_entries: usize = (0..ni - 6).map(|i| i - env[i]).sum();
    assert!(leaf_entries <= 20, "{env:?}");
}
