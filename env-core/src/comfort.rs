//! Ride-comfort measures: the ISO 2631-1 Wk frequency weighting, streaming weighted RMS, VDV
//! and crest factor, and the paper's per-bump peaks.
//!
//! Wk (vertical, seated) is the product of four continuous transfer functions of
//! ISO 2631-1:1997 Annex A, each discretised by the bilinear transform pre-warped at its own
//! characteristic frequency into one biquad:
//!
//! - band-limiting high-pass, 2nd-order Butterworth, f1 = 0.4 Hz:
//!   s^2 / (s^2 + s w1 / Q1 + w1^2), Q1 = 1/sqrt(2);
//! - band-limiting low-pass, 2nd-order Butterworth, f2 = 100 Hz:
//!   w2^2 / (s^2 + s w2 / Q1 + w2^2);
//! - acceleration-velocity transition, f3 = f4 = 12.5 Hz, Q4 = 0.63:
//!   (1 + s / w3) / (1 + s / (Q4 w4) + s^2 / w4^2);
//! - upward step, f5 = 2.37 Hz, f6 = 3.35 Hz, Q5 = Q6 = 0.91:
//!   (s^2 + s w5 / Q5 + w5^2) / (s^2 + s w6 / Q6 + w6^2).
//!
//! With these the analytic gain |H(j 2 pi f)| reproduces the Wk column of ISO 2631-1 Table 3
//! (0.482 at 1 Hz, 0.967 at 4 Hz, 1.054 at 6.3 Hz, 1.036 at 8 Hz, 0.768 at 16 Hz), which is
//! how the form of the upward step (unit gain at high frequency, (f5/f6)^2 at low frequency)
//! is checked in the tests.

use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::road::Road;

/// Lowest rate at which the Wk biquads run (Hz).
///
/// The weighting includes the band limit f2 = 100 Hz; at 400 Hz the Nyquist frequency is twice
/// f2, so the pre-warped low-pass corner and the weighting up to the 80 Hz band are still
/// represented. Below it the band limit would sit at or beyond Nyquist and the weighting would
/// be wrong where it is defined. Input sampled more slowly (a physics step above 2.5 ms) is
/// oversampled by linear interpolation to at least this rate (see [`WkFilter::new`]).
pub const MIN_SAMPLE_RATE_HZ: f64 = 400.0;

/// Lowest input sample rate accepted by [`WkFilter::new`] (Hz): a 20 ms step; ridegym's
/// largest physics step is 10 ms.
pub const MIN_INPUT_SAMPLE_RATE_HZ: f64 = 50.0;

/// Largest sample rate accepted by [`WkFilter::new`] (Hz): the 0.4 Hz high-pass biquad
/// stays well conditioned in f64 far beyond this.
pub const MAX_SAMPLE_RATE_HZ: f64 = 1.0e6;

/// One second-order section, transposed direct form II.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    s: [f64; 2],
}

impl Biquad {
    /// Bilinear transform of (n0 s^2 + n1 s + n2) / (d0 s^2 + d1 s + d2), pre-warped so that
    /// the digital response equals the analogue one at `warp_rad_s` (rad/s).
    fn bilinear(num: [f64; 3], den: [f64; 3], warp_rad_s: f64, sample_rate_hz: f64) -> Self {
        let k = warp_rad_s / (warp_rad_s / (2.0 * sample_rate_hz)).tan();
        let k2 = k * k;
        let z = |c: [f64; 3]| {
            [
                c[0] * k2 + c[1] * k + c[2],
                2.0 * (c[2] - c[0] * k2),
                c[0] * k2 - c[1] * k + c[2],
            ]
        };
        let (bn, an) = (z(num), z(den));
        Biquad {
            b: [bn[0] / an[0], bn[1] / an[0], bn[2] / an[0]],
            a: [an[1] / an[0], an[2] / an[0]],
            s: [0.0; 2],
        }
    }

