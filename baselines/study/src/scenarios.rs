//! Operating scenarios of the robust study: what the suspension designer does not control.
//!
//! A [`Scenario`] is one payload on the cargo bed, one speed, one bump height and one tyre
//! stiffness. A [`ScenarioSpace`] gives each a uniform range; [`ScenarioSpace::sample`] draws a
//! seeded Latin hypercube of them, and the robust study evaluates every design point on the
//! same list (common random numbers: design points differ only by their design).
//!
//! Every scenario goes through existing vehicle-file fields (dotted paths of
//! [`VehicleConfig::set`]), so no new field is needed:
//! - the payload moves `mass.total_kg`, the total-mass CG (`mass.cg_to_front_axle_m`,
//!   `mass.cg_to_rear_axle_m`, `mass.cg_height_m`) and the chassis inertia
//!   (`chassis.inertia_kg_m2`): the load is a uniform box fixed to the chassis at the
//!   [`CargoBed`]'s position;
//! - the tyre stiffness scales `tyre.radial_stiffness_n_per_m`;
//! - the bump height sets the height of every bump of the road's `[series]` and `[[bump]]`
//!   entries (`[[obstacle]]` humps are left as they are);
//! - the speed is the run's initial (and, with the constant-speed driver, constant) speed.
//!
//! The vehicle's static equilibrium is solved when it is assembled, with the spring preloads
//! found so that the design position stays the static ride position: the payload changes the
//! sprung mass, its CG and inertia, and the axle loads, not the ride height (as a
//! self-levelling or re-shimmed truck would). The spring rates are unchanged, so the ride
//! frequencies drop with the load.

use serde::{Deserialize, Serialize};

use ridegym_core::road::RoadConfig;
use ridegym_core::vehicle::VehicleConfig;
use ridegym_optim::doe::{Factor, random_lhs};

use super::StudyError;

/// Where the payload sits: a uniform box on the cargo bed, fixed to the chassis.
///
/// The default is a light truck's bed: the cab sits over the front axle and the bed runs
/// from 1.7 m to 4.5 m behind the front axle (the rear axle is 4.1 m behind it), its floor
/// 0.85 m above the ground. A 2.8 m x 1.8 m x 0.4 m load covering the floor has its centre
/// 3.1 m behind the front axle (1.0 m ahead of the rear axle) and 1.05 m above the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CargoBed {
    /// Horizontal distance from the front axle back to the load's centre, m.
    pub load_centre_behind_front_axle_m: f64,
    /// Height of the load's centre above the ground at the design position, m.
    pub load_centre_height_m: f64,
    /// The load's length (along x), width (y) and height (z), m: its own inertia is that of a
    /// uniform box of these sides.
    pub load_size_m: [f64; 3],
}

impl Default for CargoBed {
    fn default() -> Self {
        Self {
            load_centre_behind_front_axle_m: 3.1,
            load_centre_height_m: 1.05,
            load_size_m: [2.8, 1.8, 0.4],
        }
    }
}

