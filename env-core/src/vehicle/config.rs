//! The vehicle file: a TOML description of the vehicle, validated field by field.
//!
//! The built-in default is the paper's vehicle (`env-core/data/paper-vehicle.toml`), whose
//! comments give the reasoning behind every value the paper does not state. Geometry points are
//! given for the left side (y > 0) in the chassis frame at the design position; the right side is
//! mirrored. The chassis frame has its origin at the centre of the front axle, at wheel-centre
//! height, axes as ISO 8855 (x forward, y left, z up).

use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::driveline::DrivelineParams;
use crate::error::{CoreError, check_range};
use crate::tyre::TyreParams;
use crate::vehicle::damper::SemiActiveDamperConfig;

/// A point or vector in the chassis frame, m.
pub type Point = [f64; 3];

/// The whole vehicle file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// A short name for reports.
    pub name: String,
    /// Gravitational acceleration, m/s^2 (acts along -z).
    pub gravity_m_per_s2: f64,
    /// Total mass and centre of gravity (the paper's Table 1).
    pub mass: MassConfig,
    /// Chassis (sprung body) inertia and named points.
    pub chassis: ChassisConfig,
    /// Front double-wishbone suspension with torsion bars, per side.
    pub front: FrontConfig,
    /// Rear rigid axle on leaf springs.
    pub rear: RearConfig,
    /// Wheel bodies (rim and tyre), per wheel.
    pub wheel: WheelConfig,
    /// Tyre force model.
    pub tyre: TyreParams,
    /// Driveline and brakes.
    pub driveline: DrivelineParams,
    /// Aerodynamic drag.
    pub aero: AeroConfig,
}

/// Total mass and the position of the total-mass centre of gravity (Table 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassConfig {
    /// Total vehicle mass, kg (Table 1: 2519).
    pub total_kg: f64,
    /// Horizontal distance from the total-mass CG to the front axle, m (Table 1: 1.767).
    pub cg_to_front_axle_m: f64,
    /// Horizontal distance from the total-mass CG to the rear axle, m (Table 1: 2.333).
    pub cg_to_rear_axle_m: f64,
    /// Height of the total-mass CG above the ground at the design position, m (Table 1: 1.2).
    pub cg_height_m: f64,
}

/// The chassis (sprung body). Its mass is what remains of the total after the unsprung parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChassisConfig {
    /// Principal moments of inertia about the chassis CG (roll, pitch, yaw), kg m^2.
    pub inertia_kg_m2: [f64; 3],
    /// Driver seat point (chassis frame), where a second vertical acceleration is measured, m.
    pub driver_seat_m: Point,
}

/// Front double wishbone (left side; the right is mirrored).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrontConfig {
    /// Track width (wheel centre to wheel centre), m.
    pub track_m: f64,
    /// Torsion-bar stiffness on the lower-arm pivot, N m/rad (the paper's k_f, 4901).
    pub torsion_bar_stiffness_n_m_per_rad: f64,
    /// Damper coefficient per side, N s/m (the paper's c_f, 4400).
    pub damper_n_s_per_m: f64,
    /// Lower control arm mass, kg.
    pub lower_arm_mass_kg: f64,
    /// Knuckle (upright, hub, brake) mass including the lumped upper arm, kg.
    pub knuckle_mass_kg: f64,
    /// Lower-arm pivot axis point on the chassis, m (the axis is along x).
    pub lower_arm_pivot_m: Point,
    /// Lower ball joint (lower arm to knuckle), m.
    pub lower_ball_joint_m: Point,
    /// Front chassis pivot of the upper arm, m.
    pub upper_arm_front_pivot_m: Point,
    /// Rear chassis pivot of the upper arm, m.
    pub upper_arm_rear_pivot_m: Point,
    /// Upper ball joint (upper arm to knuckle), m.
    pub upper_ball_joint_m: Point,
    /// Inner tie-rod joint on the steering rack, m.
    pub tie_rod_inner_m: Point,
    /// Outer tie-rod joint on the knuckle's steering arm, m.
    pub tie_rod_outer_m: Point,
    /// Damper top mount on the chassis, m.
    pub damper_upper_m: Point,
    /// Damper bottom mount on the lower arm, m.
    pub damper_lower_m: Point,
    /// Steering rack mass, kg.
    pub steering_rack_mass_kg: f64,
    /// Front anti-roll bar: torsional stiffness of the bar between the two lower arms, N m per
    /// rad of twist, the twist being the difference of the two arms' wheel-up rotations (the
    /// bar's levers on the lower arms, so it acts with the arms' own motion ratio, like the
    /// torsion bars). 0 (the default): no bar. It adds nothing in heave and pitch, and
    /// 2 x this to the front roll stiffness at the arm pivots.
    #[serde(default)]
    pub anti_roll_bar_n_m_per_rad: f64,
    /// Stiffness holding the steering rack straight (steering wheel held), N/m.
    pub steering_rack_stiffness_n_per_m: f64,
    /// Damping of the steering rack, N s/m.
    pub steering_rack_damping_n_s_per_m: f64,
    /// Continuously variable dampers of this axle (`[front.semi_active_damper]`): the range and
    /// lag a damping command acts within (see `crate::vehicle::damper`). Absent: the dampers
    /// cannot be commanded. Passive runs always use `damper_n_s_per_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub semi_active_damper: Option<SemiActiveDamperConfig>,
}

