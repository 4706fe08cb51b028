//! ISO 8608 random road profiles on two correlated wheel tracks.
//!
//! # Convention (pinned: the literature mixes them)
//!
//! The displacement PSD is the one-sided *harmonic* form, in the spatial frequency n
//! (cycles/m), not the angular form in Omega = 2 pi n (rad/m):
//!
//! G_d(n) = G_d(n0) (n / n0)^(-w),  n0 = 0.1 cycles/m, w = 2,
//!
//! with G_d(n0) the geometric mean of the class in ISO 8608 (Table 1, in 1e-6 m^3):
//! A 16, B 64, C 256, D 1024, E 4096, F 16384, G 65536, H 262144 (each class is a factor 4
//! above the previous one). The variance of the profile in a band is the integral of G_d(n)
//! over n in that band (m^2). (The angular form, G_d(Omega0) with Omega0 = 1 rad/m, is a
//! different number for the same road: G_d(Omega) = G_d(n) / (2 pi).)
//!
//! # Generation
//!
//! A periodic sum of harmonics on a grid of [`GRID_STEP_M`], evaluated by one inverse FFT
//! (rustfft) per track at reset: bin k of a period L = N dx has n_k = k / L and the
//! deterministic amplitude A_k = sqrt(2 G_d(n_k) / L) (its variance A_k^2 / 2 is G_d(n_k) dn),
//! with uniformly random phases from a ChaCha8 stream seeded with the road's seed. Harmonics
//! are generated over [`GENERATED_BAND`], which contains the ISO band 0.011-2.83 cycles/m with
//! room for the analysis window's leakage at both ends. An FFT rather than a direct sum:
//! with N = 2^13..2^18 points the direct sum costs N^2/2 cosines (0.03-30 s per reset), the
//! FFT N log N.
//!
//! # Two tracks: the isotropic-surface model
//!
//! The left and right tracks (wheel paths a track width B apart) follow the isotropic
//! surface model of Dodds and Robson (C. J. Dodds, J. D. Robson, "The description of road
//! surface roughness", J. Sound Vib. 31(2), 1973, 175-183): the road is a homogeneous and
//! isotropic random surface, so the cross-spectrum of two parallel tracks is real and their
//! coherence (cross-spectrum over auto-spectrum) depends on n and B only. For w = 2 the 1-D
//! spectrum C / k^2 (angular wavenumber k = 2 pi n) comes from the 2-D spectrum C / (2 |k|^3),
//! and integrating it against cos(k_y B) gives
//!
//! rho(n) = G_lr(n) / G_d(n) = (2 pi n B) K_1(2 pi n B),
//!
//! with K_1 the modified Bessel function of the second kind (pxfm's `f_k1`): rho -> 1 for
//! long waves, 0.5 near 2 pi n B = 1.6. It is realised harmonic by harmonic with a common
//! and an own phase per track: c_k = sqrt(rho_k) e^(i phi_common) + sqrt(1 - rho_k)
//! e^(i phi_own), whose expected power is 1 and expected cross-product rho_k.

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, check_range};

/// Reference spatial frequency n0 of ISO 8608 (cycles/m).
pub const N0_CYCLES_PER_M: f64 = 0.1;

/// Waviness w of ISO 8608's fitted PSD (dimensionless).
pub const WAVINESS: f64 = 2.0;

/// Grid step of the generated profile (m): 4 samples per wavelength at the top of
/// [`GENERATED_BAND`], so the linear interpolation between samples (the polyline the tyre
/// rolls on) keeps the band's power within 10% at its top (sinc^2 of a linear interpolant).
pub const GRID_STEP_M: f64 = 0.05;

/// Spatial-frequency band of the generated harmonics (cycles/m): 200 m to 0.2 m wavelengths.
/// ISO 8608 classifies roads over 0.011-2.83 cycles/m; the rigid disc's envelope filters the
/// shorter waves anyway.
pub const GENERATED_BAND: [f64; 2] = [0.005, 5.0];

/// Allowed road lengths (m).
pub const LENGTH_RANGE_M: [f64; 2] = [10.0, 20_000.0];

/// Allowed track widths B (m), the lateral distance between the two wheel paths.
pub const TRACK_WIDTH_RANGE_M: [f64; 2] = [0.5, 4.0];

/// An ISO 8608 road class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[allow(missing_docs)]
pub enum RoadClass {
    A,
    B,
    C,
    D,
    E,
    F,
    G,
    H,
}

