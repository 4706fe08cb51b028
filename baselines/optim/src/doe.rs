//! Design of experiments: factors, Latin hypercubes (random, centred, maximin and the
//! optimal Latin hypercube of the paper's section 3.1 by the enhanced stochastic evolutionary
//! algorithm), full factorials, and space-filling metrics.
//!
//! A [`Design`] holds `n` samples of `d` factors in physical units (rows are samples, columns
//! factors, as in the paper's Table 3). Every metric is computed on the unit-cube view, where
//! factor `j` maps `[lower_j, upper_j]` onto `[0, 1]`.
//!
//! ## Latin hypercube positions
//!
//! A Latin hypercube of `n` samples gives every factor `n` strata and puts exactly one sample
//! in each (each column is a permutation of `n` fixed positions). The positions of a column in
//! the unit cube are:
//! - discrete factor (`levels == Some(n)`): the levels themselves, `k / (n - 1)`, `k = 0..n`,
//!   so the bounds are sampled (the paper's Tables 2-3: 40 levels of each suspension parameter);
//! - continuous factor, centred: the stratum midpoints `(k + 1/2) / n`;
//! - continuous factor, random: `(k + U_k) / n` with `U_k` uniform on `[0, 1)`.
//!
//! The maximin and ESE designs use the centred positions of continuous factors, so the two are
//! optimised over the same set of candidate designs.
//!
//! ## Optimal Latin hypercube (ESE)
//!
//! [`optimal_lhs`] minimises the Morris-Mitchell criterion
//! `phi_p = (sum_{i<j} d_ij^-p)^(1/p)` (Euclidean distances in the unit cube, `p = 10` by
//! default) with the enhanced stochastic evolutionary algorithm of Jin, Chen and Sudjianto
//! (2005), "An efficient algorithm for constructing optimal design of computer experiments",
//! J. Statistical Planning and Inference 134, 268-287:
//! - inner loop of `M` steps; step `i` works on column `i mod d`, draws `J` distinct pairs of
//!   rows, evaluates the design after each exchange of the two entries of that column, and keeps
//!   the best candidate `X_try`; it is accepted when `phi(X_try) - phi(X) <= T_h * U(0, 1)`
//!   (a threshold acceptance that lets the search go uphill), and the best design so far is
//!   kept;
//! - outer loop updating the threshold `T_h` (initially `0.005 phi(X_0)`): when the best design
//!   improved during the inner loop (improvement process) `T_h` is multiplied by 0.8 if the
//!   acceptance ratio exceeds 0.1 and not every accepted move improved the best, left as is if
//!   every accepted move improved it, and divided by 0.8 otherwise; when it did not improve
//!   (exploration process) `T_h` is first increased rapidly (divided by 0.7 per outer step)
//!   until the acceptance ratio exceeds 0.8, then decreased slowly (times 0.9) until it falls
//!   below 0.1, and so on;
//! - defaults from the paper: `J = min(n_e / 5, 50)` with `n_e = n (n - 1) / 2` distinct
//!   exchanges per column, `M = min(2 n_e d / J, 100)`.
//!
//! An exchange of two entries of one column only changes the distances from the two rows to
//! all others, so `phi_p^p` is updated in O(n d) from the stored pairwise squared distances
//! instead of O(n^2 d) from scratch.

use crate::OptimError;
use nalgebra::DMatrix;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One design variable: its name, range and optional discrete levels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Factor {
    /// Name, e.g. `k_f`.
    pub name: String,
    /// Lower bound (physical units of the factor, e.g. N m/rad).
    pub lower: f64,
    /// Upper bound (same units), strictly above `lower`.
    pub upper: f64,
    /// Number of equally spaced discrete levels `lower + k (upper - lower) / (levels - 1)`,
    /// `k = 0..levels`, both bounds included; `None` for a continuous factor.
    pub levels: Option<usize>,
}

impl Factor {
    /// A continuous factor on `[lower, upper]`.
    pub fn continuous(name: impl Into<String>, lower: f64, upper: f64) -> Result<Self, OptimError> {
        let f = Self {
            name: name.into(),
            lower,
            upper,
            levels: None,
        };
        f.validate()?;
        Ok(f)
    }

    /// A factor with `levels` equally spaced discrete levels from `lower` to `upper`.
    pub fn discrete(
        name: impl Into<String>,
        lower: f64,
        upper: f64,
        levels: usize,
    ) -> Result<Self, OptimError> {
        let f = Self {
            name: name.into(),
            lower,
            upper,
            levels: Some(levels),
        };
        f.validate()?;
        Ok(f)
    }

    /// Checks finite, increasing bounds and at least two levels if discrete.
    pub fn validate(&self) -> Result<(), OptimError> {
        if !(self.lower.is_finite() && self.upper.is_finite() && self.lower < self.upper) {
            return Err(OptimError::InvalidBounds {
                factor: self.name.clone(),
                lower: self.lower,
                upper: self.upper,
            });
        }
        if let Some(levels) = self.levels
            && levels < 2
        {
            return Err(OptimError::TooFewLevels {
                factor: self.name.clone(),
                levels,
            });
        }
        Ok(())
    }

    /// Width of the range, `upper - lower` (factor units).
    pub fn range(&self) -> f64 {
        self.upper - self.lower
    }

    /// Maps a physical value onto the unit interval (0 at `lower`, 1 at `upper`).
    pub fn to_unit(&self, x: f64) -> f64 {
        (x - self.lower) / self.range()
    }

    /// Maps a unit-interval coordinate back to physical units.
    pub fn from_unit(&self, u: f64) -> f64 {
        self.lower + u * self.range()
    }

    /// Value of discrete level `k` (factor units); `None` for a continuous factor or
    /// `k >= levels`.
    pub fn level_value(&self, k: usize) -> Option<f64> {
        let levels = self.levels?;
        (k < levels).then(|| self.from_unit(k as f64 / (levels - 1) as f64))
    }

    /// All discrete level values in increasing order; `None` for a continuous factor.
    pub fn level_values(&self) -> Option<Vec<f64>> {
        let levels = self.levels?;
        Some((0..levels).filter_map(|k| self.level_value(k)).collect())
    }
}

