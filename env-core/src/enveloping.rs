//! The tandem-cam enveloping tyre (Schmeitz; Pacejka, *Tire and Vehicle Dynamics*, ch. 10;
//! MF-Swift's contact model): an effective road plane seen by the tyre instead of the raw
//! profile.
//!
//! A tyre rolling over an obstacle shorter than its contact patch does not follow the profile:
//! it envelops it. The model places two cams, a distance l_s apart, fore and aft of the wheel
//! centre. Each cam is a super-ellipse of half-length a_e, half-height b_e and exponent c_e,
//! |u / a_e|^c_e + |v / b_e|^c_e = 1, whose lower half rests on the profile w(x). The height of
//! a cam's lowest point when it rests at position x is
//!
//! h(x) = max over |u| <= a_e of [ w(x + u) - f(u) ],   f(u) = b_e (1 - (1 - |u / a_e|^c_e)^(1 / c_e)),
//!
//! with f the cam's contour above its lowest point. The effective road at the wheel centre x is
//! the plane through height (h(x + l_s/2) + h(x - l_s/2)) / 2 with the slope
//! (h(x + l_s/2) - h(x - l_s/2)) / l_s; the tyre's radial spring acts along its normal
//! ([`crate::tyre::tyre_force`]).
//!
//! Two limits pin it: a single circular cam of the disc's radius (a_e = b_e = r, c_e = 2,
//! l_s -> 0) rests exactly where the rigid disc does, so the zero-load height of the wheel
//! centre is the rigid disc's (a test); and on a profile whose wavelengths are long against
//! a_e the effective road is the profile. In between, the tandem spreads a step's slope over
//! l_s instead of the disc's kink where a second edge takes over.
//!
//! Where each cam rests is computed once per road and track (at model assembly), on a lattice
//! of [`LATTICE_M`] over the stretch where the profile is not constant, with the profile's own
//! breakpoints (step walls, arc edges) taken exactly; a query evaluates the cam on the resting
//! points of the two nodes around it ([`EffectiveTrack::cam_height`]): four contour
//! evaluations per tyre, no allocation.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, check_range};

/// Lattice spacing of the precomputed cam resting points (m); see
/// [`EffectiveTrack::cam_height`] for the error it leaves.
pub const LATTICE_M: f64 = 0.002;

/// Parameters of the tandem-cam contact (a `[tyre.enveloping]` table of a vehicle file).
/// MF-Swift's defaults (ELLIPS_LENGTH = ELLIPS_HEIGHT = 1, ELLIPS_ORDER = 1.8, ELLIPS_SHIFT =
/// 0.8) are [`TandemCam::swift_default`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TandemCam {
    /// Cam half-length a_e (m), along the road.
    pub cam_half_length_m: f64,
    /// Cam half-height b_e (m).
    pub cam_half_height_m: f64,
    /// Super-ellipse exponent c_e (dimensionless; 2 is an ellipse, lower is more pointed).
    pub cam_exponent: f64,
    /// Distance l_s between the front and the rear cam (m).
    pub cam_spacing_m: f64,
}

impl TandemCam {
    /// MF-Swift's default shape for a tyre of unloaded radius `radius_m` (m) whose static
    /// contact length is `contact_length_m` (m): a_e = b_e = r, c_e = 1.8, l_s = 0.8 times the
    /// contact length.
    pub fn swift_default(radius_m: f64, contact_length_m: f64) -> Self {
        TandemCam {
            cam_half_length_m: radius_m,
            cam_half_height_m: radius_m,
            cam_exponent: 1.8,
            cam_spacing_m: 0.8 * contact_length_m,
        }
    }

    /// Checks every field; errors name it as `{prefix}.{field}` (e.g. `tyre.enveloping`).
    pub fn validate(&self, prefix: &str) -> Result<(), CoreError> {
        let f = |name: &str| format!("{prefix}.{name}");
        check_range(&f("cam_half_length_m"), self.cam_half_length_m, 0.01, 2.0)?;
        check_range(&f("cam_half_height_m"), self.cam_half_height_m, 0.01, 2.0)?;
        check_range(&f("cam_exponent"), self.cam_exponent, 1.0, 4.0)?;
        check_range(&f("cam_spacing_m"), self.cam_spacing_m, 0.0, 1.0)?;
        Ok(())
    }

