//! How far to trust a calibration where its samples did not go: the predicted error of |h_c|
//! over the whole sphere of directions, and the parameters' uncertainty.
//!
//! The fit is a least-squares problem in the nine parameters θ of the ellipsoid (U upper
//! triangular, centre c; `crate::refine`): near the optimum its estimate scatters as
//! Σ = s² τ (JᵀJ)⁻¹, J the gradient of the radial residuals, s² their variance and τ the
//! inflation of a sum of time-correlated residuals over independent ones. The calibrated
//! magnitude of a reading in direction u (a unit vector of the calibrated frame) is
//! B |U (h − c)|; to first order its error is gᵀ δθ with g = B ∂|U (h − c)|/∂θ at the point
//! h = c + U⁻¹u of the fitted ellipsoid, of variance gᵀ Σ g. Over directions spread evenly on
//! the whole sphere, the root mean of that variance is the predicted RMS error, and the 95th
//! percentile of its square root the predicted p95. The error is against the calibration's own
//! B: what its JSON claims, |h_c| = B in every orientation.
//!
//! Logs in time order carry correlated noise (a sensor's bandwidth, repeats of a slow sensor,
//! hand motion): sums of the scores ψ = r ∂r/∂θ over batches of consecutive samples then vary
//! more than their count explains. The predicted variance is taken from the sandwich
//! (JᵀJ)⁻¹ Ω (JᵀJ)⁻¹ with Ω the sum of the batch sums' outer products, over the longest
//! power-of-two batches that leave at least [`MIN_BATCHES`] of them (batch means, which also
//! take in a lack of fit that moves with time); τ is its ratio to the independent-noise
//! prediction, at least 1, and the effective number of samples is n/τ.
//!
//! Real logs add two things the batches miss (measured on real recordings, tests/holdout.rs).
//! Samples alike in direction but apart in time (a rest, a region passed twice) are not
//! independent either: the scores are clustered by direction cell too (two-way clustering, Ω =
//! Ω_batches + Ω_cells − Ω_both, each sum scaled by G / (G − k) for the k parameters its G
//! clusters lose, never below the batches' alone). And residuals vary with direction beyond
//! any ellipsoid: a misfit of spherical-harmonic degrees 3 and 4 is estimated from the residuals
//! and propagated into Σ ([`harmonics`], `misfit`). The error's 90 % bound
//! ([`Uncertainty::upper`]) is what acceptance is judged by.
//!
//! The prediction is first order: it holds while the parameters' scatter is small enough for the
//! residuals to stay linear in it. Where it cannot be trusted it says so ([`Doubt`]): when JᵀJ is
//! too ill-conditioned to invert, and when a step of two standard deviations along the least
//! determined direction of θ raises the cost by a factor far from the quadratic prediction (the
//! cost is not a bowl over the range the parameters scatter in). Two passes in all: JᵀJ and the cost first, then the batch sums with the check.

use core::f64::consts::FRAC_1_SQRT_2;
use core::fmt;

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen};

use crate::choice::{FieldReference, FitKind};
use crate::error::Error;
use crate::executor::CHUNK;
// The passes' traits live with the executor; here for the callers of `estimate`.
pub use crate::executor::{Accumulate, Chunked, Serial, Visit};
use crate::math;
use crate::metrics::{COVERAGE_CELLS, SphereGrid, fibonacci_direction};
use crate::refine::{self, Params};
use crate::residuals::{LANES, Lanes, Normal, Residuals, dot, push_block_into, radial_lanes, residual_block, triangle};

/// The quantile of the error that [`Uncertainty::upper`] gives.
pub const UPPER_QUANTILE: f64 = 0.9;

/// The standard normal quantile of [`UPPER_QUANTILE`].
const UPPER_Z: f64 = 1.281_551_565_544_600_5;

/// The [`UPPER_QUANTILE`] quantile of χ²_ν / ν (Wilson–Hilferty; ν need not be whole).
fn chi_square_quantile_per_degree(nu: f64) -> f64 {
    let h = 2.0 / (9.0 * nu);
    libm::pow((1.0 - h + UPPER_Z * math::sqrt(h)).max(0.0), 3.0)
}

/// Directions over which the prediction is averaged (a Fibonacci lattice on the whole sphere).
pub const DIRECTIONS: usize = refine::DIRECTIONS;
/// Fewest batches the batch length must leave (the batch sums' scatter estimate has about
/// 1/√(batches / 2) relative error: 25 % with 32).
pub const MIN_BATCHES: usize = 32;
/// Condition number of the scaled JᵀJ beyond which its inverse is not trusted.
pub const MAX_CONDITION: f64 = 1e10;
/// How far (as a factor either way) the cost may rise from its quadratic prediction at two
/// standard deviations before the linearisation is doubted.
pub const MAX_CURVATURE_RATIO: f64 = 2.0;

/// Why a prediction cannot be trusted.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(tag = "kind", rename_all = "snake_case")
)]
pub enum Doubt {
    /// JᵀJ is too ill-conditioned to invert: some combination of the parameters is not
    /// determined by the samples (a plane, a narrow arc).
    IllConditioned {
        /// Its condition number after scaling to unit diagonal.
        condition: f64,
    },
    /// The cost is not quadratic over the parameters' scatter: a step of two standard
    /// deviations along the least determined direction raised it `ratio` times the quadratic
    /// prediction. The parameters move far, and not linearly, under a small change of the data.
    Nonlinear {
        /// Actual over predicted rise of the cost.
        ratio: f64,
    },
    /// Held out in turn, regions of the directions visited were missed by the calibrations
    /// fitted without them by `ratio` times the error those predicted there
    /// (`validation::hold_out_regions`): the prediction is too low for these samples.
    MissedHeldOut {
        /// Observed over predicted error on the held-out regions.
        ratio: f64,
        /// Regions held out.
        regions: usize,
    },
}