/// Original (initial) suspension parameters of the paper's Table 2: `k_f` (N m/rad),
/// `c_f` (N s/m), `c_r` (N s/m).
pub const PAPER_ORIGINAL_LEVELS: [f64; 3] = [4900.0, 4400.0, 7400.0];

/// The paper's Table 2: front torsion-bar stiffness `k_f` 4400..5300 N m/rad, front damping
/// `c_f` 3400..5400 N s/m, rear damping `c_r` 5800..9000 N s/m, 40 levels each.
///
/// The levels are `lower + k (upper - lower) / 39`, which reproduces every value of the
/// paper's Table 3 (e.g. `k_f` = 5046.154 = 4400 + 28 * 900/39). Table 2's own listing
/// (4400, 4422.5, 4445, ..., step 900/40) would give 41 levels and is not what Table 3 uses.
pub fn paper_factors() -> Vec<Factor> {
    let f = |name: &str, lower: f64, upper: f64| Factor {
        name: name.to_string(),
        lower,
        upper,
        levels: Some(40),
    };
    vec![
        f("k_f", 4400.0, 5300.0),
        f("c_f", 3400.0, 5400.0),
        f("c_r", 5800.0, 9000.0),
    ]
}

/// Space-filling and uniformity figures of a design, all on its unit-cube view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DesignMetrics {
    /// Smallest Euclidean distance between two samples (unit cube); 0 if two coincide.
    pub min_distance: f64,
    /// Morris-Mitchell criterion `(sum_{i<j} d_ij^-p)^(1/p)` (unit cube); `+inf` if two
    /// samples coincide. Lower is more space filling.
    pub phi_p: f64,
    /// The `p` used for `phi_p`.
    pub p: f64,
    /// Largest absolute Pearson correlation between two columns (0 for one factor; a
    /// constant column counts as uncorrelated).
    pub max_abs_column_correlation: f64,
    /// Hickernell's centred L2 discrepancy CD2 (the square root of the closed form
    /// `CD2^2`). Lower is more uniform.
    pub centred_l2_discrepancy: f64,
}

/// `n` samples of `d` factors in physical units, with their factors.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    factors: Vec<Factor>,
    points: DMatrix<f64>,
}

impl Design {
    /// A design from an `n x d` matrix of physical values (row = sample). Checks the factors,
    /// the sizes, finiteness and that every value lies within its factor's bounds.
    pub fn new(factors: Vec<Factor>, points: DMatrix<f64>) -> Result<Self, OptimError> {
        check_factors(&factors)?;
        if points.ncols() != factors.len() {
            return Err(OptimError::DimensionMismatch {
                what: "design columns".into(),
                expected: factors.len(),
                got: points.ncols(),
            });
        }
        if points.nrows() < 2 {
            return Err(OptimError::TooFewSamples {
                samples: points.nrows(),
            });
        }
        for (j, f) in factors.iter().enumerate() {
            for i in 0..points.nrows() {
                let v = points[(i, j)];
                if !v.is_finite() {
                    return Err(OptimError::NonFinite {
                        what: format!("design sample {i}, factor `{}`", f.name),
                    });
                }
                // A relative slack of a few ulps of the range so that level values computed
                // from the unit cube are accepted at the bounds.
                let slack = 1e-12 * f.range();
                if v < f.lower - slack || v > f.upper + slack {
                    return Err(OptimError::OutOfBounds {
                        sample: i,
                        factor: f.name.clone(),
                        value: v,
                        lower: f.lower,
                        upper: f.upper,
                    });
                }
            }
        }
        Ok(Self { factors, points })
    }

    /// A design from unit-cube coordinates (row-major, `n * d` values).
    fn from_unit_rows(factors: &[Factor], n: usize, unit: &[f64]) -> Result<Self, OptimError> {
        let d = factors.len();
        let points = DMatrix::from_fn(n, d, |i, j| factors[j].from_unit(unit[i * d + j]));
        Self::new(factors.to_vec(), points)
    }

    /// The factors (columns).
    pub fn factors(&self) -> &[Factor] {
        &self.factors
    }

    /// The `n x d` samples in physical units.
    pub fn points(&self) -> &DMatrix<f64> {
        &self.points
    }

    /// Number of samples `n`.
    pub fn n_samples(&self) -> usize {
        self.points.nrows()
    }

    /// Number of factors `d`.
    pub fn n_factors(&self) -> usize {
        self.points.ncols()
    }

    /// Sample `i` in physical units; `None` if out of range.
    pub fn point(&self, i: usize) -> Option<Vec<f64>> {
        (i < self.n_samples()).then(|| self.points.row(i).iter().copied().collect())
    }

    /// All samples as rows in physical units.
    pub fn rows(&self) -> Vec<Vec<f64>> {
        (0..self.n_samples())
            .map(|i| self.points.row(i).iter().copied().collect())
            .collect()
    }

    /// The unit-cube view: factor `j` scaled from `[lower_j, upper_j]` to `[0, 1]`.
    pub fn unit_points(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.n_samples(), self.n_factors(), |i, j| {
            self.factors[j].to_unit(self.points[(i, j)])
        })
    }

    /// Metrics with the paper's `p = 10`.
    pub fn metrics(&self) -> DesignMetrics {
        let u = self.unit_points();
        DesignMetrics {
            min_distance: min_distance(&u),
            phi_p: phi_p(&u, DEFAULT_P),
            p: DEFAULT_P,
            max_abs_column_correlation: max_abs_column_correlation(&u),
            centred_l2_discrepancy: centred_l2_discrepancy(&u),
        }
    }

    /// Metrics with a chosen `p >= 1` for `phi_p`.
    pub fn metrics_with_p(&self, p: f64) -> Result<DesignMetrics, OptimError> {
        check_p(p)?;
        let mut m = self.metrics();
        m.phi_p = phi_p(&self.unit_points(), p);
        m.p = p;
        Ok(m)
    }
}

/// The paper's exponent of the Morris-Mitchell criterion.
pub const DEFAULT_P: f64 = 10.0;

fn check_p(p: f64) -> Result<(), OptimError> {
    if p.is_finite() && (1.0..=100.0).contains(&p) {
        Ok(())
    } else {
        Err(OptimError::InvalidOption {
            name: "p".into(),
            value: p.to_string(),
            allowed: "1 <= p <= 100".into(),
        })
    }
}

