//! Tests that pin single physical laws directly, each against an independent computation, so
//! that a small mutation of that law fails here and not only by accident elsewhere:
//! the driver-seat acceleration (rigid-body transfer from the chassis state), the torsion bar
//! (its stiffness in the linearised equations, the front wheel rate and ride rate against k_f),
//! and the tyre's radial damping (the energy its damper dissipates).

use nalgebra::{DMatrix, DVector, Vector3};
use ridegym_core::road::Road;
use ridegym_core::sim::{SimSettings, Simulation};
use ridegym_core::tyre::{TyreInput, TyreParams, tyre_force};
use ridegym_core::vehicle::VehicleConfig;

fn sim_at(speed_kmh: f64, cfg: &VehicleConfig, road: &Road) -> Simulation {
    let s = SimSettings {
        physics_step_s: 1e-3,
        initial_speed_m_per_s: speed_kmh / 3.6,
        ..SimSettings::default()
    };
    Simulation::new(cfg, road, &s).expect("vehicle assembles")
}

#[test]
fn seat_acceleration_is_the_rigid_body_transfer_from_the_cg() {
    // Rigid-body kinematics: a_seat = a_cg + alpha x r + omega x (omega x r), r = R (p_seat -
    // p_cg) with the seat point from the vehicle file, R the chassis rotation and omega, alpha
    // its angular velocity and acceleration. The identity is exact, so the only error is
    // round-off (1e-12 of accelerations of ~10 m/s^2 and lever arms of ~1 m); 1e-9 m/s^2 is
    // far above that and far below the transfer terms, which over the bumps reach several
    // m/s^2 (asserted below, so a seat output taken at the CG must fail).
    let cfg = VehicleConfig::paper_default();
    let mut sim = sim_at(25.0, &cfg, &Road::paper_default());
    let seat = Vector3::from(cfg.chassis.driver_seat_m);
    let r_local = seat - sim.vehicle().cg_local();
    let ch = sim.vehicle().bodies().chassis;
    let (mut worst, mut largest_transfer) = (0.0_f64, 0.0_f64);
    // 3 s at 25 km/h: the run-in and the first two bumps.
    for _ in 0..3000 {
        sim.step(0.0).unwrap();
        let m = sim.vehicle().model();
        let r = m.body_rotation(ch) * r_local;
        let w = m.angular_velocity(ch);
        let alpha = m.angular_acceleration(ch);
        let transfer = (alpha.cross(&r) + w.cross(&w.cross(&r))).z;
        let o = sim.outputs();
        worst = worst.max((o.seat_accel_z - (o.cg_accel_z + transfer)).abs());
        largest_transfer = largest_transfer.max(transfer.abs());
    }
    assert!(
        worst < 1e-9,
        "seat output off the rigid-body transfer by {worst} m/s^2"
    );
    assert!(
        largest_transfer > 1.0,
        "the test must see the lever arm: largest transfer {largest_transfer} m/s^2"
    );
}

/// The vehicle at rest at its static equilibrium, linearised: K = -M dA/dz in the independent
/// coordinates (central differences, 1e-7 m or rad), with M the reduced mass matrix. At the
/// equilibrium the accelerations vanish, so K = -dQ/dz exactly (the dM/dz term multiplies
/// zero): the stiffness of the force laws, without the mass matrix's own approximations.
struct Linearised {
    k: DMatrix<f64>,
    sim: Simulation,
}

fn linearise(cfg: &VehicleConfig) -> Linearised {
    let sim = sim_at(0.0, cfg, &Road::paper_default());
    let n = sim.vehicle().dof();
    let y0 = sim.state().to_vec();
    let mut vm = sim.vehicle().clone();
    let mut da = DMatrix::zeros(n, n);
    let (mut ap, mut am) = (vec![0.0; n], vec![0.0; n]);
    for j in 0..n {
        let h = 1e-7;
        let mut z = y0[..n].to_vec();
        z[j] += h;
        vm.evaluate(&z, &y0[n..], &mut ap).unwrap();
        z[j] -= 2.0 * h;
        vm.evaluate(&z, &y0[n..], &mut am).unwrap();
        for i in 0..n {
            da[(i, j)] = (ap[i] - am[i]) / (2.0 * h);
        }
    }
    let mut vm0 = sim.vehicle().clone();
    let mut a0 = vec![0.0; n];
    vm0.evaluate(&y0[..n], &y0[n..], &mut a0).unwrap();
    let m = vm0.model().reduced_mass_matrix();
    Linearised {
        k: -(&m * &da),
        sim,
    }
}

/// Position in the independent coordinates of coordinate `k` of body `body`.
fn independent_index(sim: &Simulation, body: ridegym_core::multibody::BodyId, k: usize) -> usize {
    let m = sim.vehicle().model();
    let z = m.coord_index(body, k);
    m.independent().iter().position(|&c| c == z).unwrap()
}

