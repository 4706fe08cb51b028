//! The plain description of one frame: what is drawn, in metres, radians and seconds, with no
//! simulation type inside. Axes: x along the road (forward), z up; the view is from the right
//! side of the vehicle (a camera at y < 0 looking along +y), so x runs to the right of the frame
//! and the near side is the vehicle's right.

/// Pose of the chassis (sprung body) in the side view.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChassisPose {
    /// x of the chassis centre of gravity (m).
    pub cg_x_m: f64,
    /// z of the chassis centre of gravity above the road datum (m).
    pub cg_z_m: f64,
    /// Pitch angle, rotation about y, nose down positive as ISO 8855 (rad).
    pub pitch_rad: f64,
}

/// The body's side outline, a box in the chassis frame relative to the CG (x forward, z up),
/// drawn with a sloped bonnet and windscreen. Display only: not the vehicle's mass geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyOutline {
    /// Front end ahead of the CG (m, > 0).
    pub front_x_m: f64,
    /// Rear end behind the CG (m, < 0).
    pub rear_x_m: f64,
    /// Underside relative to the CG (m, < 0).
    pub bottom_z_m: f64,
    /// Roof relative to the CG (m, > 0).
    pub top_z_m: f64,
}

impl Default for BodyOutline {
    fn default() -> Self {
        BodyOutline {
            front_x_m: 2.6,
            rear_x_m: -3.3,
            bottom_z_m: -0.8,
            top_z_m: 0.7,
        }
    }
}

/// One wheel in the side view.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelPose {
    /// x of the wheel centre (m).
    pub x_m: f64,
    /// z of the wheel centre (m).
    pub z_m: f64,
    /// Tyre radius (m).
    pub radius_m: f64,
    /// Spin angle about the wheel axis (rad); drawn as the rim's spokes.
    pub spin_rad: f64,
    /// On the near (right) side; far-side wheels are drawn faint, behind the body.
    pub near: bool,
}

/// One discrete obstacle of the road (bump, hump, cushion or pothole), for highlighting.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ObstacleMark {
    /// x where it starts (m).
    pub start_x_m: f64,
    /// x where it ends (m).
    pub end_x_m: f64,
    /// Height of its top (m); negative for a pothole.
    pub height_m: f64,
    /// On the near (right) track.
    pub near: bool,
}

/// Everything one frame shows. The view spans the road samples' x range; the `Vec`s are
/// refilled in place from frame to frame, so drawing a stream of frames does not allocate.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// Simulated time (s).
    pub time_s: f64,
    /// x of the road samples, evenly spaced and increasing (m); at least two.
    pub road_x_m: Vec<f64>,
    /// Height of the near (right) track at each `road_x_m` (m).
    pub road_z_m: Vec<f64>,
    /// Height of the far (left) track at each `road_x_m` (m); empty to omit it.
    pub far_road_z_m: Vec<f64>,
    /// The obstacles (those outside the view are skipped).
    pub obstacles: Vec<ObstacleMark>,
    /// The chassis pose.
    pub chassis: ChassisPose,
    /// The body outline.
    pub body: BodyOutline,
    /// The wheels.
    pub wheels: Vec<WheelPose>,
    /// Forward speed now (m/s).
    pub speed_m_per_s: f64,
    /// Vertical acceleration of the chassis CG now, gravity removed (m/s^2).
    pub accel_z_m_per_s2: f64,
    /// Time between two history samples (s).
    pub history_dt_s: f64,
    /// Length of the strip chart's time axis (s); the history fills its right end.
    pub history_window_s: f64,
    /// Forward speed over the recent past, oldest first, the last sample now (m/s).
    pub speed_history_m_per_s: Vec<f64>,
    /// CG vertical acceleration over the recent past, oldest first (m/s^2).
    pub accel_z_history_m_per_s2: Vec<f64>,
}
