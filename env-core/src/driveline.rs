//! The driveline: a commanded longitudinal acceleration becomes four wheel torques.
//!
//! Model: the total wheel torque that gives acceleration a on flat road is
//! T = T_cruise + r m_eff a, with m_eff = m + 4 I_w / r^2 (the wheels' spin inertia adds to
//! the mass) and T_cruise the torque that holds the initial speed against rolling resistance
//! and drag (computed by the vehicle). T > 0 is drive torque, split equally over the driven
//! wheels (an open differential) and clipped per wheel; T < 0 is braking, split front/rear by
//! `brake_front_fraction`, each brake torque opposing its wheel's rotation through
//! tanh(omega / 0.5 rad/s) so that a brake never drives a wheel backwards at standstill, and
//! clipped per wheel. The engine, gearbox and brake hydraulics have no dynamics here: the
//! torque follows the command within the step (the paper updates it every 100 ms).

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, check_range};

/// Spin-rate scale of the brake-torque sign regularisation tanh(omega / 0.5 rad/s) (rad/s).
/// At 1 km/h a 0.35 m wheel spins at 0.8 rad/s: full brake torque down to walking pace.
pub const BRAKE_SPIN_SCALE_RAD_PER_S: f64 = 0.5;

/// Which wheels the engine drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DrivenAxle {
    /// Front-wheel drive (FL, FR).
    Front,
    /// Rear-wheel drive (RL, RR): the paper's light truck with a leaf-spring rear axle.
    Rear,
    /// Four-wheel drive, torque split equally over the four wheels.
    All,
}

impl DrivenAxle {
    /// Whether wheel `i` (FL, FR, RL, RR) is driven.
    fn drives(self, i: usize) -> bool {
        match self {
            DrivenAxle::Front => i < 2,
            DrivenAxle::Rear => i >= 2,
            DrivenAxle::All => true,
        }
    }

    /// Number of driven wheels.
    fn count(self) -> usize {
        match self {
            DrivenAxle::Front | DrivenAxle::Rear => 2,
            DrivenAxle::All => 4,
        }
    }
}

/// Driveline parameters (a `[driveline]` table of a vehicle file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DrivelineParams {
    /// Driven axle: `front`, `rear` or `all`.
    pub driven_axle: DrivenAxle,
    /// Fraction of the brake torque on the front axle, in [0, 1].
    pub brake_front_fraction: f64,
    /// Largest drive torque per driven wheel (N m).
    pub max_drive_torque_n_m: f64,
    /// Largest brake torque per wheel (N m).
    pub max_brake_torque_n_m: f64,
}

impl DrivelineParams {
    /// The paper's vehicle, a rear-driven light truck: brake_front_fraction 0.65; 1500 N m per
    /// rear wheel (about 3.3 m/s^2 for 2519 kg, near the rear wheels' traction limit of
    /// 0.9 x 5.3 kN x 0.35 m = 1.7 kN m, and a ~110 kW engine's pull at 45 km/h); 3000 N m per
    /// wheel of brake (the front brakes alone reach about 10 m/s^2, past the friction limit).
    pub fn paper_default() -> Self {
        DrivelineParams {
            driven_axle: DrivenAxle::Rear,
            brake_front_fraction: 0.65,
            max_drive_torque_n_m: 1500.0,
            max_brake_torque_n_m: 3000.0,
        }
    }

    /// Checks every field; errors name it as `{prefix}.{field}` (e.g. prefix `driveline`).
    pub fn validate(&self, prefix: &str) -> Result<(), CoreError> {
        let f = |name: &str| format!("{prefix}.{name}");
        check_range(
            &f("brake_front_fraction"),
            self.brake_front_fraction,
            0.0,
            1.0,
        )?;
        check_range(
            &f("max_drive_torque_n_m"),
            self.max_drive_torque_n_m,
            1.0,
            1.0e5,
        )?;
        check_range(
            &f("max_brake_torque_n_m"),
            self.max_brake_torque_n_m,
            1.0,
            1.0e5,
        )?;
        Ok(())
    }
}

impl Default for DrivelineParams {
    /// [`DrivelineParams::paper_default`].
    fn default() -> Self {
        Self::paper_default()
    }
}

/// A driveline bound to a vehicle's mass, wheel radius and cruise torque.
#[derive(Debug, Clone, PartialEq)]
pub struct Driveline {
    params: DrivelineParams,
    effective_mass_kg: f64,
    wheel_radius_m: f64,
    cruise_torque_n_m: f64,
}