fn check_factors(factors: &[Factor]) -> Result<(), OptimError> {
    if factors.is_empty() {
        return Err(OptimError::NoFactors);
    }
    factors.iter().try_for_each(Factor::validate)
}

/// Smallest pairwise Euclidean distance between rows of `unit` (0 for fewer than 2 rows).
pub fn min_distance(unit: &DMatrix<f64>) -> f64 {
    let n = unit.nrows();
    let mut best = f64::INFINITY;
    for i in 0..n {
        for j in i + 1..n {
            best = best.min(row_sq_dist(unit, i, j));
        }
    }
    if best.is_finite() { best.sqrt() } else { 0.0 }
}

fn row_sq_dist(u: &DMatrix<f64>, i: usize, j: usize) -> f64 {
    (0..u.ncols())
        .map(|k| (u[(i, k)] - u[(j, k)]).powi(2))
        .sum()
}

/// Morris-Mitchell `phi_p = (sum_{i<j} d_ij^-p)^(1/p)` of the rows of `unit` (Euclidean
/// distances); `+inf` when two rows coincide.
pub fn phi_p(unit: &DMatrix<f64>, p: f64) -> f64 {
    let n = unit.nrows();
    let mut sum = 0.0;
    for i in 0..n {
        for j in i + 1..n {
            sum += inv_pow(row_sq_dist(unit, i, j), p);
        }
    }
    sum.powf(1.0 / p)
}

/// `d^-p` from `d^2`, with an integer power when `p` is even (the usual `p = 10`).
fn inv_pow(sq: f64, p: f64) -> f64 {
    let half = 0.5 * p;
    if half.fract() == 0.0 {
        sq.powi(-(half as i32))
    } else {
        sq.powf(-half)
    }
}

/// Largest absolute Pearson correlation between two columns of `m` (0 for one column; a
/// constant column has no defined correlation and counts as 0).
pub fn max_abs_column_correlation(m: &DMatrix<f64>) -> f64 {
    let (n, d) = (m.nrows(), m.ncols());
    let centred: Vec<Vec<f64>> = (0..d)
        .map(|j| {
            let mean = m.column(j).sum() / n as f64;
            m.column(j).iter().map(|v| v - mean).collect()
        })
        .collect();
    let norms: Vec<f64> = centred
        .iter()
        .map(|c| c.iter().map(|v| v * v).sum::<f64>().sqrt())
        .collect();
    let mut worst: f64 = 0.0;
    for a in 0..d {
        for b in a + 1..d {
            if norms[a] > 0.0 && norms[b] > 0.0 {
                let dot: f64 = centred[a].iter().zip(&centred[b]).map(|(x, y)| x * y).sum();
                worst = worst.max((dot / (norms[a] * norms[b])).abs());
            }
        }
    }
    worst
}

/// Hickernell's centred L2 discrepancy of points in the unit cube (rows of `unit`), from the
/// closed form
/// `CD2^2 = (13/12)^d - (2/n) sum_i prod_k (1 + |z_ik|/2 - z_ik^2/2)
///          + (1/n^2) sum_i sum_j prod_k (1 + |z_ik|/2 + |z_jk|/2 - |x_ik - x_jk|/2)`,
/// `z = x - 1/2`. Returns `CD2` (the square root).
pub fn centred_l2_discrepancy(unit: &DMatrix<f64>) -> f64 {
    let (n, d) = (unit.nrows(), unit.ncols());
    if n == 0 {
        return 0.0;
    }
    let z = |i: usize, k: usize| (unit[(i, k)] - 0.5).abs();
    let mut s1 = 0.0;
    for i in 0..n {
        s1 += (0..d)
            .map(|k| 1.0 + 0.5 * z(i, k) - 0.5 * z(i, k).powi(2))
            .product::<f64>();
    }
    let mut s2 = 0.0;
    for i in 0..n {
        for j in 0..n {
            s2 += (0..d)
                .map(|k| {
                    1.0 + 0.5 * z(i, k) + 0.5 * z(j, k) - 0.5 * (unit[(i, k)] - unit[(j, k)]).abs()
                })
                .product::<f64>();
        }
    }
    let nf = n as f64;
    let sq = (13.0f64 / 12.0).powi(d as i32) - 2.0 / nf * s1 + s2 / (nf * nf);
    // CD2^2 >= 0 exactly; clamp the rounding of the three O(1) terms.
    sq.max(0.0).sqrt()
}

/// How the positions within the strata of continuous factors are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Positions {
    Centred,
    Random,
}

/// Per column, the sorted unit-cube positions of a Latin hypercube of `n` samples.
fn lhs_positions(
    factors: &[Factor],
    n: usize,
    positions: Positions,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Vec<f64>>, OptimError> {
    check_factors(factors)?;
    if n < 2 {
        return Err(OptimError::TooFewSamples { samples: n });
    }
    let mut columns = Vec::with_capacity(factors.len());
    for f in factors {
        let col: Vec<f64> = match f.levels {
            Some(levels) if levels != n => {
                return Err(OptimError::LevelsMismatch {
                    factor: f.name.clone(),
                    levels,
                    samples: n,
                });
            }
            Some(_) => (0..n).map(|k| k as f64 / (n - 1) as f64).collect(),
            None => match positions {
                Positions::Centred => (0..n).map(|k| (k as f64 + 0.5) / n as f64).collect(),
                Positions::Random => (0..n)
                    .map(|k| (k as f64 + rng.random::<f64>()) / n as f64)
                    .collect(),
            },
        };
        columns.push(col);
    }
    Ok(columns)
}

/// Row-major `n x d` unit coordinates with each column an independent random permutation of
/// its positions.
fn permuted_rows(columns: &[Vec<f64>], rng: &mut ChaCha8Rng) -> Vec<f64> {
    let d = columns.len();
    let n = columns[0].len();
    let mut rows = vec![0.0; n * d];
    for (j, col) in columns.iter().enumerate() {
        let mut perm: Vec<usize> = (0..n).collect();
        perm.shuffle(rng);
        for i in 0..n {
            rows[i * d + j] = col[perm[i]];
        }
    }
    rows
}

/// A random Latin hypercube of `samples` samples: each column a random permutation, random
/// positions within the strata of continuous factors (discrete factors use their levels and
/// need `levels == samples`). Reproducible for a given `seed`.
pub fn random_lhs(factors: &[Factor], samples: usize, seed: u64) -> Result<Design, OptimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cols = lhs_positions(factors, samples, Positions::Random, &mut rng)?;
    let rows = permuted_rows(&cols, &mut rng);
    Design::from_unit_rows(factors, samples, &rows)
}