    fn step(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.s[0];
        self.s[0] = self.b[1] * x - self.a[0] * y + self.s[1];
        self.s[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

/// The ISO 2631-1 Wk weighting filter (vertical, seated), streaming, four biquads.
#[derive(Debug, Clone, PartialEq)]
pub struct WkFilter {
    sections: [Biquad; 4],
    sample_rate_hz: f64,
    /// Sub-samples per input sample (1 at >= 400 Hz).
    oversampling: usize,
    /// The previous input, the start of the interpolation.
    previous: f64,
}

impl WkFilter {
    /// A Wk filter for input at `sample_rate_hz` (Hz), finite and in
    /// [[`MIN_INPUT_SAMPLE_RATE_HZ`], [`MAX_SAMPLE_RATE_HZ`]]. Below [`MIN_SAMPLE_RATE_HZ`]
    /// (the 100 Hz band limit needs 400 Hz) the input is oversampled by linear interpolation
    /// by the smallest integer factor that reaches 400 Hz: the signal between two samples is
    /// taken as the straight line between them, as the integrator's own output is.
    pub fn new(sample_rate_hz: f64) -> Result<Self, CoreError> {
        if !(sample_rate_hz.is_finite()
            && (MIN_INPUT_SAMPLE_RATE_HZ..=MAX_SAMPLE_RATE_HZ).contains(&sample_rate_hz))
        {
            return Err(CoreError::invalid(
                "sample_rate_hz",
                sample_rate_hz,
                format!(
                    "finite, in [{MIN_INPUT_SAMPLE_RATE_HZ}, {MAX_SAMPLE_RATE_HZ}] (below \
                     {MIN_SAMPLE_RATE_HZ} Hz the input is oversampled)"
                ),
            ));
        }
        let oversampling = (MIN_SAMPLE_RATE_HZ / sample_rate_hz).ceil().max(1.0) as usize;
        let input_rate_hz = sample_rate_hz;
        let sample_rate_hz = input_rate_hz * oversampling as f64;
        let w = |f: f64| 2.0 * std::f64::consts::PI * f;
        let (w1, w2, w3, w4, w5, w6) = (w(0.4), w(100.0), w(12.5), w(12.5), w(2.37), w(3.35));
        let q1 = std::f64::consts::FRAC_1_SQRT_2;
        let (q4, q5, q6) = (0.63, 0.91, 0.91);
        let fs = sample_rate_hz;
        let sections = [
            Biquad::bilinear([1.0, 0.0, 0.0], [1.0, w1 / q1, w1 * w1], w1, fs),
            Biquad::bilinear([0.0, 0.0, w2 * w2], [1.0, w2 / q1, w2 * w2], w2, fs),
            Biquad::bilinear(
                [0.0, 1.0 / w3, 1.0],
                [1.0 / (w4 * w4), 1.0 / (q4 * w4), 1.0],
                w4,
                fs,
            ),
            Biquad::bilinear(
                [1.0, w5 / q5, w5 * w5],
                [1.0, w6 / q6, w6 * w6],
                (w5 * w6).sqrt(),
                fs,
            ),
        ];
        Ok(WkFilter {
            sections,
            sample_rate_hz: input_rate_hz,
            oversampling,
            previous: 0.0,
        })
    }

    /// The input sample rate (Hz).
    pub fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }

    /// Sub-samples per input sample: the biquads run at `oversampling() * sample_rate_hz()`.
    pub fn oversampling(&self) -> usize {
        self.oversampling
    }

    /// Filters one sample of acceleration `a` (m/s^2) and returns the weighted acceleration
    /// (m/s^2). A non-finite sample makes the state non-finite until [`WkFilter::reset`].
    pub fn filter(&mut self, a: f64) -> f64 {
        let mut last = 0.0;
        self.filter_each(a, |w| last = w);
        last
    }

    /// Filters one input sample `a` (m/s^2) and passes every weighted sub-sample (m/s^2, at
    /// the oversampled rate) to `out`, in order.
    pub fn filter_each(&mut self, a: f64, mut out: impl FnMut(f64)) {
        let k = self.oversampling;
        let a0 = self.previous;
        for j in 1..=k {
            let x = if j == k {
                a
            } else {
                a0 + (a - a0) * (j as f64 / k as f64)
            };
            out(self.sections.iter_mut().fold(x, |x, s| s.step(x)));
        }
        self.previous = a;
    }

    /// Clears the filter state (as at construction).
    pub fn reset(&mut self) {
        for s in &mut self.sections {
            s.s = [0.0; 2];
        }
        self.previous = 0.0;
    }
}

/// Keeps the largest value seen; a NaN sticks, so a non-finite input is never hidden.
fn keep_max(peak: &mut f64, v: f64) {
    if !peak.is_nan() && (v.is_nan() || v > *peak) {
        *peak = v;
    }
}

/// Running sums of one signal: mean square, fourth power, peak |x|.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct RunningStats {
    count: u64,
    sum_sq: f64,
    sum_4th: f64,
    peak: f64,
}

impl RunningStats {
    fn push(&mut self, x: f64) {
        let x2 = x * x;
        self.count += 1;
        self.sum_sq += x2;
        self.sum_4th += x2 * x2;
        keep_max(&mut self.peak, x.abs());
    }

