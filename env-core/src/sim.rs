//! Fixed-step explicit Runge-Kutta over the vehicle's independent coordinates, the measured
//! outputs, and whole runs over the road with their summary metrics.
//!
//! Only the independent coordinates z_i and their rates are integrated; the dependent ones are
//! recovered at every evaluation by the multibody engine, so the loop constraints never drift.
//! The first stage of a step is the evaluation that produced the previous step's outputs,
//! reused when the command has not changed, so a step of an s-stage method costs s
//! evaluations (the last one, at the new state, gives the outputs). See [`Integrator`].

use serde::{Deserialize, Serialize};

use crate::comfort::{BumpPeakTracker, ComfortAccumulator, ComfortMetrics};
use crate::driveline::Driveline;
use crate::error::{CoreError, check_range};
use crate::road::Road;
use crate::vehicle::{VehicleConfig, VehicleModel};

/// Settings of one simulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimSettings {
    /// Integration step, s (default 1 ms; allowed 0.05-10 ms).
    pub physics_step_s: f64,
    /// Initial forward speed, m/s (default 25 km/h).
    pub initial_speed_m_per_s: f64,
    /// Distance from the front axle's start position to the first bump's start, m (default 10).
    pub run_in_m: f64,
    /// The integration method (default RK4).
    pub integrator: Integrator,
    /// Where the integrator may take a double step (default fixed steps everywhere).
    pub physics_schedule: PhysicsSchedule,
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            physics_step_s: 1e-3,
            initial_speed_m_per_s: 25.0 / 3.6,
            run_in_m: 10.0,
            integrator: Integrator::Rk4,
            physics_schedule: PhysicsSchedule::Fixed,
        }
    }
}

impl SimSettings {
    /// Checks every field; the error names it and its allowed range.
    pub fn validate(&self) -> Result<(), CoreError> {
        check_range("physics_step_s", self.physics_step_s, 5e-5, 1e-2)?;
        check_range(
            "initial_speed_m_per_s",
            self.initial_speed_m_per_s,
            0.0,
            40.0,
        )?;
        check_range("run_in_m", self.run_in_m, 1.0, 1000.0)?;
        self.physics_schedule.check_with(self.integrator)?;
        Ok(())
    }
}

/// Where the integrator takes its steps, chosen by the episode setting `physics_schedule`
/// (`"fixed"` or `"obstacle"`).
///
/// Every schedule keeps the output grid of `physics_step_s` (h): the comfort filters, the peak
/// tracker, the env's per-step sums and the traces see one [`Outputs`] per h either way.
/// [`PhysicsSchedule::Obstacle`] takes one Heun step of 2h where no tyre can reach an obstacle
/// during it, and the output of the grid point in its middle is the linear interpolation of
/// the outputs at its ends (the signal between two samples taken as a straight line, which is
/// what `crate::comfort::WkFilter`'s oversampling already assumes). The integration error is
/// made across the impacts (where a tyre first touches an obstacle the contact force's slope
/// jumps), so they keep the fine step; see env-core/docs/performance.md, "The obstacle
/// schedule". The rule depends only on the state and the road, so a run is deterministic and
/// bit-identical at any thread count.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhysicsSchedule {
    /// A step of h everywhere (the default, bit for bit the schedule before it existed).
    /// Setting `"fixed"`.
    #[default]
    Fixed,
    /// Heun at h while a tyre's reach is within [`OBSTACLE_MARGIN_AHEAD_M`] before or
    /// [`OBSTACLE_MARGIN_BEHIND_M`] after an obstacle, one Heun step of 2h elsewhere (never
    /// across a control-period boundary, nor on a rough ISO 8608 road, which has no flat
    /// ground). Only with `integrator = "heun"`, the method whose accuracy was measured with
    /// it; RK4 is refused. Setting `"obstacle"`.
    Obstacle,
}

/// How far before an obstacle's start a tyre's reach must stay during a double step of the
/// obstacle schedule, m: the first contact is always integrated at the fine step.
pub const OBSTACLE_MARGIN_AHEAD_M: f64 = 0.05;

/// How far past an obstacle's end a tyre's reach must be before the obstacle schedule takes
/// a double step, m: the wheel-hop ringing and the chassis response right after an impact stay
/// at the fine step. Chosen by the accuracy contract: 0.5, 1 and 2 m all meet it with the same
/// headroom (env-core/docs/performance.md, "Cheaper integration"); 1 m keeps the metre after
/// an impact, where the wheel hop rings, fine at 1.55x fewer evaluations on the paper's road.
pub const OBSTACLE_MARGIN_BEHIND_M: f64 = 1.0;

