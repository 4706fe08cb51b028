//! The tyre: a rigid disc with a radial spring-damper at the closest profile point, lift-off,
//! and slip-based longitudinal and lateral forces.
//!
//! Normal force: the disc (radius r, in the x-z plane) meets the exact road profile of its
//! track (the left one for a wheel centre at y >= 0) at the point closest to the wheel centre
//! ([`Road::disc_contact_on`]); with penetration d and its rate
//! d' = -v_centre . n, the normal force is F_n = max(0, k d + c d') along the surface normal n,
//! so on a bump face it pushes the wheel backwards as well as up (the longitudinal-vertical
//! coupling of the paper's Figure 2), and it is zero once the tyre leaves the ground.
//!
//! Tangential force: slip ratio kappa = -v_s / max(|v_r|, v_low) with v_s the contact point's
//! material velocity along the forward tangent t and v_r the wheel centre's; the longitudinal
//! force follows a Magic-Formula-shaped curve F_x = D sin(C atan(B kappa)), D = mu F_n,
//! C = 1.65, B = C_kappa / (C mu), whose slope at zero slip is C_kappa F_n. The lateral force
//! follows the same curve in the lateral slip -v_l / max(|v_r|, v_low) with the lateral slip
//! stiffness. The pair is scaled onto the friction circle when |F| > mu F_n. Rolling
//! resistance -f_r F_n tanh(v_r / 0.1 m/s) acts along t.
//!
//! For the rigid disc the free-rolling radius is the loaded radius r - d (the distance from
//! the centre to the contact point): a wheel with spin rate omega = v / (r - d) has zero slip.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::enveloping::TandemCam;
use crate::error::{CoreError, check_range};
use crate::road::{Road, Side};

/// Shape factor C of the Magic-Formula-shaped slip curves (a typical longitudinal value).
pub const SHAPE_FACTOR: f64 = 1.65;

/// Speed scale of the rolling-resistance sign regularisation tanh(v_r / 0.1 m/s) (m/s).
pub const ROLLING_RESISTANCE_SPEED_SCALE_M_PER_S: f64 = 0.1;

/// Real-axis stability limit of classical RK4: h lambda must stay below it for a decaying
/// mode of rate lambda (1/s) with step h (s).
pub const RK4_REAL_AXIS_LIMIT: f64 = 2.785;

/// Tyre parameters (a `[tyre]` table of a vehicle file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TyreParams {
    /// Unloaded radius r of the rigid disc (m). The paper's rolling radius: 0.3495 m.
    pub radius_m: f64,
    /// Radial stiffness k (N/m).
    pub radial_stiffness_n_per_m: f64,
    /// Radial damping c (N s/m).
    pub radial_damping_n_s_per_m: f64,
    /// Friction coefficient mu (dimensionless).
    pub friction_coefficient: f64,
    /// Longitudinal slip stiffness per newton of load C_kappa (dimensionless):
    /// dF_x/dkappa at zero slip = C_kappa F_n.
    pub longitudinal_slip_stiffness: f64,
    /// Lateral slip stiffness per newton of load (1/rad): dF_y/dalpha at zero slip angle
    /// = this times F_n.
    pub lateral_slip_stiffness: f64,
    /// Rolling-resistance coefficient f_r (dimensionless).
    pub rolling_resistance_coefficient: f64,
    /// Low-speed limit v_low of the slip denominator max(|v_r|, v_low) (m/s).
    ///
    /// Below it the slip ratio becomes slip velocity / v_low, a viscous law, which keeps the
    /// wheel-spin mode stable with explicit RK4 when the vehicle is slow or stopped. That mode
    /// (one wheel's spin against its tyre slip) decays at the rate
    /// lambda = C_kappa F_z r^2 / (I_w max(|v|, v_low)) (1/s), with I_w the wheel's spin
    /// inertia (kg m^2); RK4 with step h is stable only while h lambda < 2.785
    /// ([`RK4_REAL_AXIS_LIMIT`]); [`spin_mode_eigenvalue`] computes lambda. Example: C_kappa = 15,
    /// F_z = 7 kN, r = 0.3495 m, I_w = 1.5 kg m^2 and v_low = 4 m/s give lambda = 2140 1/s,
    /// h lambda = 2.14 at h = 1 ms; the limit is reached at 1.3 times that load.
    pub low_speed_limit_m_per_s: f64,
    /// The tandem-cam enveloping contact (`[tyre.enveloping]`, [`crate::enveloping`]); absent:
    /// the rigid disc on the exact profile.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enveloping: Option<TandemCam>,
}

