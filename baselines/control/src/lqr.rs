//! The paper's "optimal controller" (section 2.2): an LQR speed controller on the
//! longitudinal-vertical coupling model of its Figure 2.
//!
//! The paper gives the state `x = [v_x, x_z, v_z]`, the input `u = a_x`, the output
//! `y = v_x`, the form `x' = A x + B u + Gamma w`, `y = C x` (its equations (3), (4)) and the
//! cost (5), but not `A`, `B`, `C`, `Gamma`. They are derived here.
//!
//! # Derivation of the coupling model
//!
//! Assumptions (each a modelling choice, stated so that it can be revisited):
//!
//! 1. **One vertical mode.** The body is a sprung mass in heave on one suspension
//!    spring-damper: natural frequency `omega_n` (rad/s), damping ratio `zeta`. Pitch and the
//!    second axle are left out: the paper's `x_z`, `v_z` are the vertical displacement and
//!    velocity of the vehicle, and a heave mode is the one-mode model of them. The default
//!    ([`CouplingModel::paper_front_corner`]) is the front corner of the paper's vehicle.
//! 2. **Rigid tyre on the bump arc** (the paper: "the deformation of the tire is negligible")
//!    and no wheel hop, so the lower end of the suspension (the wheel centre) follows the path of
//!    the centre of a disc of radius `r` rolling over the arc of radius `R_b`: with `X` the
//!    wheel-centre position relative to the bump centre, its lift above the flat-road height is
//!    `l(X) = -(R_b - h) + sqrt((R_b + r)^2 - X^2) - r` for `|X| < X_c`, else 0 (see
//!    [`BumpArc`]). This is the `delta r` of Figure 2; the unsprung mass is not a state.
//! 3. **Body equation.** `m z'' = -k (z - l) - c (z' - l')`, i.e.
//!    `v_z' = -omega_n^2 (x_z - l) - 2 zeta omega_n (v_z - l')`, with `x_z` measured from the
//!    static equilibrium on the flat road (gravity cancels against the spring preload).
//! 4. **The coupling.** `l' = (dl/dX) X' = s v_x`, with `s = dl/dX` the slope of the
//!    wheel-centre path (Figure 2: the wheel's rotation `delta theta` advances it by
//!    `r delta theta` and lifts it by `delta r`). The speed thus sets how fast the road pushes
//!    the body through the damper: `v_z'` contains `+2 zeta omega_n s v_x`.
//! 5. **Longitudinal equation.** `v_x' = a_x - c_d v_x^2 + a_r`: `a_x` the commanded net
//!    longitudinal acceleration (the driveline realises it), `c_d` an optional quadratic
//!    resistance (1/m; default 0, as `a_x` is already net), `a_r` the retarding acceleration of
//!    the bump (the contact force, along the line to the wheel centre, is inclined by
//!    `atan s`, so `a_r ~ -(F_n / m) s`), a disturbance.
//! 6. **Linearisation.** Freeze the slope `s` over one controller update (100 ms) and write
//!    the speed as a deviation `dv = v_x - v_x0` from the operating (reference) speed `v_x0`.
//!    The LQR regulates this deviation: regulating the absolute `v_x` to zero would stop the
//!    vehicle. The coupling term is linear in `v_x` at fixed `s`, so it is exact:
//!
//! ```text
//! dv'  = -2 c_d v_x0 dv                           + a_x + (a_r - c_d v_x0^2)
//! x_z' =                  v_z
//! v_z' = 2 zeta omega_n s dv - omega_n^2 x_z - 2 zeta omega_n v_z + (omega_n^2 l + 2 zeta omega_n s v_x0)
//!
//!     [ -2 c_d v_x0     0          0          ]       [1]           [1 0]
//! A = [  0              0          1          ],  B = [0],  Gamma = [0 0],  C = [1 0 0]
//!     [ 2 zeta omega_n s  -omega_n^2  -2 zeta omega_n ]  [0]           [0 1]
//!
//! w = [a_r - c_d v_x0^2,  omega_n^2 l + 2 zeta omega_n s v_x0]   (m/s^2, m/s^2)
//! ```
//!
//! `w_2` is the road's push on the body per unit mass when the body is at rest and the vehicle
//! runs at `v_x0` ([`CouplingModel::road_input`]). `B` and `C` are rank one and `Gamma` has a
//! zero row: "not full rank", as the paper says.
//!
//! What the frozen slope leaves out is the curvature term `l''(X) v_x0 dX` (the position
//! deviation `dX` is not a state of the paper's 3-state model). At 25 km/h the wheel crosses
//! the `2 X_c = 0.573 m` contact zone of the default bump in 83 ms, less than one 100 ms
//! update, so the slope to schedule on is the mean slope over the distance the wheel travels
//! until the next update, [`BumpArc::mean_slope`]`(X, X + v_x T)`: a road preview.
//!
//! **Sign of the coupling.** On a rising face (`s > 0`, the vehicle moves towards `+X`, the
//! wheel climbs) `dv_z'/dv = 2 zeta omega_n s > 0`: going faster pushes the body up harder,
//! going slower pushes it less. An LQR that weights `x_z`, `v_z` therefore decelerates when
//! the body is pushed up on a rising face (gain on `v_z` positive, `u = -K x < 0` for
//! `v_z > 0`). On a falling face (`s < 0`) the road pulls the body down and slowing again
//! reduces the pull: the substitution `dv -> -dv`, `u -> -u` maps the model at `s` to the
//! model at `-s`, so `k_v` is even in `s` and `k_z`, `k_vz` are odd. Both signs are tested.
//!
//! **Existence at every operating point.** With `q_v > 0`, `r > 0`, `zeta > 0`, `omega_n > 0`:
//! the only marginal mode is the speed integrator (eigenvalue `-2 c_d v_x0 <= 0`), which `B`
//! reaches directly and `q_v` observes; the suspension modes (`Re = -zeta omega_n < 0`) are
//! stable, so they need be neither controllable (at `s = 0`, on the flat, they are not) nor
//! observable. `(A, B)` is stabilisable and `(Q, A)` detectable for every `v_x0 >= 0`
//! (standstill included: `A` does not degenerate) and every slope.
//!
//! # Weights (Bryson's rule)
//!
//! `Q = diag(1/dv_max^2, 1/x_z_max^2, 1/v_z_max^2)`, `R = 1/a_max^2`: each term of the cost is
//! 1 when its variable reaches its largest acceptable value ([`LqrWeights::bryson`]).
//! Defaults ([`LqrWeights::default_for`]):
//! - `dv_max = 1.0 m/s` (3.6 km/h, 14 % of 25 km/h): a slow-down a driver accepts on a bumpy
//!   stretch; the paper keeps the final speed "nearly constant".
//! - `x_z_max = 0.02 m`: one third of the 60 mm bump, well inside the paper's displacement
//!   constraint `z_c <= 0.053 m`.
//! - `v_z_max = omega_n x_z_max` (0.157 m/s by default): the velocity amplitude of a harmonic
//!   vibration of amplitude `x_z_max` at the body frequency, so displacement and velocity are
//!   weighted consistently.
//! - `a_max = 2.0 m/s^2` (0.2 g): a comfortable longitudinal acceleration or deceleration,
//!   below the ~0.3 g of normal braking.
//!
//! To choose them for another vehicle or road: set each to the largest value acceptable for
//! that quantity; to trade vibration for speed, lower `x_z_max`, `v_z_max` or raise `dv_max`,
//! `a_max`. They are not tuned against the paper's result tables.
//!
//! # Threshold rule
//!
//! The paper regulates only while "the vertical vibration amplitude and peaks" exceed a
//! threshold. The amplitude is estimated from the state as that of a free vibration at the body
//! frequency, `A = sqrt(x_z^2 + (v_z / omega_n)^2)` ([`CouplingModel::vibration_amplitude`],
//! exact for an undamped harmonic motion, a slowly varying envelope with damping). The default
//! threshold ([`comfort_threshold`]) is the amplitude whose peak acceleration
//! `omega_n^2 A` equals the ISO 2631-1 boundary of "not uncomfortable", 0.315 m/s^2 r.m.s.
//! (peak `0.315 sqrt 2`): `A_th = 0.445 / omega_n^2 = 7.2 mm` for the default model. On the flat
//! after settling the amplitude is far below it; one 60 mm bump at the paper's speeds gives
//! tens of mm. Frequency weighting W_k (about 0.5 near 1.25 Hz) is ignored, so the controller
//! engages somewhat before the weighted comfort limit is reached.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::riccati::{Lqr, RiccatiError, lqr_gain};

