//! Whether a simulation's explicit integrator (RK4 or Heun, see `crate::sim::Integrator`) is
//! stable at its physics step: the vehicle's equations of motion, linearised at the initial
//! state (static equilibrium, tyres in contact, and lifted off the ground), must have every
//! eigenvalue lambda with lambda h inside the method's absolute stability region
//! |R(z)| <= 1, R the amplification polynomial of its Butcher tableau
//! ([`amplification_polynomial`]: RK4 1 + z + z^2/2 + z^3/6 + z^4/24, Heun 1 + z + z^2/2).
//!
//! The stiff modes are the wheel hops (tyre radial stiffness and damping against the unsprung
//! masses) and the damper modes (c_f, c_r against the unsprung masses): with a stiff damper or a
//! long step their lambda h leaves the region and the state grows without bound within a few
//! steps. Checking at reset refuses such settings with the largest stable step instead.
//! Heun's region is smaller (2 on the negative real axis against 2.785, no part of the
//! imaginary axis), so it refuses more: see [`NEUTRAL_GROWTH_PER_S`] and the README's settings
//! table.

use nalgebra::{Complex, DMatrix, DVector, Schur};

use crate::error::CoreError;
use crate::sim::{Integrator, PhysicsSchedule, Simulation};

/// Fraction of the linearised stability limit that a physics step may use. The limit is exact
/// for the two linearisations (in contact and airborne); over a bump the modes move with the
/// loads (the contact normal turns, the suspension geometry changes with travel), and the
/// finite-difference Jacobian is accurate to about 1e-6. Measured with c_f = 50000 N s/m
/// (tests/step_stability.rs): runs over the paper's bumps stay finite up to the limit and blow
/// up at 1.1 of it; 0.9 keeps that 10% as the margin.
pub const STABLE_STEP_FRACTION: f64 = 0.9;

/// Coefficients c_k of the amplification polynomial R(z) = sum_k c_k z^k of an explicit
/// Runge-Kutta method, from its Butcher tableau (y' = lambda y, z = lambda h: one step maps
/// y to R(z) y). Each stage's h k_j is a polynomial in z: h k_0 = z, h k_{s+1} = z (1 +
/// sum_j a_sj h k_j), and R = 1 + sum_j b_j h k_j. RK4 gives 1 + z + z^2/2 + z^3/6 + z^4/24,
/// Heun 1 + z + z^2/2.
pub fn amplification_polynomial(integrator: Integrator) -> Vec<f64> {
    let (a, b) = integrator.tableau();
    let degree = b.len();
    // z times the polynomial `p`.
    let times_z = |p: &[f64]| {
        let mut q = vec![0.0; degree + 1];
        q[1..].copy_from_slice(&p[..degree]);
        q
    };
    let mut one = vec![0.0; degree + 1];
    one[0] = 1.0;
    let mut stages = vec![times_z(&one)];
    for row in a {
        let mut y = one.clone();
        for (k, &w) in stages.iter().zip(row.iter()) {
            for (yi, ki) in y.iter_mut().zip(k) {
                *yi += w * ki;
            }
        }
        stages.push(times_z(&y));
    }
    let mut r = one;
    for (k, &w) in stages.iter().zip(b) {
        for (ri, ki) in r.iter_mut().zip(k) {
            *ri += w * ki;
        }
    }
    r
}

/// |R(z)| for the amplification polynomial `poly` (coefficients from degree 0 up).
pub fn amplification(poly: &[f64], z: Complex<f64>) -> f64 {
    poly.iter()
        .rev()
        .fold(Complex::new(0.0, 0.0), |acc, &c| acc * z + c)
        .norm()
}