impl TyreParams {
    /// The default tyre, following the paper's assumption that tyre deformation is negligible:
    /// a stiff radial spring of 2 MN/m (about 3.5 mm deflection under a front wheel's 7 kN)
    /// with 2000 N s/m of damping (damping ratio about 0.1 on a 40 kg unsprung mass; a
    /// 36 Hz wheel-hop mode, h omega = 0.23 at 1 ms), mu = 0.9, C_kappa = 15, lateral 10/rad,
    /// f_r = 0.012, v_low = 4 m/s.
    pub fn paper_default() -> Self {
        TyreParams {
            radius_m: 0.3495,
            radial_stiffness_n_per_m: 2.0e6,
            radial_damping_n_s_per_m: 2000.0,
            friction_coefficient: 0.9,
            longitudinal_slip_stiffness: 15.0,
            lateral_slip_stiffness: 10.0,
            rolling_resistance_coefficient: 0.012,
            low_speed_limit_m_per_s: 4.0,
            enveloping: None,
        }
    }

    /// A realistic light-truck tyre: 250 kN/m radial stiffness and 500 N s/m damping, the rest
    /// as [`TyreParams::paper_default`].
    pub fn realistic() -> Self {
        TyreParams {
            radial_stiffness_n_per_m: 2.5e5,
            radial_damping_n_s_per_m: 500.0,
            ..Self::paper_default()
        }
    }

    /// Checks every field; errors name it as `{prefix}.{field}` (e.g. prefix `tyre`).
    pub fn validate(&self, prefix: &str) -> Result<(), CoreError> {
        let f = |name: &str| format!("{prefix}.{name}");
        check_range(&f("radius_m"), self.radius_m, 0.05, 2.0)?;
        check_range(
            &f("radial_stiffness_n_per_m"),
            self.radial_stiffness_n_per_m,
            1.0e3,
            1.0e8,
        )?;
        check_range(
            &f("radial_damping_n_s_per_m"),
            self.radial_damping_n_s_per_m,
            0.0,
            1.0e6,
        )?;
        check_range(
            &f("friction_coefficient"),
            self.friction_coefficient,
            0.05,
            2.0,
        )?;
        check_range(
            &f("longitudinal_slip_stiffness"),
            self.longitudinal_slip_stiffness,
            0.1,
            100.0,
        )?;
        check_range(
            &f("lateral_slip_stiffness"),
            self.lateral_slip_stiffness,
            0.1,
            100.0,
        )?;
        check_range(
            &f("rolling_resistance_coefficient"),
            self.rolling_resistance_coefficient,
            0.0,
            0.1,
        )?;
        check_range(
            &f("low_speed_limit_m_per_s"),
            self.low_speed_limit_m_per_s,
            0.01,
            20.0,
        )?;
        if let Some(cam) = &self.enveloping {
            cam.validate(&f("enveloping"))?;
        }
        Ok(())
    }
}

impl Default for TyreParams {
    /// [`TyreParams::paper_default`].
    fn default() -> Self {
        Self::paper_default()
    }
}