/// The controller update interval of the paper (s): the drive torque is updated every 100 ms.
pub const UPDATE_INTERVAL: f64 = 0.1;

/// The paper's vehicle mass (kg), Table 1.
pub const PAPER_VEHICLE_MASS: f64 = 2519.0;
/// The paper's front suspension (unsprung) mass per side (kg), Table 1.
pub const PAPER_FRONT_UNSPRUNG_MASS: f64 = 38.78;
/// The paper's rear suspension (unsprung, rigid axle) mass (kg), Table 1.
pub const PAPER_REAR_UNSPRUNG_MASS: f64 = 188.53;
/// Distance from the centre of gravity to the front axle (m), Table 1.
pub const PAPER_CG_TO_FRONT: f64 = 1.767;
/// Distance from the centre of gravity to the rear axle (m), Table 1.
pub const PAPER_CG_TO_REAR: f64 = 2.333;
/// Mid-range front torsion-bar stiffness (N m/rad), Table 1 range (4400, 5300).
pub const PAPER_FRONT_TORSION_STIFFNESS: f64 = 4850.0;
/// Lever arm converting the torsion stiffness to a wheel rate, `k / arm^2` (m), as in DESIGN.md.
pub const TORSION_LEVER_ARM: f64 = 0.35;
/// Mid-range front damping at the wheel (N s/m), Table 1 range (3400, 5400).
pub const PAPER_FRONT_DAMPING: f64 = 4400.0;
/// ISO 2631-1 upper bound of "not uncomfortable" (weighted r.m.s. acceleration, m/s^2).
pub const ISO2631_NOT_UNCOMFORTABLE: f64 = 0.315;

