//! The clipped-optimal semi-active baseline of `ridegym/SemiActive-v0` (issue 11): an LQR on
//! the full vehicle linearised from the simulator, a steady-state Kalman observer on the
//! observation, and the clipping of the wanted damper force to what the damper can give
//! (Butsuen 1989; Tseng & Hrovat 1990).
//!
//! # Linear model ([`LinearVehicle::linearise`])
//! The vehicle of the episode's settings on a flat road at the episode's initial speed, in the
//! cruise equilibrium (the simulation's start state, settled for 4 s with the passive
//! dampers), its dampers then set to 0 N s/m (they are the actuators). Its state
//! `[z_i; z_i']` (the 16 independent coordinates and their rates) is differentiated by central
//! differences of [`VehicleModel::evaluate_with_inputs`], the simulator's own state derivative,
//! with the inputs `F` (the ideal force along each damper's axis, pushing its mounts apart, N)
//! and the road height and vertical velocity under each tyre.
//! Steps: 1e-6 (m, rad) on positions and road heights, 1e-5 (m/s, rad/s) on rates, 10 N on the
//! forces. Central differences err by h^2 f''' / 6 and by round-off eps |f| / h: for lengths of
//! order 0.1-1 m the two balance near h = eps^(1/3) x 0.1 m ~ 1e-6 m; the loop-closure Newton
//! stops at |Phi| < 1e-12, a noise of 1e-12 / 1e-6 = 1e-6 relative; the forces enter linearly,
//! so their step only has to be far above round-off.
//!
//! Dropped: the chassis x and y and the wheel-spin angles (the flat road is invariant under
//! them: zero columns), and two rigid motions, each replaced by a relative rate: the yaw angle
//! (a yaw turns the velocity with it; the kept lateral velocity is the sideslip one,
//! v_y - V psi) and the forward speed (a speed change rolls the wheels with it; the kept spin
//! rates are relative to rolling, w - v / r). Both are integrators (eigenvalue ~0) that no
//! damper force reaches, which would make the Riccati equations unsolvable. What is not
//! dropped, and why (measured by the pulse test): holding the spin rates, or the speed with
//! absolute spin rates, leaves a first-order error (the wheel centre moves fore and aft with the
//! suspension, and a held spin turns that into slip): the linear rear travel after a front
//! pulse was off by 94 % with spins and speed held (from the unsettled start state), 5 % with
//! the speed held and absolute spins (settled), 0.6 % at 200 N and twice that at 400 N (second
//! order) as done here. Kept: 9 positions and 15 rates.
//!
//! Road: each tyre's road height h_i is a state, `h_i' = -omega_c h_i + w_i` with w_i white:
//! ISO 8608's `G_d(n) ~ n^-2` is a white road velocity at constant speed, and omega_c =
//! 2 pi 0.011 cycles/m x V is the lower end of ISO 8608's band (it keeps the road states
//! stable, hence the Riccati equations solvable). The two-sided intensity of w is
//! `2 pi^2 n0^2 G_d(n0) V` (m^2/s; ISO class C, n0 = 0.1 cycles/m).
//!
//! # LQR ([`ClippedLqr`])
//! Cost `integral (a^2 / a_ref^2 + sum s_i^2 / s_max^2 + sum t_i^2 / t_max^2 + sum F_i^2 /
//! F_max^2) dt` with a the chassis vertical acceleration at the CG (a = C x + D F: the force
//! appears in it, hence the cross-weighted form), s_i the damper extensions, t_i the tyre
//! deflections (wheel centre height above the road); a_ref = 1 m/s^2 and (F_max, s_max,
//! t_max) the parameters (Bryson's rule). Solved by [`lqr_gain`] on the transformed problem
//! `A - B R^-1 N^T`, `Q - N R^-1 N^T`; `K = R^-1 (B^T P + N^T)`, `F* = -K x_hat`.
//!
//! # Estimator
//! A steady-state Kalman filter on the 18 measured signals of the observation (body vertical
//! velocity and acceleration at the four top mounts, damper extensions and rates, roll and
//! pitch rates), on the model sampled at the control period (Van Loan's exponential for the
//! noise), its gain the fixed point of the discrete Riccati recursion, found by doubling. (The
//! continuous dual CARE was tried first: with the 2 MN/m tyres its Hamiltonian is too badly
//! scaled for the solver's eigenvalue iteration.) Each step: correct the prior with y_k, act on
//! the posterior, predict the next prior with the damper force held. The force the filter is
//! told is what the dampers give, `-c(u_eff) L'`, u_eff the valve lag's output tracked from
//! the commands the observation reports. Sensor noise (one sigma per sample): 0.005 m/s,
//! 0.05 m/s^2, 0.5 mm, 0.005 m/s, 0.002 rad/s, chosen before any run as the float32
//! observation's model error, not tuned. The feedthrough of the road velocity into the
//! accelerations (tyre damping) is left out of the filter's noise model.
//!
//! # Clipping
//! Per corner, `c = F* / (-L')` where `F* L' < 0` (the damper can give F*: dissipative), else
//! c_min; clipped to [c_min, c_max]; in rebound with a rebound/compression ratio other than 1
//! the compression coefficient `c / ratio` is commanded ([`clipped_coefficient`]).

use nalgebra::linalg::balancing::balance_parlett_reinsch;
use nalgebra::{DMatrix, DVector};
use ridegym_core::env::SemiActiveSettings;
use ridegym_core::env::semi_active::{OBSERVATION_FIELDS, scale};
use ridegym_core::iso8608::{N0_CYCLES_PER_M, RoadClass};
use ridegym_core::road::Road;
use ridegym_core::sim::{SimSettings, Simulation};
use ridegym_core::vehicle::{SemiActiveDamperConfig, VehicleInputs, VehicleModel};

use crate::policy::PolicyError;
use crate::riccati::{care_residual, lqr_gain};
use crate::semi_active::DampingPolicy;

/// Finite-difference step on positions (m, rad) and road heights (m).
const POSITION_STEP: f64 = 1e-6;
/// Finite-difference step on rates (m/s, rad/s) and road velocities (m/s).
const RATE_STEP: f64 = 1e-5;
/// Finite-difference step on the damper forces, N.
const FORCE_STEP_N: f64 = 10.0;
/// Settling time of the cruise equilibrium, s (the passive body modes decay in ~1 s).
const SETTLE_S: f64 = 4.0;
/// Lower end of the ISO 8608 band, cycles/m: the road states' corner.
const ISO_BAND_LOW_CYCLES_PER_M: f64 = 0.011;
/// Comfort reference of the cost, m/s^2.
const ACCEL_REF_M_PER_S2: f64 = 1.0;