    /// The cam's contour height above its lowest point at offset `u` (m) from its centre:
    /// f(u) = b_e (1 - (1 - |u / a_e|^c_e)^(1 / c_e)), b_e at |u| = a_e.
    pub fn contour(&self, u: f64) -> f64 {
        let s = (u.abs() / self.cam_half_length_m).min(1.0);
        let c = self.cam_exponent;
        self.cam_half_height_m * (1.0 - (1.0 - s.powf(c)).max(0.0).powf(1.0 / c))
    }
}

/// A track's precomputed cam resting points, and the constant heights beyond them.
#[derive(Debug, Clone, PartialEq)]
pub struct EffectiveTrack {
    cam: TandemCam,
    /// x of lattice node 0 (m).
    x0: f64,
    /// Where a cam centred at node i rests on the profile: the road point's x (m) and its
    /// height (m), the argmax of w(x_i + u) - f(u).
    rest_x: Vec<f64>,
    rest_z: Vec<f64>,
    /// The cam height before the lattice and after it (m): the profile is constant there.
    h_before: f64,
    h_after: f64,
}

impl EffectiveTrack {
    /// The cam resting points on the profile `height(x)` (m), which is constant for x < `x_lo`
    /// and for x > `x_hi`, with slope breaks or steps only at lattice points or at
    /// `breakpoints` (m; walls and kinks, taken exactly: the higher one-sided limit of a step).
    pub fn new(
        cam: TandemCam,
        height: impl Fn(f64) -> f64,
        x_lo: f64,
        x_hi: f64,
        breakpoints: &[f64],
    ) -> Self {
        let a = cam.cam_half_length_m;
        let reach = (a / LATTICE_M).ceil() as usize;
        let x0 = x_lo - a - LATTICE_M;
        let n = (((x_hi + a + LATTICE_M) - x0) / LATTICE_M).ceil() as usize + 1;
        let lattice_x = |j: usize| x0 + (j as f64 - reach as f64) * LATTICE_M;
        // The profile on the lattice (and `reach` nodes beyond each end, for the windows).
        let w: Vec<f64> = (0..n + 2 * reach).map(|j| height(lattice_x(j))).collect();
        let contour: Vec<f64> = (0..=reach)
            .map(|k| cam.contour(k as f64 * LATTICE_M))
            .collect();
        let mut sorted: Vec<f64> = breakpoints.to_vec();
        sorted.sort_by(f64::total_cmp);
        sorted.dedup();
        let eps = 1e-9;
        let bp: Vec<(f64, f64)> = sorted
            .iter()
            .map(|&xb| (xb, height(xb - eps).max(height(xb + eps)).max(height(xb))))
            .collect();
        // The highest profile sample in each node's window w[i..=i + 2 reach] (a monotone
        // deque: O(n) in all).
        let mut window_max = Vec::with_capacity(n);
        let mut deque = std::collections::VecDeque::new();
        for (j, &wj) in w.iter().enumerate() {
            while deque.back().is_some_and(|&b: &usize| w[b] <= wj) {
                deque.pop_back();
            }
            deque.push_back(j);
            if j >= 2 * reach {
                let start = j - 2 * reach;
                while deque.front().is_some_and(|&f| f < start) {
                    deque.pop_front();
                }
                window_max.push(w[deque[0]]);
            }
        }
        let (mut rest_x, mut rest_z) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let xi = x0 + i as f64 * LATTICE_M;
            // (value, road x, road z) of the best resting point so far.
            let mut best = (f64::NEG_INFINITY, xi, 0.0);
            for (k, f) in contour.iter().enumerate() {
                // The contour rises with |u|: once even the window's highest point minus it
                // cannot beat the best, no farther point can (the scan stops after a few cm on
                // a random road instead of a_e).
                if window_max[i] - f <= best.0 {
                    break;
                }
                for j in [i + reach + k, i + reach - k] {
                    if w[j] - f > best.0 {
                        best = (w[j] - f, lattice_x(j), w[j]);
                    }
                }
            }
            let first = bp.partition_point(|&(xb, _)| xb < xi - a);
            for &(xb, zb) in &bp[first..] {
                if xb > xi + a {
                    break;
                }
                let v = zb - cam.contour(xb - xi);
                if v > best.0 {
                    best = (v, xb, zb);
                }
            }
            rest_x.push(best.1);
            rest_z.push(best.2);
        }
        let mut t = EffectiveTrack {
            cam,
            x0,
            rest_x,
            rest_z,
            h_before: 0.0,
            h_after: 0.0,
        };
        // The lattice reaches a_e beyond the constant stretches, where the cam rests on the
        // constant profile alone (at a wall, height(x_lo) would be the step's other side).
        t.h_before = t.resting_height(0, x0);
        t.h_after = t.resting_height(n - 1, x0 + (n - 1) as f64 * LATTICE_M);
        t
    }

    /// The cam parameters.
    pub fn cam(&self) -> &TandemCam {
        &self.cam
    }

    /// Height of the lowest point of a cam centred at `x` resting on node i's point (m).
    fn resting_height(&self, i: usize, x: f64) -> f64 {
        self.rest_z[i] - self.cam.contour(self.rest_x[i] - x)
    }

    /// Height of a cam's lowest point resting at `x` (m): the higher of the resting points of
    /// the two lattice nodes around `x`, evaluated exactly at `x`. Where the cam's support
    /// jumps from one profile point to another (a kink of h, such as where a bump is first
    /// touched), each side is one of the two nodes' points, so the kink is exact; along a
    /// smooth stretch the support moves by less than the spacing, an error of order
    /// (spacing / 2)^2 times the curvature of w - f (below 1 um on the paper's bump).
    pub fn cam_height(&self, x: f64) -> f64 {
        let s = (x - self.x0) / LATTICE_M;
        if s.is_nan() {
            return f64::NAN;
        }
        if s <= 0.0 {
            return self.h_before;
        }
        let i = s.floor() as usize;
        if i + 1 >= self.rest_x.len() {
            return self.h_after;
        }
        self.resting_height(i, x).max(self.resting_height(i + 1, x))
    }

    /// The effective road at wheel-centre position `x` (m): its height (m) and its slope
    /// dz/dx (dimensionless).
    pub fn effective(&self, x: f64) -> (f64, f64) {
        let half = 0.5 * self.cam.cam_spacing_m;
        if half <= 0.0 {
            // A single cam: the slope from the lattice's own neighbours.
            let (lo, hi) = (
                self.cam_height(x - LATTICE_M),
                self.cam_height(x + LATTICE_M),
            );
            return (self.cam_height(x), (hi - lo) / (2.0 * LATTICE_M));
        }
        let (front, rear) = (self.cam_height(x + half), self.cam_height(x - half));
        (
            0.5 * (front + rear),
            (front - rear) / self.cam.cam_spacing_m,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn contour_is_zero_at_the_centre_and_the_half_height_at_the_half_length() {
        let cam = TandemCam::swift_default(0.35, 0.1);
        assert_eq!(cam.contour(0.0), 0.0);
        assert!((cam.contour(0.35) - 0.35).abs() < 1e-12);
        // A circle (c_e = 2): f(u) = r - sqrt(r^2 - u^2).
        let circle = TandemCam {
            cam_exponent: 2.0,
            ..cam
        };
        let u: f64 = 0.1;
        assert!((circle.contour(u) - (0.35 - (0.35f64.powi(2) - u * u).sqrt())).abs() < 1e-12);
    }

    #[test]
    fn flat_profile_gives_a_flat_effective_road() {
        let cam = TandemCam::swift_default(0.35, 0.1);
        let t = EffectiveTrack::new(cam, |_| 0.02, 0.0, 5.0, &[]);
        for x in [-3.0, 0.0, 1.234, 5.0, 9.0] {
            let (w, s) = t.effective(x);
            assert!((w - 0.02).abs() < 1e-15 && s.abs() < 1e-12, "{x}: {w} {s}");
        }
    }

    #[test]
    fn bad_parameters_name_their_key() {
        let cam = TandemCam {
            cam_exponent: 0.5,
            ..TandemCam::swift_default(0.35, 0.1)
        };
        let e = cam.validate("tyre.enveloping").unwrap_err().to_string();
        assert!(
            e.contains("tyre.enveloping.cam_exponent") && e.contains("0.5"),
            "{e}"
        );
    }
}