/// Rear rigid axle on leaf springs: vertical, roll and wind-up freedoms relative to the chassis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RearConfig {
    /// Track width, m.
    pub track_m: f64,
    /// Vertical rate of one leaf spring, N/m.
    pub leaf_spring_rate_n_per_m: f64,
    /// Lateral distance between the two leaf springs, m (sets the roll stiffness).
    pub leaf_spring_track_m: f64,
    /// Wind-up (axle rotation about y) stiffness of the spring pack, N m/rad.
    pub wind_up_stiffness_n_m_per_rad: f64,
    /// Wind-up damping (interleaf friction, linearised), N m s/rad.
    pub wind_up_damping_n_m_s_per_rad: f64,
    /// Damper coefficient per side, N s/m (the paper's c_r, 7400).
    pub damper_n_s_per_m: f64,
    /// Damper top mount on the chassis (relative to the rear axle centre), m.
    pub damper_upper_m: Point,
    /// Damper bottom mount on the axle (relative to the rear axle centre), m.
    pub damper_lower_m: Point,
    /// Axle mass without the wheels, kg (Table 1: axle with wheels 188.53).
    pub axle_mass_kg: f64,
    /// Axle principal inertia about its CG, kg m^2.
    pub axle_inertia_kg_m2: [f64; 3],
    /// Rear anti-roll bar: roll stiffness it adds between the axle and the chassis, N m per
    /// rad of axle roll relative to the chassis (the leaf springs give
    /// leaf_spring_rate x leaf_spring_track^2 / 2, 21 kN m/rad for the paper's vehicle).
    /// 0 (the default): no bar.
    #[serde(default)]
    pub anti_roll_bar_n_m_per_rad: f64,
    /// Continuously variable dampers of this axle (`[rear.semi_active_damper]`): the range and
    /// lag a damping command acts within (see `crate::vehicle::damper`). Absent: the dampers
    /// cannot be commanded. Passive runs always use `damper_n_s_per_m`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub semi_active_damper: Option<SemiActiveDamperConfig>,
}

/// A wheel (rim and tyre) body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelConfig {
    /// Front wheel mass, kg.
    pub front_mass_kg: f64,
    /// Rear wheel mass, kg.
    pub rear_mass_kg: f64,
    /// Spin inertia about the wheel axis, kg m^2.
    pub spin_inertia_kg_m2: f64,
    /// Inertia about a diameter, kg m^2.
    pub diametral_inertia_kg_m2: f64,
}

/// Aerodynamic drag, applied at the chassis CG height.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AeroConfig {
    /// Drag area C_d A, m^2.
    pub drag_area_m2: f64,
    /// Air density, kg/m^3.
    pub air_density_kg_per_m3: f64,
}