/// The matrices `(A, B, Gamma)` of `x' = A x + B u + Gamma w`.
pub type StateSpace = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

/// Errors of the LQR design.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum LqrError {
    /// A parameter or an input is non-finite or out of its range.
    #[error("invalid value for `{name}`: {value} (allowed: {allowed})")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// The allowed range, as text.
        allowed: &'static str,
    },
    /// The Riccati equation could not be solved.
    #[error(transparent)]
    Riccati(#[from] RiccatiError),
}

fn check(name: &'static str, value: f64, ok: bool, allowed: &'static str) -> Result<f64, LqrError> {
    if value.is_finite() && ok {
        Ok(value)
    } else {
        Err(LqrError::InvalidParameter {
            name,
            value,
            allowed,
        })
    }
}

fn positive(name: &'static str, value: f64) -> Result<f64, LqrError> {
    check(name, value, value > 0.0, "finite, > 0")
}

fn non_negative(name: &'static str, value: f64) -> Result<f64, LqrError> {
    check(name, value, value >= 0.0, "finite, >= 0")
}

fn finite(name: &'static str, value: f64) -> Result<f64, LqrError> {
    check(name, value, true, "finite")
}

/// The longitudinal-vertical coupling model (see the module docs for the derivation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CouplingModel {
    /// Undamped natural frequency of the body's vertical mode `omega_n` (rad/s).
    pub natural_frequency: f64,
    /// Damping ratio of the body's vertical mode `zeta` (-), > 0.
    pub damping_ratio: f64,
    /// Quadratic resistance `c_d` in `v_x' = a_x - c_d v_x^2` (1/m); 0 if `a_x` is net.
    pub drag_coefficient: f64,
}

impl Default for CouplingModel {
    fn default() -> Self {
        Self::paper_front_corner()
    }
}

impl CouplingModel {
    /// A model from its natural frequency (rad/s), damping ratio (-) and drag coefficient (1/m).
    pub fn new(
        natural_frequency: f64,
        damping_ratio: f64,
        drag_coefficient: f64,
    ) -> Result<Self, LqrError> {
        let model = Self {
            natural_frequency,
            damping_ratio,
            drag_coefficient,
        };
        model.validate()?;
        Ok(model)
    }

    /// A model from one suspension corner: sprung mass (kg), wheel rate (N/m) and damping at the
    /// wheel (N s/m): `omega_n = sqrt(k/m)`, `zeta = c / (2 sqrt(k m))`, no drag.
    pub fn from_corner(sprung_mass: f64, wheel_rate: f64, damping: f64) -> Result<Self, LqrError> {
        positive("sprung_mass", sprung_mass)?;
        positive("wheel_rate", wheel_rate)?;
        positive("damping", damping)?;
        Self::new(
            (wheel_rate / sprung_mass).sqrt(),
            damping / (2.0 * (wheel_rate * sprung_mass).sqrt()),
            0.0,
        )
    }

    /// The front corner of the paper's vehicle (Table 1): sprung mass
    /// `2519 - 2 x 38.78 - 188.53 = 2252.9 kg`, front static share `2.333 / 4.1 = 0.569`, so
    /// 641.0 kg per front corner; wheel rate `4850 N m/rad / (0.35 m)^2 = 39.59 kN/m`;
    /// damping 4400 N s/m: `omega_n = 7.859 rad/s` (1.251 Hz), `zeta = 0.437`. The rear
    /// leaf-spring rate is not given by the paper, so the front corner stands for the body.
    pub fn paper_front_corner() -> Self {
        let sprung =
            PAPER_VEHICLE_MASS - 2.0 * PAPER_FRONT_UNSPRUNG_MASS - PAPER_REAR_UNSPRUNG_MASS;
        let front_share = PAPER_CG_TO_REAR / (PAPER_CG_TO_FRONT + PAPER_CG_TO_REAR);
        let corner_mass = sprung * front_share / 2.0;
        let wheel_rate = PAPER_FRONT_TORSION_STIFFNESS / TORSION_LEVER_ARM.powi(2);
        Self {
            natural_frequency: (wheel_rate / corner_mass).sqrt(),
            damping_ratio: PAPER_FRONT_DAMPING / (2.0 * (wheel_rate * corner_mass).sqrt()),
            drag_coefficient: 0.0,
        }
    }

    /// Checks the parameters: `omega_n > 0`, `zeta > 0` (an undamped body mode would sit on the
    /// imaginary axis, uncontrollable on the flat), `c_d >= 0`.
    pub fn validate(&self) -> Result<(), LqrError> {
        positive("natural_frequency", self.natural_frequency)?;
        positive("damping_ratio", self.damping_ratio)?;
        non_negative("drag_coefficient", self.drag_coefficient)?;
        Ok(())
    }