/// A centred Latin hypercube: random permutations, stratum midpoints for continuous factors.
pub fn centred_lhs(factors: &[Factor], samples: usize, seed: u64) -> Result<Design, OptimError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cols = lhs_positions(factors, samples, Positions::Centred, &mut rng)?;
    let rows = permuted_rows(&cols, &mut rng);
    Design::from_unit_rows(factors, samples, &rows)
}

/// The best of `candidates` random centred Latin hypercubes by the largest minimum distance
/// (ties broken by the lower `phi_p`, `p = 10`).
pub fn maximin_lhs(
    factors: &[Factor],
    samples: usize,
    candidates: usize,
    seed: u64,
) -> Result<Design, OptimError> {
    if candidates == 0 {
        return Err(OptimError::InvalidOption {
            name: "candidates".into(),
            value: "0".into(),
            allowed: ">= 1".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let cols = lhs_positions(factors, samples, Positions::Centred, &mut rng)?;
    let d = factors.len();
    let mut best: Option<(f64, f64, Vec<f64>)> = None;
    for _ in 0..candidates {
        let rows = permuted_rows(&cols, &mut rng);
        let state = PhiState::new(rows, samples, d, DEFAULT_P);
        let dmin = state.min_sq_distance();
        let phi = state.phi();
        let better = match &best {
            None => true,
            Some((bd, bp, _)) => dmin > *bd || (dmin == *bd && phi < *bp),
        };
        if better {
            best = Some((dmin, phi, state.x));
        }
    }
    let rows = best.map(|b| b.2).unwrap_or_default();
    Design::from_unit_rows(factors, samples, &rows)
}

/// Options of the enhanced stochastic evolutionary (ESE) algorithm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EseOptions {
    /// Exponent `p` of `phi_p` (1..=100; the paper's 10).
    pub p: f64,
    /// Outer-loop iterations (threshold updates).
    pub outer_iterations: usize,
    /// Inner-loop steps `M` per outer iteration; `None` = `min(2 n_e d / J, 100)`.
    pub inner_iterations: Option<usize>,
    /// Exchanges `J` tried per inner step; `None` = `min(n_e / 5, 50)` (at least 1).
    pub exchanges_per_step: Option<usize>,
    /// Initial threshold as a fraction of the initial `phi_p` (Jin et al.: 0.005).
    pub initial_threshold: f64,
    /// Relative decrease of the best `phi_p` over an inner loop that counts as an
    /// improvement for the threshold update.
    pub improvement_tolerance: f64,
}

impl Default for EseOptions {
    fn default() -> Self {
        Self {
            p: DEFAULT_P,
            outer_iterations: 100,
            inner_iterations: None,
            exchanges_per_step: None,
            initial_threshold: 0.005,
            improvement_tolerance: 1e-6,
        }
    }
}

/// What an ESE run did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EseReport {
    /// `phi_p` of the starting design.
    pub initial_phi_p: f64,
    /// `phi_p` of the returned (best) design.
    pub final_phi_p: f64,
    /// Outer iterations done.
    pub outer_iterations: usize,
    /// Inner steps per outer iteration `M`.
    pub inner_iterations: usize,
    /// Exchanges tried per inner step `J`.
    pub exchanges_per_step: usize,
    /// Candidate designs evaluated in all (`outer * M * J`), each by an O(n d) update.
    pub candidates_evaluated: usize,
    /// Accepted moves.
    pub accepted: usize,
    /// Best `phi_p` after each outer iteration.
    pub best_history: Vec<f64>,
    /// Threshold `T_h` after each outer iteration.
    pub threshold_history: Vec<f64>,
}

/// An optimised design with its run report.
#[derive(Debug, Clone, PartialEq)]
pub struct EseResult {
    /// The best design found.
    pub design: Design,
    /// What the run did.
    pub report: EseReport,
}

/// Optimal Latin hypercube: a random centred Latin hypercube (seeded) optimised for
/// `phi_p` by ESE ([`ese_optimize`]). Reproducible for a given `seed`.
pub fn optimal_lhs(
    factors: &[Factor],
    samples: usize,
    options: &EseOptions,
    seed: u64,
) -> Result<EseResult, OptimError> {
    // Separate streams for the start and the search, so that changing the options does not
    // change the start.
    let start = centred_lhs(factors, samples, seed)?;
    ese_optimize(&start, options, seed.wrapping_add(0x9E37_79B9_7F4A_7C15))
}

/// Runs ESE from `start`. Only exchanges of two entries of one column are made, so a Latin
/// hypercube stays one (and every factor keeps its set of values).
pub fn ese_optimize(
    start: &Design,
    options: &EseOptions,
    seed: u64,
) -> Result<EseResult, OptimError> {
    check_p(options.p)?;
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(OptimError::InvalidOption {
                name: name.into(),
                value: v.to_string(),
                allowed: "finite, >= 0".into(),
            })
        }
    };
    positive("initial_threshold", options.initial_threshold)?;
    positive("improvement_tolerance", options.improvement_tolerance)?;
    for (name, v) in [
        ("inner_iterations", options.inner_iterations),
        ("exchanges_per_step", options.exchanges_per_step),
    ] {
        if v == Some(0) {
            return Err(OptimError::InvalidOption {
                name: name.into(),
                value: "0".into(),
                allowed: ">= 1 or None".into(),
            });
        }
    }
    let (n, d) = (start.n_samples(), start.n_factors());
    let unit = start.unit_points();
    let rows: Vec<f64> = (0..n)
        .flat_map(|i| (0..d).map(move |j| (i, j)))
        .map(|(i, j)| unit[(i, j)])
        .collect();
    let mut state = PhiState::new(rows, n, d, options.p);
    if let Some((first, second)) = state.coincident_pair() {
        return Err(OptimError::CoincidentSamples { first, second });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);

    let n_e = n * (n - 1) / 2;
    let j_ex = options
        .exchanges_per_step
        .unwrap_or((n_e / 5).clamp(1, 50))
        .min(n_e);
    let m_in = options
        .inner_iterations
        .unwrap_or((2 * n_e * d / j_ex).clamp(1, 100));

    let phi0 = state.phi();
    let mut phi_cur = phi0;
    let mut best_x = state.x.clone();
    let mut best_phi = phi0;
    let mut threshold = options.initial_threshold * phi0;
    let mut warming = true;
    let mut was_improving = true;
    let mut accepted = 0;
    let mut best_history = Vec::with_capacity(options.outer_iterations);
    let mut threshold_history = Vec::with_capacity(options.outer_iterations);
    let mut pairs: Vec<(usize, usize)> = Vec::with_capacity(j_ex);
    let inv_p = 1.0 / options.p;

    for _ in 0..options.outer_iterations {
        let old_best = best_phi;
        let (mut n_acpt, mut n_imp) = (0usize, 0usize);
        for step in 0..m_in {
            let k = step % d;
            pairs.clear();
            while pairs.len() < j_ex {
                let a = rng.random_range(0..n);
                let b = rng.random_range(0..n - 1);
                // b skips a, so the two rows differ.
                let b = if b >= a { b + 1 } else { b };
                let pair = (a.min(b), a.max(b));
                if !pairs.contains(&pair) {
                    pairs.push(pair);
                }
            }
            let mut try_best: Option<(f64, usize, usize)> = None;
            for &(a, b) in &pairs {
                let s = state.exchange_sum(k, a, b);
                if try_best.is_none_or(|t| s < t.0) {
                    try_best = Some((s, a, b));
                }
            }
            let Some((s_try, a, b)) = try_best else {
                continue;
            };
            let phi_try = s_try.powf(inv_p);
            if phi_try - phi_cur <= threshold * rng.random::<f64>() {
                state.apply_exchange(k, a, b);
                phi_cur = state.phi();
                n_acpt += 1;
                if phi_cur < best_phi {
                    best_phi = phi_cur;
                    best_x.clone_from(&state.x);
                    n_imp += 1;
                }
            }
        }
        accepted += n_acpt;
        // Wipe the rounding drift of the running sum once per outer iteration.
        state.recompute_sum();
        phi_cur = state.phi();

        let ratio = n_acpt as f64 / m_in as f64;
        let improving = old_best - best_phi > options.improvement_tolerance * old_best;
        if improving {
            if ratio > 0.1 && n_imp < n_acpt {
                threshold *= 0.8;
            } else if !(ratio > 0.1 && n_imp == n_acpt) {
                threshold /= 0.8;
            }
        } else {
            if was_improving {
                warming = true;
            }
            if warming && ratio > 0.8 {
                warming = false;
            } else if !warming && ratio < 0.1 {
                warming = true;
            }
            if warming {
                threshold /= 0.7;
            } else {
                threshold *= 0.9;
            }
        }
        was_improving = improving;
        best_history.push(best_phi);
        threshold_history.push(threshold);
    }

    // Report phi_p of the returned design exactly (not the running sum).
    let best_state = PhiState::new(best_x, n, d, options.p);
    let final_phi = best_state.phi();
    let design = Design::from_unit_rows(start.factors(), n, &best_state.x)?;
    Ok(EseResult {
        design,
        report: EseReport {
            initial_phi_p: phi0,
            final_phi_p: final_phi,
            outer_iterations: options.outer_iterations,
            inner_iterations: m_in,
            exchanges_per_step: j_ex,
            candidates_evaluated: options.outer_iterations * m_in * j_ex,
            accepted,
            best_history,
            threshold_history,
        },
    })
}