/// The wheel's state as the tyre sees it (global frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TyreInput {
    /// Wheel centre (m).
    pub centre: Vector3<f64>,
    /// Velocity of the wheel centre (m/s).
    pub centre_velocity: Vector3<f64>,
    /// Unit spin axis (the wheel body's y axis). The forward tangent is
    /// t = spin_axis x n / |spin_axis x n|, which is (n_z, 0, -n_x) for a wheel spinning
    /// about +y; the forces do not depend on the axis' sign.
    pub spin_axis: Vector3<f64>,
    /// Angular velocity of the wheel body (rad/s).
    pub angular_velocity: Vector3<f64>,
    /// Stability floor of the slip reference speed per newton of normal load (m/s per N; 0 to
    /// disable): the slip denominator is max(|v_r|, v_low, this x F_n). The vehicle sets it
    /// from its integration step so that the wheel-spin mode keeps h lambda bounded under the
    /// load peaks of a bump impact (see [`spin_mode_eigenvalue`]); it then softens the slip
    /// stiffness as a tyre's relaxation length does at high frequency.
    pub slip_floor_per_newton: f64,
}

/// The tyre's force on the wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TyreForce {
    /// Total force on the wheel, applied at `point` (N).
    pub force: Vector3<f64>,
    /// Point of application: the contact point with y = the centre's y (m); the centre when
    /// the disc does not reach the road (the force is zero then, so the point is immaterial).
    pub point: Vector3<f64>,
    /// Normal force F_n (N), >= 0.
    pub normal_load: f64,
    /// Longitudinal slip ratio kappa (dimensionless; > 0 driving), 0 out of contact.
    pub slip_ratio: f64,
    /// Whether the tyre carries load (F_n > 0).
    pub in_contact: bool,
}

impl TyreForce {
    /// No force: the tyre is off the ground at `point`.
    pub fn free(point: Vector3<f64>) -> Self {
        TyreForce {
            force: Vector3::zeros(),
            point,
            normal_load: 0.0,
            slip_ratio: 0.0,
            in_contact: false,
        }
    }
}

/// The force of the road on one wheel. No allocation.
///
/// Out of contact, or when the radial spring-damper would pull (k d + c d' <= 0: lift-off),
/// the force is exactly zero. Non-finite input does not panic: it gives a force, point,
/// normal load and slip ratio of NaN, which the caller's non-finite state check catches
/// (this function never turns a NaN input into a plausible finite force).
pub fn tyre_force(p: &TyreParams, road: &Road, input: &TyreInput) -> TyreForce {
    let all_finite = [
        input.centre,
        input.centre_velocity,
        input.spin_axis,
        input.angular_velocity,
    ]
    .iter()
    .all(|v| v.iter().all(|c| c.is_finite()));
    if !all_finite {
        let nan = Vector3::repeat(f64::NAN);
        return TyreForce {
            force: nan,
            point: nan,
            normal_load: f64::NAN,
            slip_ratio: f64::NAN,
            in_contact: false,
        };
    }
    let side = Side::of_y(input.centre.y);
    let contact = if p.enveloping.is_some() {
        road.enveloped_contact_on(side, input.centre.x, input.centre.z, p.radius_m)
    } else {
        road.disc_contact_on(side, input.centre.x, input.centre.z, p.radius_m)
    };
    let Some(c) = contact else {
        return TyreForce::free(input.centre);
    };
    let n = Vector3::new(c.normal_x, 0.0, c.normal_z);
    let point = Vector3::new(c.point_x, input.centre.y, c.point_z);
    let penetration_rate = -input.centre_velocity.dot(&n);
    let f_n =
        p.radial_stiffness_n_per_m * c.penetration + p.radial_damping_n_s_per_m * penetration_rate;
    if f_n <= 0.0 {
        return TyreForce::free(point);
    }

    let mut t = input.spin_axis.cross(&n);
    let t_norm = t.norm();
    if t_norm > 1e-9 {
        t /= t_norm;
    } else {
        // Spin axis along the normal (degenerate): fall back to the x-z plane's tangent.
        t = Vector3::new(n.z, 0.0, -n.x);
    }
    let l = n.cross(&t);

    let v_contact = input.centre_velocity + input.angular_velocity.cross(&(point - input.centre));
    let v_r = input.centre_velocity.dot(&t);
    let denom = v_r
        .abs()
        .max(p.low_speed_limit_m_per_s)
        .max(input.slip_floor_per_newton * f_n);
    let kappa = -v_contact.dot(&t) / denom;
    let lateral_slip = -v_contact.dot(&l) / denom;

    let mu = p.friction_coefficient;
    let d = mu * f_n;
    let curve = |stiffness: f64, slip: f64| {
        let b = stiffness / (SHAPE_FACTOR * mu);
        d * (SHAPE_FACTOR * (b * slip).atan()).sin()
    };
    let mut f_x = curve(p.longitudinal_slip_stiffness, kappa);
    let mut f_y = curve(p.lateral_slip_stiffness, lateral_slip);
    // Compared squared, the root only when the friction circle clips (forces of N to MN: no
    // overflow, so hypot's scaling buys nothing here and costs ~60 instructions a call).
    let magnitude2 = f_x * f_x + f_y * f_y;
    if magnitude2 > d * d {
        let scale = d / magnitude2.sqrt();
        f_x *= scale;
        f_y *= scale;
    }
    let f_rr = -p.rolling_resistance_coefficient
        * f_n
        * (v_r / ROLLING_RESISTANCE_SPEED_SCALE_M_PER_S).tanh();

    TyreForce {
        force: n * f_n + t * (f_x + f_rr) + l * f_y,
        point,
        normal_load: f_n,
        slip_ratio: kappa,
        in_contact: true,
    }
}