    /// The matrices `(A, B, Gamma)` (3 x 3, 3 x 1, 3 x 2) of the model linearised at the
    /// operating speed `v_x0` (m/s, >= 0) and the frozen wheel-path slope `slope` (-), for the
    /// state `[v_x - v_x0, x_z, v_z]` (m/s, m, m/s), input `a_x` (m/s^2) and disturbance
    /// [`road_input`](Self::road_input).
    pub fn matrices(&self, v_x0: f64, slope: f64) -> Result<StateSpace, LqrError> {
        self.validate()?;
        non_negative("v_x0", v_x0)?;
        finite("slope", slope)?;
        let w = self.natural_frequency;
        let two_zw = 2.0 * self.damping_ratio * w;
        #[rustfmt::skip]
        let a = DMatrix::from_row_slice(3, 3, &[
            -2.0 * self.drag_coefficient * v_x0, 0.0,    0.0,
            0.0,                                 0.0,    1.0,
            two_zw * slope,                      -w * w, -two_zw,
        ]);
        let b = DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 0.0]);
        #[rustfmt::skip]
        let gamma = DMatrix::from_row_slice(3, 2, &[
            1.0, 0.0,
            0.0, 0.0,
            0.0, 1.0,
        ]);
        Ok((a, b, gamma))
    }

    /// The output matrix `C = [1, 0, 0]` (1 x 3): the output is the speed.
    pub fn output_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0])
    }

    /// The disturbance `w = [a_r - c_d v_x0^2, omega_n^2 l + 2 zeta omega_n s v_x0]`
    /// (m/s^2, m/s^2) from the operating speed `v_x0` (m/s), the slope `s` (-), the wheel-centre
    /// lift `l` (m) and the bump's retarding acceleration `a_r` (m/s^2).
    pub fn road_input(
        &self,
        v_x0: f64,
        slope: f64,
        lift: f64,
        retarding_acceleration: f64,
    ) -> Result<[f64; 2], LqrError> {
        self.validate()?;
        non_negative("v_x0", v_x0)?;
        finite("slope", slope)?;
        finite("lift", lift)?;
        finite("retarding_acceleration", retarding_acceleration)?;
        let w = self.natural_frequency;
        Ok([
            retarding_acceleration - self.drag_coefficient * v_x0 * v_x0,
            w * w * lift + 2.0 * self.damping_ratio * w * slope * v_x0,
        ])
    }

    /// Amplitude of the body's vertical vibration (m) estimated from its displacement `x_z`
    /// (m) and velocity `v_z` (m/s): `sqrt(x_z^2 + (v_z / omega_n)^2)`.
    pub fn vibration_amplitude(&self, x_z: f64, v_z: f64) -> Result<f64, LqrError> {
        self.validate()?;
        finite("x_z", x_z)?;
        finite("v_z", v_z)?;
        Ok(x_z.hypot(v_z / self.natural_frequency))
    }
}

/// The LQR weights `Q = diag(q_v, q_z, q_vz)` and `R = r` of the cost
/// `J = 1/2 integral (x^T Q x + u^T R u) dt`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LqrWeights {
    /// Weight of the speed deviation (s^2/m^2), > 0 (it makes the speed integrator detectable).
    pub q_v: f64,
    /// Weight of the vertical displacement (1/m^2), >= 0.
    pub q_z: f64,
    /// Weight of the vertical velocity (s^2/m^2), >= 0.
    pub q_vz: f64,
    /// Weight of the longitudinal acceleration (s^4/m^2), > 0.
    pub r: f64,
}

impl LqrWeights {
    /// Bryson's rule: each weight is one over the square of the largest acceptable value of its
    /// variable: speed deviation (m/s), vertical displacement (m), vertical velocity (m/s),
    /// longitudinal acceleration (m/s^2), all > 0.
    pub fn bryson(
        max_speed_deviation: f64,
        max_displacement: f64,
        max_vertical_velocity: f64,
        max_acceleration: f64,
    ) -> Result<Self, LqrError> {
        let dv = positive("max_speed_deviation", max_speed_deviation)?;
        let dz = positive("max_displacement", max_displacement)?;
        let dvz = positive("max_vertical_velocity", max_vertical_velocity)?;
        let da = positive("max_acceleration", max_acceleration)?;
        let weights = Self {
            q_v: 1.0 / (dv * dv),
            q_z: 1.0 / (dz * dz),
            q_vz: 1.0 / (dvz * dvz),
            r: 1.0 / (da * da),
        };
        weights.validate()?;
        Ok(weights)
    }

    /// The documented defaults for a model (module docs): `dv_max = 1 m/s`,
    /// `x_z_max = 0.02 m`, `v_z_max = omega_n x_z_max`, `a_max = 2 m/s^2`.
    pub fn default_for(model: &CouplingModel) -> Result<Self, LqrError> {
        model.validate()?;
        let dz = 0.02;
        Self::bryson(1.0, dz, model.natural_frequency * dz, 2.0)
    }

    /// Checks `q_v > 0`, `q_z >= 0`, `q_vz >= 0`, `r > 0`, all finite.
    pub fn validate(&self) -> Result<(), LqrError> {
        positive("q_v", self.q_v)?;
        non_negative("q_z", self.q_z)?;
        non_negative("q_vz", self.q_vz)?;
        positive("r", self.r)?;
        Ok(())
    }
}