/// The 18 measured signals, in [`LinearVehicle::measured`]'s rows: the observation's fields
/// before `speed` (one list of names, the env's).
pub const MEASURED: &[&str] = OBSERVATION_FIELDS.as_slice().split_at(18).0;
/// Scales of the measured signals in the observation (its fields 0-17).
const MEASURED_SCALE: [f64; 18] = [
    scale::BODY_VEL_M_PER_S,
    scale::BODY_VEL_M_PER_S,
    scale::BODY_VEL_M_PER_S,
    scale::BODY_VEL_M_PER_S,
    scale::BODY_ACCEL_M_PER_S2,
    scale::BODY_ACCEL_M_PER_S2,
    scale::BODY_ACCEL_M_PER_S2,
    scale::BODY_ACCEL_M_PER_S2,
    scale::TRAVEL_M,
    scale::TRAVEL_M,
    scale::TRAVEL_M,
    scale::TRAVEL_M,
    scale::TRAVEL_RATE_M_PER_S,
    scale::TRAVEL_RATE_M_PER_S,
    scale::TRAVEL_RATE_M_PER_S,
    scale::TRAVEL_RATE_M_PER_S,
    scale::ANGULAR_RATE_RAD_PER_S,
    scale::ANGULAR_RATE_RAD_PER_S,
];
/// Sensor noise, one sigma per sample, in the units of [`MEASURED`] (module docs).
const SENSOR_SIGMA: [f64; 5] = [0.005, 0.05, 0.5e-3, 0.005, 0.002];
/// First observation index of the damper rates.
const OBS_TRAVEL_RATE: usize = 12;
/// First observation index of the last commands.
const OBS_COMMAND: usize = 19;

/// Outputs of [`LinearVehicle`]: the weighted ones (CG acceleration, damper extensions, tyre
/// deflections: 9) then the measured ones (18).
const N_WEIGHTED: usize = 9;
const N_OUTPUTS: usize = N_WEIGHTED + 18;

/// The vehicle linearised about its operating point (module docs): `x' = A x + B F + G_h h +
/// G_v h'` with x the kept states' deviations, F the damper forces (N), h the road heights (m);
/// outputs `y = C x + D F + E_h h`.
#[derive(Debug, Clone)]
pub struct LinearVehicle {
    /// Names of the kept states (`z[k]` / `z'[k]`, k the coordinate index).
    pub states: Vec<String>,
    /// State matrix (1/s, 1/s^2).
    pub a: DMatrix<f64>,
    /// Damper-force input (per N).
    pub b: DMatrix<f64>,
    /// Road-height input (per m).
    pub g_height: DMatrix<f64>,
    /// Road-velocity input (per m/s).
    pub g_velocity: DMatrix<f64>,
    /// Outputs: CG vertical acceleration (m/s^2), damper extensions (m), wheel-centre heights
    /// above the road (m), then [`MEASURED`].
    pub c: DMatrix<f64>,
    /// Outputs' force feedthrough.
    pub d: DMatrix<f64>,
    /// Outputs' road-height feedthrough.
    pub e_height: DMatrix<f64>,
    /// The outputs at the operating point (the measured travels from the start state's
    /// damper lengths, as the observation's).
    pub outputs_at_rest: DVector<f64>,
    /// Largest |A[kept, dropped] x| over the dropped states (1/s^2 per unit): how much the
    /// dropped states would feed the kept ones (a check of the reduction).
    pub dropped_coupling: f64,
    /// Index (into the full state [z_i; z_i']) of each kept state.
    kept: Vec<usize>,
    /// Full-state indices of the chassis yaw angle and lateral velocity, and the kept index of
    /// the yaw rate (the sideslip form, module docs).
    yaw: Option<(usize, usize, usize)>,
    /// Full-state index of the forward speed and, per wheel, of its spin rate with the
    /// rolling ratio spin / speed (1/m) of the operating point.
    forward: Option<(usize, Vec<(usize, f64)>)>,
    /// The operating point [z_i; z_i'] and the model at it.
    y0: Vec<f64>,
    vehicle: VehicleModel,
}

fn core(e: ridegym_core::CoreError) -> PolicyError {
    PolicyError::Core(e)
}

impl LinearVehicle {
    /// Linearises the vehicle of `settings` at its initial speed (module docs).
    pub fn linearise(settings: &SemiActiveSettings) -> Result<Self, PolicyError> {
        let ep = &settings.episode;
        let passive = ep.vehicle_config()?;
        let road = Road::flat(1000.0).map_err(core)?;
        let sim_settings = SimSettings {
            physics_step_s: ep.physics_step_s,
            initial_speed_m_per_s: ep.initial_speed_kmh / 3.6,
            run_in_m: 10.0,
            integrator: ep.integrator,
            // The linearisation needs the fixed step (its discrete model is of one step).
            physics_schedule: Default::default(),
        };
        // The cruise equilibrium: the start state (static at rest, set rolling) settled with
        // the passive dampers, so that the unperturbed linear and nonlinear motions both stay
        // at rest (a drifting operating point would leave a first-order error).
        let mut settle = Simulation::new(&passive, &road, &sim_settings).map_err(core)?;
        let steps = (SETTLE_S / ep.physics_step_s).round() as usize;
        for _ in 0..steps {
            settle.step(0.0).map_err(core)?;
        }
        let mut cfg = passive;
        cfg.front.damper_n_s_per_m = 0.0;
        cfg.rear.damper_n_s_per_m = 0.0;
        let sim = Simulation::new(&cfg, &road, &sim_settings).map_err(core)?;
        let vehicle = sim.vehicle().clone();
        // The env measures the travel from the damper lengths of the start state.
        let static_lengths = sim.vehicle().damper_lengths();
        let y0 = settle.state().to_vec();
        let n = vehicle.dof();
        let model = vehicle.model();
        let ch = vehicle.bodies().chassis;
        let coord = |k: usize| model.independent().iter().position(|&z| z == k);
        let spins: Vec<usize> = vehicle
            .spin_coords()
            .iter()
            .filter_map(|&k| coord(k))
            .collect();
        let cx = coord(model.coord_index(ch, 0));
        let cy = coord(model.coord_index(ch, 1));
        let cyaw = coord(model.coord_index(ch, 5));
        let mut kept = Vec::new();
        let mut states = Vec::new();
        let indep = model.independent().to_vec();
        for i in 0..n {
            let p = Some(i);
            if p != cx && p != cy && p != cyaw && !spins.contains(&i) {
                kept.push(i);
                states.push(format!("z[{}]", indep[i]));
            }
        }
        // Every rate but the forward speed's stays; the spin rates relative to rolling at the
        // current speed (module docs).
        for (i, z) in indep.iter().enumerate() {
            if Some(i) != cx {
                kept.push(n + i);
                states.push(format!("z'[{z}]"));
            }
        }
        let rolling = match cx {
            Some(x) => {
                let v = y0[n + x];
                spins
                    .iter()
                    .map(|&w| (n + w, if v != 0.0 { y0[n + w] / v } else { 0.0 }))
                    .collect()
            }
            None => Vec::new(),
        };
        let yaw = match (cy, cyaw) {
            (Some(y), Some(psi)) => kept
                .iter()
                .position(|&k| k == n + psi)
                .map(|rate| (psi, n + y, rate)),
            _ => None,
        };
        let mut lin = LinearVehicle {
            forward: cx.map(|x| (n + x, rolling)),
            yaw,
            states,
            a: DMatrix::zeros(0, 0),
            b: DMatrix::zeros(0, 0),
            g_height: DMatrix::zeros(0, 0),
            g_velocity: DMatrix::zeros(0, 0),
            c: DMatrix::zeros(0, 0),
            d: DMatrix::zeros(0, 0),
            e_height: DMatrix::zeros(0, 0),
            outputs_at_rest: DVector::zeros(N_OUTPUTS),
            dropped_coupling: 0.0,
            kept,
            y0,
            vehicle,
        };
        lin.differentiate()?;
        for (i, l) in static_lengths.iter().enumerate() {
            lin.outputs_at_rest[N_WEIGHTED + 8 + i] -= l;
        }
        Ok(lin)
    }