/// Row-major unit coordinates with their pairwise squared distances and `d^-p` terms, so an
/// exchange is evaluated in O(n d).
#[derive(Debug, Clone)]
struct PhiState {
    n: usize,
    d: usize,
    p: f64,
    /// Unit coordinates, row-major `n x d`.
    x: Vec<f64>,
    /// Squared distances, `n x n` symmetric.
    sq: Vec<f64>,
    /// `d_ij^-p`, `n x n` symmetric.
    pw: Vec<f64>,
    /// `sum_{i<j} d_ij^-p`.
    sum: f64,
}

impl PhiState {
    fn new(x: Vec<f64>, n: usize, d: usize, p: f64) -> Self {
        let mut s = Self {
            n,
            d,
            p,
            x,
            sq: vec![0.0; n * n],
            pw: vec![0.0; n * n],
            sum: 0.0,
        };
        for i in 0..n {
            s.refresh_row(i);
        }
        s.recompute_sum();
        s
    }

    fn sq_dist(&self, i: usize, j: usize) -> f64 {
        let (a, b) = (
            &self.x[i * self.d..][..self.d],
            &self.x[j * self.d..][..self.d],
        );
        a.iter().zip(b).map(|(u, v)| (u - v).powi(2)).sum()
    }

    /// Recomputes row and column `i` of `sq` and `pw` from the coordinates.
    fn refresh_row(&mut self, i: usize) {
        for j in 0..self.n {
            if j != i {
                let s = self.sq_dist(i, j);
                let w = inv_pow(s, self.p);
                self.sq[i * self.n + j] = s;
                self.sq[j * self.n + i] = s;
                self.pw[i * self.n + j] = w;
                self.pw[j * self.n + i] = w;
            }
        }
    }

