//! The road: two wheel tracks (left, y >= 0, and right), each a longitudinal profile z(x):
//! the paper's circular-arc speed bumps on flat ground, trapezoidal speed humps, speed
//! cushions and potholes ([`ObstacleSpec`]) on one track or both, and an ISO 8608 random
//! profile ([`crate::iso8608`]) under them.
//!
//! x is forward and z up (m). A wheel rolls on the track of its side ([`Side::of_y`]). A track
//! with arcs only is handled exactly, as below; a track with a random profile or another
//! obstacle is a polyline on which the obstacles are superposed (added) on the random
//! profile. A bump of height h and base
//! width w (the chord at the base) is an arc of a circle of radius
//! R_b = (h^2 + w^2/4) / (2 h) (60 mm x 400 mm gives 0.3633 m), centred at
//! (x_mid, -(R_b - h)), so it meets the flat ground at x_mid -/+ w/2.
//!
//! [`Road::disc_contact`] gives the contact of a rigid disc (the tyre, in the x-z plane) with
//! the exact profile: the point of the profile closest to the wheel centre. This is what makes
//! a bump both lift and retard a wheel (the longitudinal-vertical coupling of the paper's
//! Figure 2): on the bump face the normal tilts backwards.

use serde::{Deserialize, Serialize};

use crate::enveloping::{EffectiveTrack, TandemCam};
use crate::error::{CoreError, check_range};
use crate::iso8608::{self, Iso8608Spec};

/// Run-out after the last bump's end when `end_x_m` is not given (m).
///
/// 20 m is 1.6 s at 45 km/h and 2.9 s at 25 km/h: the rear axle (4.1 m behind the front one)
/// has cleared the last bump and the body's bounce (about 1.2 Hz) has had one to two periods
/// to decay before the episode ends (the rear axle past `end_x`).
pub const DEFAULT_RUN_OUT_M: f64 = 20.0;

/// Largest number of bumps in a road (series `count` or `[[bump]]` entries).
pub const MAX_BUMPS: usize = 100;

/// Largest bump height (m).
pub const MAX_BUMP_HEIGHT_M: f64 = 0.3;

/// Largest bump base width (m).
pub const MAX_BUMP_WIDTH_M: f64 = 5.0;

/// Largest |x| of any road coordinate in a file (m): keeps positions where f64 resolves
/// micrometres.
const MAX_ABS_X_M: f64 = 1.0e6;

/// A regular series of identical bumps (`[series]` in a road file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BumpSeries {
    /// Number of bumps, 1..=100.
    pub count: u32,
    /// Height of each bump (m), 0 < h <= 0.3 and h < width_m / 2.
    pub height_m: f64,
    /// Base width (chord at the base) of each bump (m), in (0, 5].
    pub width_m: f64,
    /// Spacing between consecutive bump centres (m), at least `width_m` (no overlap).
    pub spacing_m: f64,
    /// x of the first bump's centre (m).
    pub first_bump_x_m: f64,
}

/// One bump of an explicit list (`[[bump]]` in a road file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BumpSpec {
    /// x of the bump's centre (m). Bumps are listed in increasing x.
    pub centre_x_m: f64,
    /// Height (m), 0 < h <= 0.3 and h < width_m / 2.
    pub height_m: f64,
    /// Base width (chord at the base) (m), in (0, 5].
    pub width_m: f64,
}

/// The road settings (a road file in TOML, or part of the episode settings).
///
/// Give either a regular `[series]` or an explicit `[[bump]]` list (not both), and any
/// `[[obstacle]]` tables and an `[iso8608]` random profile; with none of them the road is flat
/// and `end_x_m` is required. Example:
///
/// ```toml
/// end_x_m = 80.0        # optional; top-level keys come before the tables
/// [series]
/// count = 5
/// height_m = 0.060
/// width_m = 0.400
/// spacing_m = 10.0
/// first_bump_x_m = 15.0
/// ```
///
/// A random class C road with a one-sided hump and a pothole:
///
/// ```toml
/// track_width_m = 1.70   # wheel paths at y = +/-0.85 m
/// [iso8608]
/// class = "C"
/// seed = 7
/// length_m = 200.0
/// [[obstacle]]
/// type = "hump"          # or "arc", "cushion", "pothole"
/// centre_x_m = 40.0
/// height_m = 0.075
/// ramp_length_m = 0.9
/// top_length_m = 2.5
/// tracks = "left"        # "both" (default), "left", "right"
/// [[obstacle]]
/// type = "pothole"
/// centre_x_m = 80.0
/// depth_m = 0.05
/// length_m = 0.4
/// tracks = "right"
/// ```
///
/// The default ([`RoadConfig::paper_default`]) is the paper's study: five bumps of
/// 0.060 m x 0.400 m, spaced 10.0 m centre to centre, the first centred at x = 15.0 m.
///
/// Why 10 m: the paper gives no spacing. At 45 km/h (12.5 m/s) a 10 m spacing excites the
/// vehicle at 1.25 Hz, near its body bounce frequency, which produces the build-up of
/// vibration over the series that the paper reports at 45 km/h (the largest peak at the third
/// bump, Table 7); at 25 km/h the excitation is 0.69 Hz, well below bounce, and the peaks stay
/// level (Table 6). With a 4.1 m wheelbase each 10 m window around a bump holds that bump for
/// both axles (the rear axle meets it 4.1 m after the front one) and no other. The first bump
/// at 15 m leaves a flat run-in for the motion at the initial speed to settle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoadConfig {
    /// A regular series of identical bumps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub series: Option<BumpSeries>,
    /// An explicit list of bumps, in increasing x (`[[bump]]` tables).
    #[serde(default, rename = "bump", skip_serializing_if = "Vec::is_empty")]
    pub bumps: Vec<BumpSpec>,
    /// End of the road section (m); default: the last obstacle's end + [`DEFAULT_RUN_OUT_M`],
    /// or the random profile's `length_m` if that is further.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_x_m: Option<f64>,
    /// Lateral distance between the two wheel paths (m), in [0.5, 4]; default
    /// [`DEFAULT_TRACK_WIDTH_M`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_width_m: Option<f64>,
    /// An ISO 8608 random profile under both tracks (`[iso8608]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iso8608: Option<Iso8608Spec>,
    /// Discrete obstacles (`[[obstacle]]` tables), in any order; on one track they may touch,
    /// not overlap.
    #[serde(default, rename = "obstacle", skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<ObstacleSpec>,
}

impl RoadConfig {
    /// The paper's study: 5 bumps, 0.060 m x 0.400 m, 10.0 m apart, the first at x = 15.0 m
    /// (see the type's documentation for why 10 m).
    pub fn paper_default() -> Self {
        RoadConfig {
            series: Some(BumpSeries {
                count: 5,
                height_m: 0.060,
                width_m: 0.400,
                spacing_m: 10.0,
                first_bump_x_m: 15.0,
            }),
            ..Self::flat()
        }
    }

    /// Nothing: no bumps, obstacles or random profile, no end (a flat road needs `end_x_m`).
    pub fn flat() -> Self {
        RoadConfig {
            series: None,
            bumps: Vec::new(),
            end_x_m: None,
            track_width_m: None,
            iso8608: None,
            obstacles: Vec::new(),
        }
    }
}