/// Kinematic motion ratio d(z_wheel - z_chassis)/d(theta_arm) of the front-left corner, in the
/// chassis frame, from the model's positions alone (no force law): central difference of the
/// wheel centre's height over a +-1e-6 rad arm rotation, the loops re-solved each time.
fn front_motion_ratio(sim: &Simulation) -> f64 {
    let mut vm = sim.vehicle().clone();
    let n = vm.dof();
    let y0 = sim.state().to_vec();
    let arm = independent_index(sim, vm.bodies().lower_arm[0], 0);
    let (ch, wheel) = (vm.bodies().chassis, vm.bodies().wheel[0]);
    let mut acc = vec![0.0; n];
    let mut height = |d: f64| {
        let mut z = y0[..n].to_vec();
        z[arm] += d;
        vm.evaluate(&z, &y0[n..], &mut acc).unwrap();
        let m = vm.model();
        let rel = m.body_position(wheel) - m.body_position(ch);
        (m.body_rotation(ch).inverse() * rel).z
    };
    let h = 1e-6;
    (height(h) - height(-h)) / (2.0 * h)
}

#[test]
fn torsion_bar_adds_k_f_to_the_arm_stiffness_and_k_f_over_lever_squared_to_the_wheel_rate() {
    // Between two vehicles that differ only in k_f, the static equilibrium (design position,
    // preloads from the same loads) is the same, so the linearised stiffness matrices differ
    // only by the torsion bars: exactly k_f2 - k_f1 on each lower-arm coordinate, zero
    // elsewhere. Tolerance: the central differences of accelerations of order 1e-7 m/s^2 at
    // the equilibrium carry round-off of ~1e-16 x 1e4 N m / 1e-7 ~ 1e-5 N m/rad per entry; 1e-3
    // relative (5 N m/rad on a change of 5000) is far above that and 100x below a 10% error.
    let base = 4901.0;
    let mut cfg = VehicleConfig::paper_default();
    cfg.set("front.torsion_bar_stiffness_n_m_per_rad", base)
        .unwrap();
    let lin0 = linearise(&cfg);
    let arms =
        [0, 1].map(|s| independent_index(&lin0.sim, lin0.sim.vehicle().bodies().lower_arm[s], 0));
    let mr = front_motion_ratio(&lin0.sim);
    // The vehicle file's lever: the lower arm from its pivot axis to the ball joint (0.30 m).
    // The wheel centre moves with the knuckle, which tilts a little as the arm swings (camber
    // gain of the short-long arms) and carries the centre 0.05 m outboard and 0.13 m above
    // the ball joint, so the kinematic ratio is near, not at, that lever (measured 0.295):
    // 5% tolerance (a lever 5% off would be a wheel rate 10% off).
    let lever = (Vector3::from(cfg.front.lower_ball_joint_m)
        - Vector3::from(cfg.front.lower_arm_pivot_m))
    .norm();
    assert!(
        ((mr.abs() - lever) / lever).abs() < 0.05,
        "motion ratio {mr} m/rad vs the file's lever {lever} m"
    );
    for k_f in [1000.0, 10000.0, 20000.0] {
        cfg.set("front.torsion_bar_stiffness_n_m_per_rad", k_f)
            .unwrap();
        let lin = linearise(&cfg);
        let dk = &lin.k - &lin0.k;
        let expected = k_f - base;
        for &a in &arms {
            let got = dk[(a, a)];
            assert!(
                ((got - expected) / expected).abs() < 1e-3,
                "k_f {k_f}: arm stiffness changed by {got} N m/rad, expected {expected}"
            );
        }
        // Nothing else moves: every other entry changes by less than the same 1e-3 of k_f.
        let mut rest = dk.clone();
        for &a in &arms {
            rest[(a, a)] = 0.0;
        }
        assert!(rest.amax() < 1e-3 * expected.abs(), "k_f {k_f}: {rest}");
        // The wheel rate of the bar alone by virtual work: k_f / MR^2 (N/m).
        let wheel_rate_change = dk[(arms[0], arms[0])] / (mr * mr);
        let expected_wheel = (k_f - base) / (lever * lever);
        // MR is 1.7% below the lever, so k_f / MR^2 is 3.4% above k_f / lever^2: 5%.
        assert!(
            ((wheel_rate_change - expected_wheel) / expected_wheel).abs() < 0.05,
            "wheel rate change {wheel_rate_change} vs k_f / lever^2 {expected_wheel}"
        );
    }
}

