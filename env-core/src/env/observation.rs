//! The observation vector: what a driver knows, as float32.

use super::settings::EpisodeSettings;

/// Number of observation fields.
pub const OBS_DIM: usize = 11;

/// Names of the observation fields, in order. Units and bounds (see [`observation_bounds`]):
///
/// | index | name | unit | bounds |
/// |---|---|---|---|
/// | 0 | `speed_m_per_s` | m/s | [0, 100] |
/// | 1 | `cg_disp_z_m` (from the static height, up positive) | m | [-inf, inf] |
/// | 2 | `cg_vel_z_m_per_s` | m/s | [-inf, inf] |
/// | 3 | `pitch_rad` (nose down positive) | rad | [-inf, inf] |
/// | 4 | `pitch_rate_rad_per_s` | rad/s | [-inf, inf] |
/// | 5 | `next_bump_distance_m` (front axle to the next bump's start; 0 on it) | m | [0, horizon] |
/// | 6 | `second_bump_distance_m` (front axle to the start of the one after) | m | [0, horizon] |
/// | 7 | `next_bump_height_m` (0 when none is left) | m | [0, 0.15] |
/// | 8 | `accel_x_m_per_s2` (measured longitudinal acceleration) | m/s^2 | [-inf, inf] |
/// | 9 | `last_accel_cmd_m_per_s2` (a_cmd of the previous step, 0 at reset) | m/s^2 | [-a_brake_max, a_drive_max] |
/// | 10 | `remaining_time_fraction` (1 at reset, 0 at the time limit) | - | [0, 1] |
///
/// Distances to bumps that do not exist, or lie beyond the preview horizon, read as the horizon.
pub const OBSERVATION_FIELDS: [&str; OBS_DIM] = [
    "speed_m_per_s",
    "cg_disp_z_m",
    "cg_vel_z_m_per_s",
    "pitch_rad",
    "pitch_rate_rad_per_s",
    "next_bump_distance_m",
    "second_bump_distance_m",
    "next_bump_height_m",
    "accel_x_m_per_s2",
    "last_accel_cmd_m_per_s2",
    "remaining_time_fraction",
];

/// Upper bound of the speed observation (m/s): 360 km/h, far above anything reachable in the
/// time limits allowed from the allowed initial speeds with a sane drive limit.
pub const SPEED_BOUND_M_PER_S: f32 = 100.0;

/// Lower and upper bounds of each observation field for these settings (see
/// [`OBSERVATION_FIELDS`]); infinite where the physics sets no bound.
pub fn observation_bounds(settings: &EpisodeSettings) -> ([f32; OBS_DIM], [f32; OBS_DIM]) {
    let inf = f32::INFINITY;
    let horizon = settings.preview_horizon_m as f32;
    let low = [
        0.0,
        -inf,
        -inf,
        -inf,
        -inf,
        0.0,
        0.0,
        0.0,
        -inf,
        -(settings.a_brake_max_m_per_s2 as f32),
        0.0,
    ];
    let high = [
        SPEED_BOUND_M_PER_S,
        inf,
        inf,
        inf,
        inf,
        horizon,
        horizon,
        super::settings::BUMP_HEIGHT_RANGE_M[1] as f32,
        inf,
        settings.a_drive_max_m_per_s2 as f32,
        1.0,
    ];
    (low, high)
}