impl Default for RoadConfig {
    /// [`RoadConfig::paper_default`].
    fn default() -> Self {
        Self::paper_default()
    }
}

/// One circular-arc bump of a validated [`Road`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArcBump {
    /// x of the bump's centre (its top) (m).
    pub centre_x: f64,
    /// Height h (m).
    pub height: f64,
    /// Base width w, the chord at the base (m).
    pub width: f64,
    /// Arc radius R_b = (h^2 + w^2/4) / (2 h) (m).
    pub radius: f64,
}

impl ArcBump {
    /// A bump from its centre x, height and width (m); `field` prefixes error messages
    /// (e.g. `bump[2]`). Requires finite values, 0 < h <= 0.3, w in (0, 5], h < w/2.
    fn new(field: &str, centre_x: f64, height: f64, width: f64) -> Result<Self, CoreError> {
        check_range(
            &format!("{field}.centre_x_m"),
            centre_x,
            -MAX_ABS_X_M,
            MAX_ABS_X_M,
        )?;
        if !(height.is_finite() && height > 0.0 && height <= MAX_BUMP_HEIGHT_M) {
            return Err(CoreError::invalid(
                format!("{field}.height_m"),
                height,
                format!("finite, in (0, {MAX_BUMP_HEIGHT_M}]"),
            ));
        }
        if !(width.is_finite() && width > 0.0 && width <= MAX_BUMP_WIDTH_M) {
            return Err(CoreError::invalid(
                format!("{field}.width_m"),
                width,
                format!("finite, in (0, {MAX_BUMP_WIDTH_M}]"),
            ));
        }
        // h < w/2 keeps the arc less than a half circle, so z(x) is a function of x.
        if height >= 0.5 * width {
            return Err(CoreError::invalid(
                format!("{field}.height_m"),
                height,
                format!(
                    "< width_m / 2 = {} (an arc, not more than a half circle)",
                    0.5 * width
                ),
            ));
        }
        let radius = (height * height + 0.25 * width * width) / (2.0 * height);
        Ok(ArcBump {
            centre_x,
            height,
            width,
            radius,
        })
    }

    /// x where the bump starts (its front base edge) (m).
    pub fn start_x(&self) -> f64 {
        self.centre_x - 0.5 * self.width
    }

    /// x where the bump ends (its rear base edge) (m).
    pub fn end_x(&self) -> f64 {
        self.centre_x + 0.5 * self.width
    }

    /// z of the arc's centre, -(R_b - h) (m).
    pub fn arc_centre_z(&self) -> f64 {
        self.height - self.radius
    }

    /// Profile height of this bump at `x` (m): the arc inside [start_x, end_x], 0 outside.
    pub fn height_at(&self, x: f64) -> f64 {
        let dx = x - self.centre_x;
        if dx.abs() <= 0.5 * self.width {
            // max(0) absorbs rounding at the edges, where the arc meets z = 0.
            (self.arc_centre_z() + (self.radius * self.radius - dx * dx).sqrt()).max(0.0)
        } else {
            0.0
        }
    }
}

/// The contact of a rigid disc with the road profile, in the x-z plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscContact {
    /// x of the contact point: the profile point closest to the disc centre (m).
    pub point_x: f64,
    /// z of the contact point (m).
    pub point_z: f64,
    /// x component of the unit surface normal at the contact, pointing out of the road, which
    /// is from the contact point towards the disc centre while the centre is above the road.
    pub normal_x: f64,
    /// z component of the unit surface normal (see `normal_x`).
    pub normal_z: f64,
    /// Penetration d = radius - distance from the centre to the profile (m), > 0 in contact.
    pub penetration: f64,
}

/// One of the two wheel tracks (wheel paths) of a road. ISO 8855: y points left.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The left track, y >= 0.
    Left,
    /// The right track, y < 0.
    Right,
}

impl Side {
    /// The track a wheel centred at lateral position `y` (m) rolls on: left for y >= 0.
    pub fn of_y(y: f64) -> Side {
        if y >= 0.0 { Side::Left } else { Side::Right }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Which tracks an obstacle lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tracks {
    /// Both tracks: the obstacle spans the road.
    #[default]
    Both,
    /// The left track only (y >= 0).
    Left,
    /// The right track only (y < 0).
    Right,
}

impl Tracks {
    /// Whether the obstacle lies on `side`.
    pub fn has(self, side: Side) -> bool {
        matches!(
            (self, side),
            (Tracks::Both, _) | (Tracks::Left, Side::Left) | (Tracks::Right, Side::Right)
        )
    }
}

/// One discrete obstacle of a road file (`[[obstacle]]`, with a `type` key) or of the
/// `obstacles` setting. x is the centre along the road (m); the front axle starts at x = 0 in
/// an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ObstacleSpec {
    /// The paper's circular-arc bump (see [`ArcBump`]).
    Arc {
        /// x of the centre (m).
        centre_x_m: f64,
        /// Height (m), in (0, 0.3] and below `width_m / 2`.
        height_m: f64,
        /// Base chord along x (m), in (0, 5].
        width_m: f64,
        /// Tracks it lies on (default both).
        #[serde(default)]
        tracks: Tracks,
    },
    /// A trapezoidal (flat-topped) speed hump: linear ramps up and down, a flat top.
    Hump {
        /// x of the centre (m).
        centre_x_m: f64,
        /// Height (m), in (0, 0.3].
        height_m: f64,
        /// Length of each ramp along x (m), in (0, 10] (UK flat-top humps: ramps of 1:10 to
        /// 1:15 on 75 mm, so 0.75-1.1 m).
        ramp_length_m: f64,
        /// Length of the flat top along x (m), in [0, 20] (0: a triangular hump).
        top_length_m: f64,
        /// Tracks it lies on (default both).
        #[serde(default)]
        tracks: Tracks,
    },
    /// A speed cushion: a trapezoidal hump of limited width across the road. It touches each
    /// track whose wheel path (y = +/- track_width_m / 2) lies within its width (the tyre's own
    /// width and the cushion's side ramps are neglected); one that touches neither is refused.
    Cushion {
        /// x of the centre (m).
        centre_x_m: f64,
        /// Height (m), in (0, 0.3].
        height_m: f64,
        /// Length of each ramp along x (m), in (0, 10].
        ramp_length_m: f64,
        /// Length of the flat top along x (m), in [0, 20].
        top_length_m: f64,
        /// Lateral position of its centre line (m, y left), in [-5, 5].
        centre_y_m: f64,
        /// Its width across the road (m), in (0, 5] (UK cushions: 1.5-1.9 m).
        width_y_m: f64,
    },
    /// A pothole: a rectangular depression with vertical walls (sharp edges).
    Pothole {
        /// x of the centre (m).
        centre_x_m: f64,
        /// Depth (m), in (0, 0.3].
        depth_m: f64,
        /// Length along x (m), in (0, 5].
        length_m: f64,
        /// Tracks it lies on (default both).
        #[serde(default)]
        tracks: Tracks,
    },
}

/// The shape of an [`Obstacle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObstacleShape {
    /// A circular arc.
    Arc(ArcBump),
    /// A trapezoid (a hump or a cushion): ramp and top lengths along x (m).
    Trapezoid {
        /// Length of each ramp (m).
        ramp_length: f64,
        /// Length of the flat top (m).
        top_length: f64,
    },
    /// A rectangular pothole of depth -height.
    Pothole,
}