impl CargoBed {
    /// Checks the position and size; errors name `{name}.<field>`.
    pub fn validate(&self, name: &str) -> Result<(), StudyError> {
        let check = |field: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(StudyError::invalid(
                    &format!("{name}.{field}"),
                    v,
                    &format!("finite, in [{lo}, {hi}]"),
                ))
            }
        };
        check(
            "load_centre_behind_front_axle_m",
            self.load_centre_behind_front_axle_m,
            -5.0,
            10.0,
        )?;
        check("load_centre_height_m", self.load_centre_height_m, 0.0, 5.0)?;
        for (i, &s) in self.load_size_m.iter().enumerate() {
            check(&format!("load_size_m.{i}"), s, 0.0, 10.0)?;
        }
        Ok(())
    }

    /// `vehicle` carrying `payload_kg` on this bed: the total mass, the total-mass CG and the
    /// chassis inertia about the new chassis CG (parallel-axis theorem on the chassis and the
    /// load, plus the load's own box inertia; the products of inertia the shift creates are
    /// dropped, as the vehicle file holds principal moments only). A payload of 0 returns the
    /// vehicle unchanged, bit for bit.
    pub fn load(
        &self,
        vehicle: &VehicleConfig,
        payload_kg: f64,
    ) -> Result<VehicleConfig, StudyError> {
        if payload_kg == 0.0 {
            return Ok(vehicle.clone());
        }
        if !(payload_kg.is_finite() && payload_kg > 0.0) {
            return Err(StudyError::invalid(
                "payload_kg",
                payload_kg,
                "finite, >= 0",
            ));
        }
        let m = &vehicle.mass;
        let m_total = m.total_kg + payload_kg;
        let wheelbase = vehicle.wheelbase_m();
        let a = (m.total_kg * m.cg_to_front_axle_m
            + payload_kg * self.load_centre_behind_front_axle_m)
            / m_total;
        let h = (m.total_kg * m.cg_height_m + payload_kg * self.load_centre_height_m) / m_total;
        // Chassis inertia about the combined (chassis + load) CG: the chassis' own about its CG,
        // the load's own box inertia, and the reduced mass times the squared CG separation
        // perpendicular to each axis.
        let c = vehicle.chassis_cg_m();
        let m_ch = vehicle.chassis_mass_kg();
        let load = [
            -self.load_centre_behind_front_axle_m,
            0.0,
            self.load_centre_height_m - vehicle.tyre.radius_m,
        ];
        let d = [load[0] - c[0], load[1] - c[1], load[2] - c[2]];
        let reduced = m_ch * payload_kg / (m_ch + payload_kg);
        let [l, w, t] = self.load_size_m;
        let own = [
            payload_kg * (w * w + t * t) / 12.0,
            payload_kg * (l * l + t * t) / 12.0,
            payload_kg * (l * l + w * w) / 12.0,
        ];
        let perp = [
            d[1] * d[1] + d[2] * d[2],
            d[0] * d[0] + d[2] * d[2],
            d[0] * d[0] + d[1] * d[1],
        ];
        let inertia = vehicle.chassis.inertia_kg_m2;
        // Set directly and validate once: the fields belong together (mass and CG).
        let mut loaded = vehicle.clone();
        loaded.mass.total_kg = m_total;
        loaded.mass.cg_to_front_axle_m = a;
        loaded.mass.cg_to_rear_axle_m = wheelbase - a;
        loaded.mass.cg_height_m = h;
        for k in 0..3 {
            loaded.chassis.inertia_kg_m2[k] = inertia[k] + own[k] + reduced * perp[k];
        }
        loaded.validate().map_err(|e| {
            StudyError::invalid(
                "payload_kg",
                payload_kg,
                &format!("a load the vehicle accepts ({e})"),
            )
        })?;
        Ok(loaded)
    }
}

/// A closed range `[min, max]` of one uncertain quantity, sampled uniformly; `min == max`
/// fixes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Interval {
    /// Lower end.
    pub min: f64,
    /// Upper end.
    pub max: f64,
}

impl Interval {
    /// `[min, max]`.
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }
    /// The single point `v`.
    pub const fn point(v: f64) -> Self {
        Self { min: v, max: v }
    }
    /// Checks `lo <= min <= max <= hi`; errors name `{name}.min` or `{name}.max`.
    fn validate(&self, name: &str, lo: f64, hi: f64) -> Result<(), StudyError> {
        let allowed = format!("finite, in [{lo}, {hi}]");
        for (field, v) in [("min", self.min), ("max", self.max)] {
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(StudyError::invalid(&format!("{name}.{field}"), v, &allowed));
            }
        }
        if self.max < self.min {
            return Err(StudyError::invalid(
                &format!("{name}.max"),
                self.max,
                &format!(">= {name}.min = {}", self.min),
            ));
        }
        Ok(())
    }
}

/// One operating scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Payload on the cargo bed, kg.
    pub payload_kg: f64,
    /// Speed (constant), km/h.
    pub speed_kmh: f64,
    /// Height of every bump, m.
    pub bump_height_m: f64,
    /// Factor on the tyres' radial stiffness (1: the vehicle file's).
    pub tyre_stiffness_factor: f64,
}

impl Scenario {
    /// The paper's deterministic study: empty, 25 km/h, 0.06 m bumps, the file's tyres.
    pub const NOMINAL: Scenario = Scenario {
        payload_kg: 0.0,
        speed_kmh: 25.0,
        bump_height_m: 0.06,
        tyre_stiffness_factor: 1.0,
    };

