//! The observation vector: what a driver knows, as float32, inside bounds that hold for every
//! allowed setting (one space serves every sub-env of a vector env and every reset option).

use super::settings::{
    ACCEL_LIMIT_RANGE, BUMP_HEIGHT_RANGE_M, EpisodeSettings, PREVIEW_HORIZON_RANGE_M,
};

/// Number of observation fields.
pub const OBS_DIM: usize = 11;

/// Names of the observation fields, in order. Units and bounds (see [`observation_bounds`]):
///
/// | index | name | unit | bounds |
/// |---|---|---|---|
/// | 0 | `speed_m_per_s` | m/s | [0, 100] |
/// | 1 | `cg_disp_z_m` (from the static height, up positive) | m | [-1, 1] |
/// | 2 | `cg_vel_z_m_per_s` | m/s | [-10, 10] |
/// | 3 | `pitch_rad` (nose down positive) | rad | [-1, 1] |
/// | 4 | `pitch_rate_rad_per_s` | rad/s | [-10, 10] |
/// | 5 | `next_bump_distance_m` (front axle to the next bump's start; 0 on it) | m | [0, 1000] |
/// | 6 | `second_bump_distance_m` (front axle to the start of the one after) | m | [0, 1000] |
/// | 7 | `next_bump_height_m` (0 when none is left) | m | [0, 0.15] |
/// | 8 | `accel_x_m_per_s2` (measured longitudinal acceleration) | m/s^2 | [-100, 100] |
/// | 9 | `last_accel_cmd_m_per_s2` (a_cmd of the previous step, 0 at reset) | m/s^2 | [-10, 10] |
/// | 10 | `remaining_time_fraction` (1 at reset, 0 at the time limit) | - | [0, 1] |
///
/// Distances to bumps that do not exist, or lie beyond the preview horizon, read as the horizon.
/// Every value is clipped into its bounds. Where the setting ranges bound a field (distances:
/// the largest horizon; a_cmd: the largest acceleration limit; height: the tallest bump) the
/// bound is that; where the physics sets none, the bound is far outside anything the vehicle
/// does while its simulation is sane (a chassis 1 m off its static height, pitched 1 rad or
/// accelerating at 10 g), so clipping only ever touches a run that is already broken. Speed is
/// clipped at 0: the brakes' sign regularisation lets a stopped vehicle creep back by
/// centimetres per second, which is standstill to a driver.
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

/// Bound of |cg_disp_z| (m).
const CG_DISP_BOUND_M: f32 = 1.0;
/// Bound of |cg_vel_z| (m/s).
const CG_VEL_BOUND_M_PER_S: f32 = 10.0;
/// Bound of |pitch| (rad).
const PITCH_BOUND_RAD: f32 = 1.0;
/// Bound of |pitch rate| (rad/s).
const PITCH_RATE_BOUND_RAD_PER_S: f32 = 10.0;
/// Bound of |accel_x| (m/s^2): 10 g.
const ACCEL_X_BOUND_M_PER_S2: f32 = 100.0;

/// Lower and upper bounds of each observation field (see [`OBSERVATION_FIELDS`]): the same for
/// every allowed setting, and finite.
pub fn observation_bounds(_settings: &EpisodeSettings) -> (Vec<f32>, Vec<f32>) {
    let (low, high) = bounds_v0();
    (low.to_vec(), high.to_vec())
}

fn bounds_v0() -> ([f32; OBS_DIM], [f32; OBS_DIM]) {
    let horizon = PREVIEW_HORIZON_RANGE_M[1] as f32;
    let a_cmd = ACCEL_LIMIT_RANGE[1] as f32;
    let high = [
        SPEED_BOUND_M_PER_S,
        CG_DISP_BOUND_M,
        CG_VEL_BOUND_M_PER_S,
        PITCH_BOUND_RAD,
        PITCH_RATE_BOUND_RAD_PER_S,
        horizon,
        horizon,
        BUMP_HEIGHT_RANGE_M[1] as f32,
        ACCEL_X_BOUND_M_PER_S2,
        a_cmd,
        1.0,
    ];
    let low = [
        0.0,
        -CG_DISP_BOUND_M,
        -CG_VEL_BOUND_M_PER_S,
        -PITCH_BOUND_RAD,
        -PITCH_RATE_BOUND_RAD_PER_S,
        0.0,
        0.0,
        0.0,
        -ACCEL_X_BOUND_M_PER_S2,
        -a_cmd,
        0.0,
    ];
    (low, high)
}

/// Clips `obs` into the bounds of [`observation_bounds`].
pub(crate) fn clip_v0(obs: &mut [f32; OBS_DIM]) {
    let (low, high) = bounds_v0();
    for ((o, lo), hi) in obs.iter_mut().zip(low).zip(high) {
        *o = o.clamp(lo, hi);
    }
}