/// One validated obstacle: its extent along x and its height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// x of the centre (m).
    pub centre_x: f64,
    /// Height of its top (m); negative for a pothole (minus its depth).
    pub height: f64,
    /// Length along x from its start to its end (m); for an arc its base chord.
    pub width: f64,
    /// The tracks it lies on.
    pub tracks: Tracks,
    /// Its shape.
    pub shape: ObstacleShape,
}

impl Obstacle {
    fn arc(b: ArcBump, tracks: Tracks) -> Obstacle {
        Obstacle {
            centre_x: b.centre_x,
            height: b.height,
            width: b.width,
            tracks,
            shape: ObstacleShape::Arc(b),
        }
    }

    /// x where it starts (m).
    pub fn start_x(&self) -> f64 {
        self.centre_x - 0.5 * self.width
    }

    /// x where it ends (m).
    pub fn end_x(&self) -> f64 {
        self.centre_x + 0.5 * self.width
    }

    /// Its profile height at `x` from the left and from the right (m): equal except at a
    /// pothole's walls, where the profile steps.
    fn height_limits(&self, x: f64) -> (f64, f64) {
        let (s, e) = (self.start_x(), self.end_x());
        match self.shape {
            ObstacleShape::Arc(b) => {
                let h = b.height_at(x);
                (h, h)
            }
            ObstacleShape::Trapezoid {
                ramp_length,
                top_length,
            } => {
                let h = if x <= s || x >= e {
                    0.0
                } else if x < s + ramp_length {
                    self.height * (x - s) / ramp_length
                } else if x <= s + ramp_length + top_length {
                    self.height
                } else {
                    self.height * (e - x) / ramp_length
                };
                (h, h)
            }
            ObstacleShape::Pothole => (
                if x > s && x <= e { self.height } else { 0.0 },
                if x >= s && x < e { self.height } else { 0.0 },
            ),
        }
    }

    /// The x of its profile's breakpoints (m): arcs are sampled every [`ARC_SAMPLE_M`].
    fn breakpoints(&self, out: &mut Vec<f64>) {
        let (s, e) = (self.start_x(), self.end_x());
        match self.shape {
            ObstacleShape::Arc(_) => {
                let n = (self.width / ARC_SAMPLE_M).ceil().max(1.0) as usize;
                out.extend((0..=n).map(|i| s + self.width * i as f64 / n as f64));
            }
            ObstacleShape::Trapezoid {
                ramp_length,
                top_length,
            } => out.extend([s, s + ramp_length, s + ramp_length + top_length, e]),
            ObstacleShape::Pothole => out.extend([s, e]),
        }
    }
}

/// Step of the samples of an arc bump laid into a polyline track (m): the chord's sag
/// step^2 / (8 R_b) is 0.03 mm on the paper's bump (R_b = 0.363 m).
pub const ARC_SAMPLE_M: f64 = 0.01;

/// Default lateral distance between the two wheel paths (m): the paper vehicle's front
/// track (1.70 m; its rear track is 1.65 m).
pub const DEFAULT_TRACK_WIDTH_M: f64 = 1.70;

/// A track profile as a polyline: vertices (x_i, z_i) with x non-decreasing (two vertices at
/// one x make a vertical wall), flat beyond its ends.
#[derive(Debug, Clone, PartialEq)]
struct Polyline {
    x: Vec<f64>,
    z: Vec<f64>,
}

impl Polyline {
    fn height(&self, x: f64) -> f64 {
        let k = self.x.partition_point(|&xi| xi <= x);
        if k == 0 {
            return self.z[0];
        }
        if k == self.x.len() {
            return self.z[k - 1];
        }
        let (x0, x1) = (self.x[k - 1], self.x[k]);
        let (z0, z1) = (self.z[k - 1], self.z[k]);
        z0 + (z1 - z0) * (x - x0) / (x1 - x0)
    }