impl PhysicsSchedule {
    /// The values of the episode setting `physics_schedule`, as the user writes them.
    pub const SETTING_VALUES: [&'static str; 2] = ["fixed", "obstacle"];

    /// The setting's value of this schedule.
    pub fn setting_name(self) -> &'static str {
        match self {
            PhysicsSchedule::Fixed => "fixed",
            PhysicsSchedule::Obstacle => "obstacle",
        }
    }

    /// Refuses the obstacle schedule with another integrator than Heun, naming
    /// `physics_schedule`.
    pub fn check_with(self, integrator: Integrator) -> Result<(), CoreError> {
        if self == PhysicsSchedule::Obstacle && integrator != Integrator::Heun2 {
            return Err(CoreError::invalid(
                "physics_schedule",
                format!(
                    "\"obstacle\" with integrator = \"{}\"",
                    integrator.setting_name().unwrap_or(integrator.name())
                ),
                "\"fixed\", or \"obstacle\" with integrator = \"heun\" (the method whose \
                 accuracy was measured with it)",
            ));
        }
        Ok(())
    }
}

/// The fixed-step explicit method of [`Simulation::step`], chosen by the episode setting
/// `integrator` (`"rk4"` or `"heun"`).
///
/// [`Integrator::Rk4`] is the default of [`Simulation`] and of SpeedBumps-v0 (whose trajectories
/// stay bit for bit). [`Integrator::Heun2`] meets the accuracy contract at the default 1 ms step
/// with half the evaluations (the error at 1 ms is that of sampling the peak once per step, not
/// of the method: see the test `accuracy_contract_against_rk4_eighth_ms`). Its stability region
/// is smaller (`h |lambda| < 2` on the negative real axis against RK4's 2.785, and none of the
/// imaginary axis), so the reset-time check (`crate::stability`) tests each method against its
/// own region, from its Butcher tableau.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classical 4th-order Runge-Kutta: 4 evaluations per step (the default). Setting `"rk4"`.
    #[default]
    Rk4,
    /// Bogacki-Shampine 3rd-order, first-same-as-last: 3 evaluations per step (its 4th stage is
    /// the evaluation at the new state, which the outputs need anyway). Not an episode setting
    /// (no cheaper than Heun at equal accuracy, see benchmarks/PROFILE.md).
    #[serde(skip)]
    BogackiShampine3,
    /// Heun's 2nd-order method (explicit trapezoid): 2 evaluations per step. Setting `"heun"`.
    #[serde(rename = "heun")]
    Heun2,
}

impl Integrator {
    /// The values of the episode setting `integrator`, as the user writes them.
    pub const SETTING_VALUES: [&'static str; 2] = ["rk4", "heun"];

    /// The setting's value of this method (`None` for a method that is not a setting).
    pub fn setting_name(self) -> Option<&'static str> {
        match self {
            Integrator::Rk4 => Some("rk4"),
            Integrator::Heun2 => Some("heun"),
            Integrator::BogackiShampine3 => None,
        }
    }

    /// The method's name in reports and messages.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Rk4 => "RK4",
            Integrator::BogackiShampine3 => "Bogacki-Shampine 3",
            Integrator::Heun2 => "Heun",
        }
    }

    /// Butcher tableau rows `a[s]` (stage s+1's weights on k[0..=s]; stage 0 is f(y)) and the
    /// weights `b`.
    pub fn tableau(self) -> (&'static [&'static [f64]], &'static [f64]) {
        match self {
            Integrator::Rk4 => (
                &[&[0.5], &[0.0, 0.5], &[0.0, 0.0, 1.0]],
                &[1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0],
            ),
            Integrator::BogackiShampine3 => {
                (&[&[0.5], &[0.0, 0.75]], &[2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0])
            }
            Integrator::Heun2 => (&[&[1.0]], &[0.5, 0.5]),
        }
    }
}