    fn rms(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            (self.sum_sq / self.count as f64).sqrt()
        }
    }

    /// (sum x^4 dt)^(1/4), the rectangle rule of the VDV integral.
    fn vdv(&self, dt: f64) -> f64 {
        (self.sum_4th * dt).powf(0.25)
    }

    fn crest(&self) -> f64 {
        let rms = self.rms();
        if rms == 0.0 { 0.0 } else { self.peak / rms }
    }
}

/// Comfort measures of a vertical acceleration record.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComfortMetrics {
    /// Wk-weighted RMS acceleration a_w (m/s^2).
    pub weighted_rms: f64,
    /// Vibration dose value of the weighted acceleration, (integral a_w^4 dt)^(1/4) (m/s^1.75).
    pub vdv: f64,
    /// Crest factor: peak |a_w| / a_w (dimensionless); 0 for an all-zero record.
    pub crest_factor: f64,
    /// RMS of the unweighted acceleration (m/s^2).
    pub unweighted_rms: f64,
    /// Peak |a_z| of the unweighted acceleration (m/s^2).
    pub peak_abs: f64,
}

/// Streaming comfort measures: push one vertical acceleration sample (gravity removed) per
/// step; no allocation.
#[derive(Debug, Clone, PartialEq)]
pub struct ComfortAccumulator {
    filter: WkFilter,
    dt: f64,
    weighted: RunningStats,
    unweighted: RunningStats,
}

impl ComfortAccumulator {
    /// An empty accumulator for samples at `sample_rate_hz` (Hz; below 400 Hz the weighting
    /// runs oversampled, see [`WkFilter::new`]).
    pub fn new(sample_rate_hz: f64) -> Result<Self, CoreError> {
        let filter = WkFilter::new(sample_rate_hz)?;
        let dt = 1.0 / (sample_rate_hz * filter.oversampling() as f64);
        Ok(ComfortAccumulator {
            filter,
            dt,
            weighted: RunningStats::default(),
            unweighted: RunningStats::default(),
        })
    }

    /// Adds one sample of vertical acceleration `a_z` (m/s^2, gravity removed). A non-finite
    /// sample makes the metrics non-finite (never silently dropped).
    pub fn push(&mut self, a_z: f64) {
        let weighted = &mut self.weighted;
        self.filter.filter_each(a_z, |a_w| weighted.push(a_w));
        self.unweighted.push(a_z);
    }

    /// The measures so far (all 0 before the first sample). Includes the filter's start-up
    /// transient (about 1 s for the 0.4 Hz high-pass), as a measurement from rest does.
    pub fn metrics(&self) -> ComfortMetrics {
        ComfortMetrics {
            weighted_rms: self.weighted.rms(),
            vdv: self.weighted.vdv(self.dt),
            crest_factor: self.weighted.crest(),
            unweighted_rms: self.unweighted.rms(),
            peak_abs: self.unweighted.peak,
        }
    }