    /// The vehicle of this scenario (payload on `bed`, tyre stiffness scaled).
    pub fn vehicle(
        &self,
        base: &VehicleConfig,
        bed: &CargoBed,
    ) -> Result<VehicleConfig, StudyError> {
        let mut v = bed.load(base, self.payload_kg)?;
        if self.tyre_stiffness_factor != 1.0 {
            let k = base.tyre.radial_stiffness_n_per_m * self.tyre_stiffness_factor;
            v.set("tyre.radial_stiffness_n_per_m", k).map_err(|e| {
                StudyError::invalid(
                    "tyre_stiffness_factor",
                    self.tyre_stiffness_factor,
                    &e.to_string(),
                )
            })?;
        }
        Ok(v)
    }

    /// The road of this scenario: `base` with every `[series]` and `[[bump]]` height set.
    pub fn road(&self, base: &RoadConfig) -> RoadConfig {
        let mut r = base.clone();
        if let Some(s) = r.series.as_mut() {
            s.height_m = self.bump_height_m;
        }
        for b in &mut r.bumps {
            b.height_m = self.bump_height_m;
        }
        r
    }
}

/// The uncertain quantities and their ranges (uniform). The defaults are issue 10's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpace {
    /// Payload on the cargo bed, kg (default 0-1000).
    pub payload_kg: Interval,
    /// Speed, km/h (default 15-45).
    pub speed_kmh: Interval,
    /// Bump height, m (default 0.04-0.08).
    pub bump_height_m: Interval,
    /// Factor on the tyre radial stiffness (default 0.8-1.2, i.e. +-20 %).
    pub tyre_stiffness_factor: Interval,
}

impl Default for ScenarioSpace {
    fn default() -> Self {
        Self {
            payload_kg: Interval::new(0.0, 1000.0),
            speed_kmh: Interval::new(15.0, 45.0),
            bump_height_m: Interval::new(0.04, 0.08),
            tyre_stiffness_factor: Interval::new(0.8, 1.2),
        }
    }
}

/// Allowed ends of each range: (name, lower, upper).
pub const SCENARIO_LIMITS: [(&str, f64, f64); 4] = [
    ("payload_kg", 0.0, 5000.0),
    ("speed_kmh", 5.0, 144.0),
    ("bump_height_m", 0.005, 0.19),
    ("tyre_stiffness_factor", 0.2, 5.0),
];

impl ScenarioSpace {
    /// The single nominal scenario (every range collapsed onto [`Scenario::NOMINAL`]).
    pub fn nominal() -> Self {
        let n = Scenario::NOMINAL;
        Self {
            payload_kg: Interval::point(n.payload_kg),
            speed_kmh: Interval::point(n.speed_kmh),
            bump_height_m: Interval::point(n.bump_height_m),
            tyre_stiffness_factor: Interval::point(n.tyre_stiffness_factor),
        }
    }

    fn intervals(&self) -> [Interval; 4] {
        [
            self.payload_kg,
            self.speed_kmh,
            self.bump_height_m,
            self.tyre_stiffness_factor,
        ]
    }

    /// Checks every range against [`SCENARIO_LIMITS`]; errors name `{prefix}.<quantity>.min`
    /// or `.max`.
    pub fn validate(&self, prefix: &str) -> Result<(), StudyError> {
        for (iv, (name, lo, hi)) in self.intervals().iter().zip(SCENARIO_LIMITS) {
            iv.validate(&format!("{prefix}{name}"), lo, hi)?;
        }
        Ok(())
    }