/// What is measured after every step. "CG" is the chassis (sprung body) centre of gravity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Outputs {
    /// Simulated time, s.
    pub time: f64,
    /// CG longitudinal position, m.
    pub x: f64,
    /// CG forward speed, m/s.
    pub speed: f64,
    /// CG longitudinal acceleration, m/s^2.
    pub accel_x: f64,
    /// CG vertical acceleration with gravity removed (kinematic), m/s^2.
    pub cg_accel_z: f64,
    /// CG vertical displacement from its static height, m.
    pub cg_disp_z: f64,
    /// CG vertical velocity, m/s.
    pub cg_vel_z: f64,
    /// Pitch angle (rotation about y; nose down positive as ISO 8855), rad.
    pub pitch: f64,
    /// Pitch rate (chassis angular velocity about y), rad/s.
    pub pitch_rate: f64,
    /// Vertical acceleration at the driver seat point, gravity removed, m/s^2.
    pub seat_accel_z: f64,
    /// Mean x of the front wheel centres, m.
    pub front_axle_x: f64,
    /// Mean x of the rear wheel centres, m.
    pub rear_axle_x: f64,
    /// Damper length change from static, extension positive (FL, FR, RL, RR), m.
    pub suspension_travel: [f64; 4],
    /// Tyre normal loads (FL, FR, RL, RR), N.
    pub tyre_load: [f64; 4],
    /// Largest loop-closure residual at this step, m^2 or m.
    pub constraint_residual: f64,
    /// Commanded longitudinal acceleration applied during the last step, m/s^2.
    pub a_cmd: f64,
}

impl Outputs {
    /// The outputs halfway between `a` and `b` by linear interpolation (every field; the time
    /// is `time`, the grid's own), for the grid point inside a double step.
    fn midpoint(a: &Outputs, b: &Outputs, time: f64) -> Outputs {
        let m = |x: f64, y: f64| 0.5 * (x + y);
        let m4 = |x: [f64; 4], y: [f64; 4]| [0, 1, 2, 3].map(|i| m(x[i], y[i]));
        Outputs {
            time,
            x: m(a.x, b.x),
            speed: m(a.speed, b.speed),
            accel_x: m(a.accel_x, b.accel_x),
            cg_accel_z: m(a.cg_accel_z, b.cg_accel_z),
            cg_disp_z: m(a.cg_disp_z, b.cg_disp_z),
            cg_vel_z: m(a.cg_vel_z, b.cg_vel_z),
            pitch: m(a.pitch, b.pitch),
            pitch_rate: m(a.pitch_rate, b.pitch_rate),
            seat_accel_z: m(a.seat_accel_z, b.seat_accel_z),
            front_axle_x: m(a.front_axle_x, b.front_axle_x),
            rear_axle_x: m(a.rear_axle_x, b.rear_axle_x),
            suspension_travel: m4(a.suspension_travel, b.suspension_travel),
            tyre_load: m4(a.tyre_load, b.tyre_load),
            constraint_residual: m(a.constraint_residual, b.constraint_residual),
            a_cmd: b.a_cmd,
        }
    }
}

/// One vehicle on one road, integrated with a fixed-step explicit [`Integrator`] (RK4 unless
/// [`Simulation::set_integrator`] chooses another).
#[derive(Debug, Clone)]
pub struct Simulation {
    settings: SimSettings,
    vehicle: VehicleModel,
    initial_vehicle: VehicleModel,
    n: usize,
    /// State y = [z_i; z_i'] and its initial value.
    y: Vec<f64>,
    y0: Vec<f64>,
    /// The integration method.
    integrator: Integrator,
    /// Runge-Kutta stages and the stage state.
    k: [Vec<f64>; 4],
    y_stage: Vec<f64>,
    /// Command for which k[0] holds f(y); NaN when k[0] is stale.
    k0_cmd: f64,
    /// The step (s) whose slip floor the vehicle uses, and k[0] was evaluated with (see
    /// [`VehicleModel::set_slip_floor_step`]): `physics_step_s`, or twice it in a double step.
    floor_step: f64,
    /// How far from a wheel centre along x its tyre can touch the road, m: the radius, or the
    /// tandem cams' reach of an enveloping tyre.
    tyre_reach_m: f64,
    /// The grid outputs of the last [`Simulation::advance`] (1 or 2, in time order).
    grid: [Outputs; 2],
    grid_len: usize,
    /// Derivative evaluations since `new` or the last reset.
    evaluations: u64,
    time: f64,
    static_cg_z: f64,
    static_damper: [f64; 4],
    outputs: Outputs,
    initial_outputs: Outputs,
}