    /// The integral of the squared Wk-weighted signal so far, sum a_w^2 dt ((m/s^2)^2 s): the
    /// weighted RMS squared times the duration, without the square root's rounding.
    pub fn weighted_square_integral(&self) -> f64 {
        self.weighted.sum_sq * self.dt
    }

    /// Clears the filter and the sums.
    pub fn reset(&mut self) {
        self.filter.reset();
        self.weighted = RunningStats::default();
        self.unweighted = RunningStats::default();
    }
}

/// The paper's per-bump peaks of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BumpPeaks {
    /// Peak |a_z| in each bump's window (m/s^2), one per bump; 0 for a window never reached.
    pub accel: Vec<f64>,
    /// Peak |z| of the displacement in each bump's window (m).
    pub displacement: Vec<f64>,
    /// Mean of `accel` (m/s^2) (the paper's "average"), 0 for a road without bumps.
    pub mean_accel: f64,
    /// Mean of `displacement` (m), 0 for a road without bumps.
    pub mean_displacement: f64,
}

/// Per-bump peak tracker: the paper's "peak value for each speed bump" (section 4.2,
/// Tables 6 and 7).
///
/// The paper does not say how a peak is assigned to a bump; our reading: the run is split into
/// one window per bump by the front axle position x_f. Window k spans from midway between the
/// end of bump k-1 and the start of bump k (-inf for the first) to midway between the end of
/// bump k and the start of bump k+1 (+inf for the last), so it holds the response to bump k
/// under both axles (with the default 10 m spacing the rear axle, 4.1 m behind, meets bump k
/// while the front axle is still in window k). The peak of a window is the largest |a_z| (and
/// |z|) recorded in it.
#[derive(Debug, Clone, PartialEq)]
pub struct BumpPeakTracker {
    /// Interior window boundaries in x_f (m), ascending, one fewer than the bumps.
    boundaries: Vec<f64>,
    accel: Vec<f64>,
    displacement: Vec<f64>,
}

impl BumpPeakTracker {
    /// A tracker with one window per bump of `road`.
    pub fn new(road: &Road) -> Self {
        let bumps = road.bumps();
        let boundaries = bumps
            .windows(2)
            .map(|pair| 0.5 * (pair[0].end_x() + pair[1].start_x()))
            .collect();
        BumpPeakTracker {
            boundaries,
            accel: vec![0.0; bumps.len()],
            displacement: vec![0.0; bumps.len()],
        }
    }

    /// The window (bump index) holding front axle position `front_axle_x` (m); `None` for a
    /// road without bumps or a NaN position. O(log n).
    pub fn window_of(&self, front_axle_x: f64) -> Option<usize> {
        if self.accel.is_empty() || front_axle_x.is_nan() {
            return None;
        }
        Some(self.boundaries.partition_point(|&b| b <= front_axle_x))
    }

    /// Records one sample: front axle position (m), vertical acceleration `a_z` (m/s^2) and
    /// vertical displacement `z_disp` (m). No allocation. A NaN value sticks in its window.
    pub fn record(&mut self, front_axle_x: f64, a_z: f64, z_disp: f64) {
        if let Some(k) = self.window_of(front_axle_x) {
            keep_max(&mut self.accel[k], a_z.abs());
            keep_max(&mut self.displacement[k], z_disp.abs());
        }
    }

