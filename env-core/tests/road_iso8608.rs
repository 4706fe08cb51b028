//! ISO 8608 roads against their definition: the Welch PSD of a generated profile against the
//! class's G_d(n) over 0.011-2.83 cycles/m, and the coherence of the two tracks against the
//! isotropic model.
//!
//! Welch here is a small implementation of its own (Hann window, no overlap, rustfft forward
//! transforms), independent of the generator's inverse FFT of chosen amplitudes.

use std::f64::consts::PI;

use ridegym_core::iso8608::{
    GRID_STEP_M, N0_CYCLES_PER_M, RoadClass, generate_periodic, isotropic_coherence,
};
use rustfft::FftPlanner;
use rustfft::num_complex::Complex;

/// Segment length of the Welch estimate (samples): 409.6 m, a resolution of 0.00244
/// cycles/m, so the ISO band's lowest frequency (0.011) is 4.5 bins from zero and the
/// Hann main lobe (2 bins each side) stays inside the generated band (from 0.005).
const SEGMENT: usize = 8192;
/// Segments averaged for the PSD: K = 64 disjoint segments, a 26 km profile (2^19 samples).
const SEGMENTS: usize = 64;
/// Segments averaged for the coherence: 256, a 105 km profile (2^21 samples), so that a
/// coherence off by a tenth in the mid band (2 pi n B near 2) is detected.
const COHERENCE_SEGMENTS: usize = 256;

struct Welch {
    /// One-sided PSD estimates of the left and right tracks (m^3), per bin.
    g_ll: Vec<f64>,
    g_rr: Vec<f64>,
    /// Real part of the one-sided cross-spectrum (m^3).
    g_lr: Vec<f64>,
    /// Bin spacing (cycles/m).
    dn: f64,
}

/// Welch's averaged, Hann-windowed periodograms of two equally long records sampled every
/// `dx` m, over disjoint segments of `SEGMENT` samples.
fn welch(left: &[f64], right: &[f64], dx: f64) -> Welch {
    let fft = FftPlanner::new().plan_fft_forward(SEGMENT);
    let window: Vec<f64> = (0..SEGMENT)
        .map(|j| 0.5 - 0.5 * (2.0 * PI * j as f64 / SEGMENT as f64).cos())
        .collect();
    let u: f64 = window.iter().map(|w| w * w).sum();
    let half = SEGMENT / 2;
    let (mut g_ll, mut g_rr, mut g_lr) = (vec![0.0; half], vec![0.0; half], vec![0.0; half]);
    let k = left.len() / SEGMENT;
    for s in 0..k {
        let seg = |x: &[f64]| -> Vec<Complex<f64>> {
            x[s * SEGMENT..(s + 1) * SEGMENT]
                .iter()
                .zip(&window)
                .map(|(v, w)| Complex::new(v * w, 0.0))
                .collect()
        };
        let (mut l, mut r) = (seg(left), seg(right));
        fft.process(&mut l);
        fft.process(&mut r);
        for b in 1..half {
            // One-sided density: 2 |X|^2 dx / sum(w^2).
            let scale = 2.0 * dx / u / k as f64;
            g_ll[b] += scale * l[b].norm_sqr();
            g_rr[b] += scale * r[b].norm_sqr();
            g_lr[b] += scale * (l[b] * r[b].conj()).re;
        }
    }
    Welch {
        g_ll,
        g_rr,
        g_lr,
        dn: 1.0 / (SEGMENT as f64 * dx),
    }
}

/// The one-third-octave bands (ISO 8608 analyses in such bands) that cover [0.011, 2.83]
/// cycles/m: (lower edge, upper edge) in cycles/m, from 0.0088 to 2.85.
fn third_octave_bands() -> Vec<(f64, f64)> {
    let mut bands = Vec::new();
    // Centres n0 * 2^(i/3): from 0.0099 (i = -10, its band holds 0.011) to 2.54 (i = 14,
    // its band reaches 2.85).
    for i in -10..=14 {
        let centre = N0_CYCLES_PER_M * 2f64.powf(i as f64 / 3.0);
        bands.push((
            centre * 2f64.powf(-1.0 / 6.0),
            centre * 2f64.powf(1.0 / 6.0),
        ));
    }
    bands
}

/// Bins of the Welch estimate whose frequency lies in [lo, hi).
fn bins_in(w: &Welch, lo: f64, hi: f64) -> std::ops::Range<usize> {
    let first = (lo / w.dn).ceil() as usize;
    let last = (hi / w.dn).ceil() as usize;
    first.max(1)..last.min(w.g_ll.len())
}

/// Number of independent chi-square(2) averages in a band of `bins` Hann bins over K
/// segments: adjacent Hann bins are correlated (their power estimates at 0.25-ish), so count
/// only every other bin as independent (conservative), at least one.
fn independent_averages(bins: usize, segments: usize) -> f64 {
    (segments * bins.div_ceil(2)) as f64
}