    /// The forward speed of the operating point, m/s.
    pub fn speed(&self) -> f64 {
        let n = self.y0.len() / 2;
        self.vehicle
            .model()
            .independent()
            .iter()
            .position(|&k| {
                k == self
                    .vehicle
                    .model()
                    .coord_index(self.vehicle.bodies().chassis, 0)
            })
            .map(|i| self.y0[n + i])
            .unwrap_or(0.0)
    }

    /// Number of kept states.
    pub fn n_states(&self) -> usize {
        self.kept.len()
    }

    /// The full state derivative and the outputs at the full state `y` with `inputs`.
    pub fn evaluate(
        &mut self,
        y: &[f64],
        inputs: &VehicleInputs,
        y_dot: &mut [f64],
        outputs: &mut [f64],
    ) -> Result<(), PolicyError> {
        let n = self.vehicle.dof();
        let vm = &mut self.vehicle;
        y_dot[..n].copy_from_slice(&y[n..]);
        vm.evaluate_with_inputs(&y[..n], &y[n..], inputs, &mut y_dot[n..])
            .map_err(core)?;
        let m = vm.model();
        let ch = vm.bodies().chassis;
        let wheels = vm.bodies().wheel;
        let (vz, az) = vm.corner_body_vertical();
        let lengths = vm.damper_lengths();
        let rates = vm.damper_rates();
        let w = m.angular_velocity(ch);
        outputs[0] = m.point_acceleration(ch, vm.cg_local()).z;
        for i in 0..4 {
            outputs[1 + i] = lengths[i];
            outputs[5 + i] = m.body_position(wheels[i]).z - inputs.road_lift_m[i];
            outputs[N_WEIGHTED + i] = vz[i];
            outputs[N_WEIGHTED + 4 + i] = az[i];
            outputs[N_WEIGHTED + 8 + i] = lengths[i];
            outputs[N_WEIGHTED + 12 + i] = rates[i];
        }
        outputs[N_WEIGHTED + 16] = w.x;
        outputs[N_WEIGHTED + 17] = w.y;
        Ok(())
    }

    /// The operating point [z_i; z_i'].
    pub fn operating_point(&self) -> &[f64] {
        &self.y0
    }

    /// Index (into the full state) of each kept state.
    pub fn kept(&self) -> &[usize] {
        &self.kept
    }

    fn differentiate(&mut self) -> Result<(), PolicyError> {
        let n2 = self.y0.len();
        let n = n2 / 2;
        let ns = self.kept.len();
        let mut yd_p = vec![0.0; n2];
        let mut yd_m = vec![0.0; n2];
        let mut o_p = vec![0.0; N_OUTPUTS];
        let mut o_m = vec![0.0; N_OUTPUTS];
        let mut rest = vec![0.0; N_OUTPUTS];
        let y0 = self.y0.clone();
        let forward = self.forward.clone();
        self.evaluate(&y0, &VehicleInputs::default(), &mut yd_p, &mut rest)?;
        self.outputs_at_rest = DVector::from_vec(rest);
        // One central-difference column: (state rows, output rows) of d/dp.
        let mut column = |lin: &mut Self,
                          perturb: &dyn Fn(&mut Vec<f64>, &mut VehicleInputs, f64),
                          h: f64|
         -> Result<(Vec<f64>, Vec<f64>), PolicyError> {
            let mut y = y0.clone();
            let mut u = VehicleInputs::default();
            perturb(&mut y, &mut u, h);
            lin.evaluate(&y, &u, &mut yd_p, &mut o_p)?;
            let mut y = y0.clone();
            let mut u = VehicleInputs::default();
            perturb(&mut y, &mut u, -h);
            lin.evaluate(&y, &u, &mut yd_m, &mut o_m)?;
            let mut ds: Vec<f64> = (0..n2).map(|r| (yd_p[r] - yd_m[r]) / (2.0 * h)).collect();
            if let Some((vx, rolling)) = &forward {
                // Spin rates relative to rolling: (w - k v)' = w' - k v'.
                for &(w, k) in rolling {
                    ds[w] -= k * ds[*vx];
                }
            }
            let dout = (0..N_OUTPUTS)
                .map(|r| (o_p[r] - o_m[r]) / (2.0 * h))
                .collect();
            Ok((ds, dout))
        };
        let kept = self.kept.clone();
        let speed = self.speed();
        let mut a = DMatrix::zeros(ns, ns);
        let mut c = DMatrix::zeros(N_OUTPUTS, ns);
        let mut coupling: f64 = 0.0;
        for j in 0..n2 {
            let h = if j < n { POSITION_STEP } else { RATE_STEP };
            // A yaw turns the velocity with it: the rigid rotation the flat road cannot see.
            let turn = self
                .yaw
                .filter(|&(psi, _, _)| psi == j)
                .map(|(_, vy, _)| vy);
            // A change of speed keeps the relative spin rates: the wheels roll with it.
            let roll = forward
                .as_ref()
                .filter(|(vx, _)| *vx == j)
                .map(|(_, r)| r.clone());
            let perturb = |y: &mut Vec<f64>, _: &mut VehicleInputs, d: f64| {
                y[j] += d;
                if let Some(vy) = turn {
                    y[vy] += speed * d;
                }
                for &(w, k) in roll.iter().flatten() {
                    y[w] += k * d;
                }
            };
            let (ds, dout) = column(self, &perturb, h)?;
            match kept.iter().position(|&k| k == j) {
                Some(col) => {
                    for (r, &k) in kept.iter().enumerate() {
                        a[(r, col)] = ds[k];
                    }
                    for r in 0..N_OUTPUTS {
                        c[(r, col)] = dout[r];
                    }
                }
                None => {
                    // A dropped state: how much would it feed the kept accelerations?
                    for &k in kept.iter().filter(|&&k| k >= n) {
                        coupling = coupling.max(ds[k].abs());
                    }
                }
            }
        }
        let mut b = DMatrix::zeros(ns, 4);
        let mut gh = DMatrix::zeros(ns, 4);
        let mut gv = DMatrix::zeros(ns, 4);
        let mut d = DMatrix::zeros(N_OUTPUTS, 4);
        let mut eh = DMatrix::zeros(N_OUTPUTS, 4);
        for i in 0..4 {
            let perturb = |_: &mut Vec<f64>, u: &mut VehicleInputs, x: f64| {
                u.damper_force_n[i] += x;
            };
            let (ds, dout) = column(self, &perturb, FORCE_STEP_N)?;
            for (r, &k) in kept.iter().enumerate() {
                b[(r, i)] = ds[k];
            }
            d.set_column(i, &DVector::from_vec(dout));
            let perturb = |_: &mut Vec<f64>, u: &mut VehicleInputs, x: f64| {
                u.road_lift_m[i] += x;
            };
            let (ds, dout) = column(self, &perturb, POSITION_STEP)?;
            for (r, &k) in kept.iter().enumerate() {
                gh[(r, i)] = ds[k];
            }
            eh.set_column(i, &DVector::from_vec(dout));
            let perturb = |_: &mut Vec<f64>, u: &mut VehicleInputs, x: f64| {
                u.road_lift_rate_m_per_s[i] += x;
            };
            let (ds, _) = column(self, &perturb, RATE_STEP)?;
            for (r, &k) in kept.iter().enumerate() {
                gv[(r, i)] = ds[k];
            }
        }
        if let Some((_, vy, rate)) = self.yaw {
            // The kept lateral velocity is the sideslip one, v_y - V psi: its rate loses
            // V psi'.
            if let Some(row) = kept.iter().position(|&k| k == vy) {
                a[(row, rate)] -= speed;
            }
        }
        self.a = a;
        self.b = b;
        self.g_height = gh;
        self.g_velocity = gv;
        self.c = c;
        self.d = d;
        self.e_height = eh;
        self.dropped_coupling = coupling;
        Ok(())
    }