impl fmt::Display for Doubt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Doubt::IllConditioned { condition } => write!(
                f,
                "the samples leave some combination of the parameters undetermined (condition number {condition:.1e})"
            ),
            Doubt::Nonlinear { ratio } => write!(
                f,
                "the fit is not linear over the range its parameters scatter in (the cost rose {ratio:.2} times its \
                 first-order prediction two standard deviations out)"
            ),
            Doubt::MissedHeldOut { ratio, regions } => write!(
                f,
                "held out in turn, {regions} regions of the directions visited were missed by {ratio:.1} times the error \
                 predicted there by the fit on the others: the prediction is too low for these samples"
            ),
        }
    }
}

/// The predicted accuracy of a calibration, in the units of its samples (1σ figures).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Uncertainty {
    /// Predicted RMS error of |h_c| − B over directions covering the whole sphere.
    pub rms: f64,
    /// Predicted 95th percentile over those directions of the error's standard deviation.
    pub p95: f64,
    /// The upper bound that acceptance is judged by: the [`UPPER_QUANTILE`] quantile of the RMS
    /// error over the whole sphere, over the calibrations that recordings like this one would
    /// give. One calibration's error scatters about `rms` as the norm of a few Gaussian modes:
    /// the fewer modes carry it, the wider (1.6 `rms` for one mode, towards `rms` for many).
    #[cfg_attr(feature = "serde", serde(default))]
    pub upper: f64,
    /// Standard deviation of each component of the offset b.
    pub offset: [f64; 3],
    /// Relative standard deviation of the gains (the diagonal of the shape's triangular factor).
    pub gains: [f64; 3],
    /// Standard deviation, in radians, of the non-orthogonality angles (xy, xz, yz: the
    /// off-diagonal of the triangular factor over its row's diagonal).
    pub nonorthogonality: [f64; 3],
    /// Standard deviation of B, when B comes from the fit (the mean radius); `None` when B was
    /// given or is the median of the raw norms.
    pub field: Option<f64>,
    /// The part of `rms` that is the automatic fit's lack of fit (see `fit::choose_fit`); 0 for
    /// a kind asked for, whose prediction assumes the kind is right.
    pub lack_of_fit: f64,
    /// RMS radial residual of the samples from the fitted ellipsoid.
    pub noise: f64,
    /// Samples the prediction used (outliers left out).
    pub samples: usize,
    /// The number of independent samples they are worth: `samples` / τ.
    pub effective_samples: f64,
    /// Why the first-order prediction cannot be trusted, if it cannot; treat it as unknown then.
    pub doubt: Option<Doubt>,
    /// The orientations whose visit would most lower the predicted error.
    pub guidance: Guidance,
    /// Σ, the covariance of the nine parameters θ (U's upper triangle, then c; see
    /// `crate::refine`) in the units of U and c, for [`Uncertainty::error_at`]. Not in the JSON.
    #[cfg_attr(feature = "serde", serde(skip, default))]
    pub covariance: [[f64; 9]; 9],
}

impl Uncertainty {
    /// True when the prediction can be trusted ([`doubt`](Self::doubt) is `None`).
    pub fn trusted(&self) -> bool {
        self.doubt.is_none()
    }

    /// The predicted standard deviation of the error of |h_c| in direction `direction` (a unit
    /// vector of the calibrated frame of `cal`, the calibration this was estimated for), sample
    /// units; statistical error only. NaN when the covariance is not known (read from JSON).
    pub fn error_at(&self, cal: &Affine, direction: [f64; 3]) -> f64 {
        let Ok(p) = parameters(cal) else { return f64::NAN };
        let u = refine::upper(&p);
        let Some(u_inv) = u.try_inverse() else { return f64::NAN };
        if self.covariance.iter().flatten().all(|&x| x == 0.0) {
            return f64::NAN;
        }
        let sigma = SMatrix::<f64, 9, 9>::from_fn(|i, j| self.covariance[i][j]);
        // The calibrated frame of M is U's up to a rotation (none for a triangular M): the same
        // reading, h − c = M⁻¹ v = U⁻¹ w.
        let Some(m_inv) = Matrix3::from_fn(|i, j| cal.matrix[i][j]).try_inverse() else { return f64::NAN };
        let w = u * m_inv * nalgebra::Vector3::from(direction);
        let w = w / w.norm();
        let g = refine::magnitude_gradient(&u, &u_inv, [w[0], w[1], w[2]]) * cal.field;
        math::sqrt((g.transpose() * sigma * g)[(0, 0)].max(0.0))
    }
}

/// The scores ψ = r ∂r/∂θ summed over consecutive batches of one length (by input index), and
/// the sum over batches of S_bᵀ A S_b: with A = Σ₀ W Σ₀ (Σ₀ = (JᵀJ)⁻¹, W the mean over
/// directions of g gᵀ) that is the mean predicted variance of |h_c| of the sandwich Σ₀ Ω Σ₀,
/// Ω = Σ_b S_b S_bᵀ (batch means: one pass, no storage of the samples).
struct BatchScores {
    a: SMatrix<f64, 9, 9>,
    /// log2 of the batch length.
    level: u32,
    batch: Option<usize>,
    variance: f64,
    /// The cells the open batch touched (its scores summed by cell are in the [`CellRows`]).
    touched: u128,
    /// Σ over batches and cells of the batch's cell sums' quadratic forms (the intersection of
    /// the two clusterings).
    both: f64,
    /// The scores summed by direction cell over the closed batches.
    cells: [[f64; 9]; COVERAGE_CELLS],
}

impl BatchScores {
    /// Batches of 2^`level` samples ([`BatchScores::level`]), weighed by `a`.
    fn new(a: SMatrix<f64, 9, 9>, level: u32) -> Self {
        Self { a, level, batch: None, variance: 0.0, touched: 0, both: 0.0, cells: [[0.0; 9]; COVERAGE_CELLS] }
    }

