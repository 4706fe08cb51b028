//! The paper's 16-DOF vehicle, assembled on the semi-recursive [`multibody`](crate::multibody)
//! engine from a [`VehicleConfig`].
//!
//! Topology (13 bodies, 22 relative coordinates, 6 loop-closure equations, 16 DOF):
//! - chassis: floating joint to the ground (6);
//! - per front corner: lower arm, revolute to the chassis about x, carrying the torsion bar (1);
//!   knuckle, spherical on the lower arm (3); wheel, revolute on the knuckle (1); the upper arm
//!   is removed as two distance constraints and the tie rod as one, so each corner keeps 1 DOF
//!   of suspension travel;
//! - steering rack: prismatic on the chassis along y, held by a stiff spring (1);
//! - rear rigid axle on leaf springs: prismatic heave, revolute roll, revolute wind-up through
//!   two massless links (3); two wheels, revolute on the axle (2).
//!
//! Forces: gravity; torsion bars, leaf rates, wind-up and rack springs as joint spring-dampers;
//! dampers c_f, c_r as point-to-point elements; tyres ([`crate::tyre`]) on the [`Road`]; drive
//! and brake torques on the wheel-spin joints ([`crate::driveline`]); aerodynamic drag.
//!
//! Static equilibrium is solved at assembly ([`VehicleModel::new`]): the spring preloads that
//! make the design position the static ride position, then the tyre deflections, by Newton on
//! the static part of the equations of motion.

pub mod config;
pub mod damper;

use nalgebra::{DMatrix, DVector};

pub use config::{BUILTIN_VEHICLES, VehicleConfig};
pub use damper::{DamperLag, SemiActiveDamperConfig};

use crate::driveline::Driveline;
use crate::error::CoreError;
use crate::multibody::{BodyDef, BodyId, GROUND, Joint, Mat3, Model, ModelBuilder, Rot3, Vec3};
use crate::road::Road;
use crate::tyre::{TyreForce, TyreInput, tyre_force};

/// Wheel order used everywhere: front left, front right, rear left, rear right.
pub const WHEEL_NAMES: [&str; 4] = ["FL", "FR", "RL", "RR"];

/// Largest |lambda h| allowed for the tyre's wheel-spin (slip) mode with explicit RK4, whose
/// real-axis stability limit is 2.785; see [`VehicleModel::slip_reference_floor`].
const SLIP_MODE_LAMBDA_H: f64 = 1.5;

fn v3(p: &[f64; 3]) -> Vec3 {
    Vec3::new(p[0], p[1], p[2])
}

fn mirror(p: Vec3) -> Vec3 {
    Vec3::new(p.x, -p.y, p.z)
}

/// Body handles of the assembled vehicle.
#[derive(Debug, Clone, Copy)]
pub struct VehicleBodies {
    /// The chassis (sprung body).
    pub chassis: BodyId,
    /// Front lower arms, left and right.
    pub lower_arm: [BodyId; 2],
    /// Front knuckles, left and right.
    pub knuckle: [BodyId; 2],
    /// The steering rack.
    pub rack: BodyId,
    /// The rear axle.
    pub rear_axle: BodyId,
    /// The four wheels in [`WHEEL_NAMES`] order.
    pub wheel: [BodyId; 4],
}

/// The inputs of [`VehicleModel::evaluate_with_inputs`], per corner in [`WHEEL_NAMES`] order.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleInputs {
    /// Ideal force along each damper's axis, pushing its mounts apart, N.
    pub damper_force_n: [f64; 4],
    /// Road height under each tyre above the profile, m.
    pub road_lift_m: [f64; 4],
    /// Vertical velocity of that road height, m/s.
    pub road_lift_rate_m_per_s: [f64; 4],
}

/// Damper mount points (body, local point) per corner, for suspension travel.
#[derive(Debug, Clone, Copy)]
struct DamperMount {
    top: (BodyId, Vec3),
    bottom: (BodyId, Vec3),
    /// The damper's point spring-damper element in the model.
    element: usize,
}

/// The commanded state of the four continuously variable dampers (see [`damper`]).
#[derive(Debug, Clone, Copy)]
struct SemiActiveState {
    /// Range and lag per corner ([`WHEEL_NAMES`] order).
    config: [SemiActiveDamperConfig; 4],
    /// The lag of each corner's normalised command.
    lag: [DamperLag; 4],
    /// Time of the evaluation being made, s (the Runge-Kutta stage's).
    time: f64,
}