    /// The road-augmented model (module docs) at speed `v` (m/s): state `[x; h]`,
    /// `(A, B, G_w, C, D)` with `G_w` the white road velocity's input.
    pub fn with_road_states(&self, v: f64) -> AugmentedModel {
        let ns = self.n_states();
        let na = ns + 4;
        let omega_c = 2.0 * std::f64::consts::PI * ISO_BAND_LOW_CYCLES_PER_M * v.max(0.1);
        let mut a = DMatrix::zeros(na, na);
        a.view_mut((0, 0), (ns, ns)).copy_from(&self.a);
        a.view_mut((0, ns), (ns, 4))
            .copy_from(&(&self.g_height - &self.g_velocity * omega_c));
        for i in 0..4 {
            a[(ns + i, ns + i)] = -omega_c;
        }
        let mut b = DMatrix::zeros(na, 4);
        b.view_mut((0, 0), (ns, 4)).copy_from(&self.b);
        let mut g = DMatrix::zeros(na, 4);
        g.view_mut((0, 0), (ns, 4)).copy_from(&self.g_velocity);
        for i in 0..4 {
            g[(ns + i, i)] = 1.0;
        }
        let mut c = DMatrix::zeros(N_OUTPUTS, na);
        c.view_mut((0, 0), (N_OUTPUTS, ns)).copy_from(&self.c);
        // (The outputs' road-velocity feedthrough is left out: module docs.)
        c.view_mut((0, ns), (N_OUTPUTS, 4))
            .copy_from(&self.e_height);
        AugmentedModel {
            a,
            b,
            g,
            c,
            d: self.d.clone(),
        }
    }
}

/// The road-augmented linear model: `x' = A x + B F + G w`, `y = C x + D F`.
#[derive(Debug, Clone)]
pub struct AugmentedModel {
    /// State matrix.
    pub a: DMatrix<f64>,
    /// Damper-force input, per N.
    pub b: DMatrix<f64>,
    /// Road-velocity noise input, per m/s.
    pub g: DMatrix<f64>,
    /// Outputs (weighted 9, then measured 18).
    pub c: DMatrix<f64>,
    /// Force feedthrough.
    pub d: DMatrix<f64>,
}

/// The LQR weights as the largest acceptable values (Bryson's rule, module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LqrLimits {
    /// Damper force F_max, N, in [10, 1e5].
    pub force_n: f64,
    /// Damper extension s_max, m, in [1e-3, 1].
    pub travel_m: f64,
    /// Tyre deflection t_max, m, in [1e-4, 1].
    pub tyre_deflection_m: f64,
}

/// Allowed range of [`LqrLimits::force_n`], N.
pub const FORCE_RANGE_N: [f64; 2] = [10.0, 1e5];
/// Allowed range of [`LqrLimits::travel_m`], m.
pub const TRAVEL_RANGE_M: [f64; 2] = [1e-3, 1.0];
/// Allowed range of [`LqrLimits::tyre_deflection_m`], m.
pub const TYRE_DEFLECTION_RANGE_M: [f64; 2] = [1e-4, 1.0];

impl LqrLimits {
    /// Checked limits; a bad one is refused naming its key, value and range.
    pub fn new(force_n: f64, travel_m: f64, tyre_deflection_m: f64) -> Result<Self, PolicyError> {
        for (name, v, r) in [
            ("force_n", force_n, FORCE_RANGE_N),
            ("travel_m", travel_m, TRAVEL_RANGE_M),
            (
                "tyre_deflection_m",
                tyre_deflection_m,
                TYRE_DEFLECTION_RANGE_M,
            ),
        ] {
            if !(v.is_finite() && (r[0]..=r[1]).contains(&v)) {
                return Err(PolicyError::Invalid {
                    name: name.into(),
                    value: v.to_string(),
                    allowed: format!("a number in [{}, {}]", r[0], r[1]),
                });
            }
        }
        Ok(LqrLimits {
            force_n,
            travel_m,
            tyre_deflection_m,
        })
    }
}

/// The design: gain, observer and what was checked.
#[derive(Debug, Clone)]
pub struct LqrDesignReport {
    /// Feedback gain K (4 x states), `F* = -K x`.
    pub k: DMatrix<f64>,
    /// Relative CARE residual ||res|| / ||Q|| of the regulator's Riccati equation.
    pub care_residual: f64,
    /// The estimator.
    pub filter: KalmanFilter,
    /// Largest real part of the closed-loop regulator's eigenvalues, 1/s.
    pub slowest_regulator_pole: f64,
}

fn riccati_err(which: &str, e: crate::riccati::RiccatiError) -> PolicyError {
    PolicyError::Invalid {
        name: format!("lqr ({which})"),
        value: e.to_string(),
        allowed: "a solvable Riccati equation".into(),
    }
}