/// Growth rate (1/s) that the integrator may add to an undamped mode (Re lambda >= 0): e over
/// 1000 s, 6% over the default 60 s episode. Explicit methods of order 1-2 have no part of the
/// imaginary axis in their region (Heun: |R(iy)|^2 = 1 + y^4/4, a growth rate of about
/// omega^4 h^3 / 8), so a strict region test would refuse every undamped oscillation at every
/// step; below this rate the spurious growth is far below the physics' own over an episode.
/// In contact the tyre damps every mode; undamped modes are those of a wheel off the ground
/// with a zero damper (c_f or c_r = 0).
pub const NEUTRAL_GROWTH_PER_S: f64 = 1e-3;

/// Largest step h (s) at which the method with amplification polynomial `poly` is stable for
/// the mode `lambda` (1/s): for every h' in (0, h], |R(h' lambda~)| <= exp(g h'), with lambda~
/// = lambda with its real part clamped at 0 (a growing mode is checked as undamped: its growth
/// is the physics', not the integrator's) and g = [`NEUTRAL_GROWTH_PER_S`]. For a damped mode
/// this is the boundary of the region {z : |R(z)| <= 1} along lambda's ray, to within g h
/// (1e-6 at 1 ms); in units of h |lambda|: RK4 2.785 on the negative real axis and 2 sqrt(2)
/// on the imaginary one, Heun 2 on the negative real axis.
pub fn max_stable_step(poly: &[f64], lambda: Complex<f64>) -> f64 {
    let z = Complex::new(lambda.re.min(0.0), lambda.im);
    let w = z.norm();
    if w == 0.0 {
        return f64::INFINITY;
    }
    let d = z / w;
    // 1e-12: round-off of |R| near the imaginary axis, where RK4's |R|^2 = 1 - y^6/72 + ...
    // touches 1.
    let inside =
        |t: f64| amplification(poly, d * t) <= (NEUTRAL_GROWTH_PER_S * t / w).exp() + 1e-12;
    // The regions of the methods here lie within |z| < 3 and, in the left half-plane, are
    // star-shaped about the origin: scan t = h |lambda| in steps of 0.01, then bisect.
    let dt = 1e-2;
    let mut lo = 0.0;
    while lo < 4.0 && inside(lo + dt) {
        lo += dt;
    }
    let mut hi = lo + dt;
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if inside(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo / w
}

/// Which part of the vehicle a mode lives in (by its largest coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeGroup {
    /// Front corners: lower arms and front wheels (k_f, c_f, the tyre).
    FrontSuspension,
    /// Rear axle and rear wheels (c_r, leaf springs, the tyre).
    RearSuspension,
    /// Wheel spin against the tyre's slip stiffness.
    WheelSpin,
    /// The chassis or the steering rack.
    Body,
}

impl ModeGroup {
    fn describe(self) -> &'static str {
        match self {
            ModeGroup::FrontSuspension => "front suspension (wheel hop / damper) mode",
            ModeGroup::RearSuspension => "rear suspension (axle hop / damper) mode",
            ModeGroup::WheelSpin => "wheel-spin (tyre slip) mode",
            ModeGroup::Body => "chassis or steering-rack mode",
        }
    }
}

/// The largest stable step of a simulation's integrator and the mode that sets it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepLimit {
    /// The method whose stability region was checked (the simulation's).
    pub integrator: Integrator,
    /// Largest step h (s) with every lambda h inside the method's stability region (no margin).
    pub max_stable_step_s: f64,
    /// The eigenvalue that sets it (1/s).
    pub limiting_eigenvalue: Complex<f64>,
    /// Where that mode lives.
    pub limiting_mode: ModeGroup,
    /// Whether the limit is that of the wheels off the ground (else in contact).
    pub airborne: bool,
}

impl StepLimit {
    /// The limiting mode and the contact state it was found in, for the refusals' messages.
    fn mode_description(&self) -> String {
        let contact = if self.airborne {
            "with the wheels off the ground"
        } else {
            "with the tyres in contact"
        };
        format!("{} {contact}", self.limiting_mode.describe())
    }

    /// The largest step the check accepts: [`STABLE_STEP_FRACTION`] of the limit, rounded down
    /// to three significant digits so the printed value is itself accepted (s).
    pub fn allowed_step_s(&self) -> f64 {
        floor_sig3(STABLE_STEP_FRACTION * self.max_stable_step_s)
    }
}

