//! What a rendered frame shows, read off a [`Simulation`]: [`fill_scene`] fills a
//! [`ridegym_render::Scene`] (a plain description, no env type inside) from any simulation of a
//! vehicle on a road and a [`SceneHistory`] of its recent outputs. Reading only: rendering
//! never changes a trajectory.
//!
//! The view is from the vehicle's right (x to the right of the frame): the near track and
//! wheels are the right ones, the far ones are drawn faint behind.

use ridegym_render::{BodyOutline, ChassisPose, ObstacleMark, Scene, WheelPose};

use crate::road::Side;
use crate::sim::{Outputs, Simulation};

/// Road shown behind the CG (m).
pub const VIEW_BEHIND_M: f64 = 4.0;
/// Road shown ahead of the CG (m); with [`VIEW_BEHIND_M`] the view spans 10 m.
pub const VIEW_AHEAD_M: f64 = 6.0;
/// Largest spacing of the road samples (m): a pixel or less at the default 640 px over 10 m.
pub const ROAD_SAMPLE_M: f64 = 0.015;
/// Default length of the strip chart's history (s).
pub const HISTORY_WINDOW_S: f64 = 5.0;
/// Allowed lengths of the history (s).
pub const HISTORY_WINDOW_RANGE_S: std::ops::RangeInclusive<f64> = 0.1..=60.0;

/// Display outline of the body around the axles (m): overhangs beyond the axles, underside
/// above the wheel centres, roof above the underside. Display only; the paper gives no body.
const FRONT_OVERHANG_M: f64 = 0.9;
const REAR_OVERHANG_M: f64 = 1.1;
const SILL_ABOVE_WHEEL_CENTRE_M: f64 = 0.05;
const BODY_HEIGHT_M: f64 = 1.45;

/// Wheel indices (FL, FR, RL, RR) on the near (right) side.
const NEAR_WHEELS: [usize; 2] = [1, 3];

/// A ring buffer of the speed and CG vertical acceleration of the last `window_s` seconds,
/// one sample per physics step; pushing does not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneHistory {
    window_s: f64,
    dt_s: f64,
    speed: Vec<f64>,
    accel_z: Vec<f64>,
    /// Index of the oldest sample once full.
    head: usize,
    len: usize,
}

impl SceneHistory {
    /// An empty history of `window_s` seconds sampled every `dt_s` seconds (both > 0).
    pub fn new(window_s: f64, dt_s: f64) -> Self {
        let mut h = SceneHistory {
            window_s,
            dt_s,
            speed: Vec::new(),
            accel_z: Vec::new(),
            head: 0,
            len: 0,
        };
        h.restart(dt_s);
        h
    }

    /// Empties it, for samples `dt_s` apart from now on (a new episode's physics step).
    pub fn restart(&mut self, dt_s: f64) {
        let capacity = ((self.window_s / dt_s).ceil() as usize).clamp(2, 1 << 20);
        self.dt_s = dt_s;
        self.speed.resize(capacity, 0.0);
        self.accel_z.resize(capacity, 0.0);
        self.head = 0;
        self.len = 0;
    }

    /// Records one physics step's outputs.
    pub fn push(&mut self, o: &Outputs) {
        let cap = self.speed.len();
        let i = (self.head + self.len) % cap;
        self.speed[i] = o.speed;
        self.accel_z[i] = o.cg_accel_z;
        if self.len < cap {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % cap;
        }
    }