/// Designs the regulator and the filter for `m` with `limits` at speed `v` (m/s).
pub fn design(
    m: &AugmentedModel,
    limits: &LqrLimits,
    v: f64,
    period_s: f64,
) -> Result<LqrDesignReport, PolicyError> {
    // Weighted outputs.
    let cw = m.c.rows(0, N_WEIGHTED).into_owned();
    let dw = m.d.rows(0, N_WEIGHTED).into_owned();
    let mut wdiag = DVector::zeros(N_WEIGHTED);
    wdiag[0] = 1.0 / ACCEL_REF_M_PER_S2.powi(2);
    for i in 0..4 {
        wdiag[1 + i] = 1.0 / limits.travel_m.powi(2);
        wdiag[5 + i] = 1.0 / limits.tyre_deflection_m.powi(2);
    }
    let w = DMatrix::from_diagonal(&wdiag);
    // In the force unit F_max (u = F / F_max): B of order one, so that the rank tests of the
    // Riccati solver compare like with like (B per newton is ~1e-4 against ||A|| ~ 1e5).
    let f_max = limits.force_n;
    let b = &m.b * f_max;
    let dw = dw * f_max;
    let q = cw.transpose() * &w * &cw;
    let nq = cw.transpose() * &w * &dw;
    let r = DMatrix::identity(4, 4) + dw.transpose() * &w * &dw;
    let r = (&r + r.transpose()) * 0.5;
    let r_inv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| PolicyError::Invalid {
            name: "force_n".into(),
            value: limits.force_n.to_string(),
            allowed: "a weight that leaves R invertible".into(),
        })?;
    let a_t = &m.a - &b * &r_inv * nq.transpose();
    let q_t = &q - &nq * &r_inv * nq.transpose();
    // Balanced coordinates x = D x~ (Parlett-Reinsch): the stiff tyres put 1e5 beside 1 in A,
    // which the eigenvalue iterations of the solver do not survive.
    let (a_b, d_mat, d_inv) = balanced(&a_t);
    let b_b = &d_inv * &b;
    let q_b = &d_mat * &q_t * &d_mat;
    // Scaling Q and R by one alpha scales P and leaves K: alpha puts B R^-1 B^T and Q at one
    // size in the Hamiltonian, whose eigenvalue iteration fails when they are far apart.
    let alpha =
        ((&b_b * &r_inv * b_b.transpose()).norm() / q_b.norm().max(f64::MIN_POSITIVE)).sqrt();
    let q_b = (&q_b + q_b.transpose()) * (0.5 * alpha);
    let r_s = &r * alpha;
    // nalgebra's Schur iteration stalls on some of these Hamiltonians as they come, not on the
    // same problem with its states in reverse order (x = J x'): try both.
    let nb = a_b.nrows();
    let j = DMatrix::from_fn(nb, nb, |r, c| if r + c == nb - 1 { 1.0 } else { 0.0 });
    let attempt = |order: &DMatrix<f64>| {
        let a_o = order * &a_b * order;
        let b_o = order * &b_b;
        let q_o = order * &q_b * order;
        lqr_gain(&a_o, &b_o, &q_o, &r_s).map(|l| {
            let res = care_residual(&a_o, &b_o, &q_o, &r_s, &l.p)
                .map(|x| x.norm() / q_o.norm().max(f64::MIN_POSITIVE))
                .unwrap_or(f64::INFINITY);
            (l.k * order, res, l.closed_loop_eigenvalues)
        })
    };
    let (k_b, res, poles) = attempt(&DMatrix::identity(nb, nb))
        .or_else(|_| attempt(&j))
        .map_err(|e| riccati_err("regulator", e))?;
    // Back to the model's coordinates and newtons: F* = -K x.
    let k = (&k_b * &d_inv + &r_inv * nq.transpose()) * f_max;
    let slowest = poles.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);

    let filter = kalman(m, v, period_s)?;
    Ok(LqrDesignReport {
        k,
        care_residual: res,
        slowest_regulator_pole: slowest,
        filter,
    })
}

/// The sampled model and the steady-state Kalman filter of the observation.
#[derive(Debug, Clone)]
pub struct KalmanFilter {
    /// State transition over one control period, exp(A T).
    pub a_d: DMatrix<f64>,
    /// Force input over one period (the force held), per N.
    pub b_d: DMatrix<f64>,
    /// Measured outputs (18 x states) and their force feedthrough (18 x 4).
    pub c: DMatrix<f64>,
    /// Force feedthrough of the measured outputs.
    pub d: DMatrix<f64>,
    /// Steady-state gain M (states x 18): x_post = x_prior + M (y - C x_prior - D F).
    pub gain: DMatrix<f64>,
    /// Relative residual of the discrete Riccati equation at the fixed point.
    pub residual: f64,
    /// Iterations of the Riccati recursion to the fixed point.
    pub iterations: usize,
}

/// Largest number of plain Riccati-recursion steps of [`kalman`] after the doubling (a
/// fallback: from a bad start the slowest filtered modes, the road states at 0.9 rad/s,
/// need ~4e4 steps of 10 ms).
const KALMAN_MAX_ITERATIONS: usize = 50_000;
/// Doubling steps of [`kalman`] (each doubles the horizon: 2^60 periods).
const DOUBLING_STEPS: usize = 60;