    /// The longest power-of-two batch length that leaves at least [`MIN_BATCHES`] of `n`
    /// samples (one sample when there are fewer), at most a chunk of the passes (2¹⁶ samples:
    /// batches never straddle two chunks).
    fn level(n: usize) -> u32 {
        (1..=CHUNK.trailing_zeros()).take_while(|&j| n >> j >= MIN_BATCHES).last().unwrap_or(0)
    }

    /// Closes the open batch: its sum is that of its cells' sums (in `rows`, cleared here),
    /// which also add to the cells' totals (each score is added once per sample, to its batch's
    /// cell).
    fn close(&mut self, rows: &mut CellRows) {
        let mut open = SVector::<f64, 9>::zeros();
        while self.touched != 0 {
            let cell = self.touched.trailing_zeros() as usize;
            self.touched &= self.touched - 1;
            let scores = &mut rows[cell][row::SCORE..row::SCORE + 9];
            let s = SVector::<f64, 9>::from_column_slice(scores);
            self.both += (s.transpose() * self.a * s)[(0, 0)];
            open += s;
            for (t, x) in self.cells[cell].iter_mut().zip(s.iter()) {
                *t += x;
            }
            scores.fill(0.0);
        }
        self.variance += (open.transpose() * self.a * open)[(0, 0)];
    }

    /// Enters sample `index` in direction cell `cell` (its score is added to `rows` after):
    /// the batch before is closed when this sample begins another.
    #[inline(always)]
    fn enter(&mut self, index: usize, cell: usize, rows: &mut CellRows) {
        let batch = index >> self.level;
        if self.batch.is_some_and(|b| b != batch) {
            self.close(rows);
        }
        self.batch = Some(batch);
        self.touched |= 1 << cell;
    }

    /// The sums from the batches: over batches, over the batches' cells, and each cell's total.
    fn finish(&mut self, rows: &mut CellRows) -> (f64, f64, [[f64; 9]; COVERAGE_CELLS]) {
        self.close(rows);
        (self.variance, self.both, self.cells)
    }
}

/// Where a sample's terms sit in its row of [`CellRows`] ([`rows_lanes`]).
mod row {
    /// ∂r/∂θ, 9 terms.
    pub const JACOBIAN: usize = 0;
    /// The residual r.
    pub const RESIDUAL: usize = 9;
    /// The unit direction y / ρ, 3 terms.
    pub const DIRECTION: usize = 10;
    /// 1 (the count).
    pub const COUNT: usize = 13;
    /// The score less the mean score, 9 terms (summed over the open batch only).
    pub const SCORE: usize = 14;
    /// Terms in a row: the last is 0, so that a row is whole vectors of 2, 4 or 8.
    pub const LEN: usize = 24;
}

/// Per direction cell, the sums of pass 2 in [`row`]'s order: what the misfit estimate needs
/// ([`CellSums`]) over every sample, and the scores over the open batch.
type CellRows = [[f64; row::LEN]; COVERAGE_CELLS];

/// Pass 2: the batch sums of the scores (less their mean), and the cost at θ ± a step.
struct Scatter {
    u: [f64; 6],
    c: [f64; 3],
    lanes: Lanes,
    scratch: Residuals,
    lanes_out: RowLanes,
    mean_score: [f64; 9],
    batches: BatchScores,
    variance: f64,
    both: f64,
    /// The scores summed by direction cell (of U (h − c), on the coverage grid).
    cells: [[f64; 9]; COVERAGE_CELLS],
    /// Per cell: the residuals' gradients, the residuals, the unit directions, the count, and
    /// the open batch's scores.
    rows: CellRows,
    grid: SphereGrid,
    /// U's triangle and c at θ + step and θ − step, when the linearisation is checked.
    check: Option<[([f64; 6], [f64; 3]); 2]>,
    costs: [f64; 2],
}

impl Scatter {
    /// The two-way clustered sum of the scores (time batches and direction cells, less what
    /// both count) and the time batches' sum alone: (time, two-way). Each clustering's sum of G
    /// residual scores is short by about k/G of its expectation (the fit absorbs k degrees of
    /// freedom), so it is scaled back by G / (G − k); with too few cells the direction clustering
    /// says nothing, and the batches alone are used. Closes the batches.
    fn clustered(&mut self, a: &SMatrix<f64, 9, 9>, k: usize, n: usize, level: u32) -> (f64, f64) {
        let (last, last_both, last_cells) = self.batches.finish(&mut self.rows);
        let (in_time, both) = (self.variance + last, self.both + last_both);
        let (mut in_direction, mut cells) = (0.0, 0usize);
        for (total, last) in self.cells.iter().zip(&last_cells) {
            let s = SVector::<f64, 9>::from(*total) + SVector::<f64, 9>::from(*last);
            if s.iter().all(|&x| x == 0.0) {
                continue;
            }
            in_direction += (s.transpose() * a * s)[(0, 0)];
            cells += 1;
        }
        let corrected = |sum: f64, clusters: usize| sum * clusters as f64 / (clusters - k) as f64;
        let batches = n.div_ceil(1 << level);
        let in_time = if batches > k { corrected(in_time, batches) } else { in_time };
        // The two-way sum is a difference of three noisy sums: it may not fall below what the
        // time batches alone show.
        let scattered =
            if cells > k + 1 { (in_time + corrected(in_direction, cells) - both).max(in_time) } else { in_time };
        (in_time, scattered)
    }