    fn recompute_sum(&mut self) {
        let n = self.n;
        self.sum = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| self.pw[i * n + j])
            .sum();
    }

    fn phi(&self) -> f64 {
        self.sum.powf(1.0 / self.p)
    }

    fn min_sq_distance(&self) -> f64 {
        let n = self.n;
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .map(|(i, j)| self.sq[i * n + j])
            .fold(f64::INFINITY, f64::min)
    }

    fn coincident_pair(&self) -> Option<(usize, usize)> {
        let n = self.n;
        (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .find(|&(i, j)| self.sq[i * n + j] == 0.0)
    }

    /// `sum_{i<j} d_ij^-p` after exchanging `x[a][k]` and `x[b][k]`, in O(n): only the
    /// distances from rows `a` and `b` to the others change (`d_ab` does not).
    fn exchange_sum(&self, k: usize, a: usize, b: usize) -> f64 {
        let (n, d) = (self.n, self.d);
        let (xa, xb) = (self.x[a * d + k], self.x[b * d + k]);
        let mut delta = 0.0;
        for j in 0..n {
            if j == a || j == b {
                continue;
            }
            let xj = self.x[j * d + k];
            let (ea, eb) = ((xa - xj).powi(2), (xb - xj).powi(2));
            let new_a = (self.sq[a * n + j] - ea + eb).max(0.0);
            let new_b = (self.sq[b * n + j] - eb + ea).max(0.0);
            delta += inv_pow(new_a, self.p) + inv_pow(new_b, self.p)
                - self.pw[a * n + j]
                - self.pw[b * n + j];
        }
        self.sum + delta
    }

    /// Makes the exchange; rows `a` and `b` are recomputed exactly and the sum updated by
    /// their change.
    fn apply_exchange(&mut self, k: usize, a: usize, b: usize) {
        let (n, d) = (self.n, self.d);
        let old: f64 = (0..n)
            .filter(|&j| j != a && j != b)
            .map(|j| self.pw[a * n + j] + self.pw[b * n + j])
            .sum();
        self.x.swap(a * d + k, b * d + k);
        self.refresh_row(a);
        self.refresh_row(b);
        let new: f64 = (0..n)
            .filter(|&j| j != a && j != b)
            .map(|j| self.pw[a * n + j] + self.pw[b * n + j])
            .sum();
        self.sum += new - old;
    }
}