    /// The peaks so far, and their means.
    pub fn peaks(&self) -> BumpPeaks {
        let mean = |v: &[f64]| {
            if v.is_empty() {
                0.0
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        BumpPeaks {
            accel: self.accel.clone(),
            displacement: self.displacement.clone(),
            mean_accel: mean(&self.accel),
            mean_displacement: mean(&self.displacement),
        }
    }

    /// Clears the peaks (for a new run on the same road).
    pub fn reset(&mut self) {
        self.accel.iter_mut().for_each(|v| *v = 0.0);
        self.displacement.iter_mut().for_each(|v| *v = 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::road::RoadConfig;
    use nalgebra::Complex;
    use std::f64::consts::PI;

    /// Analytic |H(j 2 pi f)| of the Annex A formulas (written out again, independently of the
    /// biquad code).
    fn analytic_wk(f: f64) -> f64 {
        let s = Complex::new(0.0, 2.0 * PI * f);
        let w = |f: f64| 2.0 * PI * f;
        let (w1, w2, w3, w4, w5, w6) = (w(0.4), w(100.0), w(12.5), w(12.5), w(2.37), w(3.35));
        let q1 = 1.0 / 2f64.sqrt();
        let one = Complex::new(1.0, 0.0);
        let hh = s * s / (s * s + s * (w1 / q1) + w1 * w1);
        let hl = one * (w2 * w2) / (s * s + s * (w2 / q1) + w2 * w2);
        let ht = (one + s / w3) / (one + s / (0.63 * w4) + s * s / (w4 * w4));
        let hs = (s * s + s * (w5 / 0.91) + w5 * w5) / (s * s + s * (w6 / 0.91) + w6 * w6);
        (hh * hl * ht * hs).norm()
    }

    /// Steady-state RMS of the filtered sine of unit RMS at `f` Hz, sampled at `fs`, measured
    /// over 20 s after 20 s of warm-up (integer numbers of periods for the frequencies used).
    fn steady_gain(f: f64, fs: f64) -> f64 {
        let mut filt = WkFilter::new(fs).unwrap();
        let n = (20.0 * fs) as usize;
        let x = |i: usize| 2f64.sqrt() * (2.0 * PI * f * i as f64 / fs).sin();
        for i in 0..n {
            filt.filter(x(i));
        }
        let mut sum = 0.0;
        for i in n..2 * n {
            sum += filt.filter(x(i)).powi(2);
        }
        (sum / n as f64).sqrt()
    }

    #[test]
    fn unit_rms_sine_at_6_3_hz_gives_1_054() {
        // ISO 2631-1 Table 3, Wk at 6.3 Hz: 1.054.
        let g = steady_gain(6.3, 1000.0);
        assert!((g - 1.054).abs() < 0.01 * 1.054, "{g}");
        // Also at the lowest rate the biquads run at.
        let g = steady_gain(6.3, 400.0);
        assert!((g - 1.054).abs() < 0.01 * 1.054, "{g}");
    }

    #[test]
    fn oversampled_input_at_200_hz_still_gives_1_054() {
        // A 5 ms physics step samples at 200 Hz: the filter oversamples x2 by linear
        // interpolation. The sampled sine's RMS is the input's; interpolation between samples
        // 5 ms apart loses ~(pi f dt)^2 / 6 = 0.16 % of a 6.3 Hz amplitude, within the 1 %
        // of the Table 3 check.
        let fs = 200.0;
        let mut acc = ComfortAccumulator::new(fs).unwrap();
        let n = (60.0 * fs) as usize;
        for i in 0..n {
            acc.push(2f64.sqrt() * (2.0 * PI * 6.3 * i as f64 / fs).sin());
        }
        let mut filt = WkFilter::new(fs).unwrap();
        assert_eq!(filt.oversampling(), 2);
        let mut sum = 0.0;
        let mut count = 0;
        for i in 0..2 * n {
            filt.filter_each(2f64.sqrt() * (2.0 * PI * 6.3 * i as f64 / fs).sin(), |w| {
                if i >= n {
                    sum += w * w;
                    count += 1;
                }
            });
        }
        let g = (sum / count as f64).sqrt();
        assert!((g - 1.054).abs() < 0.01 * 1.054, "steady gain {g}");
        // The accumulator over 60 s from rest includes the start-up transient: 1 %.
        let a_w = acc.metrics().weighted_rms;
        assert!((a_w - 1.054).abs() < 0.01 * 1.054, "a_w {a_w}");
    }

    #[test]
    fn gains_match_iso_table_and_analytic_formula() {
        // ISO 2631-1:1997 Table 3, Wk column (factor / 1000): 482, 967, 1036, 768.
        for (f, table) in [(1.0, 0.482), (4.0, 0.967), (8.0, 1.036), (16.0, 0.768)] {
            let g = steady_gain(f, 1000.0);
            let exact = analytic_wk(f);
            assert!(
                (g - table).abs() < 0.02 * table,
                "{f} Hz: {g} vs table {table}"
            );
            // Pre-warped bilinear at 1 kHz: frequency warping below 0.1 % up to 16 Hz.
            assert!(
                (g - exact).abs() < 0.002 * exact,
                "{f} Hz: {g} vs analytic {exact}"
            );
            // And the analytic formula itself reproduces the table to its 3 digits.
            assert!((exact - table).abs() < 1.5e-3, "{f} Hz: {exact}");
        }
    }

    #[test]
    fn sample_rates_below_400_hz_are_oversampled_and_below_50_hz_rejected() {
        // Regression: a 5 ms physics step (200 Hz) used to make every env and `simulate` fail.
        assert!(WkFilter::new(49.0).is_err());
        assert_eq!(WkFilter::new(399.0).unwrap().oversampling(), 2);
        assert_eq!(WkFilter::new(400.0).unwrap().oversampling(), 1);
        assert_eq!(WkFilter::new(100.0).unwrap().oversampling(), 4);
        assert!(WkFilter::new(f64::NAN).is_err());
        assert!(ComfortAccumulator::new(100.0).is_ok());
        assert!(ComfortAccumulator::new(10.0).is_err());
    }

    #[test]
    fn vdv_and_crest_of_sampled_sine_match_closed_forms() {
        // 5 Hz sine, amplitude A, sampled at 1 kHz over T = 10 s: 200 points per period, so the
        // sampled sums of sin^2 and sin^4 equal N/2 and 3N/8 exactly (up to rounding), and the
        // crest is sampled (t = 0.05 s).
        let (a, fs, t) = (2.5, 1000.0, 10.0);
        let mut st = RunningStats::default();
        let n = (t * fs) as usize;
        for i in 0..n {
            st.push(a * (2.0 * PI * 5.0 * i as f64 / fs).sin());
        }
        let vdv = (3.0 / 8.0 * a.powi(4) * t).powf(0.25);
        assert!((st.vdv(1.0 / fs) - vdv).abs() < 1e-12 * vdv);
        assert!((st.rms() - a / 2f64.sqrt()).abs() < 1e-12);
        assert!((st.crest() - 2f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn weighted_metrics_of_long_sine() {
        // Through the filter: steady amplitude A |Wk(6.3 Hz)|; over 60 s the start-up
        // transient (~1 s) is a small part: 1 % on a_w and VDV, 2 % on the crest factor.
        let (a, fs, t) = (2.0, 1000.0, 60.0);
        let mut acc = ComfortAccumulator::new(fs).unwrap();
        for i in 0..(t * fs) as usize {
            acc.push(a * (2.0 * PI * 6.3 * i as f64 / fs).sin());
        }
        let m = acc.metrics();
        let aw = a * analytic_wk(6.3);
        assert!(
            (m.weighted_rms - aw / 2f64.sqrt()).abs() < 0.01 * aw,
            "{m:?}"
        );
        let vdv = (3.0 / 8.0 * aw.powi(4) * t).powf(0.25);
        assert!((m.vdv - vdv).abs() < 0.01 * vdv, "{} vs {vdv}", m.vdv);
        // From rest the weighted peak includes the start-up overshoot (3.6 % here), so the
        // crest factor is only bounded below by sqrt(2); see the ramped test for its value.
        assert!(m.crest_factor > 2f64.sqrt() * (1.0 - 1e-3), "{m:?}");
        assert!((m.unweighted_rms - a / 2f64.sqrt()).abs() < 1e-3);
        assert!((m.peak_abs - a).abs() < 1e-3);
        acc.reset();
        assert_eq!(acc.metrics().weighted_rms, 0.0);
        assert_eq!(acc.metrics().crest_factor, 0.0);
        acc.push(f64::NAN);
        assert!(acc.metrics().weighted_rms.is_nan() && acc.metrics().peak_abs.is_nan());
    }

    #[test]
    fn crest_factor_of_ramped_sine() {
        // A sine ramped in linearly over 5 s leaves no start-up overshoot: the weighted peak is
        // the steady amplitude A_w and the mean square is A_w^2 / 2 (T - 5 s + 5 s / 3) / T, so
        // crest = sqrt(2) / sqrt(1 - 10 / (3 T)). 0.5 %: the slow envelope's sidebands
        // (+-0.2 Hz around 6.3 Hz) see the same gain within 0.1 %.
        let (a, fs, t, ramp) = (1.0, 1000.0, 60.0, 5.0);
        let mut acc = ComfortAccumulator::new(fs).unwrap();
        for i in 0..(t * fs) as usize {
            let ti = i as f64 / fs;
            acc.push(a * (ti / ramp).min(1.0) * (2.0 * PI * 6.3 * ti).sin());
        }
        let expected = 2f64.sqrt() / (1.0 - 10.0 / (3.0 * t)).sqrt();
        let crest = acc.metrics().crest_factor;
        assert!(
            (crest - expected).abs() < 0.005 * expected,
            "{crest} vs {expected}"
        );
    }

    #[test]
    fn peak_windows_on_synthetic_signal() {
        let road = Road::paper_default(); // bumps at 15, 25, ..., 55 m, 0.4 m wide
        let mut tr = BumpPeakTracker::new(&road);
        // Boundaries midway between bumps: 20, 30, 40, 50 m.
        assert_eq!(tr.window_of(-100.0), Some(0));
        assert_eq!(tr.window_of(19.999), Some(0));
        assert_eq!(tr.window_of(20.0), Some(1));
        assert_eq!(tr.window_of(49.999), Some(3));
        assert_eq!(tr.window_of(1e9), Some(4));
        // A pulse of known height 2 m after each bump (where the rear axle meets it), with
        // alternating sign, on a background below 0.1.
        let heights = [3.0, -5.0, 4.0, -6.0, 2.0];
        for i in 0..8000 {
            let x = i as f64 * 0.01;
            let mut a = 0.1 * (x * 3.0).sin();
            let mut z = 0.001 * (x * 2.0).cos();
            for (k, h) in heights.iter().enumerate() {
                let centre = 17.0 + 10.0 * k as f64;
                a += h * (-((x - centre) / 0.2).powi(2)).exp();
                z += 0.01 * h * (-((x - centre) / 0.2).powi(2)).exp();
            }
            tr.record(x, a, z);
        }
        let p = tr.peaks();
        for k in 0..5 {
            // Sampled exactly at each pulse centre; the background there is below 0.1.
            assert!(
                (p.accel[k] - heights[k].abs()).abs() < 0.1,
                "{k}: {}",
                p.accel[k]
            );
            assert!((p.displacement[k] - 0.01 * heights[k].abs()).abs() < 0.001);
        }
        let mean: f64 = p.accel.iter().sum::<f64>() / 5.0;
        assert_eq!(p.mean_accel, mean);
        assert!((p.mean_accel - 4.0).abs() < 0.1);
        tr.reset();
        assert_eq!(tr.peaks().accel, vec![0.0; 5]);
        // A road without bumps has no windows.
        let flat = Road::from_config(&RoadConfig {
            series: None,
            bumps: vec![],
            end_x_m: Some(10.0),
            ..RoadConfig::flat()
        })
        .unwrap();
        let mut tr = BumpPeakTracker::new(&flat);
        tr.record(1.0, 5.0, 0.1);
        assert_eq!(tr.peaks().accel.len(), 0);
        assert_eq!(tr.peaks().mean_accel, 0.0);
    }
}