    fn flush(&mut self) {
        let n = self.lanes.len;
        if n == 0 {
            return;
        }
        let out = &mut self.scratch;
        residual_block(&self.u, self.c, &self.lanes.xyz, n, out);
        let Residuals { r, j, dist, y, rho } = out;
        // What each sample adds, lane by lane; then added one sample at a time, in order.
        let RowLanes { rows, cell } = &mut self.lanes_out;
        self.grid.cells_of([&y[0], &y[1], &y[2]], rho, n, cell);
        rows_lanes(j, r, y, rho, &self.mean_score, n, rows);
        add_rows(&mut self.batches, &mut self.rows, rows, cell, dist, &self.lanes.index, n);
        if let Some(check) = self.check {
            for (cost, (u, c)) in self.costs.iter_mut().zip(check) {
                radial_lanes(&u, c, &self.lanes.xyz, n, &mut out.r);
                *cost += dot(&out.r, &out.r, n);
            }
        }
        self.lanes.len = 0;
    }
}

impl Accumulate for Scatter {
    fn push(&mut self, index: usize, h: [f64; 3]) {
        if self.lanes.push(index, h) {
            self.flush();
        }
    }
    fn push_block(&mut self, start: usize, xyz: [&[f64]; 3], outliers: Option<&[bool]>) {
        push_block_into(self, |a| &mut a.lanes, Self::flush, start, xyz, outliers);
    }
    fn merge(&mut self, mut next: Self) {
        next.flush();
        let (variance, both, cells) = next.batches.finish(&mut next.rows);
        self.variance += variance + next.variance;
        self.both += both + next.both;
        for ((a, b), c) in self.cells.iter_mut().zip(&next.cells).zip(&cells) {
            for k in 0..9 {
                a[k] += b[k] + c[k];
            }
        }
        for (a, b) in self.rows.iter_mut().zip(&next.rows) {
            for k in row::JACOBIAN..row::SCORE {
                a[k] += b[k];
            }
        }
        self.costs[0] += next.costs[0];
        self.costs[1] += next.costs[1];
    }
}

/// Per lane, what a sample adds in pass 2 ([`row`]'s terms) and its cell. Kept by the pass
/// between its blocks.
struct RowLanes {
    rows: [[f64; row::LEN]; LANES],
    cell: [u8; LANES],
}

impl RowLanes {
    fn new() -> Self {
        Self { rows: [[0.0; row::LEN]; LANES], cell: [0; LANES] }
    }
}

/// [`RowLanes`]' rows of the first `n` lanes: ∂r/∂θ, r, y / ρ, 1 and the score less its mean.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
// The kernel's arrays one by one: a vector loop over lanes wants each its own slice.
#[allow(clippy::too_many_arguments)]
fn rows_lanes(
    j: &[[f64; LANES]; 9],
    r: &[f64; LANES],
    y: &[[f64; LANES]; 3],
    rho: &[f64; LANES],
    mean_score: &[f64; 9],
    n: usize,
    rows: &mut [[f64; row::LEN]; LANES],
) {
    for (l, out) in rows.iter_mut().enumerate().take(n.min(LANES)) {
        for a in 0..9 {
            out[row::JACOBIAN + a] = j[a][l];
            out[row::SCORE + a] = j[a][l] * r[l] - mean_score[a];
        }
        out[row::RESIDUAL] = r[l];
        for k in 0..3 {
            out[row::DIRECTION + k] = y[k][l] / rho[l];
        }
        out[row::COUNT] = 1.0;
    }
}

/// Adds the first `n` lanes' `rows` to their cells' sums one sample after the other, each
/// entered in its time batch first; a sample at the centre (distance 0) adds nothing. A row
/// is added as whole vectors: term by term the same additions in the same order.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn add_rows(
    batches: &mut BatchScores,
    sums: &mut CellRows,
    rows: &[[f64; row::LEN]; LANES],
    cell: &[u8; LANES],
    dist: &[f64; LANES],
    index: &[usize; LANES],
    n: usize,
) {
    for l in 0..n.min(LANES) {
        if dist[l] == 0.0 {
            continue;
        }
        let c = usize::from(cell[l]);
        batches.enter(index[l], c, sums);
        for (s, x) in sums[c].iter_mut().zip(&rows[l]) {
            *s += x;
        }
    }
}

/// The sums of one direction cell that the misfit estimate needs ([`misfit`]).
#[derive(Debug)]
struct CellSums {
    jacobian: [f64; 9],
    residual: f64,
    direction: [f64; 3],
    count: f64,
}

/// Spherical harmonics of the misfit model: degrees 3 and 4 (7 + 9).
pub const HARMONICS: usize = 16;

/// The real spherical harmonics of degrees 3 and 4 at unit vector `u`, each up to a constant:
/// the shapes of the misfit the prediction carries (and the simulator's, in tests/lib.rs).
pub fn harmonics(u: [f64; 3]) -> [f64; HARMONICS] {
    let [x, y, z] = u;
    let (x2, y2, z2) = (x * x, y * y, z * z);
    [
        y * (3.0 * x2 - y2),
        x * y * z,
        y * (5.0 * z2 - 1.0),
        z * (5.0 * z2 - 3.0),
        x * (5.0 * z2 - 1.0),
        z * (x2 - y2),
        x * (x2 - 3.0 * y2),
        x * y * (x2 - y2),
        y * z * (3.0 * x2 - y2),
        x * y * (7.0 * z2 - 1.0),
        y * z * (7.0 * z2 - 3.0),
        35.0 * z2 * z2 - 30.0 * z2 + 3.0,
        x * z * (7.0 * z2 - 3.0),
        (x2 - y2) * (7.0 * z2 - 1.0),
        x * z * (x2 - 3.0 * y2),
        x2 * (x2 - 3.0 * y2) - y2 * (3.0 * x2 - y2),
    ]
}