    /// Closest profile point to (cx, cz): segments within `radius` of cx, and the flat
    /// extensions beyond the ends. O(log n + segments within the disc), no allocation.
    fn disc_contact(&self, cx: f64, cz: f64, radius: f64) -> Option<DiscContact> {
        let n = self.x.len();
        // best = (distance, point x, point z)
        let mut best = (f64::INFINITY, 0.0, 0.0);
        let mut consider = |px: f64, pz: f64| {
            let d = (cx - px).hypot(cz - pz);
            if d < best.0 {
                best = (d, px, pz);
            }
        };
        if cx - radius < self.x[0] {
            consider(cx.min(self.x[0]), self.z[0]);
        }
        if cx + radius > self.x[n - 1] {
            consider(cx.max(self.x[n - 1]), self.z[n - 1]);
        }
        let first = self
            .x
            .partition_point(|&xi| xi < cx - radius)
            .saturating_sub(1);
        for i in first..n.saturating_sub(1) {
            let (x0, z0, x1, z1) = (self.x[i], self.z[i], self.x[i + 1], self.z[i + 1]);
            if x0 > cx + radius {
                break;
            }
            let (dx, dz) = (x1 - x0, z1 - z0);
            let len2 = dx * dx + dz * dz;
            let t = if len2 > 0.0 {
                (((cx - x0) * dx + (cz - z0) * dz) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            consider(x0 + t * dx, z0 + t * dz);
        }
        let (dist, px, pz) = best;
        // Signed: negative when the centre is below the profile (a deep penetration).
        let below = cz < self.height(cx);
        let signed = if below { -dist } else { dist };
        let penetration = radius - signed;
        if penetration <= 0.0 {
            return None;
        }
        let (nx, nz) = if dist > 1e-12 {
            let s = if below { -1.0 } else { 1.0 };
            (s * (cx - px) / dist, s * (cz - pz) / dist)
        } else {
            (0.0, 1.0)
        };
        Some(DiscContact {
            point_x: px,
            point_z: pz,
            normal_x: nx,
            normal_z: nz,
            penetration,
        })
    }
}

/// One wheel track: exact arcs on flat ground, or a polyline (a random profile with its
/// obstacles superposed, arcs sampled).
#[derive(Debug, Clone, PartialEq)]
struct Track {
    arcs: Vec<ArcBump>,
    polyline: Option<Polyline>,
}

/// A validated road: two wheel tracks, each either arc bumps on flat ground (z = 0), handled
/// exactly, or a polyline (a random ISO 8608 profile and/or trapezoidal humps, cushions and
/// potholes, superposed; arcs on such a track are sampled every [`ARC_SAMPLE_M`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    obstacles: Vec<Obstacle>,
    /// `obstacle_end_max[i]`: the largest end x of obstacles 0..=i (m), for
    /// [`Road::is_flat_between`].
    obstacle_end_max: Vec<f64>,
    arcs: Vec<ArcBump>,
    tracks: [Track; 2],
    track_width: f64,
    iso8608: Option<Iso8608Spec>,
    end_x: f64,
    /// The tandem-cam effective tracks (left, right), when a tyre asked for them
    /// ([`Road::with_enveloping`]); shared by the clones of a model.
    enveloped: Option<std::sync::Arc<[EffectiveTrack; 2]>>,
}

/// Largest number of `[[obstacle]]` entries, in addition to the bumps.
pub const MAX_OBSTACLES: usize = 100;

/// Largest obstacle height or pothole depth (m).
pub const MAX_OBSTACLE_HEIGHT_M: f64 = 0.3;

/// Allowed ramp length of a hump or a cushion (m).
pub const RAMP_LENGTH_RANGE_M: [f64; 2] = [0.0, 10.0];

/// Allowed flat-top length of a hump or a cushion (m).
pub const TOP_LENGTH_RANGE_M: [f64; 2] = [0.0, 20.0];

/// Allowed lateral position of a cushion's centre line (m).
pub const CUSHION_Y_RANGE_M: [f64; 2] = [-5.0, 5.0];

/// Validates one obstacle spec; errors name `{field}.{key}`.
fn obstacle_of(field: &str, spec: &ObstacleSpec, track_width: f64) -> Result<Obstacle, CoreError> {
    let f = |k: &str| format!("{field}.{k}");
    let positive = |key: &str, v: f64, hi: f64| -> Result<f64, CoreError> {
        if v.is_finite() && v > 0.0 && v <= hi {
            Ok(v)
        } else {
            Err(CoreError::invalid(
                f(key),
                v,
                format!("finite, in (0, {hi}]"),
            ))
        }
    };
    let x = |v: f64| check_range(&f("centre_x_m"), v, -MAX_ABS_X_M, MAX_ABS_X_M);
    let trapezoid = |c: f64, h: f64, ramp: f64, top: f64, tracks: Tracks| {
        let centre_x = x(c)?;
        let height = positive("height_m", h, MAX_OBSTACLE_HEIGHT_M)?;
        let ramp_length = positive("ramp_length_m", ramp, RAMP_LENGTH_RANGE_M[1])?;
        let top_length = check_range(
            &f("top_length_m"),
            top,
            TOP_LENGTH_RANGE_M[0],
            TOP_LENGTH_RANGE_M[1],
        )?;
        Ok(Obstacle {
            centre_x,
            height,
            width: 2.0 * ramp_length + top_length,
            tracks,
            shape: ObstacleShape::Trapezoid {
                ramp_length,
                top_length,
            },
        })
    };
    match *spec {
        ObstacleSpec::Arc {
            centre_x_m,
            height_m,
            width_m,
            tracks,
        } => Ok(Obstacle::arc(
            ArcBump::new(field, centre_x_m, height_m, width_m)?,
            tracks,
        )),
        ObstacleSpec::Hump {
            centre_x_m,
            height_m,
            ramp_length_m,
            top_length_m,
            tracks,
        } => trapezoid(centre_x_m, height_m, ramp_length_m, top_length_m, tracks),
        ObstacleSpec::Cushion {
            centre_x_m,
            height_m,
            ramp_length_m,
            top_length_m,
            centre_y_m,
            width_y_m,
        } => {
            let cy = check_range(
                &f("centre_y_m"),
                centre_y_m,
                CUSHION_Y_RANGE_M[0],
                CUSHION_Y_RANGE_M[1],
            )?;
            let wy = positive("width_y_m", width_y_m, 5.0)?;
            let on = |y: f64| (y - cy).abs() <= 0.5 * wy;
            let tracks = match (on(0.5 * track_width), on(-0.5 * track_width)) {
                (true, true) => Tracks::Both,
                (true, false) => Tracks::Left,
                (false, true) => Tracks::Right,
                (false, false) => {
                    return Err(CoreError::invalid(
                        f("centre_y_m"),
                        cy,
                        format!(
                            "a cushion reaching a wheel path, y = +/-{} (track_width_m / 2), \
                             within width_y_m / 2 = {} of its centre line",
                            0.5 * track_width,
                            0.5 * wy
                        ),
                    ));
                }
            };
            trapezoid(centre_x_m, height_m, ramp_length_m, top_length_m, tracks)
        }
        ObstacleSpec::Pothole {
            centre_x_m,
            depth_m,
            length_m,
            tracks,
        } => Ok(Obstacle {
            centre_x: x(centre_x_m)?,
            height: -positive("depth_m", depth_m, MAX_OBSTACLE_HEIGHT_M)?,
            width: positive("length_m", length_m, MAX_BUMP_WIDTH_M)?,
            tracks,
            shape: ObstacleShape::Pothole,
        }),
    }
}

/// The polyline of a track: `random` samples on the ISO grid (if any) plus `obstacles`,
/// superposed, with a vertex at every breakpoint of either.
fn polyline(random: Option<&[f64]>, obstacles: &[Obstacle]) -> Polyline {
    let mut xs = Vec::new();
    if let Some(r) = random {
        xs.extend((0..r.len()).map(|j| j as f64 * iso8608::GRID_STEP_M));
    }
    for o in obstacles {
        o.breakpoints(&mut xs);
    }
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let base = |x: f64| match random {
        Some(r) if x > 0.0 => {
            let u = x / iso8608::GRID_STEP_M;
            let j = (u.floor() as usize).min(r.len() - 1);
            if j + 1 >= r.len() {
                r[r.len() - 1]
            } else {
                r[j] + (r[j + 1] - r[j]) * (u - j as f64)
            }
        }
        Some(r) => r[0],
        None => 0.0,
    };
    let (mut px, mut pz) = (Vec::with_capacity(xs.len()), Vec::with_capacity(xs.len()));
    for x in xs {
        let (mut from_left, mut from_right) = (base(x), base(x));
        for o in obstacles {
            if x >= o.start_x() && x <= o.end_x() {
                let (l, r) = o.height_limits(x);
                from_left += l;
                from_right += r;
            }
        }
        px.push(x);
        pz.push(from_left);
        if from_right != from_left {
            px.push(x);
            pz.push(from_right);
        }
    }
    Polyline { x: px, z: pz }
}

impl Road {
    /// Builds and validates a road from its settings. Errors name the field and its allowed
    /// range, e.g. `bump[2].height_m`, `series.spacing_m`, `bump[3]` (overlap),
    /// `obstacle[1].depth_m`, `iso8608.length_m`.
    pub fn from_config(config: &RoadConfig) -> Result<Road, CoreError> {
        let bumps = Self::legacy_bumps(config)?;
        let track_width = match config.track_width_m {
            Some(b) => check_range(
                "track_width_m",
                b,
                iso8608::TRACK_WIDTH_RANGE_M[0],
                iso8608::TRACK_WIDTH_RANGE_M[1],
            )?,
            None => DEFAULT_TRACK_WIDTH_M,
        };
        if config.obstacles.len() > MAX_OBSTACLES {
            return Err(CoreError::invalid(
                "obstacle",
                format!("{} entries", config.obstacles.len()),
                format!("at most {MAX_OBSTACLES} entries"),
            ));
        }
        let mut named: Vec<(String, Obstacle)> = bumps
            .iter()
            .enumerate()
            .map(|(k, b)| {
                let name = if config.series.is_some() {
                    format!("series bump {k}")
                } else {
                    format!("bump[{k}]")
                };
                (name, Obstacle::arc(*b, Tracks::Both))
            })
            .collect();
        for (k, spec) in config.obstacles.iter().enumerate() {
            let name = format!("obstacle[{k}]");
            let o = obstacle_of(&name, spec, track_width)?;
            named.push((name, o));
        }
        // Stable: the bumps (already in order) keep theirs.
        named.sort_by(|a, b| a.1.start_x().total_cmp(&b.1.start_x()));
        for side in [Side::Left, Side::Right] {
            let mut prev: Option<&(String, Obstacle)> = None;
            for item in named.iter().filter(|(_, o)| o.tracks.has(side)) {
                if let Some((pname, p)) = prev
                    && item.1.start_x() < p.end_x()
                {
                    return Err(CoreError::invalid(
                        item.0.clone(),
                        format!(
                            "start x = {} overlaps {pname} (ends at x = {}) on the {side:?} \
                             track",
                            item.1.start_x(),
                            p.end_x()
                        )
                        .to_lowercase(),
                        "obstacles on one track do not overlap (they may touch)",
                    ));
                }
                prev = Some(item);
            }
        }
        let obstacles: Vec<Obstacle> = named.into_iter().map(|(_, o)| o).collect();
        let random = match &config.iso8608 {
            Some(spec) => Some(iso8608::generate(spec, track_width)?),
            None => None,
        };

        let last_end = obstacles.iter().map(Obstacle::end_x).reduce(f64::max);
        let end_x = match (config.end_x_m, last_end, &config.iso8608) {
            (Some(e), Some(last), _) => {
                check_range("end_x_m", e, last, MAX_ABS_X_M + MAX_BUMP_WIDTH_M)?
            }
            (Some(e), None, _) => check_range("end_x_m", e, 0.0, MAX_ABS_X_M)?,
            (None, Some(last), None) => last + DEFAULT_RUN_OUT_M,
            (None, last, Some(spec)) => {
                last.map_or(spec.length_m, |l| spec.length_m.max(l + DEFAULT_RUN_OUT_M))
            }
            (None, None, None) => {
                return Err(CoreError::invalid(
                    "end_x_m",
                    "missing",
                    "required for a flat road (no [series], [[bump]], [[obstacle]] or [iso8608])",
                ));
            }
        };

        let tracks = [Side::Left, Side::Right].map(|side| {
            let on: Vec<Obstacle> = obstacles
                .iter()
                .filter(|o| o.tracks.has(side))
                .copied()
                .collect();
            let all_arcs = on.iter().all(|o| matches!(o.shape, ObstacleShape::Arc(_)));
            let samples = random.as_ref().map(|p| match side {
                Side::Left => p.left.as_slice(),
                Side::Right => p.right.as_slice(),
            });
            if samples.is_none() && all_arcs {
                Track {
                    arcs: on
                        .iter()
                        .filter_map(|o| match o.shape {
                            ObstacleShape::Arc(b) => Some(b),
                            _ => None,
                        })
                        .collect(),
                    polyline: None,
                }
            } else {
                Track {
                    arcs: Vec::new(),
                    polyline: Some(polyline(samples, &on)),
                }
            }
        });
        let arcs = obstacles
            .iter()
            .filter_map(|o| match o.shape {
                ObstacleShape::Arc(b) => Some(b),
                _ => None,
            })
            .collect();
        let obstacle_end_max = obstacles
            .iter()
            .scan(f64::NEG_INFINITY, |m, o| {
                *m = m.max(o.end_x());
                Some(*m)
            })
            .collect();
        Ok(Road {
            enveloped: None,
            obstacle_end_max,
            obstacles,
            arcs,
            tracks,
            track_width,
            iso8608: config.iso8608.clone(),
            end_x,
        })
    }