fn profile(class: RoadClass, seed: u64, segments: usize) -> (Vec<f64>, Vec<f64>) {
    let p = generate_periodic(class, seed, SEGMENT * segments, 1.70);
    (p.left, p.right)
}

#[test]
fn welch_psd_matches_class_gd_over_iso_band() {
    for (class, seed) in [(RoadClass::C, 11), (RoadClass::A, 12), (RoadClass::H, 13)] {
        let (l, r) = profile(class, seed, SEGMENTS);
        let w = welch(&l, &r, GRID_STEP_M);
        for (lo, hi) in third_octave_bands() {
            let bins = bins_in(&w, lo, hi);
            assert!(!bins.is_empty(), "band [{lo}, {hi}) has no bin");
            let m = bins.len() as f64;
            // Ratio of estimate to the class's G_d at each bin, averaged: the expected value is
            // 1 up to the Hann window's leakage from the n^-2 slope (second order in the bin
            // width: below 1% a few bins from the band's low edge).
            let ratio = |g: &[f64]| {
                bins.clone()
                    .map(|b| g[b] / class.gd(b as f64 * w.dn))
                    .sum::<f64>()
                    / m
            };
            // Each bin's estimate is chi-square with 2K degrees of freedom over 2K (a Gaussian
            // profile: the sum of many harmonics per analysis bin, by the central limit
            // theorem), so the band average has a relative standard deviation of at most
            // 1 / sqrt(independent averages). 25 bands x 3 classes x 2 tracks = 150 checks at
            // 4.5 sigma: a false failure probability below 150 x 7e-6 = 1e-3, for a fixed
            // seed once and for all. A factor-2 convention error (e.g. amplitude sqrt(G dn)
            // instead of sqrt(2 G dn)) or the angular form (a factor 2 pi) fails every band.
            let sigma = 1.0 / independent_averages(bins.len(), SEGMENTS).sqrt();
            // The linear interpolation is not involved (grid samples), but the top of the band
            // (2.83 of a 10 cycles/m Nyquist) is free of aliasing: no power beyond 5.
            let tol = 4.5 * sigma + 0.01;
            for (track, g) in [("left", &w.g_ll), ("right", &w.g_rr)] {
                let q = ratio(g);
                eprintln!("{class:?} {track} [{lo:.4}, {hi:.4}) {q:.3} +- {tol:.3}");
                assert!(
                    (q - 1.0).abs() < tol,
                    "class {class:?} {track} band [{lo:.4}, {hi:.4}): estimate / G_d = {q:.3}, \
                     tolerance {tol:.3}"
                );
            }
        }
    }
}

#[test]
fn track_coherence_matches_isotropic_model() {
    let (l, r) = profile(RoadClass::C, 21, COHERENCE_SEGMENTS);
    let w = welch(&l, &r, GRID_STEP_M);
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for (lo, hi) in third_octave_bands() {
        let bins = bins_in(&w, lo, hi);
        let sum = |g: &[f64]| bins.clone().map(|b| g[b]).sum::<f64>();
        // Band coherence: the band's cross-spectrum over the band's auto-spectra.
        let est = sum(&w.g_lr) / (sum(&w.g_ll) * sum(&w.g_rr)).sqrt();
        // The model's, weighted like the estimate (by G_d over the band's bins).
        let weight: f64 = bins.clone().map(|b| RoadClass::C.gd(b as f64 * w.dn)).sum();
        let model = bins
            .clone()
            .map(|b| {
                let n = b as f64 * w.dn;
                RoadClass::C.gd(n) * isotropic_coherence(n, 1.70)
            })
            .sum::<f64>()
            / weight;
        // Standard error of a coherence estimate from n_d independent averages (Bendat &
        // Piersol, Random Data, 4th ed., eq. 9.52): (1 - rho^2) / sqrt(2 n_d), with n_d
        // counted conservatively (every other Hann bin), at 4.5 sigma over 25 bands; 0.01
        // for the window's smearing of rho across a band's edge bins.
        let nd = independent_averages(bins.len(), COHERENCE_SEGMENTS);
        let tol = 4.5 * (1.0 - model * model) / (2.0 * nd).sqrt() + 0.01;
        assert!(
            (est - model).abs() < tol,
            "band [{lo:.4}, {hi:.4}): coherence {est:.3}, model {model:.3}, tolerance {tol:.3}"
        );
        worst = worst.max((est - model).abs() / tol);
        checked += 1;
    }
    assert_eq!(checked, 25);
    eprintln!("largest |coherence - model| / tolerance: {worst:.2}");
    // The model spans the band: near 1 at its bottom, near 0 at its top (B = 1.7 m).
    assert!(isotropic_coherence(0.011, 1.7) > 0.95 && isotropic_coherence(2.83, 1.7) < 1e-6);
}