impl Driveline {
    /// Builds a driveline. `total_mass_kg` (kg) is the whole vehicle's, `wheel_radius_m` (m) the
    /// rolling radius, `wheel_spin_inertia_kg_m2` (kg m^2) one wheel's spin inertia, and
    /// `cruise_torque_n_m` (N m) the total wheel torque that holds the initial speed on flat
    /// road. Errors name the field; the cruise torque must be within the driven wheels' limit.
    pub fn new(
        params: DrivelineParams,
        total_mass_kg: f64,
        wheel_radius_m: f64,
        wheel_spin_inertia_kg_m2: f64,
        cruise_torque_n_m: f64,
    ) -> Result<Self, CoreError> {
        params.validate("driveline")?;
        check_range("total_mass_kg", total_mass_kg, 1.0, 1.0e6)?;
        check_range("wheel_radius_m", wheel_radius_m, 0.05, 2.0)?;
        check_range(
            "wheel_spin_inertia_kg_m2",
            wheel_spin_inertia_kg_m2,
            0.0,
            1.0e3,
        )?;
        let max_total = params.max_drive_torque_n_m * params.driven_axle.count() as f64;
        check_range("cruise_torque_n_m", cruise_torque_n_m, 0.0, max_total)?;
        let effective_mass_kg =
            total_mass_kg + 4.0 * wheel_spin_inertia_kg_m2 / (wheel_radius_m * wheel_radius_m);
        Ok(Driveline {
            params,
            effective_mass_kg,
            wheel_radius_m,
            cruise_torque_n_m,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &DrivelineParams {
        &self.params
    }

    /// m_eff = m + 4 I_w / r^2 (kg).
    pub fn effective_mass_kg(&self) -> f64 {
        self.effective_mass_kg
    }

    /// The cruise torque T_cruise (N m, total over the wheels).
    pub fn cruise_torque_n_m(&self) -> f64 {
        self.cruise_torque_n_m
    }

    /// Total wheel torque before the split and clipping, T = T_cruise + r m_eff a (N m), for a
    /// commanded acceleration `a_cmd_m_per_s2` (m/s^2).
    pub fn total_torque(&self, a_cmd_m_per_s2: f64) -> f64 {
        self.cruise_torque_n_m + self.wheel_radius_m * self.effective_mass_kg * a_cmd_m_per_s2
    }

    /// Wheel torques (N m) about each wheel's spin axis, positive driving forward, in the order
    /// FL, FR, RL, RR, for a commanded acceleration `a_cmd_m_per_s2` (m/s^2) and the wheels'
    /// spin rates `wheel_spin_rates` (rad/s, positive rolling forward; used by the brakes).
    /// Unclipped, the torques sum to [`Driveline::total_torque`]. No allocation. A non-finite
    /// command gives NaN torques (never a clipped plausible value); the environment rejects
    /// non-finite actions before this.
    pub fn wheel_torques(&self, a_cmd_m_per_s2: f64, wheel_spin_rates: [f64; 4]) -> [f64; 4] {
        if !a_cmd_m_per_s2.is_finite() {
            return [f64::NAN; 4];
        }
        let p = &self.params;
        let total = self.total_torque(a_cmd_m_per_s2);
        let mut torques = [0.0; 4];
        if total >= 0.0 {
            let each = (total / p.driven_axle.count() as f64).min(p.max_drive_torque_n_m);
            for (i, t) in torques.iter_mut().enumerate() {
                if p.driven_axle.drives(i) {
                    *t = each;
                }
            }
        } else {
            let brake = -total;
            let front = (0.5 * brake * p.brake_front_fraction).min(p.max_brake_torque_n_m);
            let rear = (0.5 * brake * (1.0 - p.brake_front_fraction)).min(p.max_brake_torque_n_m);
            for (i, t) in torques.iter_mut().enumerate() {
                let magnitude = if i < 2 { front } else { rear };
                // Opposes the rotation; fades to zero at standstill instead of reversing.
                *t = -magnitude * (wheel_spin_rates[i] / BRAKE_SPIN_SCALE_RAD_PER_S).tanh();
            }
        }
        torques
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const M: f64 = 2519.0;
    const R: f64 = 0.3495;
    const IW: f64 = 1.2;
    const CRUISE: f64 = 120.0;

    fn driveline(axle: DrivenAxle) -> Driveline {
        let params = DrivelineParams {
            driven_axle: axle,
            ..DrivelineParams::paper_default()
        };
        Driveline::new(params, M, R, IW, CRUISE).unwrap()
    }

    fn rolling(v: f64) -> [f64; 4] {
        [v / R; 4]
    }

    #[test]
    fn torques_sum_to_the_commanded_total() {
        // Independent: F = m a plus the wheels' spin-up torque 4 I_w (a / r), at lever arm r.
        let d = driveline(DrivenAxle::Rear);
        for a in [-3.0, -1.0, -0.2, 0.5, 1.5] {
            let expected = CRUISE + R * M * a + 4.0 * IW * a / R;
            let sum: f64 = d.wheel_torques(a, rolling(10.0)).iter().sum();
            // tanh(57) = 1 in f64; the rest is rounding.
            assert!((sum - expected).abs() < 1e-9 * expected.abs(), "{a}: {sum}");
        }
        let t = d.wheel_torques(1.0, rolling(10.0));
        assert_eq!((t[0], t[1]), (0.0, 0.0));
        assert_eq!(t[2], t[3]);
        let t = d.wheel_torques(-2.0, rolling(10.0));
        assert!((t[0] / t[2] - 0.65 / 0.35).abs() < 1e-12);
    }

    #[test]
    fn zero_command_gives_the_cruise_torque() {
        for axle in [DrivenAxle::Front, DrivenAxle::Rear, DrivenAxle::All] {
            let t = driveline(axle).wheel_torques(0.0, rolling(6.94));
            assert_eq!(t.iter().sum::<f64>(), CRUISE);
        }
        let t = driveline(DrivenAxle::Front).wheel_torques(0.0, rolling(6.94));
        assert_eq!(t, [60.0, 60.0, 0.0, 0.0]);
    }

    #[test]
    fn brakes_never_spin_a_wheel_backwards() {
        let d = driveline(DrivenAxle::Rear);
        assert_eq!(d.wheel_torques(-5.0, [0.0; 4]), [0.0; 4]);
        for w in [-3.0, -0.1, -1e-6, 0.0, 1e-6, 0.1, 3.0] {
            for t in d.wheel_torques(-5.0, [w; 4]) {
                // A brake only dissipates: torque and spin never have the same sign.
                assert!(t * w <= 0.0, "omega {w}: torque {t}");
            }
        }
    }

    #[test]
    fn torques_are_clipped_per_wheel() {
        let d = driveline(DrivenAxle::Rear);
        assert_eq!(
            d.wheel_torques(50.0, rolling(10.0)),
            [0.0, 0.0, 1500.0, 1500.0]
        );
        let t = d.wheel_torques(-50.0, rolling(10.0));
        assert_eq!((t[0], t[1]), (-3000.0, -3000.0));
        // Rear share 0.35 of 50 m_eff r / 2 = 7.7 kN m: clipped too.
        assert_eq!((t[2], t[3]), (-3000.0, -3000.0));
    }

    #[test]
    fn bad_settings_name_the_field() {
        let p = DrivelineParams::paper_default();
        let field = |r: Result<Driveline, CoreError>| match r {
            Err(CoreError::InvalidValue { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let mut bad = p.clone();
        bad.brake_front_fraction = 1.2;
        assert_eq!(
            field(Driveline::new(bad, M, R, IW, CRUISE)),
            "driveline.brake_front_fraction"
        );
        assert_eq!(
            field(Driveline::new(p.clone(), f64::NAN, R, IW, CRUISE)),
            "total_mass_kg"
        );
        assert_eq!(
            field(Driveline::new(p.clone(), M, R, IW, 5000.0)),
            "cruise_torque_n_m"
        );
        let text = "driven_axle = \"middle\"\nbrake_front_fraction = 0.6\n\
                    max_drive_torque_n_m = 1.0\nmax_brake_torque_n_m = 1.0\n";
        assert!(toml::from_str::<DrivelineParams>(text).is_err());
        let text = text.replace("middle", "rear");
        assert!(toml::from_str::<DrivelineParams>(&text).is_ok());
    }

    #[test]
    fn non_finite_command_gives_nan_not_a_clipped_torque() {
        let d = driveline(DrivenAxle::Rear);
        for a in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(d.wheel_torques(a, rolling(10.0)).iter().all(|x| x.is_nan()));
        }
    }
}