impl Simulation {
    /// Builds the vehicle on the road, solves its static equilibrium, and sets it rolling at
    /// the initial speed with its front axle `run_in_m` before the first bump.
    pub fn new(
        vehicle: &VehicleConfig,
        road: &Road,
        settings: &SimSettings,
    ) -> Result<Self, CoreError> {
        settings.validate()?;
        let first_bump = road.bumps().first().map(|b| b.start_x()).unwrap_or(0.0);
        let front_x = first_bump - settings.run_in_m;
        let mut vm = VehicleModel::new(vehicle, road, front_x, settings.physics_step_s)?;
        let n = vm.dof();
        // Static state: cruise torque from rolling resistance and drag at the initial speed.
        let v0 = settings.initial_speed_m_per_s;
        let cfg = vm.config().clone();
        let r = cfg.tyre.radius_m;
        let m = cfg.mass.total_kg;
        let resist = cfg.tyre.rolling_resistance_coefficient * m * cfg.gravity_m_per_s2
            + 0.5 * cfg.aero.air_density_kg_per_m3 * cfg.aero.drag_area_m2 * v0 * v0;
        let cruise = if v0 > 0.0 { resist * r } else { 0.0 };
        vm.set_driveline(Driveline::new(
            cfg.driveline.clone(),
            m,
            r,
            cfg.wheel.spin_inertia_kg_m2,
            cruise,
        )?);

        let model = vm.model();
        let zi: Vec<f64> = model
            .independent()
            .iter()
            .map(|&k| model.coordinates()[k])
            .collect();
        let static_cg_z = model.point_position(vm.bodies().chassis, vm.cg_local()).z;
        // Initial velocities: everything translates at v0; wheels roll freely on their loaded
        // radius (the rigid disc touches the road at distance r - deflection from the centre).
        let mut zdot_full = vec![0.0; model.n_coords()];
        zdot_full[model.coord_index(vm.bodies().chassis, 0)] = v0;
        let loads = vm.tyre_forces().map(|t| t.normal_load);
        for (w, &k) in vm.spin_coords().iter().enumerate() {
            let loaded = r - loads[w] / cfg.tyre.radial_stiffness_n_per_m;
            zdot_full[k] = v0 / loaded;
        }
        let zi_dot: Vec<f64> = model.independent().iter().map(|&k| zdot_full[k]).collect();
        let mut y0 = zi;
        y0.extend_from_slice(&zi_dot);
        // Settle the warm start of the dependent coordinates at the initial state, so that a
        // reset reproduces a fresh simulation bit for bit.
        let mut acc = vec![0.0; n];
        vm.evaluate(&y0[..n], &y0[n..], &mut acc)?;
        let static_damper = vm.damper_lengths();
        let tyre_reach_m = cfg
            .tyre
            .enveloping
            .as_ref()
            .map_or(r, |c| r.max(0.5 * c.cam_spacing_m + c.cam_half_length_m));
        let initial_vehicle = vm.clone();
        let mut sim = Simulation {
            settings: *settings,
            vehicle: vm,
            initial_vehicle,
            n,
            y: y0.clone(),
            y0,
            integrator: settings.integrator,
            k: [
                vec![0.0; 2 * n],
                vec![0.0; 2 * n],
                vec![0.0; 2 * n],
                vec![0.0; 2 * n],
            ],
            y_stage: vec![0.0; 2 * n],
            k0_cmd: f64::NAN,
            floor_step: settings.physics_step_s,
            tyre_reach_m,
            grid: [Outputs::default(); 2],
            grid_len: 0,
            evaluations: 0,
            time: 0.0,
            static_cg_z,
            static_damper,
            outputs: Outputs::default(),
            initial_outputs: Outputs::default(),
        };
        sim.refresh(0.0)?;
        sim.evaluations = 0;
        sim.initial_outputs = sim.outputs;
        Ok(sim)
    }

    /// Back to the initial state, bit for bit as a fresh [`Simulation::new`].
    pub fn reset(&mut self) {
        self.vehicle.clone_from(&self.initial_vehicle);
        self.y.copy_from_slice(&self.y0);
        self.time = 0.0;
        self.outputs = self.initial_outputs;
        self.k0_cmd = f64::NAN;
        // The initial vehicle's slip floor is that of physics_step_s.
        self.floor_step = self.settings.physics_step_s;
        self.grid_len = 0;
        self.evaluations = 0;
    }