/// Decay rate lambda = C_kappa F_z r^2 / (I_w max(|v|, v_low)) (1/s) of the wheel-spin mode at
/// normal load `normal_load_n` (N), wheel spin inertia `wheel_spin_inertia_kg_m2` (kg m^2) and
/// speed `speed_m_per_s` (m/s), with r the unloaded radius (an upper bound of the loaded lever
/// arm, so the estimate is conservative). Explicit RK4 with step h needs
/// h lambda < [`RK4_REAL_AXIS_LIMIT`].
pub fn spin_mode_eigenvalue(
    p: &TyreParams,
    normal_load_n: f64,
    wheel_spin_inertia_kg_m2: f64,
    speed_m_per_s: f64,
) -> f64 {
    p.longitudinal_slip_stiffness * normal_load_n * p.radius_m * p.radius_m
        / (wheel_spin_inertia_kg_m2 * speed_m_per_s.abs().max(p.low_speed_limit_m_per_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> Road {
        Road::flat(1000.0).unwrap()
    }

    /// A wheel at x = 50 m, centre height z, moving forward at v with spin omega about +y.
    fn input(z: f64, v: f64, omega: f64) -> TyreInput {
        TyreInput {
            centre: Vector3::new(50.0, 0.8, z),
            centre_velocity: Vector3::new(v, 0.0, 0.0),
            spin_axis: Vector3::y(),
            angular_velocity: Vector3::new(0.0, omega, 0.0),
            slip_floor_per_newton: 0.0,
        }
    }

    const FZ: f64 = 7030.0;

    #[test]
    fn static_load_equals_spring_force() {
        let p = TyreParams::paper_default();
        let z = p.radius_m - FZ / p.radial_stiffness_n_per_m;
        let f = tyre_force(&p, &flat(), &input(z, 0.0, 0.0));
        // Rounding of r - (r - d) is ~1e-16 m * 2e6 N/m ~ 1e-10 N: relative 1e-9 is ample.
        assert!((f.normal_load - FZ).abs() < 1e-9 * FZ, "{}", f.normal_load);
        assert!((f.force.z - FZ).abs() < 1e-9 * FZ);
        assert_eq!((f.force.x, f.force.y), (0.0, 0.0));
        assert_eq!(f.point, Vector3::new(50.0, 0.8, 0.0));
        assert!(f.in_contact);
    }

    #[test]
    fn free_rolling_gives_only_rolling_resistance() {
        let p = TyreParams::paper_default();
        let d = FZ / p.radial_stiffness_n_per_m;
        let v = 12.5;
        // Rigid disc: the rolling radius is the loaded radius r - d.
        let f = tyre_force(&p, &flat(), &input(p.radius_m - d, v, v / (p.radius_m - d)));
        assert!(f.slip_ratio.abs() < 1e-14);
        let expected = -p.rolling_resistance_coefficient * f.normal_load; // tanh(125) = 1
        // A slip of 1e-14 gives 15 * 7 kN * 1e-14 ~ 1e-9 N.
        assert!(
            (f.force.x - expected).abs() < 1e-6,
            "{} vs {expected}",
            f.force.x
        );
        assert_eq!(f.force.y, 0.0);
    }

    #[test]
    fn small_slip_slope_equals_c_kappa_times_load() {
        let p = TyreParams::paper_default();
        let d = FZ / p.radial_stiffness_n_per_m;
        let (v, rl) = (10.0, p.radius_m - d);
        let h = 1e-5;
        let at = |kappa: f64| tyre_force(&p, &flat(), &input(rl, v, v * (1.0 + kappa) / rl));
        let (a, b) = (at(h), at(-h));
        let slope = (a.force.x - b.force.x) / (a.slip_ratio - b.slip_ratio);
        let expected = p.longitudinal_slip_stiffness * a.normal_load;
        // Central difference error ~ 0.8 B^2 h^2 = 8e-9 relative (B = 10.1), well inside 1e-6.
        assert!(
            ((slope - expected) / expected).abs() < 1e-6,
            "{slope} vs {expected}"
        );
        assert!(
            a.slip_ratio > 0.0 && a.force.x > b.force.x,
            "driving slip pushes forward"
        );
    }

    #[test]
    fn tangential_force_stays_within_friction_limit() {
        let p = TyreParams::paper_default();
        let d = FZ / p.radial_stiffness_n_per_m;
        let rl = p.radius_m - d;
        let v = 8.0;
        let mut largest: f64 = 0.0;
        for i in -30..=30 {
            for j in -20..=20 {
                let kappa = i as f64 * 0.1;
                let mut inp = input(rl, v, v * (1.0 + kappa) / rl);
                inp.centre_velocity.y = j as f64 * 0.25;
                let f = tyre_force(&p, &flat(), &inp);
                let rr = -p.rolling_resistance_coefficient * f.normal_load * (v / 0.1f64).tanh();
                let tangential = (f.force.x - rr).hypot(f.force.y);
                let limit = p.friction_coefficient * f.normal_load;
                assert!(
                    tangential <= limit * (1.0 + 1e-12),
                    "{kappa} {j}: {tangential}"
                );
                largest = largest.max(tangential / limit);
            }
        }
        // The limit is reached (combined slip saturates onto the friction circle).
        assert!(largest > 0.999, "{largest}");
    }

    #[test]
    fn bump_face_normal_force_points_backwards_up() {
        let p = TyreParams::paper_default();
        let road = Road::paper_default();
        let b = road.arcs()[0];
        let x = b.centre_x - 0.15;
        // Centre 2 mm closer to the arc centre than the touching distance R_b + r.
        let dx = x - b.centre_x;
        let dist = b.radius + p.radius_m - 0.002;
        let z = b.arc_centre_z() + (dist * dist - dx * dx).sqrt();
        let mut inp = input(z, 0.0, 0.0);
        inp.centre.x = x;
        let f = tyre_force(&p, &road, &inp);
        assert!(f.in_contact);
        assert!(f.force.x < 0.0 && f.force.z > 0.0);
        // Direction: from the arc centre to the wheel centre (independent geometry).
        let expected = Vector3::new(dx, 0.0, z - b.arc_centre_z()).normalize();
        assert!((f.force.normalize() - expected).norm() < 1e-9);
        assert!((f.normal_load - p.radial_stiffness_n_per_m * 0.002).abs() < 1e-6);
    }

    #[test]
    fn lift_off_gives_exactly_zero_force() {
        let p = TyreParams::paper_default();
        let f = tyre_force(&p, &flat(), &input(p.radius_m + 1e-3, 10.0, 50.0));
        assert_eq!(f.force, Vector3::zeros());
        assert!(!f.in_contact);
        // Geometric overlap, but separating fast: k d + c d' < 0, the damper may not pull.
        let mut inp = input(p.radius_m - 1e-4, 10.0, 50.0);
        inp.centre_velocity.z = 1.0; // 2e6 * 1e-4 - 2000 * 1 < 0
        let f = tyre_force(&p, &flat(), &inp);
        assert_eq!(f.force, Vector3::zeros());
        assert!(!f.in_contact && f.normal_load == 0.0);
    }

    #[test]
    fn non_finite_input_does_not_panic_and_gives_non_finite_force() {
        let p = TyreParams::paper_default();
        let z = p.radius_m - 0.003;
        for k in 0..4 {
            let mut inp = input(z, 10.0, 10.0 / z);
            match k {
                0 => inp.centre.x = f64::NAN,
                1 => inp.centre_velocity.z = f64::INFINITY,
                2 => inp.spin_axis.x = f64::NAN,
                _ => inp.angular_velocity.y = f64::NAN,
            }
            let f = tyre_force(&p, &flat(), &inp);
            assert!(f.force.iter().all(|c| c.is_nan()) && f.normal_load.is_nan());
        }
    }

    #[test]
    fn spin_axis_sign_does_not_change_the_force() {
        let p = TyreParams::paper_default();
        let road = Road::paper_default();
        let mut inp = input(0.36, 9.0, 30.0);
        inp.centre.x = 14.75;
        inp.centre_velocity.y = 0.3;
        let a = tyre_force(&p, &road, &inp);
        inp.spin_axis = -inp.spin_axis;
        let b = tyre_force(&p, &road, &inp);
        assert!(a.in_contact);
        assert!((a.force - b.force).norm() < 1e-9 * a.force.norm());
    }

    #[test]
    fn spin_mode_rate_matches_tyre_force_derivative() {
        // lambda = d(r_l F_x)/d(omega) / I_w, from the force law itself, against the formula.
        let p = TyreParams::paper_default();
        let d = FZ / p.radial_stiffness_n_per_m;
        let rl = p.radius_m - d;
        let iw = 1.5;
        for v in [1.0, 4.0, 12.5] {
            let w0 = v / rl;
            let h = 1e-7 * w0;
            let fx = |w: f64| tyre_force(&p, &flat(), &input(rl, v, w)).force.x;
            let numeric = rl * (fx(w0 + h) - fx(w0 - h)) / (2.0 * h) / iw;
            let formula_loaded = p.longitudinal_slip_stiffness * FZ * rl * rl
                / (iw * v.max(p.low_speed_limit_m_per_s));
            // Central difference on a smooth curve: 1e-6 relative covers rounding.
            assert!(((numeric - formula_loaded) / formula_loaded).abs() < 1e-6);
            let bound = spin_mode_eigenvalue(&p, FZ, iw, v);
            assert!(bound >= formula_loaded && bound < 1.03 * formula_loaded);
        }
    }

    #[test]
    fn bad_params_name_the_field() {
        let mut p = TyreParams::paper_default();
        assert!(p.validate("tyre").is_ok());
        assert!(TyreParams::realistic().validate("tyre").is_ok());
        p.friction_coefficient = f64::NAN;
        match p.validate("tyre") {
            Err(CoreError::InvalidValue { field, .. }) => {
                assert_eq!(field, "tyre.friction_coefficient")
            }
            other => panic!("{other:?}"),
        }
        let mut p = TyreParams::paper_default();
        p.low_speed_limit_m_per_s = 0.0;
        assert!(p.validate("front_tyre").is_err());
        let text = "radius_m = 0.35\nradial_stiffness_n_per_m = 1e6\nradial_damping = 3.0\n";
        assert!(toml::from_str::<TyreParams>(text).is_err());
    }
}
