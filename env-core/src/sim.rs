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
}

impl Default for SimSettings {
    fn default() -> Self {
        SimSettings {
            physics_step_s: 1e-3,
            initial_speed_m_per_s: 25.0 / 3.6,
            run_in_m: 10.0,
            integrator: Integrator::Rk4,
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
            time: 0.0,
            static_cg_z,
            static_damper,
            outputs: Outputs::default(),
            initial_outputs: Outputs::default(),
        };
        sim.refresh(0.0)?;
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
    /// [`CoreError::NonFinite`] and the state is left at its last finite value.
    pub fn step(&mut self, a_cmd_m_per_s2: f64) -> Result<(), CoreError> {
        if !a_cmd_m_per_s2.is_finite() {
            return Err(CoreError::invalid("a_cmd", a_cmd_m_per_s2, "finite"));
        }
        let n2 = 2 * self.n;
        let n = self.n;
        let h = self.settings.physics_step_s;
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
        self.time += h;
        if let Err(e) = self.refresh(a_cmd_m_per_s2) {
            // Roll back so the simulation stays at its last good state.
            std::mem::swap(&mut self.y, &mut self.y_stage);
            self.time -= h;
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
        while !self.past_road_end() && self.time < time_limit_s {
            if step.is_multiple_of(steps_per_control) {
                a_cmd = driver(&self.outputs);
            }
            self.step(a_cmd)?;
            step += 1;
            let o = self.outputs;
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
                record(&o, &mut trace);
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