fn floor_sig3(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return x;
    }
    // Multiply, floor and divide by a power of ten, so that 0.003129 gives exactly 0.00312.
    let m = 10f64.powi(2 - x.log10().floor() as i32);
    (x * m).floor() / m
}

/// Jacobian (2n x 2n) of the state derivative f(y) = [z_i'; z_i''(z_i, z_i')] of `sim`'s
/// vehicle at the state `y0` and a zero command, by central differences: 1e-7 in the
/// positions (m, rad) and 1e-6 in the velocities, scaled by the coordinate's size.
pub fn state_jacobian(sim: &Simulation, y0: &[f64]) -> Result<DMatrix<f64>, CoreError> {
    let mut vm = sim.vehicle().clone();
    vm.set_command(0.0);
    let n = y0.len() / 2;
    let mut jac = DMatrix::zeros(2 * n, 2 * n);
    let (mut acc_p, mut acc_m) = (vec![0.0; n], vec![0.0; n]);
    let mut y = y0.to_vec();
    for j in 0..2 * n {
        let base = if j < n { 1e-7 } else { 1e-6 };
        let h = base * y0[j].abs().max(1.0);
        y[j] = y0[j] + h;
        vm.evaluate(&y[..n], &y[n..], &mut acc_p)?;
        y[j] = y0[j] - h;
        vm.evaluate(&y[..n], &y[n..], &mut acc_m)?;
        y[j] = y0[j];
        // d(z_i')/dy_j is the identity block.
        if j >= n {
            jac[(j - n, j)] = 1.0;
        }
        for i in 0..n {
            jac[(n + i, j)] = (acc_p[i] - acc_m[i]) / (2.0 * h);
        }
    }
    Ok(jac)
}

/// The largest stable step of `sim`'s vehicle under `sim`'s integrator, from the eigenvalues of
/// [`state_jacobian`] at two states: the initial positions at rest (static equilibrium, tyres
/// in contact) and the same state lifted 0.5 m, all wheels off the ground. A wheel that leaves the road
/// over a bump loses its tyre spring, and its damper mode becomes the faster
/// lambda ~ -c / m_unsprung; with stiff dampers that mode, not the one in contact, sets the
/// limit (with c_f = 20000 N s/m: 7.0 ms airborne against 9.5 ms in contact, and runs over the
/// bumps blow up at 7 ms).
///
/// Modes with a positive real part (the neutral rigid-body modes, within round-off) are
/// checked on the imaginary axis: their growth is the physics', not the integrator's, but
/// the integrator must not add more than [`NEUTRAL_GROWTH_PER_S`] to it (see
/// [`max_stable_step`]). The wheel-spin modes are those of the
/// simulation's own step (the vehicle bounds their rate by 1.5 / h through the slip reference
/// floor, so they never refuse it); the other modes do not depend on the step.
pub fn step_limit(sim: &Simulation) -> Result<StepLimit, CoreError> {
    // At rest: the tyre's slip stiffness is largest below its low-speed limit, so the slip
    // and wind-up modes are at their fastest; the other modes do not depend on the speed.
    let mut y0 = sim.state().to_vec();
    let n = y0.len() / 2;
    y0[n..].fill(0.0);
    let mut lifted = y0.clone();
    let vm = sim.vehicle();
    let heave = vm.model().coord_index(vm.bodies().chassis, 2);
    if let Some(i) = vm.model().independent().iter().position(|&k| k == heave) {
        lifted[i] += 0.5;
    }
    let integrator = sim.integrator();
    let poly = amplification_polynomial(integrator);
    let mut best = StepLimit {
        integrator,
        max_stable_step_s: f64::INFINITY,
        limiting_eigenvalue: Complex::new(0.0, 0.0),
        limiting_mode: ModeGroup::Body,
        airborne: false,
    };
    for (airborne, y) in [(false, &y0), (true, &lifted)] {
        let jac = state_jacobian(sim, y)?;
        let non_finite = || CoreError::NonFinite {
            time: 0.0,
            what: "linearised equations of motion".into(),
        };
        if jac.iter().any(|v| !v.is_finite()) {
            return Err(non_finite());
        }
        let eig = Schur::try_new(jac.clone(), f64::EPSILON, 100_000)
            .ok_or_else(non_finite)?
            .complex_eigenvalues();
        let mut limiting = None;
        for &lambda in eig.iter() {
            // Modes slower than 1e-6 1/s take 1e6 s to move: no step of at most 10 ms is
            // limited by them.
            if Complex::new(lambda.re.min(0.0), lambda.im).norm() < 1e-6 {
                continue;
            }
            let h = max_stable_step(&poly, lambda);
            if h < best.max_stable_step_s {
                best.max_stable_step_s = h;
                best.limiting_eigenvalue = lambda;
                best.airborne = airborne;
                limiting = Some(lambda);
            }
        }
        if let Some(lambda) = limiting {
            best.limiting_mode = mode_group(sim, &jac, lambda);
        }
    }
    Ok(best)
}