    /// Makes the dampers continuously variable (see [`crate::vehicle::damper`]), settled at the
    /// normalised commands `u` (FL, FR, RL, RR) at time 0; [`Simulation::reset`] returns to that
    /// state. An error (the vehicle file has no `semi_active_damper` tables) changes nothing.
    pub fn enable_semi_active_dampers(&mut self, u: [f64; 4]) -> Result<(), CoreError> {
        self.initial_vehicle.enable_semi_active_dampers(u, 0.0)?;
        self.vehicle.clone_from(&self.initial_vehicle);
        self.reset();
        self.refresh(0.0)?;
        self.initial_outputs = self.outputs;
        Ok(())
    }

    /// Commands the normalised damping per corner (FL, FR, RL, RR; clamped to [0, 1]) from now
    /// on. Passive dampers: nothing.
    pub fn command_dampers(&mut self, u: [f64; 4]) {
        if self.vehicle.command_dampers(u, self.time) {
            // A zero-lag coefficient jumped: the reused evaluation is stale.
            self.k0_cmd = f64::NAN;
        }
    }

    /// Chooses the integration method for the following steps (default: the settings', RK4
    /// unless they say otherwise). The stability check (`crate::stability`) reads it.
    pub fn set_integrator(&mut self, integrator: Integrator) {
        self.integrator = integrator;
        self.settings.integrator = integrator;
    }

    /// The integration method.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }

    /// The settings.
    pub fn settings(&self) -> &SimSettings {
        &self.settings
    }

    /// The vehicle model.
    pub fn vehicle(&self) -> &VehicleModel {
        &self.vehicle
    }

    /// The road.
    pub fn road(&self) -> &Road {
        self.vehicle.road()
    }

    /// Wheelbase, m.
    pub fn wheelbase(&self) -> f64 {
        self.vehicle.config().wheelbase_m()
    }

    /// The outputs after the last step.
    pub fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    /// The integrated state [z_i; z_i'].
    pub fn state(&self) -> &[f64] {
        &self.y
    }

    /// Evaluates f(y) into k[0] and the outputs from that evaluation.
    fn refresh(&mut self, a_cmd: f64) -> Result<(), CoreError> {
        let n = self.n;
        self.vehicle.set_command(a_cmd);
        self.vehicle.set_time(self.time);
        let (vel, acc) = self.k[0].split_at_mut(n);
        vel.copy_from_slice(&self.y[n..]);
        self.evaluations += 1;
        self.vehicle.evaluate(&self.y[..n], &self.y[n..], acc)?;
        self.k0_cmd = a_cmd;
        self.measure(a_cmd);
        Ok(())
    }

    fn measure(&mut self, a_cmd: f64) {
        let vm = &self.vehicle;
        let m = vm.model();
        let ch = vm.bodies().chassis;
        let cg = vm.cg_local();
        let p = m.point_position(ch, cg);
        let v = m.point_velocity(ch, cg);
        let a = m.point_acceleration(ch, cg);
        let w = m.angular_velocity(ch);
        let wheels = vm.bodies().wheel;
        let wx = |i: usize| m.body_position(wheels[i]).x;
        let dl = vm.damper_lengths();
        let pitch_z = m.coord_index(ch, 4);
        self.outputs = Outputs {
            time: self.time,
            x: p.x,
            speed: v.x,
            accel_x: a.x,
            cg_accel_z: a.z,
            cg_disp_z: p.z - self.static_cg_z,
            cg_vel_z: v.z,
            pitch: m.coordinates()[pitch_z],
            pitch_rate: w.y,
            seat_accel_z: m.point_acceleration(ch, vm.seat_local()).z,
            front_axle_x: 0.5 * (wx(0) + wx(1)),
            rear_axle_x: 0.5 * (wx(2) + wx(3)),
            suspension_travel: [0, 1, 2, 3].map(|i| dl[i] - self.static_damper[i]),
            tyre_load: vm.tyre_forces().map(|t| t.normal_load),
            constraint_residual: m.constraint_residual(),
            a_cmd,
        };
    }

    /// One step of `physics_step_s` with the chosen [`Integrator`] and the command
    /// `a_cmd_m_per_s2` held. On a non-finite state the step is refused with
    /// [`CoreError::NonFinite`] and the state is left at its last finite value. Always one
    /// step of `physics_step_s`, whatever the [`PhysicsSchedule`] ([`Simulation::advance`]
    /// follows it).
    pub fn step(&mut self, a_cmd_m_per_s2: f64) -> Result<(), CoreError> {
        self.step_grid(a_cmd_m_per_s2, 1)
    }