/// 1 / RMS over the sphere of each of [`harmonics`] (over [`DIRECTIONS`] directions).
fn harmonic_scales() -> [f64; HARMONICS] {
    let mut square = [0.0; HARMONICS];
    for i in 0..DIRECTIONS {
        for (s, v) in square.iter_mut().zip(harmonics(fibonacci_direction(i, DIRECTIONS))) {
            *s += v * v / DIRECTIONS as f64;
        }
    }
    square.map(|s| 1.0 / math::sqrt(s))
}

/// The part of the predicted variance (mean over the sphere, sample units squared) that a misfit
/// the ellipsoid cannot follow adds, and its covariance of θ.
///
/// Real sensors' residuals vary with direction beyond any ellipsoid (a small share of their
/// variance: most of it is noise, which averages out), and a fit on part of the sphere turns
/// that smooth misfit into parameter errors that grow where it did not go. The misfit is
/// modelled as m(u) = Σ a_j φ_j(u) over the spherical harmonics of degrees 3 and 4 (orthonormal
/// on the sphere), the coefficients drawn with variance s² each, which is rotation invariant. The
/// residuals show the part of m the ellipsoid cannot absorb, (I − H) Φ a: its explained sum of
/// squares is ŝ² tr(Φᵀ(I − H)Φ) plus noise, σ²τ per kept dimension, which gives ŝ² (a method of
/// moments; 0 when the noise explains it). The parameters then move by δθ = Σ₀ JᵀΦ a, of
/// covariance ŝ² Σ₀ JᵀΦ ΦᵀJ Σ₀. Sums are taken per direction cell (the harmonics at the cell's
/// mean direction): degree 4 varies over 45°, the cells are 20° across.
fn misfit(
    cells: &[CellSums; COVERAGE_CELLS],
    sigma0: &SMatrix<f64, 9, 9>,
    w: &SMatrix<f64, 9, 9>,
    noise: f64,
) -> (f64, SMatrix<f64, 9, 9>) {
    let scales = harmonic_scales();
    let mut phi_phi = SMatrix::<f64, HARMONICS, HARMONICS>::zeros();
    let mut j_phi = SMatrix::<f64, 9, HARMONICS>::zeros();
    let mut phi_r = SVector::<f64, HARMONICS>::zeros();
    for c in cells.iter().filter(|c| c.count > 0.0) {
        let norm = math::norm(c.direction);
        if !(norm > 0.0) {
            continue;
        }
        let u = c.direction.map(|x| x / norm);
        let h = harmonics(u);
        let phi = SVector::<f64, HARMONICS>::from_fn(|i, _| h[i] * scales[i]);
        phi_phi += phi * phi.transpose() * c.count;
        j_phi += SVector::<f64, 9>::from(c.jacobian) * phi.transpose();
        phi_r += phi * c.residual;
    }
    // Φᵀ(I − H)Φ, with H the kind's hat matrix J Σ₀ Jᵀ.
    let left = phi_phi - j_phi.transpose() * sigma0 * j_phi;
    let eig = SymmetricEigen::new((left + left.transpose()) * 0.5);
    let top = eig.eigenvalues.max();
    let (mut explained, mut kept, mut trace) = (0.0, 0.0, 0.0);
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        if !(l > 1e-9 * top) {
            continue;
        }
        let p = eig.eigenvectors.column(i).dot(&phi_r);
        explained += p * p / l;
        kept += 1.0;
        trace += l;
    }
    if !(trace > 0.0) {
        return (0.0, SMatrix::zeros());
    }
    let s2 = ((explained - noise * kept) / trace).max(0.0);
    let spread = sigma0 * j_phi;
    let covariance = spread * spread.transpose() * s2;
    ((w * covariance).trace(), covariance)
}

/// The parameters (U, c) of a calibration: the ellipsoid it maps onto the sphere of radius B.
pub(crate) fn parameters(cal: &Affine) -> Result<Params, Error> {
    let m = Matrix3::from_fn(|i, j| cal.matrix[i][j]) / cal.field;
    let u = (m.transpose() * m)
        .cholesky()
        .ok_or(Error::SolverFailed { step: "the uncertainty (M is singular)" })?
        .l()
        .transpose();
    Ok(Params::from_column_slice(&[
        u[(0, 0)],
        u[(0, 1)],
        u[(0, 2)],
        u[(1, 1)],
        u[(1, 2)],
        u[(2, 2)],
        cal.offset[0],
        cal.offset[1],
        cal.offset[2],
    ]))
}

/// The calibration h_c = M (h_r − b) whose accuracy is estimated (M row-major; b and B in
/// sample units), and the ellipsoid kind it was fitted as.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    /// M, row-major.
    pub matrix: [[f64; 3]; 3],
    /// b.
    pub offset: [f64; 3],
    /// B.
    pub field: f64,
    /// The kind whose parameters were fitted.
    pub fit: FitKind,
}