/// The class letters, in order.
pub const CLASS_LETTERS: [&str; 8] = ["A", "B", "C", "D", "E", "F", "G", "H"];

impl RoadClass {
    /// All classes, A to H.
    pub const ALL: [RoadClass; 8] = [
        RoadClass::A,
        RoadClass::B,
        RoadClass::C,
        RoadClass::D,
        RoadClass::E,
        RoadClass::F,
        RoadClass::G,
        RoadClass::H,
    ];

    /// The class of a letter `A`..`H` (upper case), `None` otherwise.
    pub fn from_letter(s: &str) -> Option<RoadClass> {
        CLASS_LETTERS
            .iter()
            .position(|l| *l == s)
            .map(|i| Self::ALL[i])
    }

    /// The class letter.
    pub fn letter(self) -> &'static str {
        CLASS_LETTERS[self as usize]
    }

    /// G_d(n0) of the class (m^3), the geometric mean of ISO 8608 Table 1: 16e-6 m^3 for A,
    /// times 4 per class.
    pub fn gd_n0_m3(self) -> f64 {
        16.0e-6 * 4f64.powi(self as i32)
    }

    /// The class's displacement PSD G_d(n) = G_d(n0) (n / n0)^-2 (m^3), harmonic form, at
    /// spatial frequency `n` (cycles/m).
    pub fn gd(self, n: f64) -> f64 {
        self.gd_n0_m3() * (n / N0_CYCLES_PER_M).powf(-WAVINESS)
    }
}

/// Coherence rho(n) = (2 pi n B) K_1(2 pi n B) of two parallel tracks a distance `b_m` (m)
/// apart at spatial frequency `n` (cycles/m) on an isotropic road with w = 2 (see the module
/// docs); 1 at n = 0.
pub fn isotropic_coherence(n: f64, b_m: f64) -> f64 {
    let x = 2.0 * PI * n * b_m;
    if x <= 0.0 {
        1.0
    } else {
        (x * pxfm::f_k1(x)).clamp(0.0, 1.0)
    }
}

/// A random road's settings (`[iso8608]` in a road file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Iso8608Spec {
    /// The class, `"A"`..`"H"`.
    pub class: RoadClass,
    /// Seed of the phases (the same seed gives the same road, bit for bit).
    pub seed: u64,
    /// Length of the random section from x = 0 (m), in [10, 20000]; the profile is generated
    /// a little beyond it, for the wheels past the end.
    pub length_m: f64,
}

/// Distance over which the random profile fades in from 0 at x = 0 (m): a raised cosine, so
/// the vehicle starts its episode (and its static equilibrium) on flat ground.
pub const FADE_IN_M: f64 = 10.0;

/// Profile generated past `length_m` (m): the rear axle is 4.1 m behind the front one and
/// the episode runs out a little further (`run_out_m` up to 100 m).
pub const GENERATED_PAST_END_M: f64 = 120.0;

/// Two generated tracks on a common grid x_j = j [`GRID_STEP_M`], j = 0..len (m).
#[derive(Debug, Clone, PartialEq)]
pub struct TwoTrackProfile {
    /// Left-track heights (m).
    pub left: Vec<f64>,
    /// Right-track heights (m).
    pub right: Vec<f64>,
}

/// Generates the raw (not faded) periodic two-track profile of `class` with `n_points`
/// samples (a period of `n_points` x [`GRID_STEP_M`]), tracks `track_width_m` apart, from
/// `seed`. Phases are drawn bin by bin in increasing frequency, three per bin (common, left,
/// right), so a road is reproducible from its seed.
pub fn generate_periodic(
    class: RoadClass,
    seed: u64,
    n_points: usize,
    track_width_m: f64,
) -> TwoTrackProfile {
    let n = n_points.max(2);
    let period = n as f64 * GRID_STEP_M;
    let dn = 1.0 / period;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut left = vec![Complex::new(0.0, 0.0); n];
    let mut right = left.clone();
    let phasor = |phi: f64| Complex::from_polar(1.0, phi);
    for k in 1..n.div_ceil(2) {
        let nk = k as f64 * dn;
        if !(GENERATED_BAND[0]..=GENERATED_BAND[1]).contains(&nk) {
            continue;
        }
        let amp = (2.0 * class.gd(nk) * dn).sqrt();
        let rho = isotropic_coherence(nk, track_width_m);
        let (a, b) = (rho.sqrt(), (1.0 - rho).sqrt());
        let common = phasor(2.0 * PI * rng.random::<f64>());
        let own_l = phasor(2.0 * PI * rng.random::<f64>());
        let own_r = phasor(2.0 * PI * rng.random::<f64>());
        // z_j = sum_k A_k Re(c_k e^(i 2 pi k j / N)) = sum over k and N - k of X e^(...).
        for (spec, own) in [(&mut left, own_l), (&mut right, own_r)] {
            let c = (common * a + own * b) * (0.5 * amp);
            spec[k] = c;
            spec[n - k] = c.conj();
        }
    }
    let ifft = FftPlanner::new().plan_fft_inverse(n);
    ifft.process(&mut left);
    ifft.process(&mut right);
    TwoTrackProfile {
        left: left.iter().map(|c| c.re).collect(),
        right: right.iter().map(|c| c.re).collect(),
    }
}