    /// One step of `grid_steps` (1 or 2) times `physics_step_s`; see [`Simulation::step`].
    fn step_grid(&mut self, a_cmd_m_per_s2: f64, grid_steps: usize) -> Result<(), CoreError> {
        if !a_cmd_m_per_s2.is_finite() {
            return Err(CoreError::invalid("a_cmd", a_cmd_m_per_s2, "finite"));
        }
        let n2 = 2 * self.n;
        let n = self.n;
        let base = self.settings.physics_step_s;
        let h = if grid_steps == 2 { 2.0 * base } else { base };
        let t0 = self.time;
        if self.floor_step.to_bits() != h.to_bits() {
            // Every evaluation of a step uses the slip floor of that step (the wheel-spin mode
            // is bounded by 1.5 / h, inside Heun's region at 2h only with the floor of 2h).
            self.vehicle.set_slip_floor_step(h);
            self.floor_step = h;
            self.k0_cmd = f64::NAN;
        }
        if self.k0_cmd.to_bits() != a_cmd_m_per_s2.to_bits() {
            self.refresh(a_cmd_m_per_s2)?;
        }
        self.vehicle.set_command(a_cmd_m_per_s2);
        let (a, b) = self.integrator.tableau();
        for (s, row) in a.iter().enumerate() {
            self.y_stage[..n2].copy_from_slice(&self.y);
            for (kj, &aj) in self.k.iter().zip(row.iter()) {
                if aj != 0.0 {
                    let c = aj * h;
                    for (ys, kv) in self.y_stage.iter_mut().zip(kj) {
                        *ys += c * kv;
                    }
                }
            }
            let (vel, acc) = self.k[s + 1].split_at_mut(n);
            vel.copy_from_slice(&self.y_stage[n..]);
            // The stage's time, for the damper lags (crate::vehicle::damper).
            self.vehicle
                .set_time(self.time + h * row.iter().sum::<f64>());
            self.evaluations += 1;
            self.vehicle
                .evaluate(&self.y_stage[..n], &self.y_stage[n..], acc)
                .map_err(|e| self.non_finite_or(e))?;
        }
        if self.integrator == Integrator::Rk4 {
            // Written out as before, so RK4 trajectories stay bit-identical.
            for i in 0..n2 {
                self.y_stage[i] = self.y[i]
                    + h / 6.0
                        * (self.k[0][i] + 2.0 * self.k[1][i] + 2.0 * self.k[2][i] + self.k[3][i]);
            }
        } else {
            for i in 0..n2 {
                let mut d = 0.0;
                for (kj, &bj) in self.k.iter().zip(b) {
                    d += bj * kj[i];
                }
                self.y_stage[i] = self.y[i] + h * d;
            }
        }
        if let Some(i) = self.y_stage.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                time: self.time + h,
                what: format!("state component {i}"),
            });
        }
        std::mem::swap(&mut self.y, &mut self.y_stage);
        // Grid step by grid step, so that the times are the fixed schedule's to the bit.
        for _ in 0..grid_steps {
            self.time += base;
        }
        if let Err(e) = self.refresh(a_cmd_m_per_s2) {
            // Roll back so the simulation stays at its last good state.
            std::mem::swap(&mut self.y, &mut self.y_stage);
            self.time = t0;
            self.k0_cmd = f64::NAN;
            return Err(self.non_finite_or(e));
        }
        let o = &self.outputs;
        if !(o.cg_accel_z.is_finite() && o.speed.is_finite() && o.cg_disp_z.is_finite()) {
            return Err(CoreError::NonFinite {
                time: self.time,
                what: "outputs".into(),
            });
        }
        Ok(())
    }

    /// Advances `max_grid_steps.min(2)` grid steps of `physics_step_s` with the command
    /// `a_cmd_m_per_s2` held, or one where the schedule asks for the fine step, and returns how
    /// many it took; [`Simulation::grid_outputs`] then holds the outputs of each grid point.
    /// With [`PhysicsSchedule::Fixed`] this is [`Simulation::step`]. The caller passes 1 where
    /// the command may change after the next grid step (a control-period boundary, a command
    /// that depends on the state) or the run may stop there, so that a double step never
    /// spans either. On an error nothing is taken (see [`Simulation::step`]).
    pub fn advance(
        &mut self,
        a_cmd_m_per_s2: f64,
        max_grid_steps: usize,
    ) -> Result<usize, CoreError> {
        let k = if max_grid_steps >= 2 && self.double_step_allowed() {
            2
        } else {
            1
        };
        // Kept only for a double step (the fixed schedule copies nothing more than before).
        let before = (k == 2).then_some(self.outputs);
        self.grid_len = 0;
        self.step_grid(a_cmd_m_per_s2, k)?;
        if let Some(before) = before {
            let t_mid = before.time + self.settings.physics_step_s;
            self.grid[0] = Outputs::midpoint(&before, &self.outputs, t_mid);
            self.grid[1] = self.outputs;
        } else {
            self.grid[0] = self.outputs;
        }
        self.grid_len = k;
        Ok(k)
    }

    /// The outputs of the grid points of the last [`Simulation::advance`], in time order (the
    /// last is [`Simulation::outputs`]; a double step's first is interpolated).
    pub fn grid_outputs(&self) -> &[Outputs] {
        &self.grid[..self.grid_len]
    }

    /// [`Simulation::grid_outputs`] by value (the buffer and its length), for a caller that
    /// updates its own state while reading them.
    pub fn grid_outputs_copy(&self) -> ([Outputs; 2], usize) {
        (self.grid, self.grid_len)
    }

    /// Derivative evaluations of the vehicle since [`Simulation::new`] or the last
    /// [`Simulation::reset`] (the work of the steps, counted; the static set-up excluded).
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// The schedule (see [`PhysicsSchedule`]).
    pub fn physics_schedule(&self) -> PhysicsSchedule {
        self.settings.physics_schedule
    }

    /// Whether the next step may be a double one: the obstacle schedule with Heun, and both
    /// tracks flat wherever any tyre can reach during it (its reach, the margins, the travel).
    fn double_step_allowed(&self) -> bool {
        if self.settings.physics_schedule != PhysicsSchedule::Obstacle
            || self.integrator != Integrator::Heun2
        {
            return false;
        }
        let road = self.vehicle.road();
        let travel = self.outputs.speed.abs() * 2.0 * self.settings.physics_step_s;
        let model = self.vehicle.model();
        self.vehicle.bodies().wheel.iter().all(|&w| {
            // The positions are those of the last evaluation, at the current state.
            let x = model.body_position(w).x;
            road.is_flat_between(
                x - self.tyre_reach_m - OBSTACLE_MARGIN_BEHIND_M - travel,
                x + self.tyre_reach_m + OBSTACLE_MARGIN_AHEAD_M + travel,
            )
        })
    }

    /// A copy set up as if its physics step were the obstacle schedule's double step (slip
    /// floor included), for the stability check of that step (`crate::stability`).
    pub(crate) fn with_double_step(&self) -> Simulation {
        let mut s = self.clone();
        s.settings.physics_step_s *= 2.0;
        s.vehicle.set_slip_floor_step(s.settings.physics_step_s);
        s.floor_step = s.settings.physics_step_s;
        s
    }

    fn non_finite_or(&self, e: CoreError) -> CoreError {
        match e {
            CoreError::ConstraintsNotConverged { .. } | CoreError::Singular(_) => {
                CoreError::NonFinite {
                    time: self.time,
                    what: e.to_string(),
                }
            }
            other => other,
        }
    }

    /// Whether the rear axle is past the end of the road section.
    pub fn past_road_end(&self) -> bool {
        self.outputs.rear_axle_x > self.road().end_x()
    }

    /// Runs to the end of the road (or `time_limit_s`) with a driver that maps the outputs to a
    /// command every `control_period_s` (held in between), recording a trace every
    /// `trace_every` steps (0: none).
    pub fn run(
        &mut self,
        mut driver: impl FnMut(&Outputs) -> f64,
        control_period_s: f64,
        time_limit_s: f64,
        trace_every: usize,
    ) -> Result<RunResult, CoreError> {
        let h = self.settings.physics_step_s;
        let steps_per_control = ((control_period_s / h).round() as usize).max(1);
        let mut peaks = BumpPeakTracker::new(self.road());
        let mut comfort = ComfortAccumulator::new(1.0 / h)?;
        let mut seat = ComfortAccumulator::new(1.0 / h)?;
        let mut trace = Vec::new();
        let first_start = self
            .road()
            .bumps()
            .first()
            .map(|b| b.start_x())
            .unwrap_or(0.0);
        let last_end = self.road().bumps().last().map(|b| b.end_x()).unwrap_or(0.0);
        let (mut t_enter, mut t_leave) = (None, None);
        let mut max_residual: f64 = 0.0;
        let mut min_load = f64::INFINITY;
        let mut a_cmd = 0.0;
        let mut step = 0usize;
        let record = |o: &Outputs, trace: &mut Vec<Outputs>| trace.push(*o);
        if trace_every > 0 {
            record(&self.outputs, &mut trace);
        }
        let end_x = self.road().end_x();
        while !self.past_road_end() && self.time < time_limit_s {
            if step.is_multiple_of(steps_per_control) {
                a_cmd = driver(&self.outputs);
            }
            // A double step must not span a command change, nor the end of the loop (the
            // time limit, the rear axle passing the road's end after its first grid step).
            let to_boundary = steps_per_control - step % steps_per_control;
            let o = &self.outputs;
            let may_end = self.time + h >= time_limit_s
                || o.rear_axle_x + 2.0 * h * o.speed.abs() + 0.01 > end_x;
            let max_steps = if may_end { 1 } else { to_boundary };
            self.advance(a_cmd, max_steps)?;
            for o in &self.grid[..self.grid_len] {
                step += 1;
                peaks.record(o.front_axle_x, o.cg_accel_z, o.cg_disp_z);
                comfort.push(o.cg_accel_z);
                seat.push(o.seat_accel_z);
                max_residual = max_residual.max(o.constraint_residual);
                min_load = o.tyre_load.iter().fold(min_load, |m, &l| m.min(l));
                if t_enter.is_none() && o.front_axle_x >= first_start {
                    t_enter = Some(o.time);
                }
                if t_leave.is_none() && o.rear_axle_x >= last_end {
                    t_leave = Some(o.time);
                }
                if trace_every > 0 && step.is_multiple_of(trace_every) {
                    record(o, &mut trace);
                }
            }
        }
        let p = peaks.peaks();
        let traverse = match (t_enter, t_leave) {
            (Some(a), Some(b)) => b - a,
            _ => f64::NAN,
        };
        Ok(RunResult {
            summary: RunSummary {
                accel_peaks: p.accel.clone(),
                mean_accel_peak: p.mean_accel,
                displacement_peaks: p.displacement.clone(),
                mean_displacement_peak: p.mean_displacement,
                traverse_time_s: traverse,
                final_speed_m_per_s: self.outputs.speed,
                final_time_s: self.time,
                completed: self.past_road_end(),
                comfort: comfort.metrics(),
                seat_comfort: seat.metrics(),
                max_constraint_residual: max_residual,
                min_tyre_load_n: min_load,
            },
            trace,
        })
    }
}