/// The steady-state Kalman filter of `m` sampled at `period_s` (s) at speed `v` (m/s): the
/// road velocity's intensity of ISO class C, the sensor noise of the module docs; the fixed
/// point of the Riccati recursion (the discrete dual of the CARE: plain iteration, which
/// needs no eigenvalues of the stiff, badly scaled problem).
pub fn kalman(m: &AugmentedModel, v: f64, period_s: f64) -> Result<KalmanFilter, PolicyError> {
    let n = m.a.nrows();
    let t = period_s;
    // Van Loan: exp([[-A, G W G^T], [0, A^T]] T) gives A_d and the sampled noise Q_d.
    let g0 = RoadClass::C.gd_n0_m3();
    let intensity = 2.0 * std::f64::consts::PI.powi(2) * N0_CYCLES_PER_M.powi(2) * g0 * v.max(0.1);
    let gwg = &m.g * m.g.transpose() * intensity;
    let mut vl = DMatrix::zeros(2 * n, 2 * n);
    vl.view_mut((0, 0), (n, n)).copy_from(&(-&m.a * t));
    vl.view_mut((0, n), (n, n)).copy_from(&(&gwg * t));
    vl.view_mut((n, n), (n, n))
        .copy_from(&(m.a.transpose() * t));
    let e = vl.exp();
    let a_d = e.view((n, n), (n, n)).transpose();
    let q_d = &a_d * e.view((0, n), (n, n));
    let q_d = (&q_d + q_d.transpose()) * 0.5;
    // exp([[A, B], [0, 0]] T): the held force's input.
    let mut zb = DMatrix::zeros(n + 4, n + 4);
    zb.view_mut((0, 0), (n, n)).copy_from(&(&m.a * t));
    zb.view_mut((0, n), (n, 4)).copy_from(&(&m.b * t));
    let b_d = zb.exp().view((0, n), (n, 4)).into_owned();
    let c = m.c.rows(N_WEIGHTED, 18).into_owned();
    let d = m.d.rows(N_WEIGHTED, 18).into_owned();
    let r = DMatrix::from_diagonal(&DVector::from_iterator(
        18,
        (0..18).map(|i| SENSOR_SIGMA[if i < 16 { i / 4 } else { 4 }].powi(2)),
    ));
    let kalman_err = |what: &str| PolicyError::Invalid {
        name: "lqr (filter)".into(),
        value: what.into(),
        allowed: "a Riccati recursion that converges".into(),
    };
    // The a-priori covariance's fixed point P = A_d (P - P C^T S^-1 C P) A_d^T + Q_d: the
    // structure-preserving doubling algorithm (Chu et al. 2004; quadratic, ~30 steps where the
    // plain recursion takes ~4e4 at the road states' slow poles), then plain steps that both
    // polish it and measure the residual.
    let r_inv = r.map_diagonal(|x| 1.0 / x);
    let mut a_k = a_d.transpose();
    let mut g_k = c.transpose() * DMatrix::from_diagonal(&r_inv) * &c;
    let mut p = q_d.clone();
    let eye = DMatrix::<f64>::identity(n, n);
    for _ in 0..DOUBLING_STEPS {
        let w = (&eye + &g_k * &p)
            .try_inverse()
            .ok_or_else(|| kalman_err("singular doubling step"))?;
        let aw = &a_k * &w;
        let p_next = &p + a_k.transpose() * &p * &w * &a_k;
        let g_next = &g_k + &aw * &g_k * a_k.transpose();
        a_k = &aw * &a_k;
        let change = (&p_next - &p).norm() / p_next.norm().max(f64::MIN_POSITIVE);
        p = (&p_next + p_next.transpose()) * 0.5;
        g_k = (&g_next + g_next.transpose()) * 0.5;
        if change < 1e-15 {
            break;
        }
    }
    let mut gain = DMatrix::zeros(n, 18);
    let mut iterations = 0;
    let mut residual = f64::INFINITY;
    while iterations < KALMAN_MAX_ITERATIONS {
        iterations += 1;
        let s_mat = &c * &p * c.transpose() + &r;
        let s_inv = s_mat
            .cholesky()
            .ok_or_else(|| kalman_err("innovation covariance not positive definite"))?
            .inverse();
        gain = &p * c.transpose() * s_inv;
        let post = &p - &gain * &c * &p;
        let next = &a_d * post * a_d.transpose() + &q_d;
        let next = (&next + next.transpose()) * 0.5;
        residual = (&next - &p).norm() / next.norm().max(f64::MIN_POSITIVE);
        p = next;
        if residual < 1e-13 {
            break;
        }
    }
    if residual.is_nan() || residual >= 1e-10 {
        return Err(kalman_err(&format!(
            "residual {residual:e} after {iterations} iterations"
        )));
    }
    Ok(KalmanFilter {
        a_d,
        b_d,
        c,
        d,
        gain,
        residual,
        iterations,
    })
}

/// `(D^-1 A D, D, D^-1)` with D the Parlett-Reinsch balancing of `a`.
fn balanced(a: &DMatrix<f64>) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
    let mut a_b = a.clone();
    let d = balance_parlett_reinsch(&mut a_b);
    let d_inv = d.map(|x| 1.0 / x);
    (
        a_b,
        DMatrix::from_diagonal(&d),
        DMatrix::from_diagonal(&d_inv),
    )
}

/// The clipped-optimal coefficient (N s/m) of one damper: `F* / (-L')` where `F* L' < 0`, else
/// c_min, clipped to [c_min, c_max]; `f_star` the wanted force (N, pushing the mounts apart),
/// `rate` the damper's extension rate L' (m/s).
pub fn clipped_coefficient(range: &SemiActiveDamperConfig, f_star: f64, rate: f64) -> f64 {
    let (lo, hi) = (range.c_min_n_s_per_m, range.c_max_n_s_per_m);
    if f_star * rate < 0.0 {
        (-f_star / rate).clamp(lo, hi)
    } else {
        lo
    }
}

/// The normalised command of [`clipped_coefficient`]: in rebound the compression coefficient
/// that gives it (`c / rebound_to_compression`).
pub fn clipped_command(range: &SemiActiveDamperConfig, f_star: f64, rate: f64) -> f64 {
    let c = clipped_coefficient(range, f_star, rate);
    let c_comp = if rate > 0.0 {
        c / range.rebound_to_compression
    } else {
        c
    };
    range.command_of(c_comp)
}

/// The clipped-optimal LQR as a [`DampingPolicy`] (kind `"lqr"`).
#[derive(Debug, Clone)]
pub struct ClippedLqr {
    /// The weights.
    pub limits: LqrLimits,
    run: Option<Running>,
}

/// The designed controller of the running episode's settings.
#[derive(Debug, Clone)]
struct Running {
    settings: SemiActiveSettings,
    ranges: [SemiActiveDamperConfig; 4],
    report: LqrDesignReport,
    /// Measured outputs at the operating point.
    y_rest: DVector<f64>,
    /// Valve lag factor exp(-T / tau) per corner.
    lag_factor: [f64; 4],
    // Episode state.
    x_hat: DVector<f64>,
    x_next: DVector<f64>,
    /// The damper forces now, N.
    force: DVector<f64>,
    /// y - C x_prior - D F.
    innovation: DVector<f64>,
    f_star: DVector<f64>,
    u_eff: [f64; 4],
    started: bool,
}

impl ClippedLqr {
    /// A clipped LQR with `limits`.
    pub fn new(limits: LqrLimits) -> Self {
        ClippedLqr { limits, run: None }
    }

    /// The design of the running episode (after a reset).
    pub fn report(&self) -> Option<&LqrDesignReport> {
        self.run.as_ref().map(|r| &r.report)
    }

    fn build(&self, settings: &SemiActiveSettings) -> Result<Running, PolicyError> {
        let lin = LinearVehicle::linearise(settings)?;
        let v = settings.episode.initial_speed_kmh / 3.6;
        let m = lin.with_road_states(v);
        let t = settings.episode.control_period_s;
        let report = design(&m, &self.limits, v, t)?;
        let na = m.a.nrows();
        let ranges = crate::semi_active::ranges(settings)?;
        let lag_factor = ranges.map(|r| {
            if r.lag_time_constant_s > 0.0 {
                (-t / r.lag_time_constant_s).exp()
            } else {
                0.0
            }
        });
        let y_rest = lin.outputs_at_rest.rows(N_WEIGHTED, 18).into_owned();
        Ok(Running {
            settings: settings.clone(),
            ranges,
            report,
            y_rest,
            lag_factor,
            x_hat: DVector::zeros(na),
            x_next: DVector::zeros(na),
            force: DVector::zeros(4),
            innovation: DVector::zeros(18),
            f_star: DVector::zeros(4),
            u_eff: [0.0; 4],
            started: false,
        })
    }
}

impl DampingPolicy for ClippedLqr {
    fn name(&self) -> String {
        format!(
            "lqr(F={:.0},s={:.3},t={:.4})",
            self.limits.force_n, self.limits.travel_m, self.limits.tyre_deflection_m
        )
    }