/// The default vibration threshold (m) of the threshold rule for a body frequency
/// `natural_frequency` (rad/s): `0.315 sqrt(2) / omega_n^2` (module docs).
pub fn comfort_threshold(natural_frequency: f64) -> Result<f64, LqrError> {
    positive("natural_frequency", natural_frequency)?;
    Ok(ISO2631_NOT_UNCOMFORTABLE * std::f64::consts::SQRT_2 / natural_frequency.powi(2))
}

/// The paper's threshold rule: regulate the speed only while the vertical vibration amplitude
/// (m, or m/s if `threshold` is a velocity) exceeds `threshold` (same unit, >= 0).
pub fn threshold_active(amplitude: f64, threshold: f64) -> Result<bool, LqrError> {
    let amplitude = finite("amplitude", amplitude)?.abs();
    let threshold = non_negative("threshold", threshold)?;
    Ok(amplitude > threshold)
}

/// The LQR speed controller: model, weights, threshold; gains scheduled on speed and slope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LqrDesign {
    /// The coupling model.
    pub model: CouplingModel,
    /// The cost weights.
    pub weights: LqrWeights,
    /// Vibration amplitude (m) above which the controller regulates (threshold rule).
    pub threshold: f64,
}

impl Default for LqrDesign {
    fn default() -> Self {
        let model = CouplingModel::default();
        // The default model is valid by construction, so these cannot fail; the fallbacks only
        // keep the code free of unwrap.
        let weights = LqrWeights::default_for(&model).unwrap_or(LqrWeights {
            q_v: 1.0,
            q_z: 2500.0,
            q_vz: 40.5,
            r: 0.25,
        });
        let threshold = comfort_threshold(model.natural_frequency).unwrap_or(0.0072);
        Self {
            model,
            weights,
            threshold,
        }
    }
}

impl LqrDesign {
    /// A design from its parts, validated.
    pub fn new(
        model: CouplingModel,
        weights: LqrWeights,
        threshold: f64,
    ) -> Result<Self, LqrError> {
        model.validate()?;
        weights.validate()?;
        non_negative("threshold", threshold)?;
        Ok(Self {
            model,
            weights,
            threshold,
        })
    }

    /// The full LQR design (gain, Riccati solution, closed-loop poles) at the operating speed
    /// `v_x0` (m/s, >= 0) and slope `slope` (-).
    pub fn lqr(&self, v_x0: f64, slope: f64) -> Result<Lqr, LqrError> {
        self.weights.validate()?;
        let (a, b, _) = self.model.matrices(v_x0, slope)?;
        let w = &self.weights;
        let q = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[w.q_v, w.q_z, w.q_vz]));
        let r = DMatrix::from_element(1, 1, w.r);
        Ok(lqr_gain(&a, &b, &q, &r)?)
    }

    /// The gain `K = [k_v, k_z, k_vz]` (1/s, 1/s^2, 1/s) at the operating speed `v_x0`
    /// (m/s, non-negative) and slope `slope` (-), for `a_x = -K [v_x - v_x0, x_z, v_z]`.
    /// Recompute it at every controller update ([`UPDATE_INTERVAL`]).
    pub fn gain(&self, v_x0: f64, slope: f64) -> Result<[f64; 3], LqrError> {
        let lqr = self.lqr(v_x0, slope)?;
        Ok([lqr.k[(0, 0)], lqr.k[(0, 1)], lqr.k[(0, 2)]])
    }

    /// The commanded acceleration (m/s^2) for the reference speed `reference_speed` (m/s) and
    /// the state `[v_x, x_z, v_z]` (m/s, m, m/s), scheduled at the slope `slope` (-): the LQR
    /// law `-K [v_x - v_ref, x_z, v_z]` while the vibration amplitude exceeds the threshold,
    /// otherwise 0 (the paper: "the longitudinal acceleration control will no longer be
    /// implemented").
    pub fn command(
        &self,
        reference_speed: f64,
        state: [f64; 3],
        slope: f64,
    ) -> Result<f64, LqrError> {
        non_negative("reference_speed", reference_speed)?;
        let [v_x, x_z, v_z] = state;
        finite("v_x", v_x)?;
        let amplitude = self.model.vibration_amplitude(x_z, v_z)?;
        if !threshold_active(amplitude, self.threshold)? {
            return Ok(0.0);
        }
        let k = self.gain(reference_speed, slope)?;
        Ok(-(k[0] * (v_x - reference_speed) + k[1] * x_z + k[2] * v_z))
    }
}

/// The path of the wheel centre over a circular-arc bump, for a rigid tyre (module docs,
/// assumption 2). Positions `x` are of the wheel centre relative to the bump centre (m),
/// the vehicle moving towards `+x`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BumpArc {
    /// Bump height `h` (m), > 0 and at most half the width.
    pub height: f64,
    /// Bump width `w` (m), > 0.
    pub width: f64,
    /// Tyre rolling radius `r` (m), > 0.
    pub tyre_radius: f64,
}

impl Default for BumpArc {
    /// The paper's bump (60 mm high, 400 mm wide) and tyre (0.3495 m).
    fn default() -> Self {
        Self {
            height: 0.06,
            width: 0.4,
            tyre_radius: 0.3495,
        }
    }
}