/// The vehicle's multibody model with its force laws, ready to evaluate the equations of
/// motion in the independent coordinates.
#[derive(Debug, Clone)]
pub struct VehicleModel {
    cfg: VehicleConfig,
    road: Road,
    model: Model,
    bodies: VehicleBodies,
    dampers: [DamperMount; 4],
    /// Index in z of each wheel's spin coordinate.
    spin_coord: [usize; 4],
    /// Index in z of the lower-arm angle (left, right) and of the rear heave coordinate.
    arm_coord: [usize; 2],
    heave_coord: usize,
    /// Static preloads: torsion-bar torques (left, right), N m; rear leaf force, N.
    preload: [f64; 3],
    /// Chassis CG in the chassis frame, m.
    cg_local: Vec3,
    /// Driver-seat point in the chassis frame, m.
    seat_local: Vec3,
    /// Slip-mode stability floor per newton of load (m/s per N), from the physics step.
    slip_floor_per_newton: f64,
    driveline: Option<Driveline>,
    /// Drive/brake torque command, m/s^2 (held during an evaluation).
    a_cmd: f64,
    tyre_forces: [TyreForce; 4],
    /// The commanded dampers; `None` (the default): passive, `damper_n_s_per_m`.
    semi_active: Option<SemiActiveState>,
}