/// The predicted accuracy of `cal` (B as `field` says) from the samples it was fitted on, with
/// their indices in time order (outliers left out), whose directions cover `coverage` (0..=1)
/// of the sphere (for the size of a visit in the guidance): two passes over them. See the [module
/// documentation](self). `Calibration::uncertainty` calls it.
pub fn estimate(
    cal: &Affine,
    field: FieldReference,
    coverage: f64,
    samples: &impl Visit,
) -> Result<Uncertainty, Error> {
    let p = parameters(cal)?;
    let (basis, k) = refine::basis(cal.fit);
    let u = refine::upper(&p);
    let u_inv = u.try_inverse().ok_or(Error::SolverFailed { step: "the uncertainty (U is singular)" })?;
    let c = [p[6], p[7], p[8]];

    // Pass 1: the cost and JᵀJ.
    let mut first = samples.visit(&|| Normal::new(&u, c));
    first.flush();
    let Normal { jtj, jtr, rss, n, extent, .. } = first;
    if n <= k {
        return Err(Error::TooFewSamples { got: n, need: k + 1, fit: cal.fit });
    }
    let s2 = rss / (n - k) as f64;
    // The scores' mean (zero at the least-squares optimum, not after the bias step), left out
    // of the batch sums.
    let mean_score = jtr.map(|x| x / n as f64);

    let Inverted { sigma0, least, least_eigenvalue: lo, doubt } = invert(&jtj, &basis, k);
    let mut doubt = doubt;

    // W, the mean over the directions of g gᵀ (g = B ∂|U (h − c)|/∂θ).
    let w = refine::sphere_weights(&p) * (cal.field * cal.field);
    let independent = s2 * (w * sigma0).trace();

    // Pass 2: the batch sums of the scores, and the cost two standard deviations either way
    // along the least determined direction (the linearisation check).
    let (a, level) = (sigma0 * w * sigma0, BatchScores::level(n));
    let check = doubt.is_none().then(|| probes(&p, &(least * (2.0 * math::sqrt(s2 / lo)))));
    let mut second = samples.visit(&|| Scatter {
        u: triangle(&u),
        c,
        lanes: Lanes::new(),
        scratch: Residuals::new(),
        lanes_out: RowLanes::new(),
        mean_score,
        batches: BatchScores::new(a, level),
        variance: 0.0,
        both: 0.0,
        cells: [[0.0; 9]; COVERAGE_CELLS],
        rows: [[0.0; row::LEN]; COVERAGE_CELLS],
        grid: SphereGrid::new(),
        check,
        costs: [0.0; 2],
    });
    second.flush();
    let (in_time, scattered) = second.clustered(&a, k, n, level);
    // At least 1: batch sums smaller than independent ones are within the estimate's own scatter
    // (about 25 % with 32 batches), and n / τ must not exceed n.
    let tau = if independent > 0.0 { (scattered / independent).max(1.0) } else { 1.0 };
    if doubt.is_none() {
        doubt = nonlinearity(second.costs, rss, s2, extent);
    }
    // The noise in the misfit's explained sum of squares: white, or correlated in time (the
    // direction clusters would count the misfit itself as noise).
    let tau_time = if independent > 0.0 { (in_time / independent).max(1.0) } else { 1.0 };
    let shape = second.rows.map(|r| CellSums {
        jacobian: core::array::from_fn(|a| r[row::JACOBIAN + a]),
        residual: r[row::RESIDUAL],
        direction: core::array::from_fn(|k| r[row::DIRECTION + k]),
        count: r[row::COUNT],
    });
    let (misfit_variance, misfit_covariance) = misfit(&shape, &sigma0, &w, s2 * tau_time);
    let sigma = sigma0 * (s2 * tau) + misfit_covariance;
    // A visit: as many samples as the log has per cell of the coverage grid it reached.
    let cells = libm::round(coverage * crate::metrics::COVERAGE_CELLS as f64).max(1.0);
    let visit = n as f64 / cells;
    let guidance = guide(&u, &u_inv, c, sigma0, w, s2 * tau, visit);

    let (offset, gains, nonorthogonality) = parameter_spreads(&p, &sigma);
    Ok(Uncertainty {
        upper: upper_bound(&w, &sigma),
        rms: math::sqrt((independent * tau + misfit_variance).max(0.0)),
        p95: p95_over_sphere(&u, &u_inv, &sigma, cal.field),
        offset,
        gains,
        nonorthogonality,
        field: field_sd(field, &p, &sigma, cal.field),
        lack_of_fit: 0.0,
        noise: math::sqrt(rss / n as f64),
        samples: n,
        effective_samples: n as f64 / tau,
        doubt,
        guidance,
        covariance: core::array::from_fn(|i| core::array::from_fn(|j| sigma[(i, j)])),
    })
}

/// The 1σ of the offset, of the gains (relative) and of the non-orthogonality angles from the
/// covariance `sigma` of the parameters `p`.
fn parameter_spreads(p: &Params, sigma: &SMatrix<f64, 9, 9>) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let sd = |a: usize| math::sqrt(sigma[(a, a)].max(0.0));
    // A ratio x/y: its variance to first order from the covariance of x and y.
    let ratio_sd = |x: usize, y: usize| {
        let (px, py) = (p[x], p[y]);
        let (gx, gy) = (1.0 / py, -px / (py * py));
        math::sqrt((gx * gx * sigma[(x, x)] + 2.0 * gx * gy * sigma[(x, y)] + gy * gy * sigma[(y, y)]).max(0.0))
    };
    (
        [sd(6), sd(7), sd(8)],
        [sd(0) / p[0], sd(3) / p[3], sd(5) / p[5]],
        [ratio_sd(1, 0), ratio_sd(2, 0), ratio_sd(4, 3)],
    )
}

/// The figures of a calibration whose ellipsoid parameters θ (U, c) have the covariance `sigma`,
/// found otherwise than by the ellipsoid fit (`crate::reference`): the same error of |h_c| over
/// the whole sphere and the same 90 % bound. `samples` were used, worth `samples` / `tau`; no
/// guidance, no misfit term, B given.
pub(crate) fn of_affine(
    cal: &Affine,
    sigma: &SMatrix<f64, 9, 9>,
    doubt: Option<Doubt>,
    samples: usize,
    tau: f64,
) -> Result<Uncertainty, Error> {
    let p = parameters(cal)?;
    let u = refine::upper(&p);
    let u_inv = u.try_inverse().ok_or(Error::SolverFailed { step: "the uncertainty (U is singular)" })?;
    let known = doubt.is_none() && sigma.iter().all(|x| x.is_finite());
    let sigma = if known { *sigma } else { SMatrix::zeros() };
    let doubt = doubt.or((!known).then_some(Doubt::IllConditioned { condition: f64::INFINITY }));
    let w = refine::sphere_weights(&p) * (cal.field * cal.field);
    let (offset, gains, nonorthogonality) = parameter_spreads(&p, &sigma);
    Ok(Uncertainty {
        rms: math::sqrt((w * sigma).trace().max(0.0)),
        p95: p95_over_sphere(&u, &u_inv, &sigma, cal.field),
        upper: upper_bound(&w, &sigma),
        offset,
        gains,
        nonorthogonality,
        field: None,
        lack_of_fit: 0.0,
        noise: 0.0,
        samples,
        effective_samples: samples as f64 / tau,
        doubt,
        guidance: Guidance::default(),
        covariance: core::array::from_fn(|i| core::array::from_fn(|j| sigma[(i, j)])),
    })
}