/// The group of the coordinates that dominate the eigenvector of `lambda`, found by two steps
/// of inverse iteration (position part; velocities are lambda times positions).
fn mode_group(sim: &Simulation, jac: &DMatrix<f64>, lambda: Complex<f64>) -> ModeGroup {
    let m = jac.nrows();
    let n = m / 2;
    // Shift off the eigenvalue so that the solve is regular.
    let shift = lambda + Complex::new(1e-7, 1e-7) * lambda.norm().max(1.0);
    let a = jac.map(|v| Complex::new(v, 0.0)) - DMatrix::identity(m, m) * shift;
    let lu = a.lu();
    let mut x = DVector::from_element(m, Complex::new(1.0, 0.0));
    for _ in 0..2 {
        match lu.solve(&x) {
            Some(v) if v.iter().all(|c| c.re.is_finite() && c.im.is_finite()) => {
                let s = v.norm();
                x = v / Complex::new(s, 0.0);
            }
            _ => return ModeGroup::Body,
        }
    }
    let vm = sim.vehicle();
    let model = vm.model();
    let spins = vm.spin_coords();
    let mut weight = [0.0; 4];
    for (i, &k) in model.independent().iter().enumerate().take(n) {
        let name = model.body_name(model.coord_body(k));
        let group = if spins.contains(&k) {
            ModeGroup::WheelSpin
        } else if name.starts_with("lower_arm")
            || name.starts_with("knuckle")
            || name == "wheel_FL"
            || name == "wheel_FR"
        {
            ModeGroup::FrontSuspension
        } else if name.starts_with("rear") || name == "wheel_RL" || name == "wheel_RR" {
            ModeGroup::RearSuspension
        } else {
            ModeGroup::Body
        };
        weight[group as usize] += x[i].norm();
    }
    let groups = [
        ModeGroup::FrontSuspension,
        ModeGroup::RearSuspension,
        ModeGroup::WheelSpin,
        ModeGroup::Body,
    ];
    let mut best = 0;
    for g in 1..4 {
        if weight[g] > weight[best] {
            best = g;
        }
    }
    groups[best]
}