impl BumpArc {
    /// A validated bump: `0 < h <= w/2` (at most a half circle), `r > 0`, all in m.
    pub fn new(height: f64, width: f64, tyre_radius: f64) -> Result<Self, LqrError> {
        let bump = Self {
            height,
            width,
            tyre_radius,
        };
        bump.validate()?;
        Ok(bump)
    }

    fn validate(&self) -> Result<(), LqrError> {
        positive("width", self.width)?;
        check(
            "height",
            self.height,
            self.height > 0.0 && self.height <= self.width / 2.0,
            "finite, in (0, width/2]",
        )?;
        positive("tyre_radius", self.tyre_radius)?;
        Ok(())
    }

    /// Arc radius `R_b = (h^2 + w^2/4) / (2h)` (m).
    pub fn arc_radius(&self) -> f64 {
        (self.height.powi(2) + self.width.powi(2) / 4.0) / (2.0 * self.height)
    }

    /// Half-length of the wheel-centre path on the bump `X_c` (m): the wheel centre is at
    /// `|x| = X_c` when the tyre first touches the arc.
    pub fn contact_half_length(&self) -> f64 {
        let rb = self.arc_radius();
        let r = self.tyre_radius;
        ((rb + r).powi(2) - (rb - self.height + r).powi(2)).sqrt()
    }

    /// Lift of the wheel centre above its flat-road height (m) at position `x` (m).
    pub fn lift(&self, x: f64) -> Result<f64, LqrError> {
        self.validate()?;
        finite("x", x)?;
        let xc = self.contact_half_length();
        if x.abs() >= xc {
            return Ok(0.0);
        }
        let rb = self.arc_radius();
        let r = self.tyre_radius;
        Ok(-(rb - self.height) + ((rb + r).powi(2) - x * x).sqrt() - r)
    }

    /// Slope `dl/dx` of the wheel-centre path (-) at `x` (m): positive on the rising face
    /// (`x < 0`), 0 off the bump. It jumps at `|x| = X_c` (the tyre meets the arc at an angle).
    pub fn slope(&self, x: f64) -> Result<f64, LqrError> {
        self.validate()?;
        finite("x", x)?;
        if x.abs() >= self.contact_half_length() {
            return Ok(0.0);
        }
        let rr = self.arc_radius() + self.tyre_radius;
        Ok(-x / (rr * rr - x * x).sqrt())
    }