    /// The arc bumps of `[series]` or `[[bump]]` (the original road file), validated.
    fn legacy_bumps(config: &RoadConfig) -> Result<Vec<ArcBump>, CoreError> {
        let mut bumps = Vec::new();
        match (&config.series, config.bumps.is_empty()) {
            (Some(_), false) => {
                return Err(CoreError::invalid(
                    "series",
                    "given together with [[bump]]",
                    "either [series] or [[bump]], not both",
                ));
            }
            (Some(s), true) => {
                let count = s.count as usize;
                if !(1..=MAX_BUMPS).contains(&count) {
                    return Err(CoreError::invalid(
                        "series.count",
                        s.count,
                        format!("1..={MAX_BUMPS}"),
                    ));
                }
                check_range(
                    "series.first_bump_x_m",
                    s.first_bump_x_m,
                    -MAX_ABS_X_M,
                    MAX_ABS_X_M,
                )?;
                // The shape is checked once, with the series' field names.
                let shape = ArcBump::new("series", s.first_bump_x_m, s.height_m, s.width_m)?;
                if !(s.spacing_m.is_finite() && s.spacing_m >= s.width_m) {
                    return Err(CoreError::invalid(
                        "series.spacing_m",
                        s.spacing_m,
                        format!(
                            "finite, >= width_m = {} (bumps may touch, not overlap)",
                            s.width_m
                        ),
                    ));
                }
                let last_x = s.first_bump_x_m + (count - 1) as f64 * s.spacing_m;
                check_range("series.spacing_m", last_x, -MAX_ABS_X_M, MAX_ABS_X_M).map_err(
                    |_| {
                        CoreError::invalid(
                            "series.spacing_m",
                            s.spacing_m,
                            format!("last bump centre within |x| <= {MAX_ABS_X_M} m"),
                        )
                    },
                )?;
                bumps.extend((0..count).map(|k| ArcBump {
                    centre_x: s.first_bump_x_m + k as f64 * s.spacing_m,
                    ..shape
                }));
            }
            (None, false) => {
                if config.bumps.len() > MAX_BUMPS {
                    return Err(CoreError::invalid(
                        "bump",
                        format!("{} entries", config.bumps.len()),
                        format!("1..={MAX_BUMPS} entries"),
                    ));
                }
                for (k, spec) in config.bumps.iter().enumerate() {
                    let b = ArcBump::new(
                        &format!("bump[{k}]"),
                        spec.centre_x_m,
                        spec.height_m,
                        spec.width_m,
                    )?;
                    if let Some(prev) = bumps.last() {
                        let prev: &ArcBump = prev;
                        if b.start_x() < prev.end_x() {
                            return Err(CoreError::invalid(
                                format!("bump[{k}]"),
                                format!(
                                    "start x = {} overlaps bump[{}] (ends at x = {})",
                                    b.start_x(),
                                    k - 1,
                                    prev.end_x()
                                ),
                                "bumps listed in increasing x, each starting at or after the \
                                 previous one's end",
                            ));
                        }
                    }
                    bumps.push(b);
                }
            }
            (None, true) => {}
        }

        Ok(bumps)
    }

    /// Parses a road file (TOML, see [`RoadConfig`]) and validates it. Unknown fields, wrong
    /// types and syntax errors give [`CoreError::Parse`] with the parser's message.
    pub fn from_toml_str(text: &str) -> Result<Road, CoreError> {
        let config: RoadConfig = toml::from_str(text).map_err(|e| CoreError::Parse {
            what: "road file".to_string(),
            message: e.to_string(),
        })?;
        Road::from_config(&config)
    }

    /// The paper's road ([`RoadConfig::paper_default`]).
    pub fn paper_default() -> Road {
        Road::from_config(&RoadConfig::paper_default()).expect("the built-in paper road is valid")
    }