/// Refuses a simulation whose physics step is above [`StepLimit::allowed_step_s`] for its
/// integrator, with a [`CoreError::InvalidValue`] naming `physics_step_s`, its value, the
/// largest stable step and the settings that set the limiting mode (episode keys `c_f`, `c_r`,
/// `k_f`, the vehicle paths of the tyre, and `integrator` unless it is RK4); else returns the
/// limit.
pub fn check_physics_step(sim: &Simulation) -> Result<StepLimit, CoreError> {
    let limit = step_limit(sim)?;
    let h = sim.settings().physics_step_s;
    let allowed = limit.allowed_step_s();
    if h <= allowed {
        return Ok(limit);
    }
    let c = sim.vehicle().config();
    // Off the ground the tyre takes no part in the suspension modes.
    let tyre = if limit.airborne {
        String::new()
    } else {
        format!(
            ", vehicle.tyre.radial_stiffness_n_per_m = {} N/m, \
             vehicle.tyre.radial_damping_n_s_per_m = {} N s/m",
            c.tyre.radial_stiffness_n_per_m, c.tyre.radial_damping_n_s_per_m
        )
    };
    let culprits = match limit.limiting_mode {
        ModeGroup::FrontSuspension => format!(
            "c_f = {} N s/m, k_f = {} N m/rad{tyre}",
            c.front.damper_n_s_per_m, c.front.torsion_bar_stiffness_n_m_per_rad
        ),
        ModeGroup::RearSuspension => format!(
            "c_r = {} N s/m, vehicle.rear.leaf_spring_rate_n_per_m = {} N/m{tyre}",
            c.rear.damper_n_s_per_m, c.rear.leaf_spring_rate_n_per_m
        ),
        ModeGroup::WheelSpin => format!(
            "vehicle.tyre.longitudinal_slip_stiffness = {}, vehicle.wheel.spin_inertia_kg_m2 = {} kg m^2",
            c.tyre.longitudinal_slip_stiffness, c.wheel.spin_inertia_kg_m2
        ),
        ModeGroup::Body => format!(
            "c_f = {} N s/m, c_r = {} N s/m, k_f = {} N m/rad, vehicle.front.steering_rack_stiffness_n_per_m = {} N/m",
            c.front.damper_n_s_per_m,
            c.rear.damper_n_s_per_m,
            c.front.torsion_bar_stiffness_n_m_per_rad,
            c.front.steering_rack_stiffness_n_per_m
        ),
    };
    let l = limit.limiting_eigenvalue;
    let integrator = match limit.integrator.setting_name() {
        Some(name) => format!(" with integrator = \"{name}\""),
        None => String::new(),
    };
    Err(CoreError::invalid(
        "physics_step_s",
        h,
        format!(
            "at most {allowed} s for these settings: explicit {} is unstable above {:.3e} s \
             (the {}, eigenvalue {:.0}{:+.0}i 1/s, set by {culprits}{integrator}); physics_step_s may use \
             {STABLE_STEP_FRACTION} of that limit. Lower physics_step_s, or soften those settings{}",
            limit.integrator.name(),
            limit.max_stable_step_s,
            limit.mode_description(),
            l.re,
            l.im,
            if limit.integrator == Integrator::Rk4 {
                ""
            } else {
                ", or choose integrator = \"rk4\" (a larger stability region)"
            },
        ),
    ))
}