    /// Mean slope (-) between the positions `x0` and `x1` (m): `(l(x1) - l(x0)) / (x1 - x0)`,
    /// the slope to schedule the gain on over the next update (`x1 = x0 + v_x T`); the point
    /// slope if `x0 == x1`.
    pub fn mean_slope(&self, x0: f64, x1: f64) -> Result<f64, LqrError> {
        finite("x0", x0)?;
        finite("x1", x1)?;
        if x0 == x1 {
            return self.slope(x0);
        }
        Ok((self.lift(x1)? - self.lift(x0)?) / (x1 - x0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Closed-loop characteristic polynomial s^3 + c2 s^2 + c1 s + c0 of a 3 x 3 matrix M, from
    /// its invariants (trace, principal minors, determinant), and the Routh-Hurwitz test
    /// c2 > 0, c0 > 0, c2 c1 > c0: independent of the eigenvalue solver.
    fn routh_hurwitz_stable(m: &DMatrix<f64>) -> bool {
        let tr = m.trace();
        let minors = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)]
            - m[(0, 2)] * m[(2, 0)]
            + m[(1, 1)] * m[(2, 2)]
            - m[(1, 2)] * m[(2, 1)];
        let det = m.determinant();
        let (c2, c1, c0) = (-tr, minors, -det);
        c2 > 0.0 && c0 > 0.0 && c2 * c1 > c0
    }

    fn closed_loop(design: &LqrDesign, v: f64, s: f64) -> DMatrix<f64> {
        let (a, b, _) = design.model.matrices(v, s).unwrap();
        let k = design.gain(v, s).unwrap();
        a - b * DMatrix::from_row_slice(1, 3, &k)
    }

    #[test]
    fn closed_loop_is_stable_over_speed_and_slope_grid() {
        let design = LqrDesign::default();
        for iv in 0..=13 {
            let v = 2.0 + iv as f64; // 2..15 m/s
            for is in -8..=8 {
                let s = is as f64 * 0.1; // -0.8..0.8
                let m = closed_loop(&design, v, s);
                assert!(routh_hurwitz_stable(&m), "v={v} s={s}");
                let lqr = design.lqr(v, s).unwrap();
                assert!(lqr.closed_loop_eigenvalues.iter().all(|z| z.re < 0.0));
            }
        }
    }

    /// Also with a quadratic resistance, where A depends on v_x0.
    #[test]
    fn closed_loop_is_stable_with_drag() {
        let mut design = LqrDesign::default();
        design.model.drag_coefficient = 2.1e-4; // rho C_d A / (2 m) for C_d A = 0.9 m^2
        for v in [0.0, 5.0, 15.0] {
            for s in [-0.8, 0.0, 0.4] {
                assert!(routh_hurwitz_stable(&closed_loop(&design, v, s)));
            }
        }
    }

    /// On a rising face (s > 0) the damper pushes the body up by 2 zeta omega_n s v_x per unit
    /// mass: a body moving up (v_z > 0, x_z > 0) is pushed less if the vehicle slows down, so
    /// the LQR, which penalises x_z and v_z, must command a < 0. On a falling face (s < 0) the
    /// road pulls the body down (v_z < 0) by the same term and slowing again reduces it, so
    /// a < 0 there too. Speed above the reference must also give a < 0 (k_v > 0).
    /// The combined states have v_z / x_z = 10 1/s ~ omega_n, a harmonic vibration in its
    /// upward phase; k_z alone comes out negative (the spring already pulls a raised, resting
    /// body down, so the LQR leaves that to the spring), hence no test on x_z alone.
    #[test]
    fn gain_slows_the_vehicle_when_a_bump_face_pushes_the_body() {
        let design = LqrDesign::default();
        for v in [2.0, 6.94, 12.5] {
            for s in [0.1, 0.44, 0.8] {
                let k = design.gain(v, s).unwrap();
                let u = |x: [f64; 3]| -(k[0] * x[0] + k[1] * x[1] + k[2] * x[2]);
                assert!(u([0.0, 0.0, 0.1]) < 0.0, "v={v} s={s} k={k:?}");
                assert!(u([0.0, 0.01, 0.1]) < 0.0, "v={v} s={s} k={k:?}");
                assert!(u([0.5, 0.0, 0.0]) < 0.0);
                let k_down = design.gain(v, -s).unwrap();
                let u_down = -(k_down[1] * -0.01 + k_down[2] * -0.1);
                assert!(u_down < 0.0, "v={v} s={} k={k_down:?}", -s);
                // The symmetry dv -> -dv, u -> -u: k_v even, k_z and k_vz odd in s.
                assert!((k_down[0] - k[0]).abs() < 1e-9 * k[0].abs());
                assert!((k_down[1] + k[1]).abs() < 1e-9 * k[1].abs().max(1e-9));
                assert!((k_down[2] + k[2]).abs() < 1e-9 * k[2].abs().max(1e-9));
            }
        }
    }

    /// On the flat (s = 0) the body is not reachable from a_x: the gain must be speed-only,
    /// k_v = sqrt(q_v / r) (scalar LQR of an integrator: p = sqrt(q r), k = p / r).
    #[test]
    fn flat_road_gain_is_speed_only_scalar_lqr() {
        let design = LqrDesign::default();
        let k = design.gain(7.0, 0.0).unwrap();
        let expected = (design.weights.q_v / design.weights.r).sqrt();
        assert!((k[0] - expected).abs() < 1e-10 * expected, "{k:?}");
        assert!(k[1].abs() < 1e-10 && k[2].abs() < 1e-10, "{k:?}");
    }

    /// Simulation of the frozen-slope plant with the wheel lift as a state (l' = s v_x) on a
    /// rising face at 25 km/h: the LQR slows down and the body's vertical velocity energy is
    /// lower than at constant speed (u = 0). RK4 at 1 ms (error ~1e-12, far below the effect).
    #[test]
    fn lqr_reduces_vertical_response_on_rising_face() {
        let design = LqrDesign::default();
        let (w, zeta) = (design.model.natural_frequency, design.model.damping_ratio);
        let (v_ref, s) = (6.94, 0.44);
        let k = design.gain(v_ref, s).unwrap();
        let run = |controlled: bool| {
            // [v, lift, x_z, v_z]
            let f = |y: [f64; 4]| {
                let u = if controlled {
                    -(k[0] * (y[0] - v_ref) + k[1] * y[2] + k[2] * y[3])
                } else {
                    0.0
                };
                [
                    u,
                    s * y[0],
                    y[3],
                    -w * w * (y[2] - y[1]) - 2.0 * zeta * w * (y[3] - s * y[0]),
                ]
            };
            let mut y = [v_ref, 0.0, 0.0, 0.0];
            let h = 1e-3;
            let mut energy = 0.0;
            for _ in 0..300 {
                let add = |a: [f64; 4], b: [f64; 4], c: f64| {
                    [
                        a[0] + c * b[0],
                        a[1] + c * b[1],
                        a[2] + c * b[2],
                        a[3] + c * b[3],
                    ]
                };
                let k1 = f(y);
                let k2 = f(add(y, k1, h / 2.0));
                let k3 = f(add(y, k2, h / 2.0));
                let k4 = f(add(y, k3, h));
                for i in 0..4 {
                    y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
                energy += y[3] * y[3] * h;
            }
            (y[0], energy)
        };
        let (v_free, e_free) = run(false);
        let (v_lqr, e_lqr) = run(true);
        assert_eq!(v_free, v_ref);
        assert!(v_lqr < v_ref, "LQR should slow down: {v_lqr}");
        assert!(e_lqr < e_free, "vertical energy {e_lqr} vs {e_free}");
    }

    #[test]
    fn standstill_design_is_defined() {
        let design = LqrDesign::default();
        for s in [-0.8, -0.3, 0.0, 0.3, 0.8] {
            let k = design.gain(0.0, s).unwrap();
            assert!(k.iter().all(|v| v.is_finite()));
            assert!(routh_hurwitz_stable(&closed_loop(&design, 0.0, s)));
        }
    }

    /// The default model is the paper's front corner: hand computation from Table 1,
    /// omega_n = sqrt(39591.8 / 640.98) = 7.8592 rad/s, zeta = 4400 / (2 sqrt(39591.8 x 640.98))
    /// = 0.43671.
    #[test]
    fn default_model_is_paper_front_corner() {
        let m = CouplingModel::default();
        assert!((m.natural_frequency - 7.8592).abs() < 1e-4);
        assert!((m.damping_ratio - 0.43671).abs() < 1e-5);
        let corner = CouplingModel::from_corner(640.98037, 39591.837, 4400.0).unwrap();
        assert!((corner.natural_frequency - m.natural_frequency).abs() < 1e-6);
        // Threshold: 0.315 sqrt2 / 7.8592^2 = 7.21 mm.
        assert!((comfort_threshold(m.natural_frequency).unwrap() - 7.212e-3).abs() < 1e-6);
    }

    #[test]
    fn bryson_weights_and_validation() {
        let w = LqrWeights::bryson(2.0, 0.125, 0.5, 4.0).unwrap();
        assert_eq!(
            w,
            LqrWeights {
                q_v: 0.25,
                q_z: 64.0,
                q_vz: 4.0,
                r: 1.0 / 16.0
            }
        );
        assert!(LqrWeights::bryson(0.0, 0.1, 0.5, 4.0).is_err());
        assert!(LqrWeights::bryson(1.0, f64::NAN, 0.5, 4.0).is_err());
        let mut design = LqrDesign::default();
        design.weights.q_v = 0.0; // undetectable speed integrator: rejected up front
        assert!(matches!(
            design.gain(5.0, 0.1),
            Err(LqrError::InvalidParameter { name: "q_v", .. })
        ));
        let design = LqrDesign::default();
        assert!(design.gain(-1.0, 0.1).is_err());
        assert!(design.gain(5.0, f64::INFINITY).is_err());
        assert!(CouplingModel::new(7.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn threshold_rule() {
        assert!(threshold_active(0.01, 0.0072).unwrap());
        assert!(threshold_active(-0.01, 0.0072).unwrap());
        assert!(!threshold_active(0.005, 0.0072).unwrap());
        assert!(threshold_active(f64::NAN, 0.0072).is_err());
        assert!(threshold_active(0.01, -1.0).is_err());
        let design = LqrDesign::default();
        // Quiet body: no regulation even with a speed error.
        assert_eq!(design.command(7.0, [8.0, 0.001, 0.0], 0.3).unwrap(), 0.0);
        // Vibrating body on a rising face: decelerate.
        assert!(design.command(7.0, [7.0, 0.02, 0.1], 0.3).unwrap() < 0.0);
        // Amplitude estimate: exact for x_z = A cos(wt), v_z = -A w sin(wt).
        let m = design.model;
        let (amp, ph) = (0.013, 0.7_f64);
        let est = m
            .vibration_amplitude(amp * ph.cos(), -amp * m.natural_frequency * ph.sin())
            .unwrap();
        assert!((est - amp).abs() < 1e-15);
    }

    /// DESIGN.md section 3.3: R_b = 0.3633 m, and a wheel of radius 0.3495 m first touches the
    /// arc 86 mm before the bump's edge (X_c = 0.2 + 0.086 m); lift at the top is the height.
    #[test]
    fn bump_arc_geometry_matches_design_figures() {
        let bump = BumpArc::default();
        assert!((bump.arc_radius() - 0.36333).abs() < 1e-5);
        assert!((bump.contact_half_length() - 0.286).abs() < 5e-4);
        assert!((bump.lift(0.0).unwrap() - 0.06).abs() < 1e-15);
        // Continuous at first contact.
        let xc = bump.contact_half_length();
        assert!(bump.lift(-xc + 1e-12).unwrap().abs() < 1e-9);
        // Slope against a central difference (error ~ h^2 l''' ~ 1e-10).
        for x in [-0.25, -0.1, 0.0, 0.12, 0.28] {
            let h = 1e-6;
            let fd = (bump.lift(x + h).unwrap() - bump.lift(x - h).unwrap()) / (2.0 * h);
            assert!((bump.slope(x).unwrap() - fd).abs() < 1e-7, "x={x}");
        }
        assert!(bump.slope(-0.2).unwrap() > 0.0 && bump.slope(0.2).unwrap() < 0.0);
        // Mean slope over the whole bump is zero; over the rising half it is h / X_c.
        assert!(bump.mean_slope(-0.5, 0.5).unwrap().abs() < 1e-15);
        assert!((bump.mean_slope(-xc, 0.0).unwrap() - 0.06 / xc).abs() < 1e-12);
        assert!(BumpArc::new(0.3, 0.4, 0.35).is_err());
    }
}