/// U's triangle and c at θ + step and θ − step: where pass 2 evaluates the cost.
fn probes(p: &Params, step: &Params) -> [([f64; 6], [f64; 3]); 2] {
    [p + step, p - step].map(|q| (triangle(&refine::upper(&q)), [q[6], q[7], q[8]]))
}

/// The linearisation check: at ±2σ along the least determined direction the cost rises 4 s²
/// above its minimum `rss` if it is quadratic there; far from that, the prediction is doubted.
/// Residuals at the rounding level of the samples (noise-free data, `extent` their size) have
/// nothing to check: the cost's rise is rounding too.
fn nonlinearity(costs: [f64; 2], rss: f64, s2: f64, extent: f64) -> Option<Doubt> {
    let rounding = 1e4 * f64::EPSILON * extent;
    if !(s2 > rounding * rounding) {
        return None;
    }
    let ratio = 0.5 * (costs[0] + costs[1] - 2.0 * rss) / (4.0 * s2);
    (!(1.0 / MAX_CURVATURE_RATIO..=MAX_CURVATURE_RATIO).contains(&ratio)).then_some(Doubt::Nonlinear { ratio })
}

/// The 1σ of B when B is the fitted ellipsoid's mean radius, `b`: (u00 u11 u22)^(−1/3) in the
/// units of U; `None` when B was given or is the median.
fn field_sd(field: FieldReference, p: &Params, sigma: &SMatrix<f64, 9, 9>, b: f64) -> Option<f64> {
    match field {
        FieldReference::MeanRadius => {
            let grad = Params::from_fn(|a, _| if [0, 3, 5].contains(&a) { -b / (3.0 * p[a]) } else { 0.0 });
            Some(math::sqrt((grad.transpose() * sigma * grad)[(0, 0)].max(0.0)))
        }
        _ => None,
    }
}

/// The inverse of a kind's normal matrix JᵀJ, and what the estimate needs of it.
struct Inverted {
    /// Σ₀ = (JᵀJ)⁻¹ in θ, zero outside the kind's parameters (all zero when ill-conditioned).
    sigma0: SMatrix<f64, 9, 9>,
    /// The least determined direction in θ, scaled so that its variance is 1 / `least_eigenvalue`.
    least: Params,
    /// Its eigenvalue in the scaled normal matrix.
    least_eigenvalue: f64,
    /// Set when the matrix is too ill-conditioned to invert.
    doubt: Option<Doubt>,
}

/// The kind's normal matrix scaled to unit diagonal, and its inverse by eigenvectors (the
/// inactive block is the identity; its eigenvectors have no active components).
fn invert(jtj: &[[f64; 9]; 9], basis: &SMatrix<f64, 9, 9>, k: usize) -> Inverted {
    let (scaled, scale) = refine::scaled_normal(&refine::symmetric(jtj), basis, k);
    let eig = SymmetricEigen::new(scaled);
    let active = |i: usize| eig.eigenvectors.column(i).iter().take(k).map(|v| v * v).sum::<f64>() >= 0.5;
    let (mut lo, mut lo_at, mut hi) = (f64::INFINITY, 0, 0.0f64);
    let mut inverse = SMatrix::<f64, 9, 9>::zeros();
    for (i, &l) in eig.eigenvalues.iter().enumerate() {
        if !active(i) {
            continue;
        }
        if l < lo {
            (lo, lo_at) = (l, i);
        }
        hi = hi.max(l);
        let v = eig.eigenvectors.column(i);
        inverse += v * v.transpose() / l;
    }
    let condition = if lo > 0.0 { hi / lo } else { f64::INFINITY };
    let doubt = (!(condition <= MAX_CONDITION) || scale.iter().take(k).any(|&s| !(s > 0.0)))
        .then_some(Doubt::IllConditioned { condition });
    if doubt.is_some() {
        inverse.fill(0.0);
    }
    let d = SMatrix::<f64, 9, 9>::from_diagonal(&scale);
    Inverted {
        sigma0: basis * d * inverse * d * basis.transpose(),
        least: basis * d * eig.eigenvectors.column(lo_at).into_owned(),
        least_eigenvalue: lo,
        doubt,
    }
}

/// The 95th percentile over the whole sphere of the standard deviation of |h_c| − B.
fn p95_over_sphere(u: &Matrix3<f64>, u_inv: &Matrix3<f64>, sigma: &SMatrix<f64, 9, 9>, field: f64) -> f64 {
    let mut spread = [0.0f64; DIRECTIONS];
    for (i, s) in spread.iter_mut().enumerate() {
        let grad = refine::magnitude_gradient(u, u_inv, fibonacci_direction(i, DIRECTIONS)) * field;
        *s = math::sqrt((grad.transpose() * sigma * grad)[(0, 0)].max(0.0));
    }
    spread.sort_unstable_by(f64::total_cmp);
    spread[(DIRECTIONS * 95).div_ceil(100) - 1]
}