/// Refuses the obstacle schedule (`crate::sim::PhysicsSchedule::Obstacle`) where its double
/// step, twice `physics_step_s` with the slip floor of that step, is above
/// [`StepLimit::allowed_step_s`] for Heun: a [`CoreError::InvalidValue`] naming
/// `physics_schedule`, with the largest `physics_step_s` at which it would be accepted. The
/// fixed schedule passes unchecked ([`check_physics_step`] checks its step).
pub fn check_physics_schedule(sim: &Simulation) -> Result<(), CoreError> {
    if sim.physics_schedule() != PhysicsSchedule::Obstacle {
        return Ok(());
    }
    let double = sim.with_double_step();
    let h2 = double.settings().physics_step_s;
    let limit = step_limit(&double)?;
    let allowed = limit.allowed_step_s();
    if h2 <= allowed {
        return Ok(());
    }
    Err(CoreError::invalid(
        "physics_schedule",
        "\"obstacle\"",
        format!(
            "\"fixed\" for these settings: the obstacle schedule's double step of {h2} s is above \
             {allowed} s, {STABLE_STEP_FRACTION} of explicit {}'s stability limit {:.3e} s (the {}); \
             \"obstacle\" needs physics_step_s at most {} s here",
            limit.integrator.name(),
            limit.max_stable_step_s,
            limit.mode_description(),
            floor_sig3(0.5 * allowed),
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tableau_amplification_polynomials_are_the_textbook_ones() {
        // Independent: the Taylor polynomial of e^z to the method's order (Hairer, Norsett &
        // Wanner I, II.2; an explicit s-stage method of order s = 1..4 has R = that polynomial).
        let taylor = |p: usize| (0..=p).map(|k| 1.0 / (1..=k).product::<usize>() as f64);
        for (integrator, order) in [
            (Integrator::Rk4, 4),
            (Integrator::BogackiShampine3, 3),
            (Integrator::Heun2, 2),
        ] {
            let poly = amplification_polynomial(integrator);
            let mut expected: Vec<f64> = taylor(order).collect();
            expected.resize(poly.len(), 0.0);
            for (c, e) in poly.iter().zip(&expected) {
                assert!(
                    (c - e).abs() < 1e-15,
                    "{integrator:?}: {poly:?} against {expected:?}"
                );
            }
        }
    }

    #[test]
    fn stability_regions_meet_the_axes_at_the_textbook_limits() {
        // RK4, real axis: the root of 1 + z + z^2/2 + z^3/6 + z^4/24 = -1 near -2.785 (Hairer &
        // Wanner); imaginary axis: |R(iy)|^2 = 1 - y^6/72 + y^8/576 = 1 at y = 2 sqrt 2. Heun,
        // real axis: 1 + z + z^2/2 = 1 at z = -2. Checked on modes of |lambda| = 1e4 1/s, where
        // the growth allowance exp(g h) moves the limits by less than 1e-6.
        let rk4 = amplification_polynomial(Integrator::Rk4);
        let heun = amplification_polynomial(Integrator::Heun2);
        let step =
            |poly: &[f64], re: f64, im: f64| 1e4 * max_stable_step(poly, Complex::new(re, im));
        assert!((step(&rk4, -1e4, 0.0) - 2.7853).abs() < 1e-4);
        assert!((step(&rk4, 0.0, 1e4) - 8f64.sqrt()).abs() < 1e-6);
        assert!((step(&heun, -1e4, 0.0) - 2.0).abs() < 1e-6);
        assert!(amplification(&rk4, Complex::new(-2.7, 0.0)) < 1.0);
        assert!(amplification(&rk4, Complex::new(-2.9, 0.0)) > 1.0);
        assert!(amplification(&heun, Complex::new(-1.99, 0.0)) < 1.0);
        assert!(amplification(&heun, Complex::new(-2.01, 0.0)) > 1.0);
    }

    #[test]
    fn heun_allows_an_undamped_mode_its_growth_budget_only() {
        // On the imaginary axis |R(iy)| = sqrt(1 + y^4 / 4): the largest step is where the
        // growth rate ln|R(i omega h)| / h reaches NEUTRAL_GROWTH_PER_S, about
        // omega h = (8 g / omega)^(1/3) (from |R| ~ 1 + y^4 / 8).
        let heun = amplification_polynomial(Integrator::Heun2);
        let omega = 80.0;
        let h = max_stable_step(&heun, Complex::new(0.0, omega));
        let predicted = (8.0 * NEUTRAL_GROWTH_PER_S / omega).cbrt() / omega;
        assert!(
            (h / predicted - 1.0).abs() < 1e-3,
            "{h} against {predicted}"
        );
        let growth = |h: f64| amplification(&heun, Complex::new(0.0, omega * h)).ln() / h;
        assert!(growth(0.999 * h) <= NEUTRAL_GROWTH_PER_S);
        assert!(growth(1.01 * h) > NEUTRAL_GROWTH_PER_S);
    }

    #[test]
    fn allowed_step_is_rounded_down() {
        assert_eq!(floor_sig3(0.003_129), 0.00312);
        assert!(floor_sig3(0.009_999_9) <= 0.009_999_9);
    }
}