    /// Length of the history (s).
    pub fn window_s(&self) -> f64 {
        self.window_s
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it holds no sample.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn copy_ordered(&self, src: &[f64], dst: &mut Vec<f64>) {
        dst.clear();
        let cap = src.len();
        dst.extend((0..self.len).map(|k| src[(self.head + k) % cap]));
    }
}

/// Fills `scene` from the simulation's current state and `history` (reusing its buffers):
/// the road around the vehicle, obstacles, chassis pose, wheels and the recent history (none
/// without a `history`).
pub fn fill_scene(sim: &Simulation, history: Option<&SceneHistory>, scene: &mut Scene) {
    let vm = sim.vehicle();
    let model = vm.model();
    let bodies = vm.bodies();
    let cfg = vm.config();
    let o = sim.outputs();
    let road = sim.road();
    let cg_local = vm.cg_local();
    let cg = model.point_position(bodies.chassis, cg_local);

    scene.time_s = o.time;
    scene.chassis = ChassisPose {
        cg_x_m: cg.x,
        cg_z_m: cg.z,
        pitch_rad: o.pitch,
    };
    // The chassis frame has its origin at the front axle's wheel-centre height.
    let front_axle = -cg_local.x;
    let rear_axle = -cfg.wheelbase_m() - cg_local.x;
    let bottom = -cg_local.z + SILL_ABOVE_WHEEL_CENTRE_M;
    scene.body = BodyOutline {
        front_x_m: front_axle + FRONT_OVERHANG_M,
        rear_x_m: rear_axle - REAR_OVERHANG_M,
        bottom_z_m: bottom,
        top_z_m: bottom + BODY_HEIGHT_M,
    };

    let x0 = cg.x - VIEW_BEHIND_M;
    let span = VIEW_BEHIND_M + VIEW_AHEAD_M;
    let intervals = (span / ROAD_SAMPLE_M).ceil() as usize;
    let dx = span / intervals as f64;
    scene.road_x_m.clear();
    scene
        .road_x_m
        .extend((0..=intervals).map(|i| x0 + i as f64 * dx));
    scene.road_z_m.clear();
    scene.road_z_m.extend(
        scene
            .road_x_m
            .iter()
            .map(|&x| road.height_on(Side::Right, x)),
    );
    scene.far_road_z_m.clear();
    scene.far_road_z_m.extend(
        scene
            .road_x_m
            .iter()
            .map(|&x| road.height_on(Side::Left, x)),
    );

    let x1 = x0 + span;
    scene.obstacles.clear();
    for b in road
        .bumps()
        .iter()
        .filter(|b| b.end_x() >= x0 && b.start_x() <= x1)
    {
        let mark = |near| ObstacleMark {
            start_x_m: b.start_x(),
            end_x_m: b.end_x(),
            height_m: b.height,
            near,
        };
        if b.tracks.has(Side::Right) {
            scene.obstacles.push(mark(true));
        }
        if b.tracks.has(Side::Left) {
            scene.obstacles.push(mark(false));
        }
    }

    let spin = vm.spin_coords();
    let z = model.coordinates();
    scene.wheels.clear();
    for (i, &body) in bodies.wheel.iter().enumerate() {
        let p = model.body_position(body);
        scene.wheels.push(WheelPose {
            x_m: p.x,
            z_m: p.z,
            radius_m: cfg.tyre.radius_m,
            spin_rad: z[spin[i]],
            near: NEAR_WHEELS.contains(&i),
        });
    }

    scene.speed_m_per_s = o.speed;
    scene.accel_z_m_per_s2 = o.cg_accel_z;
    match history {
        Some(h) => {
            scene.history_dt_s = h.dt_s;
            scene.history_window_s = h.window_s;
            h.copy_ordered(&h.speed, &mut scene.speed_history_m_per_s);
            h.copy_ordered(&h.accel_z, &mut scene.accel_z_history_m_per_s2);
        }
        None => {
            scene.history_dt_s = sim.settings().physics_step_s;
            scene.history_window_s = HISTORY_WINDOW_S;
            scene.speed_history_m_per_s.clear();
            scene.accel_z_history_m_per_s2.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outputs(speed: f64) -> Outputs {
        Outputs {
            speed,
            cg_accel_z: -speed,
            ..Outputs::default()
        }
    }

    #[test]
    fn history_keeps_the_newest_samples_oldest_first() {
        let mut h = SceneHistory::new(0.004, 0.001);
        for k in 0..6 {
            h.push(&outputs(f64::from(k)));
        }
        let mut v = Vec::new();
        h.copy_ordered(&h.speed, &mut v);
        assert_eq!(v, [2.0, 3.0, 4.0, 5.0]);
        h.copy_ordered(&h.accel_z, &mut v);
        assert_eq!(v, [-2.0, -3.0, -4.0, -5.0]);
        h.restart(0.002);
        assert!(h.is_empty());
        h.push(&outputs(7.0));
        h.copy_ordered(&h.speed, &mut v);
        assert_eq!(v, [7.0]);
    }
}