const PAPER_VEHICLE: &str = include_str!("../../data/paper-vehicle.toml");
const REALISTIC_TYRE_VEHICLE: &str = include_str!("../../data/paper-vehicle-realistic-tyre.toml");

/// The names of the built-in vehicles, for `--vehicle NAME` in the CLI and the env settings.
pub const BUILTIN_VEHICLES: [&str; 2] = ["paper", "paper-realistic-tyre"];

impl VehicleConfig {
    /// The paper's vehicle with the paper's near-rigid tyre (the default of every study).
    pub fn paper_default() -> Self {
        static CACHE: OnceLock<VehicleConfig> = OnceLock::new();
        CACHE
            .get_or_init(|| {
                Self::from_toml_str(PAPER_VEHICLE).expect("built-in vehicle file is valid")
            })
            .clone()
    }

    /// The paper's vehicle on a realistic passenger-car-like tyre (250 kN/m).
    pub fn paper_realistic_tyre() -> Self {
        Self::from_toml_str(REALISTIC_TYRE_VEHICLE).expect("built-in vehicle file is valid")
    }

    /// A built-in vehicle by name (see [`BUILTIN_VEHICLES`]).
    pub fn builtin(name: &str) -> Result<Self, CoreError> {
        match name {
            "paper" => Ok(Self::paper_default()),
            "paper-realistic-tyre" => Ok(Self::paper_realistic_tyre()),
            other => Err(CoreError::invalid(
                "vehicle",
                other,
                BUILTIN_VEHICLES.join(", "),
            )),
        }
    }