    fn reset(&mut self, settings: &SemiActiveSettings) -> Result<(), PolicyError> {
        // The design depends on the settings only: redo it when they change.
        let same = self.run.as_ref().is_some_and(|r| &r.settings == settings);
        if !same {
            self.run = Some(self.build(settings)?);
        }
        if let Some(r) = &mut self.run {
            r.x_hat.fill(0.0);
            r.started = false;
        }
        Ok(())
    }

    fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), PolicyError> {
        let Some(r) = &mut self.run else {
            return Err(PolicyError::Invalid {
                name: "policy".into(),
                value: "not reset".into(),
                allowed: "reset(settings) before act".into(),
            });
        };
        crate::semi_active::check_observation(obs)?;
        // The valve lag's output now, from the command the env applied over the last period
        // (the observation's `damping_command_*`; an episode starts settled at it).
        for i in 0..4 {
            let u = f64::from(obs[OBS_COMMAND + i]);
            r.u_eff[i] = if r.started {
                u + (r.u_eff[i] - u) * r.lag_factor[i]
            } else {
                u
            };
        }
        // The force the dampers give now; the measured deviations.
        for i in 0..4 {
            let rate = f64::from(obs[OBS_TRAVEL_RATE + i]) * scale::TRAVEL_RATE_M_PER_S;
            r.force[i] = -r.ranges[i].coefficient(r.u_eff[i], rate) * rate;
        }
        let kf = &r.report.filter;
        for j in 0..18 {
            r.innovation[j] = f64::from(obs[j]) * MEASURED_SCALE[j] - r.y_rest[j];
        }
        // Correct the prior with y_k, act on the posterior, predict the next prior with the
        // force held.
        r.innovation.gemv(-1.0, &kf.c, &r.x_hat, 1.0);
        r.innovation.gemv(-1.0, &kf.d, &r.force, 1.0);
        r.x_hat.gemv(1.0, &kf.gain, &r.innovation, 1.0);
        r.f_star.gemv(-1.0, &r.report.k, &r.x_hat, 0.0);
        r.x_next.gemv(1.0, &kf.a_d, &r.x_hat, 0.0);
        r.x_next.gemv(1.0, &kf.b_d, &r.force, 1.0);
        std::mem::swap(&mut r.x_hat, &mut r.x_next);
        r.started = true;
        let mut u = [0.0; 4];
        for i in 0..4 {
            let rate = f64::from(obs[OBS_TRAVEL_RATE + i]) * scale::TRAVEL_RATE_M_PER_S;
            u[i] = clipped_command(&r.ranges[i], r.f_star[i], rate);
        }
        crate::semi_active::write_action(&r.settings, &r.ranges, u, action);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::semi_active::run_damping_episode;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use ridegym_core::env::SemiActiveEnv;

    /// RK4 of `f` from `y` over `steps` steps of `h` (s).
    /// A state derivative f(t, y, y').
    type Derivative<'a> = &'a mut dyn FnMut(f64, &[f64], &mut [f64]);

    fn rk4(
        y: &mut [f64],
        h: f64,
        steps: usize,
        f: Derivative<'_>,
        record: &mut dyn FnMut(usize, &[f64]),
    ) {
        let n = y.len();
        let (mut k1, mut k2, mut k3, mut k4, mut ys) = (
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
        );
        for s in 0..steps {
            let t = s as f64 * h;
            f(t, y, &mut k1);
            for i in 0..n {
                ys[i] = y[i] + 0.5 * h * k1[i];
            }
            f(t + 0.5 * h, &ys, &mut k2);
            for i in 0..n {
                ys[i] = y[i] + 0.5 * h * k2[i];
            }
            f(t + 0.5 * h, &ys, &mut k3);
            for i in 0..n {
                ys[i] = y[i] + h * k3[i];
            }
            f(t + h, &ys, &mut k4);
            for i in 0..n {
                y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            record(s + 1, y);
        }
    }

    const PULSE_S: f64 = 0.05;
    const H: f64 = 1e-3;
    const STEPS: usize = 1000;

    fn pulse(t: f64, amplitude: f64) -> f64 {
        if t < PULSE_S - 1e-9 { amplitude } else { 0.0 }
    }

    /// The outputs compared: CG vertical acceleration, damper extensions, body vertical
    /// velocities at the mounts, roll and pitch rates.
    const COMPARED: [usize; 11] = [0, 1, 2, 3, 4, 9, 10, 11, 12, 25, 26];

    /// The nonlinear response of the outputs (perturbed minus unperturbed run) to a force
    /// pulse of `amplitude` N on damper `corner`, at every step.
    fn nonlinear_response(lin: &mut LinearVehicle, corner: usize, amplitude: f64) -> Vec<Vec<f64>> {
        let mut runs = Vec::new();
        for amp in [0.0, amplitude] {
            let mut y = lin.operating_point().to_vec();
            let mut states = vec![y.clone()];
            let mut out = vec![0.0; N_OUTPUTS];
            let lin_ref = &mut *lin;
            rk4(
                &mut y,
                H,
                STEPS,
                &mut |t, y, dy| {
                    let mut u = VehicleInputs::default();
                    u.damper_force_n[corner] = pulse(t, amp);
                    lin_ref.evaluate(y, &u, dy, &mut out).unwrap();
                },
                &mut |_, y| states.push(y.to_vec()),
            );
            let mut dy = vec![0.0; y.len()];
            let outputs: Vec<Vec<f64>> = states
                .iter()
                .enumerate()
                .map(|(s, y)| {
                    let mut u = VehicleInputs::default();
                    u.damper_force_n[corner] = pulse(s as f64 * H, amp);
                    lin.evaluate(y, &u, &mut dy, &mut out).unwrap();
                    COMPARED.iter().map(|&k| out[k]).collect()
                })
                .collect();
            runs.push(outputs);
        }
        runs[1]
            .iter()
            .zip(&runs[0])
            .map(|(p, z)| p.iter().zip(z).map(|(a, b)| a - b).collect())
            .collect()
    }

    fn linear_response(lin: &LinearVehicle, corner: usize, amplitude: f64) -> Vec<Vec<f64>> {
        let ns = lin.n_states();
        let mut x = vec![0.0; ns];
        let mut states = vec![x.clone()];
        let (a, b) = (&lin.a, &lin.b);
        rk4(
            &mut x,
            H,
            STEPS,
            &mut |t, x, dx| {
                let f = pulse(t, amplitude);
                for r in 0..ns {
                    let mut s = b[(r, corner)] * f;
                    for c in 0..ns {
                        s += a[(r, c)] * x[c];
                    }
                    dx[r] = s;
                }
            },
            &mut |_, x| states.push(x.to_vec()),
        );
        states
            .iter()
            .enumerate()
            .map(|(s, x)| {
                let f = pulse(s as f64 * H, amplitude);
                COMPARED
                    .iter()
                    .map(|&k| {
                        let mut v = lin.d[(k, corner)] * f;
                        for c in 0..ns {
                            v += lin.c[(k, c)] * x[c];
                        }
                        v
                    })
                    .collect()
            })
            .collect()
    }

    /// Largest |nonlinear - linear| over the trajectory relative to the largest |linear|,
    /// maximised over the compared outputs.
    fn relative_error(nl: &[Vec<f64>], li: &[Vec<f64>]) -> f64 {
        (0..COMPARED.len())
            .map(|j| {
                let peak = li.iter().map(|x| x[j].abs()).fold(0.0, f64::max);
                let err = nl
                    .iter()
                    .zip(li)
                    .map(|(a, b)| (a[j] - b[j]).abs())
                    .fold(0.0, f64::max);
                err / peak
            })
            .fold(0.0, f64::max)
    }

    /// The linear model's response to a small damper-force pulse (FL and RR, 50 ms) against
    /// the nonlinear simulator's (its state derivative integrated by the same RK4, minus the
    /// unperturbed run), over 1 s. A 200 N pulse moves the corner by millimetres, so the
    /// geometric nonlinearity (travel / arm length) is below 1 %. The error must be below 2 %,
    /// and doubling the pulse must double it (between 1.6x and 2.4x; relative to the doubled
    /// response): the residual is the second-order term, not a wrong first-order model (which
    /// is how dropping the longitudinal rates showed: the ratio was 1.0).
    #[test]
    fn linear_response_to_a_damper_force_pulse_matches_the_nonlinear_one() {
        let mut lin = LinearVehicle::linearise(&SemiActiveSettings::default()).unwrap();
        for corner in [0, 3] {
            let e_big = relative_error(
                &nonlinear_response(&mut lin, corner, 400.0),
                &linear_response(&lin, corner, 400.0),
            );
            let e_small = relative_error(
                &nonlinear_response(&mut lin, corner, 200.0),
                &linear_response(&lin, corner, 200.0),
            );
            eprintln!("corner {corner}: relative error {e_big:.3e} (400 N), {e_small:.3e} (200 N)");
            assert!(e_small < 0.02, "corner {corner}: {e_small}");
            // A second-order residual doubles (relative to the doubled response) with the
            // amplitude; a first-order one (a wrong A or B) would stay put.
            let ratio = e_big / e_small;
            assert!(
                (1.6..2.4).contains(&ratio),
                "corner {corner}: ratio {ratio}"
            );
        }
    }

    #[test]
    fn the_riccati_equations_are_solved_and_the_loops_stable() {
        let s = SemiActiveSettings::default();
        let lin = LinearVehicle::linearise(&s).unwrap();
        let v = s.episode.initial_speed_kmh / 3.6;
        let m = lin.with_road_states(v);
        let limits = LqrLimits::new(2000.0, 0.05, 0.002).unwrap();
        let rep = design(&m, &limits, v, s.episode.control_period_s).unwrap();
        eprintln!(
            "states {}, CARE residual {:.2e}, filter residual {:.2e} ({} iterations), slowest \
             pole {:.3}, dropped coupling {:.2e}",
            lin.n_states(),
            rep.care_residual,
            rep.filter.residual,
            rep.filter.iterations,
            rep.slowest_regulator_pole,
            lin.dropped_coupling
        );
        assert!(rep.care_residual < 1e-8, "{}", rep.care_residual);
        assert!(rep.filter.residual < 1e-10, "{}", rep.filter.residual);
        assert!(rep.slowest_regulator_pole < 0.0);
        assert_eq!(rep.k.shape(), (4, m.a.nrows()));
    }

    /// Dissipativity of the clipped law: never outside [c_min, c_max], c_min whenever
    /// F* L' >= 0, and the wanted force exactly where it lies in the range.
    #[test]
    fn the_clipped_law_is_dissipative_and_stays_in_the_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..10_000 {
            let c_min = rng.random_range(100.0..3000.0);
            let range = SemiActiveDamperConfig {
                c_min_n_s_per_m: c_min,
                c_max_n_s_per_m: c_min * rng.random_range(1.0..15.0),
                rebound_to_compression: rng.random_range(0.5..2.0),
                lag_time_constant_s: 0.015,
            };
            let f = rng.random_range(-5000.0..5000.0);
            let rate = if rng.random_bool(0.05) {
                0.0
            } else {
                rng.random_range(-1.0..1.0)
            };
            let c = clipped_coefficient(&range, f, rate);
            assert!((range.c_min_n_s_per_m..=range.c_max_n_s_per_m).contains(&c));
            if f * rate >= 0.0 {
                assert_eq!(c, range.c_min_n_s_per_m);
            } else if c > range.c_min_n_s_per_m && c < range.c_max_n_s_per_m {
                assert!((-c * rate - f).abs() <= 1e-9 * f.abs());
            }
            let u = clipped_command(&range, f, rate);
            assert!((0.0..=1.0).contains(&u));
            // The valve then gives c (compression) or ratio x the commanded one (rebound).
            let given = range.coefficient(u, rate);
            let want = if rate > 0.0 {
                c.clamp(
                    range.c_min_n_s_per_m * range.rebound_to_compression,
                    range.c_max_n_s_per_m * range.rebound_to_compression,
                )
            } else {
                c
            };
            assert!((given - want).abs() <= 1e-9 * want, "{given} {want}");
        }
    }

    fn short() -> SemiActiveSettings {
        let mut s = SemiActiveSettings::default();
        s.episode.road_length_m = 30.0;
        s.episode.road_seed = Some(5);
        s
    }

    #[test]
    fn episodes_are_deterministic_and_a_reset_policy_repeats_a_fresh_one() {
        let s = short();
        let limits = LqrLimits::new(2000.0, 0.05, 0.002).unwrap();
        let mut reused = ClippedLqr::new(limits);
        let mut returns = Vec::new();
        for _ in 0..2 {
            let mut env = SemiActiveEnv::new(s.clone(), 5).unwrap();
            let e = run_damping_episode(&mut env, &mut reused, None).unwrap();
            returns.push(e.episode_return);
        }
        let mut env = SemiActiveEnv::new(s.clone(), 5).unwrap();
        let mut fresh = ClippedLqr::new(limits);
        returns.push(
            run_damping_episode(&mut env, &mut fresh, None)
                .unwrap()
                .episode_return,
        );
        assert!(returns[0].is_finite() && returns[0] < 0.0);
        assert_eq!(returns[0].to_bits(), returns[1].to_bits());
        assert_eq!(returns[0].to_bits(), returns[2].to_bits());
    }

    #[test]
    fn bad_limits_name_the_key_value_and_range() {
        let e = LqrLimits::new(2000.0, 0.0, 0.002).unwrap_err().to_string();
        assert!(
            e.contains("travel_m") && e.contains('0') && e.contains("[0.001, 1]"),
            "{e}"
        );
        let e = LqrLimits::new(f64::NAN, 0.05, 0.002)
            .unwrap_err()
            .to_string();
        assert!(e.contains("force_n") && e.contains("NaN"), "{e}");
        let mut p = ClippedLqr::new(LqrLimits::new(2000.0, 0.05, 0.002).unwrap());
        let e = p.act(&[0.0; 23], &mut [0.0; 4]).unwrap_err().to_string();
        assert!(e.contains("reset"), "{e}");
    }
}