/// The faded two-track profile of `spec` for a road whose tracks are `track_width_m` apart:
/// samples at x_j = j [`GRID_STEP_M`] from 0 to at least `length_m` + [`GENERATED_PAST_END_M`],
/// multiplied by the fade-in over the first [`FADE_IN_M`]. Validates `spec` (errors name
/// `iso8608.length_m`, `track_width_m`).
pub fn generate(spec: &Iso8608Spec, track_width_m: f64) -> Result<TwoTrackProfile, CoreError> {
    check_range(
        "iso8608.length_m",
        spec.length_m,
        LENGTH_RANGE_M[0],
        LENGTH_RANGE_M[1],
    )?;
    check_range(
        "track_width_m",
        track_width_m,
        TRACK_WIDTH_RANGE_M[0],
        TRACK_WIDTH_RANGE_M[1],
    )?;
    let needed = ((spec.length_m + GENERATED_PAST_END_M) / GRID_STEP_M).ceil() as usize + 1;
    // A period of at least 1 / GENERATED_BAND[0] holds the band's lowest frequency.
    let min_period = (1.0 / (GENERATED_BAND[0] * GRID_STEP_M)).ceil() as usize;
    let n = needed.max(min_period).next_power_of_two();
    let mut p = generate_periodic(spec.class, spec.seed, n, track_width_m);
    p.left.truncate(needed);
    p.right.truncate(needed);
    for (j, (l, r)) in p.left.iter_mut().zip(p.right.iter_mut()).enumerate() {
        let x = j as f64 * GRID_STEP_M;
        let fade = if x >= FADE_IN_M {
            1.0
        } else {
            0.5 - 0.5 * (PI * x / FADE_IN_M).cos()
        };
        *l *= fade;
        *r *= fade;
    }
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn class_values_follow_iso_8608_table() {
        let expected = [
            16.0, 64.0, 256.0, 1024.0, 4096.0, 16384.0, 65536.0, 262144.0,
        ];
        for (c, e) in RoadClass::ALL.iter().zip(expected) {
            assert!((c.gd_n0_m3() / 1e-6 - e).abs() < 1e-9 * e, "{c:?}");
            assert_eq!(RoadClass::from_letter(c.letter()), Some(*c));
        }
        assert_eq!(RoadClass::from_letter("I"), None);
        assert_eq!(RoadClass::from_letter("c"), None);
        // w = 2: a tenth of n0 is 100 times the PSD.
        assert!((RoadClass::C.gd(0.01) / RoadClass::C.gd(0.1) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn coherence_matches_bessel_values() {
        // x K_1(x) at x = 1: K_1(1) = 0.601907230197 (Abramowitz & Stegun Table 9.8).
        let b = 1.0 / (2.0 * PI);
        assert!((isotropic_coherence(1.0, b) - 0.601_907_230_197).abs() < 1e-9);
        // Small x: x K_1(x) -> 1; large x: exponentially small.
        assert!((isotropic_coherence(1e-6, 1.7) - 1.0).abs() < 1e-9);
        assert!(isotropic_coherence(2.0, 1.7) < 1e-7);
        assert_eq!(isotropic_coherence(0.0, 1.7), 1.0);
    }

    #[test]
    fn same_seed_same_road_other_seed_other_road() {
        let spec = |seed| Iso8608Spec {
            class: RoadClass::C,
            seed,
            length_m: 100.0,
        };
        let a = generate(&spec(3), 1.7).unwrap();
        assert_eq!(a, generate(&spec(3), 1.7).unwrap());
        assert_ne!(a.left, generate(&spec(4), 1.7).unwrap().left);
        // Fade-in: exactly flat at x = 0.
        assert_eq!((a.left[0], a.right[0]), (0.0, 0.0));
    }
}