    /// A flat road (no bumps) ending at `end_x` (m), for static and cruise checks.
    pub fn flat(end_x: f64) -> Result<Road, CoreError> {
        Road::from_config(&RoadConfig {
            end_x_m: Some(end_x),
            ..RoadConfig::flat()
        })
    }

    /// Every obstacle (arcs, humps, cushions, potholes, on either track), sorted by start x.
    /// Each is a window of the per-bump metrics and an entry of the road preview.
    pub fn bumps(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// The arc bumps among [`Self::bumps`], in the same order.
    pub fn arcs(&self) -> &[ArcBump] {
        &self.arcs
    }

    /// The obstacles not yet fully passed at `x`: those whose end is beyond `x` (road
    /// preview). O(log n) for obstacles in sequence.
    pub fn bumps_ahead(&self, x: f64) -> &[Obstacle] {
        let first = self.obstacles.partition_point(|b| b.end_x() <= x);
        &self.obstacles[first..]
    }

    /// Whether both tracks are flat ground (z = 0, to the rounding of a sampled arc's ends)
    /// over the whole of [`x0`, `x1`] (m): no
    /// obstacle reaches into the interval (an obstacle only touching an end of it is outside),
    /// and the road has no random profile (an ISO 8608 road is rough everywhere, so it is
    /// never flat). O(log n), no allocation. The obstacle physics schedule
    /// (`crate::sim::PhysicsSchedule::Obstacle`) asks it where the tyres can reach.
    pub fn is_flat_between(&self, x0: f64, x1: f64) -> bool {
        if self.iso8608.is_some() || !(x0.is_finite() && x1.is_finite()) {
            return false;
        }
        // Obstacles are sorted by start x: those starting before x1 are a prefix, and the
        // interval is clear of them all when the furthest of their ends is at or before x0.
        let k = self.obstacles.partition_point(|o| o.start_x() < x1);
        k == 0 || self.obstacle_end_max[k - 1] <= x0
    }

    /// End of the road section (m). The profile stays flat beyond it (a random profile holds
    /// its last height past the generated length).
    pub fn end_x(&self) -> f64 {
        self.end_x
    }

    /// Lateral distance between the two wheel paths (m), which sets the random tracks'
    /// coherence and which tracks a cushion touches.
    pub fn track_width(&self) -> f64 {
        self.track_width
    }

    /// The random profile's settings, if the road has one.
    pub fn iso8608(&self) -> Option<&Iso8608Spec> {
        self.iso8608.as_ref()
    }

    /// Profile height z(x) of the left track (m); see [`Self::height_on`].
    pub fn height(&self, x: f64) -> f64 {
        self.height_on(Side::Left, x)
    }

    /// Profile height z(x) of the track on `side` (m): 0 on flat ground (also before the first
    /// bump and past `end_x`), the arc on a bump, the polyline of a random or obstacle track.
    /// O(log n).
    pub fn height_on(&self, side: Side, x: f64) -> f64 {
        let track = &self.tracks[side.index()];
        if let Some(p) = &track.polyline {
            return p.height(x);
        }
        let k = track.arcs.partition_point(|b| b.end_x() < x);
        match track.arcs.get(k) {
            Some(b) if b.start_x() <= x => b.height_at(x),
            _ => 0.0,
        }
    }

    /// This road with the tandem-cam effective tracks of `cam` precomputed
    /// ([`crate::enveloping`]), for [`Self::enveloped_contact_on`].
    pub fn with_enveloping(&self, cam: &TandemCam) -> Road {
        let track = |side: Side| {
            let t = &self.tracks[side.index()];
            let mut breaks = Vec::new();
            for o in self.obstacles.iter().filter(|o| o.tracks.has(side)) {
                breaks.extend([o.start_x(), o.end_x()]);
                if let ObstacleShape::Trapezoid { .. } = o.shape {
                    o.breakpoints(&mut breaks);
                }
            }
            let (lo, hi) = match &t.polyline {
                Some(p) => {
                    breaks.extend(p.x.windows(2).filter(|w| w[0] == w[1]).map(|w| w[0]));
                    (p.x[0], p.x[p.x.len() - 1])
                }
                None => (
                    t.arcs.first().map_or(0.0, |b| b.start_x()),
                    t.arcs.last().map_or(0.0, |b| b.end_x()),
                ),
            };
            EffectiveTrack::new(*cam, |x| self.height_on(side, x), lo, hi, &breaks)
        };
        Road {
            enveloped: Some(std::sync::Arc::new([track(Side::Left), track(Side::Right)])),
            ..self.clone()
        }
    }

    /// Contact of a tyre of unloaded `radius` (m) centred at (`centre_x`, `centre_z`) (m) with
    /// the tandem-cam effective road of the track on `side` ([`crate::enveloping`]): the plane
    /// through the effective height at `centre_x` with the effective slope. The penetration is
    /// the centre's vertical interpenetration times the plane's cos(slope angle), its normal
    /// distance for a locally plane road. `None` out of contact, for non-finite input, or on a
    /// road without [`Self::with_enveloping`] (which the vehicle model always calls first).
    pub fn enveloped_contact_on(
        &self,
        side: Side,
        centre_x: f64,
        centre_z: f64,
        radius: f64,
    ) -> Option<DiscContact> {
        let tracks = self.enveloped.as_ref()?;
        if !(centre_x.is_finite() && centre_z.is_finite()) {
            return None;
        }
        let (w, slope) = tracks[side.index()].effective(centre_x);
        let cos = 1.0 / slope.hypot(1.0);
        let (normal_x, normal_z) = (-slope * cos, cos);
        let penetration = (w + radius - centre_z) * cos;
        let dist = radius - penetration;
        (penetration > 0.0).then_some(DiscContact {
            point_x: centre_x - dist * normal_x,
            point_z: centre_z - dist * normal_z,
            normal_x,
            normal_z,
            penetration,
        })
    }

    /// Contact of a rigid disc with the left track; see [`Self::disc_contact_on`].
    pub fn disc_contact(&self, centre_x: f64, centre_z: f64, radius: f64) -> Option<DiscContact> {
        self.disc_contact_on(Side::Left, centre_x, centre_z, radius)
    }

    /// Contact of a rigid disc of `radius` (m) centred at (`centre_x`, `centre_z`) (m) with the
    /// profile of the track on `side`: the profile point closest to the centre, or `None` when
    /// the disc does not penetrate (distance >= radius), and for non-finite input or a
    /// non-positive radius.
    ///
    /// Arc track: candidates are the flat ground below the centre (when the centre is not over
    /// a bump), the projection onto each arc's circle (when it falls inside the arc's angular
    /// span), and the two base edges of each bump. Only bumps within `radius` of `centre_x`
    /// can be touched, found by binary search in the sorted list: O(log n + bumps within the
    /// disc), no allocation. Flat and arc distances are signed (negative if the centre is
    /// inside the road), so a deep penetration still gives radius - distance.
    ///
    /// Polyline track: the closest point over the segments within `radius` of `centre_x` (a
    /// vertex of a sharp edge is a candidate like any point), signed the same way: the rigid
    /// disc's geometric envelope of the profile (it bridges a pothole shorter than its chord).
    pub fn disc_contact_on(
        &self,
        side: Side,
        centre_x: f64,
        centre_z: f64,
        radius: f64,
    ) -> Option<DiscContact> {
        if !(centre_x.is_finite() && centre_z.is_finite() && radius.is_finite() && radius > 0.0) {
            return None;
        }
        let track = &self.tracks[side.index()];
        if let Some(p) = &track.polyline {
            return p.disc_contact(centre_x, centre_z, radius);
        }
        let arcs = &track.arcs;
        // best = (signed distance, point x, point z, normal x, normal z)
        let mut best = (f64::INFINITY, 0.0, 0.0, 0.0, 1.0);
        let mut consider = |d: f64, px: f64, pz: f64, nx: f64, nz: f64| {
            if d < best.0 {
                best = (d, px, pz, nx, nz);
            }
        };
        let first = arcs.partition_point(|b| b.end_x() < centre_x - radius);
        let mut over_bump = false;
        for b in &arcs[first..] {
            if b.start_x() > centre_x + radius {
                break;
            }
            if centre_x > b.start_x() && centre_x < b.end_x() {
                over_bump = true;
            }
            // Arc: the closest point of the circle lies on the ray from its centre.
            let az = b.arc_centre_z();
            let (dx, dz) = (centre_x - b.centre_x, centre_z - az);
            // (lengths of metres: no overflow, so a plain root instead of hypot's scaling)
            let dist = (dx * dx + dz * dz).sqrt();
            if dist > 0.0 {
                let (nx, nz) = (dx / dist, dz / dist);
                let pz = az + b.radius * nz;
                // The arc is the part of the circle above z = 0: that is its angular span.
                if pz >= 0.0 {
                    consider(dist - b.radius, b.centre_x + b.radius * nx, pz, nx, nz);
                }
            }
            // Base edges (never strictly closest from above, kept for rounding at the span's
            // ends and for centres below the surface).
            for ex in [b.start_x(), b.end_x()] {
                let (dx, dz) = (centre_x - ex, centre_z);
                let dist = (dx * dx + dz * dz).sqrt();
                if dist > 0.0 {
                    consider(dist, ex, 0.0, dx / dist, dz / dist);
                }
            }
        }
        if !over_bump {
            consider(centre_z, centre_x, 0.0, 0.0, 1.0);
        }
        let (dist, point_x, point_z, normal_x, normal_z) = best;
        let penetration = radius - dist;
        (penetration > 0.0).then_some(DiscContact {
            point_x,
            point_z,
            normal_x,
            normal_z,
            penetration,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const R_WHEEL: f64 = 0.3495;

    fn one_bump() -> (Road, ArcBump) {
        let road =
            Road::from_toml_str("[[bump]]\ncentre_x_m = 10.0\nheight_m = 0.06\nwidth_m = 0.4\n")
                .unwrap();
        let b = road.arcs()[0];
        (road, b)
    }

    fn field_of(e: CoreError) -> String {
        match e {
            CoreError::InvalidValue { field, .. } => field,
            other => panic!("expected InvalidValue, got {other:?}"),
        }
    }

    #[test]
    fn arc_radius_of_paper_bump() {
        // Closed form (0.06^2 + 0.2^2) / 0.12 = 0.0436 / 0.12.
        let (_, b) = one_bump();
        assert!((b.radius - 0.0436 / 0.12).abs() < 1e-15);
        assert!((b.radius - 0.3633).abs() < 5e-5);
    }

    #[test]
    fn paper_default_layout() {
        let road = Road::paper_default();
        let xs: Vec<f64> = road.bumps().iter().map(|b| b.centre_x).collect();
        assert_eq!(xs, vec![15.0, 25.0, 35.0, 45.0, 55.0]);
        assert_eq!(road.end_x(), 55.2 + DEFAULT_RUN_OUT_M);
        // Same road from the equivalent TOML text.
        let text = "[series]\ncount = 5\nheight_m = 0.06\nwidth_m = 0.4\nspacing_m = 10.0\n\
                    first_bump_x_m = 15.0\n";
        assert_eq!(Road::from_toml_str(text).unwrap(), road);
        // And from its own serialisation.
        let ser = toml::to_string(&RoadConfig::paper_default()).unwrap();
        assert_eq!(Road::from_toml_str(&ser).unwrap(), road);
    }

    #[test]
    fn height_profile_matches_arc_formula() {
        let (road, b) = one_bump();
        assert_eq!(road.height(9.0), 0.0);
        assert_eq!(road.height(11.0), 0.0);
        assert!((road.height(10.0) - 0.06).abs() < 1e-15);
        // Independent: z = sqrt(R^2 - dx^2) - (R - h) at dx = 0.1.
        let z = (b.radius * b.radius - 0.01).sqrt() - (b.radius - 0.06);
        assert!((road.height(10.1) - z).abs() < 1e-15);
        assert!(road.height(9.8).abs() < 1e-15 && road.height(10.2).abs() < 1e-15);
    }

    #[test]
    fn flat_ground_penetration_is_exact() {
        let (road, _) = one_bump();
        for zc in [0.30, 0.3495 - 1e-6, 0.2, -0.1] {
            let c = road.disc_contact(5.0, zc, R_WHEEL).unwrap();
            assert_eq!(c.penetration, R_WHEEL - zc);
            assert_eq!(
                (c.point_x, c.point_z, c.normal_x, c.normal_z),
                (5.0, 0.0, 0.0, 1.0)
            );
        }
        assert!(road.disc_contact(5.0, R_WHEEL, R_WHEEL).is_none());
        assert!(road.disc_contact(5.0, 0.5, R_WHEEL).is_none());
    }

    #[test]
    fn wheel_first_touches_arc_86_mm_before_edge() {
        let (road, b) = one_bump();
        let (rb, h, w) = (b.radius, b.height, b.width);
        // Closed form: the disc resting on flat ground (centre at z = r) touches the circle
        // when the centre is R_b + r from the arc centre.
        let dx_touch = ((rb + R_WHEEL).powi(2) - (rb - h + R_WHEEL).powi(2)).sqrt();
        let before_edge = dx_touch - 0.5 * w;
        assert!((before_edge - 0.086).abs() < 0.5e-3, "{before_edge}");
        // Selection is by distance, so probe with a slightly larger disc to get a contact
        // on both sides; the switch is where the flat and arc distances are both r.
        let x_touch = b.centre_x - dx_touch;
        let probe = R_WHEEL + 0.01;
        let before = road.disc_contact(x_touch - 1e-6, R_WHEEL, probe).unwrap();
        assert_eq!((before.point_z, before.normal_x), (0.0, 0.0));
        let after = road.disc_contact(x_touch + 1e-6, R_WHEEL, probe).unwrap();
        assert!(after.point_z > 0.0 && after.normal_x < 0.0);
        // The arc contact point lies on the line from the arc centre to the wheel centre.
        let px = b.centre_x - rb * dx_touch / (rb + R_WHEEL);
        assert!((after.point_x - px).abs() < 1e-5);
        // The penetration is continuous through the switch (|dd/dx| <= 1).
        assert!((after.penetration - before.penetration).abs() < 3e-6);
        // With the true radius, on flat ground at z = r: no contact until the arc is reached.
        assert!(
            road.disc_contact(x_touch - 1e-6, R_WHEEL, R_WHEEL)
                .is_none()
        );
        let c = road.disc_contact(x_touch + 1e-6, R_WHEEL, R_WHEEL).unwrap();
        assert!(c.normal_x < 0.0 && c.penetration > 0.0);
    }

    /// Rigid-wheel centre height at `x` (penetration 0), by bisection on z.
    fn centre_height(road: &Road, x: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0); // lo: in contact, hi: free
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if road.disc_contact(x, mid, R_WHEEL).is_some() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    #[test]
    fn rigid_wheel_centre_path_follows_offset_circle() {
        let (road, b) = one_bump();
        let rb = b.radius;
        for i in -56..=56 {
            let dx = i as f64 * 0.005; // |dx| <= 0.280 m < 0.286 m
            let z = centre_height(&road, b.centre_x + dx);
            let expected = -(rb - b.height) + ((rb + R_WHEEL).powi(2) - dx * dx).sqrt();
            // Bisection to 1e-16 m; the closed form is exact: 1e-9 m as the brief asks.
            assert!((z - expected).abs() < 1e-9, "dx {dx}: {z} vs {expected}");
        }
        // Beyond the first touch the wheel rides on the flat ground.
        for dx in [0.287, 0.3, 0.5, -0.287, -0.4] {
            let z = centre_height(&road, b.centre_x + dx);
            assert!((z - R_WHEEL).abs() < 1e-12, "dx {dx}: {z}");
        }
    }

    #[test]
    fn contact_normal_is_unit_and_points_to_centre() {
        let road = Road::paper_default();
        for i in 0..400 {
            let x = 14.0 + i as f64 * 0.01;
            let zc = centre_height(&road, x) - 0.003;
            let c = road.disc_contact(x, zc, R_WHEEL).unwrap();
            assert!((c.normal_x.hypot(c.normal_z) - 1.0).abs() < 1e-12);
            // centre = point + (r - d) n: the contact point is at distance r - d along n.
            let along = R_WHEEL - c.penetration;
            assert!((c.point_x + along * c.normal_x - x).abs() < 1e-9);
            assert!((c.point_z + along * c.normal_z - zc).abs() < 1e-9);
            // The point is on the profile.
            assert!((road.height(c.point_x) - c.point_z).abs() < 1e-9);
            // Lowered 3 mm vertically: penetration 3 mm * n_z (to first order), never more.
            assert!(c.penetration > 0.0 && c.penetration <= 0.003 + 1e-12);
        }
    }

    #[test]
    fn bumps_ahead_and_touching_bumps() {
        let road = Road::paper_default();
        assert_eq!(road.bumps_ahead(0.0).len(), 5);
        assert_eq!(road.bumps_ahead(25.1).len(), 4);
        assert_eq!(road.bumps_ahead(25.2).len(), 3);
        assert_eq!(road.bumps_ahead(100.0).len(), 0);
        // Touching bumps (spacing = width) are allowed.
        let text = "[series]\ncount = 3\nheight_m = 0.05\nwidth_m = 0.4\nspacing_m = 0.4\n\
                    first_bump_x_m = 1.0\n";
        let r = Road::from_toml_str(text).unwrap();
        assert!(r.disc_contact(1.2, 0.3, R_WHEEL).is_some());
    }

    #[test]
    fn bad_configs_name_the_field() {
        let series = |count: u32, h: f64, w: f64, s: f64| RoadConfig {
            series: Some(BumpSeries {
                count,
                height_m: h,
                width_m: w,
                spacing_m: s,
                first_bump_x_m: 10.0,
            }),
            bumps: vec![],
            end_x_m: None,
            ..RoadConfig::flat()
        };
        let f = |c: RoadConfig| field_of(Road::from_config(&c).unwrap_err());
        assert_eq!(f(series(0, 0.06, 0.4, 10.0)), "series.count");
        assert_eq!(f(series(101, 0.06, 0.4, 10.0)), "series.count");
        assert_eq!(f(series(5, 0.0, 0.4, 10.0)), "series.height_m");
        assert_eq!(f(series(5, 0.31, 2.0, 10.0)), "series.height_m");
        assert_eq!(f(series(5, 0.2, 0.4, 10.0)), "series.height_m"); // h >= w/2
        assert_eq!(f(series(5, f64::NAN, 0.4, 10.0)), "series.height_m");
        assert_eq!(f(series(5, 0.06, 5.1, 10.0)), "series.width_m");
        assert_eq!(f(series(5, 0.06, 0.4, 0.3)), "series.spacing_m");
        assert_eq!(f(series(5, 0.06, 0.4, f64::INFINITY)), "series.spacing_m");

        let list = |b: Vec<(f64, f64, f64)>| RoadConfig {
            series: None,
            bumps: b
                .into_iter()
                .map(|(x, h, w)| BumpSpec {
                    centre_x_m: x,
                    height_m: h,
                    width_m: w,
                })
                .collect(),
            end_x_m: None,
            ..RoadConfig::flat()
        };
        let ok = (10.0, 0.06, 0.4);
        assert_eq!(
            f(list(vec![ok, (20.0, 0.06, 0.4), (30.0, -0.06, 0.4)])),
            "bump[2].height_m"
        );
        assert_eq!(f(list(vec![ok, (10.3, 0.06, 0.4)])), "bump[1]"); // overlap
        assert_eq!(f(list(vec![ok, (5.0, 0.06, 0.4)])), "bump[1]"); // out of order
        assert_eq!(
            f(list(vec![ok, (f64::NAN, 0.06, 0.4)])),
            "bump[1].centre_x_m"
        );
        assert_eq!(f(list(vec![ok; 101])), "bump");

        let mut both = series(5, 0.06, 0.4, 10.0);
        both.bumps = list(vec![ok]).bumps;
        assert_eq!(f(both), "series");
        let mut short = list(vec![ok]);
        short.end_x_m = Some(10.1);
        assert_eq!(f(short), "end_x_m");
        assert_eq!(f(list(vec![])), "end_x_m"); // flat road without an end
        assert_eq!(Road::flat(50.0).unwrap().end_x(), 50.0);
        assert!(Road::flat(f64::NAN).is_err());
    }

    #[test]
    fn unknown_toml_field_is_a_parse_error() {
        let text = "[series]\ncount = 5\nheight_m = 0.06\nwidth_m = 0.4\nspacing_m = 10.0\n\
                    first_bump_x_m = 15.0\nspaceing = 3\n";
        match Road::from_toml_str(text) {
            Err(CoreError::Parse { what, message }) => {
                assert_eq!(what, "road file");
                assert!(message.contains("spaceing"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            Road::from_toml_str("end_x_m = \"far\""),
            Err(CoreError::Parse { .. })
        ));
    }

    #[test]
    fn non_finite_disc_input_is_no_contact() {
        let road = Road::paper_default();
        assert!(road.disc_contact(f64::NAN, 0.3, R_WHEEL).is_none());
        assert!(road.disc_contact(15.0, f64::INFINITY, R_WHEEL).is_none());
        assert!(road.disc_contact(15.0, 0.3, f64::NAN).is_none());
        assert!(road.disc_contact(15.0, 0.3, -1.0).is_none());
    }
}