/// Full-factorial design: every combination of `levels_per_factor[j]` equally spaced levels
/// `lower + k (upper - lower) / (L - 1)` of each factor (bounds included; the factors' own
/// `levels` field is not used). Rows in lexicographic order, the last factor varying fastest.
pub fn full_factorial(
    factors: &[Factor],
    levels_per_factor: &[usize],
) -> Result<Design, OptimError> {
    check_factors(factors)?;
    if levels_per_factor.len() != factors.len() {
        return Err(OptimError::DimensionMismatch {
            what: "levels_per_factor".into(),
            expected: factors.len(),
            got: levels_per_factor.len(),
        });
    }
    for (f, &l) in factors.iter().zip(levels_per_factor) {
        if l < 2 {
            return Err(OptimError::TooFewLevels {
                factor: f.name.clone(),
                levels: l,
            });
        }
    }
    let total = levels_per_factor
        .iter()
        .try_fold(1usize, |acc, &l| acc.checked_mul(l))
        .filter(|&t| t <= 10_000_000)
        .ok_or_else(|| OptimError::InvalidOption {
            name: "levels_per_factor".into(),
            value: format!("{levels_per_factor:?}"),
            allowed: "at most 1e7 combinations".into(),
        })?;
    let d = factors.len();
    let mut unit = vec![0.0; total * d];
    let mut idx = vec![0usize; d];
    for r in 0..total {
        for j in 0..d {
            unit[r * d + j] = idx[j] as f64 / (levels_per_factor[j] - 1) as f64;
        }
        // Odometer increment, last factor fastest.
        for j in (0..d).rev() {
            idx[j] += 1;
            if idx[j] < levels_per_factor[j] {
                break;
            }
            idx[j] = 0;
        }
    }
    Design::from_unit_rows(factors, total, &unit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn continuous3() -> Vec<Factor> {
        vec![
            Factor::continuous("a", -1.0, 2.0).unwrap(),
            Factor::continuous("b", 10.0, 20.0).unwrap(),
            Factor::continuous("c", 0.0, 1.0).unwrap(),
        ]
    }

    /// Stratum index of every entry of a column, checking it is a permutation of 0..n.
    /// Discrete columns must sit on a level (1e-9 of a level spacing: the values went through
    /// physical units and back); continuous columns are binned into the n strata.
    fn assert_latin(design: &Design) {
        let n = design.n_samples();
        let u = design.unit_points();
        for (j, f) in design.factors().iter().enumerate() {
            let mut idx: Vec<usize> = (0..n)
                .map(|i| {
                    let v = u[(i, j)];
                    if f.levels.is_some() {
                        let t = v * (n - 1) as f64;
                        assert!((t - t.round()).abs() < 1e-9, "off-level value {v}");
                        t.round() as usize
                    } else {
                        ((v * n as f64).floor() as usize).min(n - 1)
                    }
                })
                .collect();
            idx.sort_unstable();
            assert_eq!(idx, (0..n).collect::<Vec<_>>(), "column {j} is not Latin");
        }
    }

    fn fast_ese() -> EseOptions {
        EseOptions {
            outer_iterations: 20,
            ..EseOptions::default()
        }
    }

    #[test]
    fn every_lhs_uses_each_level_once_per_column() {
        for factors in [paper_factors(), continuous3()] {
            assert_latin(&random_lhs(&factors, 40, 1).unwrap());
            assert_latin(&centred_lhs(&factors, 40, 2).unwrap());
            assert_latin(&maximin_lhs(&factors, 40, 50, 3).unwrap());
            assert_latin(&optimal_lhs(&factors, 40, &fast_ese(), 4).unwrap().design);
        }
        // Small n edge case.
        assert_latin(
            &optimal_lhs(&continuous3(), 2, &fast_ese(), 5)
                .unwrap()
                .design,
        );
    }

    #[test]
    fn same_seed_gives_same_design() {
        let f = paper_factors();
        assert_eq!(
            random_lhs(&f, 40, 7).unwrap(),
            random_lhs(&f, 40, 7).unwrap()
        );
        assert_ne!(
            random_lhs(&f, 40, 7).unwrap(),
            random_lhs(&f, 40, 8).unwrap()
        );
        let c = continuous3();
        assert_eq!(
            random_lhs(&c, 40, 7).unwrap(),
            random_lhs(&c, 40, 7).unwrap()
        );
        assert_eq!(
            maximin_lhs(&f, 40, 20, 9).unwrap(),
            maximin_lhs(&f, 40, 20, 9).unwrap()
        );
        let a = optimal_lhs(&f, 40, &fast_ese(), 11).unwrap();
        let b = optimal_lhs(&f, 40, &fast_ese(), 11).unwrap();
        assert_eq!(a, b);
        assert_ne!(
            a.design,
            optimal_lhs(&f, 40, &fast_ese(), 12).unwrap().design
        );
    }

    /// The paper's problem (n = 40, d = 3, 40 levels). ESE must beat its own random start and
    /// the best of as many random Latin hypercubes as it evaluated candidates.
    #[test]
    fn ese_beats_random_start_and_maximin_at_equal_budget() {
        let f = paper_factors();
        let opts = EseOptions {
            outer_iterations: 30,
            ..EseOptions::default()
        };
        let t = Instant::now();
        let ese = optimal_lhs(&f, 40, &opts, 2024).unwrap();
        let t_ese = t.elapsed();
        let budget = ese.report.candidates_evaluated;
        let t = Instant::now();
        let mm = maximin_lhs(&f, 40, budget, 2024).unwrap();
        let t_mm = t.elapsed();
        let start = centred_lhs(&f, 40, 2024).unwrap().metrics();
        let (em, mmm) = (ese.design.metrics(), mm.metrics());
        println!(
            "ESE (J={}, M={}, outer={}, {} candidates, {} accepted, {:.3} s): {:?}",
            ese.report.exchanges_per_step,
            ese.report.inner_iterations,
            ese.report.outer_iterations,
            budget,
            ese.report.accepted,
            t_ese.as_secs_f64(),
            em
        );
        println!("random start: {start:?}");
        println!(
            "maximin best of {budget} ({:.3} s): {mmm:?}",
            t_mm.as_secs_f64()
        );
        assert!((ese.report.initial_phi_p - start.phi_p).abs() <= 1e-12 * start.phi_p);
        assert!((ese.report.final_phi_p - em.phi_p).abs() <= 1e-12 * em.phi_p);
        assert!(em.phi_p < start.phi_p);
        assert!(em.phi_p < mmm.phi_p);
        // Best-so-far history is monotone.
        assert!(ese.report.best_history.windows(2).all(|w| w[1] <= w[0]));
    }

    #[test]
    fn incremental_phi_update_equals_full_recomputation() {
        let f = continuous3();
        let d0 = random_lhs(&f, 30, 3).unwrap();
        let u = d0.unit_points();
        let (n, d) = (30, 3);
        let rows: Vec<f64> = (0..n)
            .flat_map(|i| (0..d).map(move |j| (i, j)))
            .map(|(i, j)| u[(i, j)])
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        for p in [10.0, 3.5] {
            let mut state = PhiState::new(rows.clone(), n, d, p);
            for _ in 0..500 {
                let k = rng.random_range(0..d);
                let a = rng.random_range(0..n);
                let b = (a + 1 + rng.random_range(0..n - 1)) % n;
                let predicted = state.exchange_sum(k, a, b);
                state.apply_exchange(k, a, b);
                let m = DMatrix::from_row_slice(n, d, &state.x);
                let full = phi_p(&m, p).powf(p);
                // 1e-9 relative: both are sums of ~n^2/2 positive terms, and the running sum
                // accumulates 500 updates (about 1e-13 relative drift expected).
                assert!(
                    (predicted - full).abs() <= 1e-9 * full,
                    "{predicted} vs {full}"
                );
                assert!((state.sum - full).abs() <= 1e-9 * full);
            }
        }
    }

    /// 1-D, points {1/4, 3/4}: CD2^2 = 13/12 - (2/2)(2 (1 + 1/8 - 1/32)) +
    /// (1/4)(2 * 1.25 + 2 * 1.0) = 13/12 - 35/16 + 9/8 = 1/48, which is also the integral
    /// of the squared local discrepancy (four triangles of area int_0^{1/4} x^2 = 1/192).
    #[test]
    fn cd2_two_point_1d_hand_value() {
        let m = DMatrix::from_column_slice(2, 1, &[0.25, 0.75]);
        let cd = centred_l2_discrepancy(&m);
        assert!((cd - (1.0f64 / 48.0).sqrt()).abs() < 1e-14);
        // Midpoint grid of m (even) points in 1-D: sawtooth local discrepancy of amplitude
        // 1/(2m), so CD2^2 = 1/(12 m^2).
        let g = DMatrix::from_fn(10, 1, |i, _| (i as f64 + 0.5) / 10.0);
        assert!((centred_l2_discrepancy(&g).powi(2) - 1.0 / 1200.0).abs() < 1e-14);
    }

    /// The integral definition for a product grid G^d: CD2^2 = sum over non-empty projections
    /// u of int (prod v - prod c)^2 = (1 + V)^d - 2 (1 + W)^d + (1 + C)^d, with the 1-D
    /// integrals V = int v^2 = 1/12, W = int v c, C = int c^2 of the anchored-box volume
    /// v(x) = min(x, 1 - x) and point fraction c(x), integrated exactly piece by piece. This
    /// does not use the closed-form kernel.
    fn grid_cd2_sq_by_integration(g: &[f64], d: i32) -> f64 {
        let m = g.len() as f64;
        let mut breaks: Vec<f64> = g.iter().copied().chain([0.0, 0.5, 1.0]).collect();
        breaks.sort_by(f64::total_cmp);
        breaks.dedup();
        let (mut w, mut c) = (0.0, 0.0);
        for s in breaks.windows(2) {
            let (a, b) = (s[0], s[1]);
            let mid = 0.5 * (a + b);
            // Box [0, x] below 1/2, [x, 1] above.
            let (frac, int_v) = if mid < 0.5 {
                (
                    g.iter().filter(|&&p| p <= mid).count() as f64 / m,
                    0.5 * (b * b - a * a),
                )
            } else {
                (
                    g.iter().filter(|&&p| p >= mid).count() as f64 / m,
                    0.5 * ((1.0 - a).powi(2) - (1.0 - b).powi(2)),
                )
            };
            w += frac * int_v;
            c += frac * frac * (b - a);
        }
        (1.0 + 1.0 / 12.0f64).powi(d) - 2.0 * (1.0 + w).powi(d) + (1.0 + c).powi(d)
    }

    #[test]
    fn cd2_full_grid_matches_integral_definition() {
        let ff = full_factorial(&paper_factors(), &[10, 10, 10]).unwrap();
        let g: Vec<f64> = (0..10).map(|k| k as f64 / 9.0).collect();
        let expected = grid_cd2_sq_by_integration(&g, 3).sqrt();
        let got = ff.metrics().centred_l2_discrepancy;
        // Both are O(1) sums of 1e6 terms; 1e-10 covers their rounding.
        assert!((got - expected).abs() < 1e-10, "{got} vs {expected}");
        // Midpoint grid 6 x 6.
        let g6: Vec<f64> = (0..6).map(|k| (k as f64 + 0.5) / 6.0).collect();
        let pts = DMatrix::from_fn(36, 2, |r, j| if j == 0 { g6[r / 6] } else { g6[r % 6] });
        let expected = grid_cd2_sq_by_integration(&g6, 2).sqrt();
        assert!((centred_l2_discrepancy(&pts) - expected).abs() < 1e-12);
    }

    #[test]
    fn column_correlation_of_known_designs() {
        // x = (0, 1/3, 2/3, 1), y = (0, 2/3, 1/3, 1): r = (1/2 - 1/18) / (5/9) = 0.8.
        let m = DMatrix::from_row_slice(
            4,
            2,
            &[0.0, 0.0, 1. / 3., 2. / 3., 2. / 3., 1. / 3., 1.0, 1.0],
        );
        assert!((max_abs_column_correlation(&m) - 0.8).abs() < 1e-14);
        // Reversed column: r = -1.
        let r = DMatrix::from_row_slice(3, 2, &[0.0, 1.0, 0.5, 0.5, 1.0, 0.0]);
        assert!((max_abs_column_correlation(&r) - 1.0).abs() < 1e-14);
        // A full factorial is orthogonal.
        let ff = full_factorial(&continuous3(), &[3, 4, 5]).unwrap();
        assert!(ff.metrics().max_abs_column_correlation < 1e-14);
    }

    #[test]
    fn full_factorial_count_and_coverage() {
        let f = paper_factors();
        let ff = full_factorial(&f, &[10, 10, 10]).unwrap();
        assert_eq!(ff.n_samples(), 1000);
        let u = ff.unit_points();
        let mut seen = std::collections::HashSet::new();
        for i in 0..1000 {
            let key: Vec<usize> = (0..3).map(|j| (u[(i, j)] * 9.0).round() as usize).collect();
            for j in 0..3 {
                assert!((u[(i, j)] * 9.0 - key[j] as f64).abs() < 1e-9);
            }
            assert!(seen.insert(key));
        }
        assert_eq!(seen.len(), 1000);
        // Bounds are included.
        for (j, fac) in f.iter().enumerate() {
            let col = ff.points().column(j);
            assert_eq!(col.min(), fac.lower);
            assert!((col.max() - fac.upper).abs() < 1e-9);
        }
        let mixed = full_factorial(&continuous3(), &[2, 3, 4]).unwrap();
        assert_eq!(mixed.n_samples(), 24);
        assert_eq!(mixed.point(0).unwrap(), vec![-1.0, 10.0, 0.0]);
        assert_eq!(mixed.point(1).unwrap()[2], 1.0 / 3.0);
    }

    /// Table 3 of the paper lists sample values rounded to 3 decimals; each must be one of the
    /// 40 levels of its factor.
    #[test]
    fn paper_factor_levels_reproduce_table3_values() {
        let f = paper_factors();
        let table3 = [
            [5046.154, 3502.564, 6866.667],
            [4492.308, 4374.359, 7523.077],
            [4746.154, 4938.462, 8917.949],
            [5207.692, 4476.923, 6292.308],
            [4538.462, 4169.231, 7523.077],
        ];
        for row in table3 {
            for (j, v) in row.iter().enumerate() {
                let levels = f[j].level_values().unwrap();
                assert_eq!(levels.len(), 40);
                assert!(
                    levels.iter().any(|l| (l - v).abs() < 5e-4),
                    "{v} is not a level of {}",
                    f[j].name
                );
            }
        }
        for (fac, orig) in f.iter().zip(PAPER_ORIGINAL_LEVELS) {
            assert!(fac.lower < orig && orig < fac.upper);
        }
    }

    #[test]
    fn bad_input_gives_typed_errors() {
        let f = paper_factors();
        assert_eq!(
            random_lhs(&f, 1, 0),
            Err(OptimError::TooFewSamples { samples: 1 })
        );
        assert!(matches!(
            random_lhs(&f, 39, 0),
            Err(OptimError::LevelsMismatch {
                levels: 40,
                samples: 39,
                ..
            })
        ));
        assert!(matches!(
            Factor::continuous("x", 1.0, 1.0),
            Err(OptimError::InvalidBounds { .. })
        ));
        assert!(matches!(
            Factor::continuous("x", f64::NAN, 1.0),
            Err(OptimError::InvalidBounds { .. })
        ));
        assert!(matches!(
            Factor::discrete("x", 0.0, 1.0, 1),
            Err(OptimError::TooFewLevels { .. })
        ));
        assert_eq!(random_lhs(&[], 10, 0), Err(OptimError::NoFactors));
        assert!(matches!(
            full_factorial(&f, &[10, 1, 10]),
            Err(OptimError::TooFewLevels { .. })
        ));
        assert!(matches!(
            full_factorial(&f, &[10, 10]),
            Err(OptimError::DimensionMismatch { .. })
        ));
        let bad = DMatrix::from_row_slice(2, 1, &[0.5, f64::NAN]);
        let c = vec![Factor::continuous("x", 0.0, 1.0).unwrap()];
        assert!(matches!(
            Design::new(c.clone(), bad),
            Err(OptimError::NonFinite { .. })
        ));
        let out = DMatrix::from_row_slice(2, 1, &[0.5, 1.5]);
        assert!(matches!(
            Design::new(c.clone(), out),
            Err(OptimError::OutOfBounds { sample: 1, .. })
        ));
        let dup = Design::new(c, DMatrix::from_row_slice(2, 1, &[0.5, 0.5])).unwrap();
        assert_eq!(dup.metrics().phi_p, f64::INFINITY);
        assert!(matches!(
            ese_optimize(&dup, &EseOptions::default(), 0),
            Err(OptimError::CoincidentSamples { .. })
        ));
        let opts = EseOptions {
            p: 0.5,
            ..EseOptions::default()
        };
        assert!(matches!(
            optimal_lhs(&f, 40, &opts, 0),
            Err(OptimError::InvalidOption { .. })
        ));
    }
}