impl VehicleModel {
    /// Assembles the vehicle on `road` with the front axle at `front_axle_x` (m) at the design
    /// position and solves its static equilibrium. `step_s` is the integration step that will be
    /// used (it bounds the tyre's slip stiffness; see [`Self::slip_reference_floor`]).
    pub fn new(
        cfg: &VehicleConfig,
        road: &Road,
        front_axle_x: f64,
        step_s: f64,
    ) -> Result<Self, CoreError> {
        cfg.validate()?;
        let g = cfg.gravity_m_per_s2;
        let r = cfg.tyre.radius_m;
        let wb = cfg.wheelbase_m();
        let f = &cfg.front;
        let rr = &cfg.rear;
        let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -g));

        // Chassis CG from the total-mass CG (Table 1) less the unsprung parts.
        let m_ch = cfg.chassis_mass_kg();
        let cg_local = Vec3::from(cfg.chassis_cg_m());
        let m_rack = f.steering_rack_mass_kg;
        let rack_pos = Vec3::new(f.tie_rod_inner_m[0], 0.0, f.tie_rod_inner_m[2]);
        let inertia = |d: &[f64; 3]| Mat3::from_diagonal(&Vec3::new(d[0], d[1], d[2]));
        let body =
            |name: &str, parent, joint, placement: Vec3, mass: f64, com: Vec3, inertia: Mat3| {
                BodyDef {
                    name: name.to_string(),
                    parent,
                    joint,
                    placement,
                    placement_rotation: Rot3::identity(),
                    mass,
                    com,
                    inertia,
                }
            };
        let chassis = b.add_body(body(
            "chassis",
            GROUND,
            Joint::Floating,
            Vec3::new(front_axle_x, 0.0, r),
            m_ch,
            cg_local,
            inertia(&cfg.chassis.inertia_kg_m2),
        ))?;

        // Front and rear wheels share the spin and diametral inertias of the vehicle file.
        let wheel_inertia = Mat3::from_diagonal(&Vec3::new(
            cfg.wheel.diametral_inertia_kg_m2,
            cfg.wheel.spin_inertia_kg_m2,
            cfg.wheel.diametral_inertia_kg_m2,
        ));

        // Steering rack (both tie rods end on it).
        let rack = b.add_body(body(
            "steering_rack",
            Some(chassis),
            Joint::Prismatic { axis: Vec3::y() },
            rack_pos,
            m_rack,
            Vec3::zeros(),
            Mat3::from_diagonal(&Vec3::new(0.01, 0.001, 0.01)),
        ))?;
        b.add_joint_spring_damper(
            rack,
            0,
            f.steering_rack_stiffness_n_per_m,
            f.steering_rack_damping_n_s_per_m,
            0.0,
            0.0,
        )?;

        let mut lower_arm = [chassis; 2];
        let mut knuckle = [chassis; 2];
        let mut wheel = [chassis; 4];
        let mut dampers = Vec::with_capacity(4);
        for (side, sname) in [(0usize, "left"), (1, "right")] {
            let m = |p: &[f64; 3]| if side == 0 { v3(p) } else { mirror(v3(p)) };
            let pivot = m(&f.lower_arm_pivot_m);
            let ball = m(&f.lower_ball_joint_m);
            let wheel_centre = Vec3::new(0.0, if side == 0 { 0.5 } else { -0.5 } * f.track_m, 0.0);
            let arm_len = (ball - pivot).norm();
            let arm = b.add_body(body(
                &format!("lower_arm_{sname}"),
                Some(chassis),
                Joint::Revolute { axis: Vec3::x() },
                pivot,
                f.lower_arm_mass_kg,
                (ball - pivot) * 0.5,
                Mat3::from_diagonal(&Vec3::new(
                    f.lower_arm_mass_kg * arm_len * arm_len / 12.0,
                    f.lower_arm_mass_kg * 0.01,
                    f.lower_arm_mass_kg * arm_len * arm_len / 12.0,
                )),
            ))?;
            // Torsion bar on the lower-arm pivot; its preload is solved with the static
            // equilibrium and applied as a joint torque.
            b.add_joint_spring_damper(arm, 0, f.torsion_bar_stiffness_n_m_per_rad, 0.0, 0.0, 0.0)?;
            let upper_ball = m(&f.upper_ball_joint_m);
            // Knuckle CG between the ball joints, 5 cm inboard of the wheel centre.
            let knuckle_cg = Vec3::new(
                0.0,
                wheel_centre.y - wheel_centre.y.signum() * 0.05,
                0.5 * (upper_ball.z + ball.z),
            );
            let kn = b.add_body(body(
                &format!("knuckle_{sname}"),
                Some(arm),
                Joint::Spherical,
                ball - pivot,
                f.knuckle_mass_kg,
                knuckle_cg - ball,
                Mat3::from_diagonal(&Vec3::new(0.25, 0.2, 0.15)),
            ))?;
            let wh = b.add_body(body(
                &format!("wheel_{}", WHEEL_NAMES[side]),
                Some(kn),
                Joint::Revolute { axis: Vec3::y() },
                wheel_centre - ball,
                cfg.wheel.front_mass_kg,
                Vec3::zeros(),
                wheel_inertia,
            ))?;
            // Upper A-arm removed as two rods, tie rod as one.
            for pv in [m(&f.upper_arm_front_pivot_m), m(&f.upper_arm_rear_pivot_m)] {
                b.add_distance_constraint(Some(chassis), pv, Some(kn), upper_ball - ball, None)?;
            }
            let tie_in = m(&f.tie_rod_inner_m);
            b.add_distance_constraint(
                Some(rack),
                tie_in - rack_pos,
                Some(kn),
                m(&f.tie_rod_outer_m) - ball,
                None,
            )?;
            let top = m(&f.damper_upper_m);
            let bottom = m(&f.damper_lower_m) - pivot;
            let element = b.add_point_spring_damper(
                Some(chassis),
                top,
                Some(arm),
                bottom,
                0.0,
                f.damper_n_s_per_m,
                0.0,
                0.0,
            )?;
            dampers.push(DamperMount {
                top: (chassis, top),
                bottom: (arm, bottom),
                element,
            });
            lower_arm[side] = arm;
            knuckle[side] = kn;
            wheel[side] = wh;
        }

        // Rear axle: heave, roll and wind-up relative to the chassis through massless links.
        let axle_centre = Vec3::new(-wb, 0.0, 0.0);
        let heave = b.add_body(body(
            "rear_heave_link",
            Some(chassis),
            Joint::Prismatic { axis: Vec3::z() },
            axle_centre,
            0.0,
            Vec3::zeros(),
            Mat3::zeros(),
        ))?;
        let roll = b.add_body(body(
            "rear_roll_link",
            Some(heave),
            Joint::Revolute { axis: Vec3::x() },
            Vec3::zeros(),
            0.0,
            Vec3::zeros(),
            Mat3::zeros(),
        ))?;
        let axle = b.add_body(body(
            "rear_axle",
            Some(roll),
            Joint::Revolute { axis: Vec3::y() },
            Vec3::zeros(),
            rr.axle_mass_kg,
            Vec3::zeros(),
            inertia(&rr.axle_inertia_kg_m2),
        ))?;
        let k_leaf = rr.leaf_spring_rate_n_per_m;
        let s = rr.leaf_spring_track_m;
        b.add_joint_spring_damper(heave, 0, 2.0 * k_leaf, 0.0, 0.0, 0.0)?;
        b.add_joint_spring_damper(roll, 0, 0.5 * k_leaf * s * s, 0.0, 0.0, 0.0)?;
        if rr.anti_roll_bar_n_m_per_rad > 0.0 {
            // Without a bar no element at all: the vehicles before bars stay bit for bit.
            b.add_joint_spring_damper(roll, 0, rr.anti_roll_bar_n_m_per_rad, 0.0, 0.0, 0.0)?;
        }
        b.add_joint_spring_damper(
            axle,
            0,
            rr.wind_up_stiffness_n_m_per_rad,
            rr.wind_up_damping_n_m_s_per_rad,
            0.0,
            0.0,
        )?;
        for side in 0..2 {
            let y = if side == 0 { 0.5 } else { -0.5 } * rr.track_m;
            wheel[2 + side] = b.add_body(body(
                &format!("wheel_{}", WHEEL_NAMES[2 + side]),
                Some(axle),
                Joint::Revolute { axis: Vec3::y() },
                Vec3::new(0.0, y, 0.0),
                cfg.wheel.rear_mass_kg,
                Vec3::zeros(),
                wheel_inertia,
            ))?;
            let mm = |p: &[f64; 3]| if side == 0 { v3(p) } else { mirror(v3(p)) };
            let top = axle_centre + mm(&rr.damper_upper_m);
            let bottom = mm(&rr.damper_lower_m);
            let element = b.add_point_spring_damper(
                Some(chassis),
                top,
                Some(axle),
                bottom,
                0.0,
                rr.damper_n_s_per_m,
                0.0,
                0.0,
            )?;
            dampers.push(DamperMount {
                top: (chassis, top),
                bottom: (axle, bottom),
                element,
            });
        }

        // Keep the rack and the lower-arm angles independent, so each front corner's three
        // loop equations are solved for that corner's three knuckle angles alone: Phi_zd and R_z
        // are then block-diagonal by corner, as the semi-recursive method intends.
        b.prefer_independent(rack, 0)?;
        for arm in lower_arm {
            b.prefer_independent(arm, 0)?;
        }
        let z0 = vec![0.0; 22];
        let model = b.build(&z0)?;
        let bodies = VehicleBodies {
            chassis,
            lower_arm,
            knuckle,
            rack,
            rear_axle: axle,
            wheel,
        };
        let spin_coord = [0, 1, 2, 3].map(|i| model.coord_index(wheel[i], 0));
        let arm_coord = [
            model.coord_index(lower_arm[0], 0),
            model.coord_index(lower_arm[1], 0),
        ];
        let heave_coord = model.coord_index(heave, 0);
        let empty = TyreForce::free(Vec3::zeros());
        let mut vm = VehicleModel {
            cfg: cfg.clone(),
            // The enveloping tyre reads the tandem-cam effective road, computed once here.
            road: match &cfg.tyre.enveloping {
                Some(cam) => road.with_enveloping(cam),
                None => road.clone(),
            },
            model,
            bodies,
            dampers: [dampers[0], dampers[1], dampers[2], dampers[3]],
            spin_coord,
            arm_coord,
            heave_coord,
            preload: [0.0; 3],
            cg_local,
            seat_local: v3(&cfg.chassis.driver_seat_m),
            slip_floor_per_newton: Self::slip_floor_per_newton(cfg, step_s),
            driveline: None,
            a_cmd: 0.0,
            tyre_forces: [empty; 4],
            semi_active: None,
        };
        vm.solve_static_equilibrium()?;
        Ok(vm)
    }

    /// The vehicle file this model was built from.
    pub fn config(&self) -> &VehicleConfig {
        &self.cfg
    }

    /// The road.
    pub fn road(&self) -> &Road {
        &self.road
    }

    /// The underlying multibody model (read-only).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Body handles.
    pub fn bodies(&self) -> &VehicleBodies {
        &self.bodies
    }

    /// Number of independent coordinates (the vehicle's degrees of freedom: 16).
    pub fn dof(&self) -> usize {
        self.model.n_independent()
    }

    /// Chassis CG in the chassis frame, m.
    pub fn cg_local(&self) -> Vec3 {
        self.cg_local
    }

    /// Driver-seat point in the chassis frame, m.
    pub fn seat_local(&self) -> Vec3 {
        self.seat_local
    }

    /// Installs the driveline (needs the cruise torque, known once the initial speed is).
    pub fn set_driveline(&mut self, d: Driveline) {
        self.driveline = Some(d);
    }

    /// Sets the commanded longitudinal acceleration used by the next evaluations, m/s^2.
    pub fn set_command(&mut self, a_cmd: f64) {
        self.a_cmd = a_cmd;
    }

    /// The tyre forces of the last evaluation, in [`WHEEL_NAMES`] order.
    pub fn tyre_forces(&self) -> &[TyreForce; 4] {
        &self.tyre_forces
    }

    /// The static preloads found at assembly: torsion-bar torques left/right (N m), rear leaf
    /// force (N).
    pub fn preloads(&self) -> [f64; 3] {
        self.preload
    }

    /// Indices in z of the wheel-spin coordinates.
    pub fn spin_coords(&self) -> [usize; 4] {
        self.spin_coord
    }

    /// Lower bound on the slip reference speed that keeps the wheel-spin mode of a tyre under
    /// load `fz` (N) stable with explicit RK4 at the model's step: the mode's eigenvalue is
    /// lambda = C_kappa F_z r^2 / (I_w V); V >= C_kappa F_z r^2 h / (I_w * 1.5) keeps
    /// |lambda h| <= 1.5. At the default 1 ms step and the static loads this floor is below
    /// 1 m/s, so it only acts during the load peaks of a bump impact, where it softens the
    /// slip stiffness as a tyre's relaxation length does; m/s.
    pub fn slip_reference_floor(&self, fz: f64) -> f64 {
        self.slip_floor_per_newton * fz.max(0.0)
    }

    /// Sets the integration step that bounds the wheel-spin mode (see
    /// [`Self::slip_reference_floor`]) to `step_s` (s), for a schedule whose step changes
    /// during a run (`crate::sim::PhysicsSchedule::Obstacle`).
    pub fn set_slip_floor_step(&mut self, step_s: f64) {
        self.slip_floor_per_newton = Self::slip_floor_per_newton(self.config(), step_s);
    }

    fn slip_floor_per_newton(cfg: &VehicleConfig, step_s: f64) -> f64 {
        let t = &cfg.tyre;
        t.longitudinal_slip_stiffness * t.radius_m * t.radius_m * step_s
            / (cfg.wheel.spin_inertia_kg_m2 * SLIP_MODE_LAMBDA_H)
    }

    /// Evaluates the equations of motion: given the independent positions `zi` and velocities
    /// `zi_dot`, writes the independent accelerations. No heap allocation.
    // Never inlined: its callgrind call count and inclusive cost are the per-evaluation
    // figures of docs/performance.md (one call costs a few instructions of ~49k).
    #[inline(never)]
    pub fn evaluate(
        &mut self,
        zi: &[f64],
        zi_dot: &[f64],
        zi_ddot: &mut [f64],
    ) -> Result<(), CoreError> {
        self.model.update(zi, zi_dot)?;
        self.apply_forces();
        self.set_damper_coefficients()?;
        self.model.accelerations(zi_ddot)
    }

    /// [`Self::evaluate`] with two inputs of the linearised vehicle added
    /// (`ridegym_control::semi_active_lqr`): `inputs.damper_force_n[i]`, an ideal force (N)
    /// along damper i's axis pushing its mounts apart (the actuator of an active suspension),
    /// and `inputs.road_lift_m[i]` / `inputs.road_lift_rate_m_per_s[i]`, a height (m) and
    /// vertical velocity (m/s) of the road under tyre i on top of the profile. The lift is
    /// applied as the opposite offset of the wheel centre seen by the tyre (exact on a locally
    /// flat road, which the tyre cannot tell from a raised one). No heap allocation.
    pub fn evaluate_with_inputs(
        &mut self,
        zi: &[f64],
        zi_dot: &[f64],
        inputs: &VehicleInputs,
        zi_ddot: &mut [f64],
    ) -> Result<(), CoreError> {
        self.model.update(zi, zi_dot)?;
        self.apply_forces_lifted(inputs);
        for (d, &f) in self.dampers.iter().zip(&inputs.damper_force_n) {
            let pa = self.model.point_position(d.top.0, d.top.1);
            let pb = self.model.point_position(d.bottom.0, d.bottom.1);
            let l = (pb - pa).norm();
            if l > 1e-12 && f != 0.0 {
                let e = (pb - pa) / l;
                self.model.apply_force(d.bottom.0, pb, e * f);
                self.model.apply_force(d.top.0, pa, -e * f);
            }
        }
        self.set_damper_coefficients()?;
        self.model.accelerations(zi_ddot)
    }

    /// Makes the four dampers continuously variable, each settled at the normalised command
    /// `u[i]` (clamped to [0, 1]) at time `time_s`, with the range and lag of the vehicle file's
    /// `semi_active_damper` tables. Without those tables: an error naming the missing one.
    pub fn enable_semi_active_dampers(
        &mut self,
        u: [f64; 4],
        time_s: f64,
    ) -> Result<(), CoreError> {
        let table = |c: &Option<SemiActiveDamperConfig>, axle: &str| {
            c.ok_or_else(|| {
                CoreError::invalid(
                    format!("{axle}.semi_active_damper"),
                    "absent",
                    "a table of the vehicle file (c_min_n_s_per_m, c_max_n_s_per_m, \
                     rebound_to_compression, lag_time_constant_s)",
                )
            })
        };
        let f = table(&self.cfg.front.semi_active_damper, "front")?;
        let r = table(&self.cfg.rear.semi_active_damper, "rear")?;
        let config = [f, f, r, r];
        let lag = [0, 1, 2, 3].map(|i| {
            DamperLag::settled(config[i].lag_time_constant_s, u[i].clamp(0.0, 1.0), time_s)
        });
        self.semi_active = Some(SemiActiveState {
            config,
            lag,
            time: time_s,
        });
        Ok(())
    }

    /// Whether the dampers are commanded (see [`Self::enable_semi_active_dampers`]).
    pub fn is_semi_active(&self) -> bool {
        self.semi_active.is_some()
    }

    /// The semi-active range and lag per corner, if the dampers are commanded.
    pub fn semi_active_config(&self) -> Option<[SemiActiveDamperConfig; 4]> {
        self.semi_active.map(|s| s.config)
    }

    /// Commands the normalised damping `u` per corner ([`WHEEL_NAMES`] order, clamped to
    /// [0, 1]) from time `time_s` on. Returns whether a coefficient jumps at `time_s` (a zero
    /// lag), so that an evaluation made before is stale. Passive dampers: nothing, false.
    pub fn command_dampers(&mut self, u: [f64; 4], time_s: f64) -> bool {
        let Some(sa) = &mut self.semi_active else {
            return false;
        };
        let mut jumped = false;
        for ((lag, cfg), ui) in sa.lag.iter_mut().zip(&sa.config).zip(u) {
            let before = cfg.coefficient(lag.effective(time_s), 0.0);
            lag.command(ui.clamp(0.0, 1.0), time_s);
            jumped |= cfg.coefficient(lag.effective(time_s), 0.0).to_bits() != before.to_bits();
        }
        jumped
    }

    /// Sets the time (s) of the following evaluations, at which the damper lags are evaluated
    /// (a Runge-Kutta stage's time). Passive dampers: nothing.
    pub fn set_time(&mut self, time_s: f64) {
        if let Some(sa) = &mut self.semi_active {
            sa.time = time_s;
        }
    }

    /// The effective normalised damping command per corner at the last set time (the lag's
    /// output), if the dampers are commanded.
    pub fn damper_effective_commands(&self) -> Option<[f64; 4]> {
        self.semi_active
            .map(|sa| sa.lag.map(|l| l.effective(sa.time)))
    }

    /// Vertical velocity (m/s) and kinematic vertical acceleration (gravity removed, m/s^2) of
    /// the chassis at each damper's top mount ([`WHEEL_NAMES`] order), at the last evaluation:
    /// what a body accelerometer above each corner gives.
    pub fn corner_body_vertical(&self) -> ([f64; 4], [f64; 4]) {
        let m = &self.model;
        (
            self.dampers.map(|d| m.point_velocity(d.top.0, d.top.1).z),
            self.dampers
                .map(|d| m.point_acceleration(d.top.0, d.top.1).z),
        )
    }

    /// Damper length rates (extension positive) in [`WHEEL_NAMES`] order, at the last update,
    /// m/s.
    pub fn damper_rates(&self) -> [f64; 4] {
        self.dampers.map(|d| self.damper_rate(&d))
    }

    fn damper_rate(&self, d: &DamperMount) -> f64 {
        let m = &self.model;
        let pa = m.point_position(d.top.0, d.top.1);
        let pb = m.point_position(d.bottom.0, d.bottom.1);
        let dv = m.point_velocity(d.bottom.0, d.bottom.1) - m.point_velocity(d.top.0, d.top.1);
        let l = (pb - pa).norm();
        // The element's own guard: no direction, no rate.
        if l > 1e-12 {
            (pb - pa).dot(&dv) / l
        } else {
            0.0
        }
    }

    /// The commanded dampers' coefficients at the evaluation's time and each damper's
    /// compression or rebound, written into their model elements.
    fn set_damper_coefficients(&mut self) -> Result<(), CoreError> {
        let Some(sa) = self.semi_active else {
            return Ok(());
        };
        for i in 0..4 {
            let cfg = &sa.config[i];
            let rate = if cfg.rebound_to_compression != 1.0 {
                self.damper_rate(&self.dampers[i])
            } else {
                0.0
            };
            let c = cfg.coefficient(sa.lag[i].effective(sa.time), rate);
            self.model.set_point_damping(self.dampers[i].element, c)?;
        }
        Ok(())
    }

    fn apply_forces(&mut self) {
        self.apply_forces_lifted(&VehicleInputs::default());
    }

    fn apply_forces_lifted(&mut self, inputs: &VehicleInputs) {
        let bd = self.bodies;
        for (i, &w) in bd.wheel.iter().enumerate() {
            // The wheel frame's origin is its centre: its position and velocity at it, and the
            // spin axis as the rotation's y column (the values of transforming the local zero
            // and e_y, without the products).
            let mut centre = self.model.body_position(w);
            let mut centre_velocity = self.model.global_point_velocity(w, centre);
            let (lift, lift_rate) = (inputs.road_lift_m[i], inputs.road_lift_rate_m_per_s[i]);
            // Skipped at zero so that the plain evaluation stays bit for bit.
            if lift != 0.0 || lift_rate != 0.0 {
                centre.z -= lift;
                centre_velocity.z -= lift_rate;
            }
            let rot = self.model.body_rotation(w);
            let input = TyreInput {
                centre,
                centre_velocity,
                spin_axis: rot.matrix().column(1).into_owned(),
                angular_velocity: self.model.angular_velocity(w),
                slip_floor_per_newton: self.slip_floor_per_newton,
            };
            let mut tf = tyre_force(&self.cfg.tyre, &self.road, &input);
            if lift != 0.0 {
                tf.point.z += lift;
            }
            if tf.in_contact {
                self.model.apply_force(w, tf.point, tf.force);
            }
            self.tyre_forces[i] = tf;
        }
        // Static preloads (torsion bars, leaf springs) as applied joint forces.
        self.model
            .apply_joint_force(self.arm_coord[0], self.preload[0]);
        self.model
            .apply_joint_force(self.arm_coord[1], self.preload[1]);
        self.model
            .apply_joint_force(self.heave_coord, self.preload[2]);
        let k_arb = self.cfg.front.anti_roll_bar_n_m_per_rad;
        if k_arb > 0.0 {
            // Both arm pivots turn about +x: wheel up is +theta on the left, -theta on the
            // right, so the bar's twist is theta_l + theta_r (0 in heave, the design position
            // being symmetric) and its energy k twist^2 / 2.
            let z = self.model.coordinates();
            let torque = -k_arb * (z[self.arm_coord[0]] + z[self.arm_coord[1]]);
            self.model.apply_joint_force(self.arm_coord[0], torque);
            self.model.apply_joint_force(self.arm_coord[1], torque);
        }
        if let Some(d) = &self.driveline {
            let z_dot = self.model.velocities();
            let spins = self.spin_coord.map(|k| z_dot[k]);
            let t = d.wheel_torques(self.a_cmd, spins);
            for (k, tq) in self.spin_coord.iter().zip(t) {
                self.model.apply_joint_force(*k, tq);
            }
        }
        let a = &self.cfg.aero;
        if a.drag_area_m2 > 0.0 {
            let cg = self.model.point_position(bd.chassis, self.cg_local);
            let v = self.model.point_velocity(bd.chassis, self.cg_local);
            let drag = -0.5 * a.air_density_kg_per_m3 * a.drag_area_m2 * v.x.abs() * v.x;
            self.model
                .apply_force(bd.chassis, cg, Vec3::new(drag, 0.0, 0.0));
        }
    }

    /// Damper lengths (top to bottom mount) in [`WHEEL_NAMES`] order, at the last update, m.
    pub fn damper_lengths(&self) -> [f64; 4] {
        self.dampers.map(|d| {
            (self.model.point_position(d.top.0, d.top.1)
                - self.model.point_position(d.bottom.0, d.bottom.1))
            .norm()
        })
    }

    /// Indices (into the independent coordinates) of those without static stiffness: chassis
    /// x, y and yaw, and the wheel spins. They are held during the static solve.
    fn neutral_independent(&self) -> Vec<bool> {
        let ch = self.bodies.chassis;
        let neutral_z: Vec<usize> = [
            self.model.coord_index(ch, 0),
            self.model.coord_index(ch, 1),
            self.model.coord_index(ch, 5),
        ]
        .into_iter()
        .chain(self.spin_coord)
        .collect();
        self.model
            .independent()
            .iter()
            .map(|k| neutral_z.contains(k))
            .collect()
    }

    /// Static equilibrium at rest: unknowns are the independent coordinates with static
    /// stiffness and the three preloads; equations are zero acceleration of those coordinates
    /// and the design ride position (lower arms and rear heave at zero). Newton with a
    /// finite-difference Jacobian (the problem is nearly linear: 2-4 iterations).
    fn solve_static_equilibrium(&mut self) -> Result<(), CoreError> {
        let n = self.model.n_independent();
        let neutral = self.neutral_independent();
        let active: Vec<usize> = (0..n).filter(|&i| !neutral[i]).collect();
        let na = active.len();
        let nu = na + 3;
        let mut zi: Vec<f64> = self
            .model
            .independent()
            .iter()
            .map(|&k| self.model.coordinates()[k])
            .collect();
        // The wheel centres start at the undeflected radius; lower the vehicle by the static
        // tyre deflection first, a good Newton start.
        let ch_z = self.model.coord_index(self.bodies.chassis, 2);
        let static_defl = self.cfg.mass.total_kg * self.cfg.gravity_m_per_s2
            / (4.0 * self.cfg.tyre.radial_stiffness_n_per_m);
        if let Some(p) = self.model.independent().iter().position(|&k| k == ch_z) {
            zi[p] -= static_defl;
        }
        let zeros = vec![0.0; n];
        let mut acc = vec![0.0; n];
        let mut residual = |vm: &mut Self,
                            zi: &[f64],
                            pre: [f64; 3],
                            out: &mut DVector<f64>|
         -> Result<(), CoreError> {
            vm.preload = pre;
            vm.evaluate(zi, &zeros, &mut acc)?;
            for (r, &i) in active.iter().enumerate() {
                out[r] = acc[i];
            }
            let z = vm.model.coordinates();
            out[na] = z[vm.arm_coord[0]];
            out[na + 1] = z[vm.arm_coord[1]];
            out[na + 2] = z[vm.heave_coord];
            Ok(())
        };
        let mut pre = [0.0; 3];
        let mut f0 = DVector::zeros(nu);
        let mut f1 = DVector::zeros(nu);
        let mut jac = DMatrix::zeros(nu, nu);
        for _iter in 0..20 {
            residual(self, &zi, pre, &mut f0)?;
            let scale_acc = f0.rows(0, na).amax();
            let scale_pos = f0.rows(na, 3).amax();
            // 1e-7 m/s^2 (or rad/s^2) is eight orders below the bump peaks and above the round-off
            // floor of a 20 MN/m tyre (~4e-9).
            if scale_acc < 1e-7 && scale_pos < 1e-12 {
                self.preload = pre;
                self.model.update(&zi, &zeros)?;
                return Ok(());
            }
            for c in 0..nu {
                let (mut zp, mut pp) = (zi.clone(), pre);
                let h = if c < na {
                    let h = 1e-7;
                    zp[active[c]] += h;
                    h
                } else {
                    let h = 1.0;
                    pp[c - na] += h;
                    h
                };
                residual(self, &zp, pp, &mut f1)?;
                jac.set_column(c, &((&f1 - &f0) / h));
            }
            let step = jac
                .clone()
                .lu()
                .solve(&f0)
                .ok_or_else(|| CoreError::Singular("static equilibrium Jacobian".into()))?;
            for (r, &i) in active.iter().enumerate() {
                zi[i] -= step[r];
            }
            for k in 0..3 {
                pre[k] -= step[na + k];
            }
        }
        Err(CoreError::Model(
            "static equilibrium did not converge in 20 Newton iterations".into(),
        ))
    }
}
