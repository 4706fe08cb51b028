//! The road: a longitudinal profile z(x) of flat segments and circular-arc speed bumps.
//!
//! x is forward and z up (m); the profile is uniform across y. A bump of height h and base
//! width w (the chord at the base) is an arc of a circle of radius
//! R_b = (h^2 + w^2/4) / (2 h) (60 mm x 400 mm gives 0.3633 m), centred at
//! (x_mid, -(R_b - h)), so it meets the flat ground at x_mid -/+ w/2.
//!
//! [`Road::disc_contact`] gives the contact of a rigid disc (the tyre, in the x-z plane) with
//! the exact profile: the point of the profile closest to the wheel centre. This is what makes
//! a bump both lift and retard a wheel (the longitudinal-vertical coupling of the paper's
//! Figure 2): on the bump face the normal tilts backwards.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, check_range};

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
/// Give either a regular `[series]` or an explicit `[[bump]]` list (not both); with neither the
/// road is flat and `end_x_m` is required. Example:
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
    /// End of the road section (m); default: the last bump's end + [`DEFAULT_RUN_OUT_M`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_x_m: Option<f64>,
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
            bumps: Vec::new(),
            end_x_m: None,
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

/// A validated road profile: sorted, non-overlapping arc bumps on flat ground (z = 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    bumps: Vec<ArcBump>,
    end_x: f64,
}

impl Road {
    /// Builds and validates a road from its settings. Errors name the field and its allowed
    /// range, e.g. `bump[2].height_m`, `series.spacing_m`, `bump[3]` (overlap).
    pub fn from_config(config: &RoadConfig) -> Result<Road, CoreError> {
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

        let end_x = match (config.end_x_m, bumps.last()) {
            (Some(e), Some(last)) => {
                check_range("end_x_m", e, last.end_x(), MAX_ABS_X_M + MAX_BUMP_WIDTH_M)?
            }
            (Some(e), None) => check_range("end_x_m", e, 0.0, MAX_ABS_X_M)?,
            (None, Some(last)) => last.end_x() + DEFAULT_RUN_OUT_M,
            (None, None) => {
                return Err(CoreError::invalid(
                    "end_x_m",
                    "missing",
                    "required for a flat road (no [series] and no [[bump]])",
                ));
            }
        };
        Ok(Road { bumps, end_x })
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
            series: None,
            bumps: Vec::new(),
            end_x_m: Some(end_x),
        })
    }

    /// The bumps, sorted by x and non-overlapping.
    pub fn bumps(&self) -> &[ArcBump] {
        &self.bumps
    }

    /// The bumps not yet fully passed at `x`: those whose end is beyond `x` (road preview).
    /// O(log n).
    pub fn bumps_ahead(&self, x: f64) -> &[ArcBump] {
        let first = self.bumps.partition_point(|b| b.end_x() <= x);
        &self.bumps[first..]
    }

    /// End of the road section (m). The profile stays flat beyond it.
    pub fn end_x(&self) -> f64 {
        self.end_x
    }

    /// Profile height z(x) (m): 0 on flat ground (also before the first bump and past
    /// `end_x`), the arc on a bump. O(log n).
    pub fn height(&self, x: f64) -> f64 {
        let k = self.bumps.partition_point(|b| b.end_x() < x);
        match self.bumps.get(k) {
            Some(b) if b.start_x() <= x => b.height_at(x),
            _ => 0.0,
        }
    }

    /// Contact of a rigid disc of `radius` (m) centred at (`centre_x`, `centre_z`) (m) with the
    /// profile: the profile point closest to the centre, or `None` when the disc does not
    /// penetrate (distance >= radius), and for non-finite input or a non-positive radius.
    ///
    /// Candidates: the flat ground below the centre (when the centre is not over a bump), the
    /// projection onto each arc's circle (when it falls inside the arc's angular span), and the
    /// two base edges of each bump. Only bumps within `radius` of `centre_x` can be touched, found
    /// by binary search in the sorted list: O(log n + bumps within the disc), no allocation.
    /// Flat and arc distances are signed (negative if the centre is inside the road), so a
    /// deep penetration still gives radius - distance.
    pub fn disc_contact(&self, centre_x: f64, centre_z: f64, radius: f64) -> Option<DiscContact> {
        if !(centre_x.is_finite() && centre_z.is_finite() && radius.is_finite() && radius > 0.0) {
            return None;
        }
        // best = (signed distance, point x, point z, normal x, normal z)
        let mut best = (f64::INFINITY, 0.0, 0.0, 0.0, 1.0);
        let mut consider = |d: f64, px: f64, pz: f64, nx: f64, nz: f64| {
            if d < best.0 {
                best = (d, px, pz, nx, nz);
            }
        };
        let first = self
            .bumps
            .partition_point(|b| b.end_x() < centre_x - radius);
        let mut over_bump = false;
        for b in &self.bumps[first..] {
            if b.start_x() > centre_x + radius {
                break;
            }
            if centre_x > b.start_x() && centre_x < b.end_x() {
                over_bump = true;
            }
            // Arc: the closest point of the circle lies on the ray from its centre.
            let az = b.arc_centre_z();
            let (dx, dz) = (centre_x - b.centre_x, centre_z - az);
            let dist = dx.hypot(dz);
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
                let dist = dx.hypot(dz);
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
        let b = road.bumps()[0];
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