/// The 90 % upper bound of the RMS error over the sphere. Its mean square is δθᵀ W δθ, a sum of
/// modes λ_i z_i² (λ the eigenvalues of W Σ): Σλ = tr(W Σ), Σλ² = tr((W Σ)²), matched by a
/// scaled χ²_ν (Welch–Satterthwaite, ν = (Σλ)² / Σλ²).
fn upper_bound(w: &SMatrix<f64, 9, 9>, sigma: &SMatrix<f64, 9, 9>) -> f64 {
    let ws = w * sigma;
    let (mean_square, spread_square) = (ws.trace().max(0.0), (ws * ws).trace());
    let nu = if spread_square > 0.0 { (mean_square * mean_square / spread_square).max(1.0) } else { 1.0 };
    math::sqrt(mean_square * chi_square_quantile_per_degree(nu))
}

/// The orientations to visit next: greedily, the field direction (a unit vector in the sensor's
/// axes) where `visit` more samples would most lower the predicted mean variance of |h_c| over
/// the whole sphere, s²τ tr(W Σ₀); Σ₀ is updated for each pick (Sherman–Morrison), so the
/// second pick is the best after the first, among directions more than 45° from those picked.
fn guide(
    u: &Matrix3<f64>,
    u_inv: &Matrix3<f64>,
    c: [f64; 3],
    mut sigma0: SMatrix<f64, 9, 9>,
    w: SMatrix<f64, 9, 9>,
    scale: f64,
    visit: f64,
) -> Guidance {
    let mut out = Guidance::default();
    if !(scale > 0.0 && visit > 0.0) || sigma0.iter().all(|&x| x == 0.0) {
        return out;
    }
    for slot in 0..out.turns.len() {
        let chosen = out.turns;
        let mut best: Option<(f64, [f64; 3], SVector<f64, 9>)> = None;
        for i in 0..DIRECTIONS {
            let dir = fibonacci_direction(i, DIRECTIONS);
            // Three different orientations: none within 45° of one already given.
            let near = |t: &Option<Turn>| {
                t.is_some_and(|t| (0..3).map(|k| t.direction[k] * dir[k]).sum::<f64>() > FRAC_1_SQRT_2)
            };
            if chosen.iter().any(near) {
                continue;
            }
            let d = u_inv * nalgebra::Vector3::from(dir);
            let h = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
            let Some((_, j)) = refine::radial_residual(u, c, h) else { continue };
            let j = SVector::<f64, 9>::from(j);
            let sj = sigma0 * j;
            let gain = visit * (sj.transpose() * w * sj)[(0, 0)] / (1.0 + visit * j.dot(&sj));
            if best.is_none_or(|(g, _, _)| gain > g) {
                best = Some((gain, dir, j));
            }
        }
        let Some((gain, dir, j)) = best else { break };
        if !(gain > 0.0) {
            break;
        }
        let sj = sigma0 * j;
        sigma0 -= sj * sj.transpose() * (visit / (1.0 + visit * j.dot(&sj)));
        let after = math::sqrt((scale * (w * sigma0).trace()).max(0.0));
        out.turns[slot] = Some(Turn { direction: dir, predicted_after: after });
    }
    out
}

/// What to turn next ([`Uncertainty::guidance`]): up to three orientations, best first.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Guidance {
    /// The orientations, best first (each chosen after the ones before were visited).
    pub turns: [Option<Turn>; 3],
}

/// One orientation to visit.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Turn {
    /// The direction of the field in the sensor's own axes (a unit vector, x y z): the sensor
    /// held so that the field comes along it.
    pub direction: [f64; 3],
    /// The predicted RMS error over the whole sphere once this and the turns before it are
    /// visited (as many samples as the log has per cell of the coverage grid it reached), in
    /// the samples' units; statistical error only.
    pub predicted_after: f64,
}

impl fmt::Display for Turn {
    /// "point the sensor's −Z axis along the field", naming a second axis when the direction
    /// lies more than 22.5° from the first.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.direction;
        let name = |k: usize| {
            let sign = if v[k] < 0.0 { '-' } else { '+' };
            (sign, ['X', 'Y', 'Z'][k])
        };
        let mut order = [0usize, 1, 2];
        order.sort_unstable_by(|&a, &b| v[b].abs().total_cmp(&v[a].abs()));
        let (s1, a1) = name(order[0]);
        // sin 22.5°: beyond it the direction is nearer the bisector of the two axes than either.
        if v[order[1]].abs() > 0.382_683_432_365_089_8 {
            let (s2, a2) = name(order[1]);
            write!(f, "point the sensor between its {s1}{a1} and {s2}{a2} axes along the field")
        } else {
            write!(f, "point the sensor's {s1}{a1} axis along the field")
        }
    }
}

/// The RMS over directions covering the whole sphere of |h_c| − B under `cal`, for the raw
/// readings that `reference` maps onto its sphere: how far two calibrations disagree where the
/// samples may not have gone (sample units of `cal`).
pub fn sphere_difference(cal: &Affine, reference: &Affine) -> f64 {
    let m = Matrix3::from_fn(|i, j| reference.matrix[i][j]);
    let Some(m_inv) = m.try_inverse() else { return f64::INFINITY };
    let mut sum = 0.0;
    for i in 0..DIRECTIONS {
        let w = nalgebra::Vector3::from(fibonacci_direction(i, DIRECTIONS)) * reference.field;
        let raw = m_inv * w;
        let h = [raw[0] + reference.offset[0], raw[1] + reference.offset[1], raw[2] + reference.offset[2]];
        let d = [h[0] - cal.offset[0], h[1] - cal.offset[1], h[2] - cal.offset[2]];
        let y: [f64; 3] =
            core::array::from_fn(|r| cal.matrix[r][0] * d[0] + cal.matrix[r][1] * d[1] + cal.matrix[r][2] * d[2]);
        let e = math::norm(y) - cal.field;
        sum += e * e;
    }
    math::sqrt(sum / DIRECTIONS as f64)
}