    /// Parses and validates a vehicle file. Unknown fields are errors.
    pub fn from_toml_str(s: &str) -> Result<Self, CoreError> {
        let cfg: VehicleConfig = toml::from_str(s).map_err(|e| CoreError::Parse {
            what: "vehicle file".into(),
            message: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The vehicle as TOML text (round-trips through [`VehicleConfig::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Sets one numeric field by its dotted path (e.g. `front.damper_n_s_per_m`, or
    /// `chassis.inertia_kg_m2.1` for an array element), then validates the whole vehicle.
    /// On error the vehicle is left unchanged.
    pub fn set(&mut self, path: &str, value: f64) -> Result<(), CoreError> {
        let mut root = toml::Value::try_from(&*self)
            .map_err(|e| CoreError::Model(format!("vehicle serialisation: {e}")))?;
        let unknown = || CoreError::invalid(path, value, "a numeric field of the vehicle file");
        let mut node = &mut root;
        for key in path.split('.') {
            node = match node {
                toml::Value::Table(t) => t.get_mut(key).ok_or_else(unknown)?,
                toml::Value::Array(a) => {
                    let i: usize = key.parse().map_err(|_| unknown())?;
                    a.get_mut(i).ok_or_else(unknown)?
                }
                _ => return Err(unknown()),
            };
        }
        match node {
            toml::Value::Float(f) => *f = value,
            toml::Value::Integer(_) => *node = toml::Value::Float(value),
            _ => return Err(unknown()),
        }
        let updated: VehicleConfig = root
            .try_into()
            .map_err(|e: toml::de::Error| CoreError::invalid(path, value, e.to_string()))?;
        updated.validate()?;
        *self = updated;
        Ok(())
    }

    /// Mass of the chassis (sprung body): total minus wheels, front corners, rear axle, rack; kg.
    pub fn chassis_mass_kg(&self) -> f64 {
        self.mass.total_kg
            - 2.0 * self.front_corner_unsprung_kg()
            - self.rear_axle_with_wheels_kg()
            - self.front.steering_rack_mass_kg
    }

    /// Centre of gravity of the chassis (sprung body) in the chassis frame at the design
    /// position, m: the total-mass CG (Table 1) less the unsprung parts, which sit at their axles
    /// at wheel-centre height (the front corners at the frame origin, so they drop out of the
    /// moments; the rack at its inner tie-rod point). Its y is 0 (the vehicle is symmetric).
    pub fn chassis_cg_m(&self) -> Point {
        let m_ch = self.chassis_mass_kg();
        let m_ra = self.rear_axle_with_wheels_kg();
        let m_rack = self.front.steering_rack_mass_kg;
        let rack = self.front.tie_rod_inner_m;
        let x_cg_total = -self.mass.cg_to_front_axle_m;
        let z_cg_total = self.mass.cg_height_m - self.tyre.radius_m;
        [
            (self.mass.total_kg * x_cg_total - m_ra * (-self.wheelbase_m()) - m_rack * rack[0])
                / m_ch,
            0.0,
            (self.mass.total_kg * z_cg_total - m_rack * rack[2]) / m_ch,
        ]
    }

    /// Unsprung mass of one front corner (lower arm, knuckle, wheel), kg (Table 1: 38.78).
    pub fn front_corner_unsprung_kg(&self) -> f64 {
        self.front.lower_arm_mass_kg + self.front.knuckle_mass_kg + self.wheel.front_mass_kg
    }

    /// Rear axle with its wheels, kg (Table 1: 188.53).
    pub fn rear_axle_with_wheels_kg(&self) -> f64 {
        self.rear.axle_mass_kg + 2.0 * self.wheel.rear_mass_kg
    }

    /// Wheelbase, m (Table 1: 4.1).
    pub fn wheelbase_m(&self) -> f64 {
        self.mass.cg_to_front_axle_m + self.mass.cg_to_rear_axle_m
    }

    /// Checks every field; the error names the field and its allowed range.
    pub fn validate(&self) -> Result<(), CoreError> {
        let r = |f: &str, v: f64, lo: f64, hi: f64| check_range(f, v, lo, hi).map(|_| ());
        let p = |f: &str, v: &Point| -> Result<(), CoreError> {
            for (i, c) in v.iter().enumerate() {
                check_range(&format!("{f}.{i}"), *c, -10.0, 10.0)?;
            }
            Ok(())
        };
        r("gravity_m_per_s2", self.gravity_m_per_s2, 0.0, 100.0)?;
        let m = &self.mass;
        r("mass.total_kg", m.total_kg, 100.0, 50_000.0)?;
        r("mass.cg_to_front_axle_m", m.cg_to_front_axle_m, 0.1, 10.0)?;
        r("mass.cg_to_rear_axle_m", m.cg_to_rear_axle_m, 0.1, 10.0)?;
        r("mass.cg_height_m", m.cg_height_m, 0.2, 5.0)?;
        for (i, v) in self.chassis.inertia_kg_m2.iter().enumerate() {
            r(&format!("chassis.inertia_kg_m2.{i}"), *v, 1.0, 1.0e6)?;
        }
        p("chassis.driver_seat_m", &self.chassis.driver_seat_m)?;
        let f = &self.front;
        r("front.track_m", f.track_m, 0.5, 4.0)?;
        r(
            "front.torsion_bar_stiffness_n_m_per_rad",
            f.torsion_bar_stiffness_n_m_per_rad,
            100.0,
            1.0e6,
        )?;
        r("front.damper_n_s_per_m", f.damper_n_s_per_m, 0.0, 1.0e5)?;
        r("front.lower_arm_mass_kg", f.lower_arm_mass_kg, 0.1, 500.0)?;
        r("front.knuckle_mass_kg", f.knuckle_mass_kg, 0.1, 500.0)?;
        for (name, pt) in [
            ("front.lower_arm_pivot_m", &f.lower_arm_pivot_m),
            ("front.lower_ball_joint_m", &f.lower_ball_joint_m),
            ("front.upper_arm_front_pivot_m", &f.upper_arm_front_pivot_m),
            ("front.upper_arm_rear_pivot_m", &f.upper_arm_rear_pivot_m),
            ("front.upper_ball_joint_m", &f.upper_ball_joint_m),
            ("front.tie_rod_inner_m", &f.tie_rod_inner_m),
            ("front.tie_rod_outer_m", &f.tie_rod_outer_m),
            ("front.damper_upper_m", &f.damper_upper_m),
            ("front.damper_lower_m", &f.damper_lower_m),
        ] {
            p(name, pt)?;
        }
        r(
            "front.steering_rack_mass_kg",
            f.steering_rack_mass_kg,
            0.1,
            100.0,
        )?;
        r(
            "front.steering_rack_stiffness_n_per_m",
            f.steering_rack_stiffness_n_per_m,
            1.0e3,
            1.0e8,
        )?;
        r(
            "front.steering_rack_damping_n_s_per_m",
            f.steering_rack_damping_n_s_per_m,
            0.0,
            1.0e6,
        )?;
        let rr = &self.rear;
        r("rear.track_m", rr.track_m, 0.5, 4.0)?;
        r(
            "rear.leaf_spring_rate_n_per_m",
            rr.leaf_spring_rate_n_per_m,
            100.0,
            1.0e7,
        )?;
        r("rear.leaf_spring_track_m", rr.leaf_spring_track_m, 0.1, 4.0)?;
        r(
            "front.anti_roll_bar_n_m_per_rad",
            f.anti_roll_bar_n_m_per_rad,
            0.0,
            1.0e6,
        )?;
        r(
            "rear.anti_roll_bar_n_m_per_rad",
            rr.anti_roll_bar_n_m_per_rad,
            0.0,
            1.0e6,
        )?;
        r(
            "rear.wind_up_stiffness_n_m_per_rad",
            rr.wind_up_stiffness_n_m_per_rad,
            100.0,
            1.0e8,
        )?;
        r(
            "rear.wind_up_damping_n_m_s_per_rad",
            rr.wind_up_damping_n_m_s_per_rad,
            0.0,
            1.0e6,
        )?;
        r("rear.damper_n_s_per_m", rr.damper_n_s_per_m, 0.0, 1.0e5)?;
        p("rear.damper_upper_m", &rr.damper_upper_m)?;
        p("rear.damper_lower_m", &rr.damper_lower_m)?;
        r("rear.axle_mass_kg", rr.axle_mass_kg, 1.0, 5000.0)?;
        for (i, v) in rr.axle_inertia_kg_m2.iter().enumerate() {
            r(&format!("rear.axle_inertia_kg_m2.{i}"), *v, 0.01, 1.0e5)?;
        }
        let w = &self.wheel;
        r("wheel.front_mass_kg", w.front_mass_kg, 1.0, 1000.0)?;
        r("wheel.rear_mass_kg", w.rear_mass_kg, 1.0, 1000.0)?;
        r(
            "wheel.spin_inertia_kg_m2",
            w.spin_inertia_kg_m2,
            0.01,
            1000.0,
        )?;
        r(
            "wheel.diametral_inertia_kg_m2",
            w.diametral_inertia_kg_m2,
            0.01,
            1000.0,
        )?;
        r("aero.drag_area_m2", self.aero.drag_area_m2, 0.0, 50.0)?;
        r(
            "aero.air_density_kg_per_m3",
            self.aero.air_density_kg_per_m3,
            0.0,
            5.0,
        )?;
        if let Some(d) = &f.semi_active_damper {
            d.validate("front.semi_active_damper")?;
        }
        if let Some(d) = &rr.semi_active_damper {
            d.validate("rear.semi_active_damper")?;
        }
        self.tyre.validate("tyre")?;
        self.driveline.validate("driveline")?;
        if self.chassis_mass_kg() < 0.2 * self.mass.total_kg {
            return Err(CoreError::invalid(
                "mass.total_kg",
                self.mass.total_kg,
                "larger than the unsprung parts by a sprung mass of at least 20% of the total",
            ));
        }
        if f.lower_ball_joint_m[1] <= f.lower_arm_pivot_m[1] {
            return Err(CoreError::invalid(
                "front.lower_ball_joint_m.1",
                f.lower_ball_joint_m[1],
                "outboard of the lower-arm pivot (greater y)",
            ));
        }
        Ok(())
    }
}