    /// `n` scenarios: a random Latin hypercube over the ranges that are not single points
    /// (seeded, so the same `seed` gives the same list), the fixed ones at their value.
    pub fn sample(&self, n: usize, seed: u64) -> Result<Vec<Scenario>, StudyError> {
        self.validate("")?;
        if n == 0 {
            return Err(StudyError::invalid("scenario count", 0, ">= 1"));
        }
        let ivs = self.intervals();
        let varying: Vec<usize> = (0..4).filter(|&k| ivs[k].max > ivs[k].min).collect();
        let mut values = vec![[0.0; 4]; n];
        for row in &mut values {
            for (k, iv) in ivs.iter().enumerate() {
                row[k] = iv.min;
            }
        }
        if !varying.is_empty() {
            let factors: Vec<Factor> = varying
                .iter()
                .map(|&k| Factor::continuous(SCENARIO_LIMITS[k].0, ivs[k].min, ivs[k].max))
                .collect::<Result<_, _>>()
                .map_err(StudyError::Design)?;
            let design = random_lhs(&factors, n, seed).map_err(StudyError::Design)?;
            for (i, row) in design.rows().into_iter().enumerate() {
                for (j, &k) in varying.iter().enumerate() {
                    values[i][k] = row[j];
                }
            }
        }
        Ok(values
            .into_iter()
            .map(|v| Scenario {
                payload_kg: v[0],
                speed_kmh: v[1],
                bump_height_m: v[2],
                tyre_stiffness_factor: v[3],
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // The payload's effect checked against hand arithmetic on the paper's vehicle: 1000 kg at
    // 3.1 m behind the front axle moves the total CG to (2519 x 1.767 + 1000 x 3.1) / 3519
    // = 2.1458 m, and the wheelbase stays 4.1 m.
    #[test]
    fn payload_moves_the_cg_back_by_the_lever_rule_and_keeps_the_wheelbase() {
        let v = VehicleConfig::paper_default();
        let loaded = CargoBed::default().load(&v, 1000.0).unwrap();
        let a = (2519.0 * 1.767 + 1000.0 * 3.1) / 3519.0;
        assert!((loaded.mass.cg_to_front_axle_m - a).abs() < 1e-12);
        assert!((loaded.wheelbase_m() - 4.1).abs() < 1e-12);
        assert_eq!(loaded.mass.total_kg, 3519.0);
        // The pitch inertia grows by more than the load's own box inertia
        // (1000 (2.8^2 + 0.4^2) / 12 = 667 kg m^2): the load sits 1.5 m behind the chassis CG.
        let own = 1000.0 * (2.8f64 * 2.8 + 0.4 * 0.4) / 12.0;
        assert!(loaded.chassis.inertia_kg_m2[1] > v.chassis.inertia_kg_m2[1] + own + 1000.0);
        assert_eq!(CargoBed::default().load(&v, 0.0).unwrap(), v);
    }

    #[test]
    fn scenarios_are_seeded_within_their_ranges_and_fixed_ranges_stay_fixed() {
        let space = ScenarioSpace {
            bump_height_m: Interval::point(0.05),
            ..ScenarioSpace::default()
        };
        let a = space.sample(20, 3).unwrap();
        assert_eq!(a, space.sample(20, 3).unwrap());
        assert_ne!(a, space.sample(20, 4).unwrap());
        for s in &a {
            assert!((0.0..=1000.0).contains(&s.payload_kg));
            assert!((15.0..=45.0).contains(&s.speed_kmh));
            assert_eq!(s.bump_height_m, 0.05);
            assert!((0.8..=1.2).contains(&s.tyre_stiffness_factor));
        }
        // Latin: one sample in each of the 20 speed strata.
        let mut strata: Vec<usize> = a
            .iter()
            .map(|s| ((s.speed_kmh - 15.0) / 30.0 * 20.0).floor() as usize)
            .collect();
        strata.sort_unstable();
        assert_eq!(strata, (0..20).collect::<Vec<_>>());
        assert_eq!(
            ScenarioSpace::nominal().sample(3, 1).unwrap(),
            vec![Scenario::NOMINAL; 3]
        );
    }

    #[test]
    fn a_bad_range_names_its_key_value_and_allowed_range() {
        let space = ScenarioSpace {
            payload_kg: Interval::new(0.0, 6000.0),
            ..ScenarioSpace::default()
        };
        let e = space.validate("scenarios.").unwrap_err().to_string();
        assert!(
            e.contains("scenarios.payload_kg.max") && e.contains("6000") && e.contains("[0, 5000]"),
            "{e}"
        );
        let space = ScenarioSpace {
            speed_kmh: Interval::new(40.0, 20.0),
            ..ScenarioSpace::default()
        };
        let e = space.validate("scenarios.").unwrap_err().to_string();
        assert!(
            e.contains("scenarios.speed_kmh.max") && e.contains(">= scenarios.speed_kmh.min = 40"),
            "{e}"
        );
    }
}