/// The paper's metrics of one run, and more.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Peak |CG vertical acceleration| in each bump's window, m/s^2.
    pub accel_peaks: Vec<f64>,
    /// Their mean (the paper's "mean value"), m/s^2.
    pub mean_accel_peak: f64,
    /// Peak |CG vertical displacement from static| in each bump's window, m.
    pub displacement_peaks: Vec<f64>,
    /// Their mean (the paper's z_c), m.
    pub mean_displacement_peak: f64,
    /// From the front axle reaching the first bump to the rear axle leaving the last, s.
    pub traverse_time_s: f64,
    /// Forward speed at the end of the run, m/s.
    pub final_speed_m_per_s: f64,
    /// Simulated time at the end of the run, s.
    pub final_time_s: f64,
    /// Whether the rear axle passed the end of the road (false: time limit).
    pub completed: bool,
    /// ISO 2631-1 metrics of the CG vertical acceleration.
    pub comfort: ComfortMetrics,
    /// ISO 2631-1 metrics at the driver seat.
    pub seat_comfort: ComfortMetrics,
    /// Largest loop-closure residual over the run.
    pub max_constraint_residual: f64,
    /// Smallest tyre load over the run (0: a tyre left the ground), N.
    pub min_tyre_load_n: f64,
}

/// A run's summary and its recorded trace.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// The metrics.
    pub summary: RunSummary,
    /// The recorded outputs.
    pub trace: Vec<Outputs>,
}