/// The front ride rate of the linearised vehicle (both sides, N/m) and the series estimate
/// 2 k_w k_t / (k_w + k_t) with k_w = k_f / MR^2.
///
/// A vertical force F at the front axle centre of a two-axle body is carried by the front
/// springs alone (moments about the rear axle), so the model's static compliance there is
/// 1 / (front ride rate). It comes from the linearised stiffness: K u = F e_z on the
/// coordinates with stiffness. The estimate uses the kinematic motion ratio MR (no force law)
/// and the tyre's radial stiffness k_t.
fn front_ride_rates(cfg: &VehicleConfig) -> (f64, f64) {
    let lin = linearise(cfg);
    let vm = lin.sim.vehicle();
    let model = vm.model();
    let ch = vm.bodies().chassis;
    // Coordinates without stiffness: chassis x, y, yaw and the wheel spins.
    let free: Vec<usize> = [0, 1, 5]
        .into_iter()
        .map(|k| model.coord_index(ch, k))
        .chain(vm.spin_coords())
        .collect();
    let stiff: Vec<usize> = (0..vm.dof())
        .filter(|&i| !free.contains(&model.independent()[i]))
        .collect();
    let ks = DMatrix::from_fn(stiff.len(), stiff.len(), |i, j| lin.k[(stiff[i], stiff[j])]);
    let ks = (&ks + ks.transpose()) * 0.5;
    let heave = independent_index(&lin.sim, ch, 2);
    let row = stiff.iter().position(|&i| i == heave).unwrap();
    // The chassis frame's origin is the front axle centre; its height is the heave coordinate
    // (the floating joint's translation), so F e_z there is a unit generalised force on that
    // coordinate and the point moves by u[heave].
    let mut f = DVector::zeros(stiff.len());
    f[row] = 1.0;
    let u = ks.lu().solve(&f).expect("stiff part is regular");
    let mr = front_motion_ratio(&lin.sim);
    let kw = cfg.front.torsion_bar_stiffness_n_m_per_rad / (mr * mr);
    let kt = cfg.tyre.radial_stiffness_n_per_m;
    (1.0 / u[row], 2.0 * kw * kt / (kw + kt))
}

#[test]
fn front_ride_rate_changes_with_k_f_as_the_wheel_rate_in_series_with_the_tyre() {
    // The model's ride rate sits about 5 kN/m (5% at the paper's k_f) below the series
    // estimate at every k_f: the geometric stiffness of the static preloads (the torsion
    // preload, ~2 kN m, acting through the curved wheel path), which the loads set and k_f
    // does not change. Differences from the paper's k_f cancel it: measured within 0.2% of the
    // estimate's differences over the allowed range [1000, 20000]; 1% tolerance. A torsion-bar
    // torque off by 10% moves each difference by about 10%.
    let mut cfg = VehicleConfig::paper_default();
    let (model0, series0) = front_ride_rates(&cfg);
    assert!(
        ((model0 - series0) / series0).abs() < 0.07,
        "paper k_f: ride rate {model0} N/m vs series estimate {series0} N/m"
    );
    for k_f in [1000.0, 10000.0, 20000.0] {
        cfg.set("front.torsion_bar_stiffness_n_m_per_rad", k_f)
            .unwrap();
        let (model, series) = front_ride_rates(&cfg);
        let (dm, ds) = (model - model0, series - series0);
        assert!(
            ((dm - ds) / ds).abs() < 0.01,
            "k_f {k_f}: ride rate changed by {dm} N/m, series estimate by {ds} N/m"
        );
    }
}

#[test]
fn tyre_damper_dissipates_the_integral_of_c_times_penetration_rate_squared() {
    // A wheel centre pressed into a flat road and bounced vertically, d(t) = d0 + A sin(w t),
    // always in contact (d0 > A and k d + c d' > 0 throughout): the work the tyre does on the
    // wheel over one period is minus the damper's dissipation, integral of c d'^2 dt =
    // pi c A^2 w (the spring's work is zero over a period). With the wheel not rolling (no
    // slip, tanh(0) = 0 rolling resistance) the force is the normal force alone. Midpoint
    // quadrature of a smooth periodic integrand converges spectrally: 1e-9 relative is ample,
    // and a reversed damping sign flips the work's sign.
    let p = TyreParams::paper_default();
    let road = Road::flat(1000.0).unwrap();
    let (d0, amp, w) = (3.5e-3, 1.0e-3, 2.0 * std::f64::consts::PI * 10.0);
    assert!(p.radial_stiffness_n_per_m * (d0 - amp) > p.radial_damping_n_s_per_m * amp * w);
    let period = 2.0 * std::f64::consts::PI / w;
    let steps = 4000;
    let dt = period / steps as f64;
    let (mut work, mut dissipation) = (0.0, 0.0);
    for s in 0..steps {
        let t = (s as f64 + 0.5) * dt;
        let d = d0 + amp * (w * t).sin();
        let d_rate = amp * w * (w * t).cos();
        // Penetration grows as the centre moves down: v_z = -d'.
        let input = TyreInput {
            centre: Vector3::new(50.0, 0.8, p.radius_m - d),
            centre_velocity: Vector3::new(0.0, 0.0, -d_rate),
            spin_axis: Vector3::y(),
            angular_velocity: Vector3::zeros(),
            slip_floor_per_newton: 0.0,
        };
        let f = tyre_force(&p, &road, &input);
        assert!(f.in_contact);
        work += f.force.dot(&input.centre_velocity) * dt;
        dissipation += p.radial_damping_n_s_per_m * d_rate * d_rate * dt;
    }
    let closed_form = std::f64::consts::PI * p.radial_damping_n_s_per_m * amp * amp * w;
    assert!(((dissipation - closed_form) / closed_form).abs() < 1e-9);
    assert!(
        ((-work - dissipation) / dissipation).abs() < 1e-9,
        "tyre work {work} J vs dissipation {dissipation} J"
    );
}
