//! Maximum-likelihood refinement of the algebraic ellipsoid.
//!
//! The algebraic fit minimises a residual that weighs samples by where they sit on the shell;
//! with radial Gaussian noise it is biased by a fraction of order cv² (cv = the noise over the
//! radius). The likelihood of radial noise is maximised instead by the ellipsoid (c, U), U upper
//! triangular, that minimises the squared distances, in sample units, from each sample to the
//! surface along the ray from the centre: e = |d| (1 − 1/|U d|), d = h − c. (Measured in radii
//! instead, as |U d| − 1, a larger ellipsoid would always look better on a partial cap.)
//! Levenberg–Marquardt from the algebraic fit, one pass over the samples per step, with the
//! parameters scaled by the diagonal of the normal matrix (U is in 1/units and c in units,
//! which would otherwise leave the normal matrix hopeless to factor). On a narrow cap the
//! algebraic start can be far off and the valley of the cost long: up to 300 steps are allowed
//! (over the trust study's 2,711 refinements a median of 1 and at most 179, ending when a step
//! could move the result by less than a tenth of its standard error). Each step's pass
//! runs the prediction's block kernels (`residuals`), by chunks on all cores with `std`: a
//! serial walk and a walk on all cores give the same bits.
//!
//! The radial residual of a noisy sample is biased by O(σ²) where the ellipsoid is not a sphere;
//! on a cap the fit turns that bias into large errors in the directions not visited (a MEMS part
//! at 26 % coverage and noise 0.75 % of the field: 6.2 counts RMS over the sphere on a 400-count
//! field, 1.0 once corrected). A corrected-score step removes it where it matters and can be
//! trusted.
//!
//! On a partial cap the algebraic fit degrades far faster with noise than on the whole sphere
//! (tests/refine.rs: at 25 % coverage and noise 1 % of the field, 2,400 nT RMS error over the
//! sphere against 520 nT refined). On the whole sphere its bias (of order cv²) matters only when
//! it can exceed the fit's statistical error (of order cv/√n). [`worth_refining`] says when:
//! coverage below 1, or cv > 1/√n. Otherwise (a fluxgate's 0.1 nT on 44,000 nT all round) the
//! two fits agree to far less than their own uncertainty, and the passes are saved.

use nalgebra::{Matrix3, SMatrix, SVector};

use crate::choice::FitKind;
use crate::ellipsoid::Ellipsoid;
use crate::executor::{Accumulate, CHUNK, Visit};
use crate::math;
use crate::residuals::{LANES, Normal, Residuals, push_block_into, radial_gradient};

/// Whether to refine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum Refinement {
    /// When it can matter (`worth_refining`): coverage below 1, or the cv of |h_c| after the
    /// algebraic fit above 1/√n. The default.
    #[default]
    Auto,
    /// Always.
    Always,
    /// Never: the algebraic fit as it is.
    Off,
}

crate::choice::choice!(Refinement, "refine", { Auto => "auto", Always => "always", Off => "off" });

/// True when the refinement can matter: the directions do not cover the whole sphere
/// (`coverage` < 1), or the algebraic fit's bias (∝ cv²) can exceed its statistical error
/// (∝ cv/√n).
pub fn worth_refining(coverage: f64, cv: f64, samples: usize) -> bool {
    coverage < 1.0 || cv * math::sqrt(samples as f64) > 1.0
}

/// Levenberg–Marquardt steps at most (each is one pass over the samples).
const MAX_STEPS: usize = 300;
/// Rejected trial steps in a row (each a pass, the damping ten times larger) before stopping.
const MAX_REJECTED: usize = 4;
/// A step that lowers the cost by less than this fraction ends the refinement: what is left is
/// far below the statistical error of any fit.
const CONVERGED: f64 = 1e-10;
/// The refinement also ends, before the step is tried, when the undamped step to the optimum of
/// the linearised cost is shorter than this many standard errors (its length in the metric of
/// the Fisher information JᵀJ/σ², σ² the residuals' variance): what it could still move adds at
/// most 0.5 % to the result's error (√(1 + 0.1²)). On a clean log that is often the algebraic
/// start itself, and the steps' passes are saved.
const SETTLED: f64 = 0.1;

/// Parameters: the six entries of U (u00, u01, u02, u11, u12, u22) then c.
pub(crate) type Params = SVector<f64, 9>;

/// Which parameters a fit kind moves: the full map (9 × k) from the kind's own parameters.
pub(crate) fn basis(kind: FitKind) -> (SMatrix<f64, 9, 9>, usize) {
    let mut p = SMatrix::<f64, 9, 9>::zeros();
    let k = match kind {
        FitKind::Full => {
            p.fill_with_identity();
            9
        }
        FitKind::Diagonal => {
            for (j, i) in [0, 3, 5, 6, 7, 8].into_iter().enumerate() {
                p[(i, j)] = 1.0;
            }
            6
        }
        FitKind::Offset => {
            // One gain on all three axes.
            for i in [0, 3, 5] {
                p[(i, 0)] = 1.0;
            }
            for (j, i) in [6, 7, 8].into_iter().enumerate() {
                p[(i, j + 1)] = 1.0;
            }
            4
        }
    };
    (p, k)
}

pub(crate) fn upper(p: &Params) -> Matrix3<f64> {
    Matrix3::new(p[0], p[1], p[2], 0.0, p[3], p[4], 0.0, 0.0, p[5])
}

/// The radial residual of sample `h` from the ellipsoid (U, c) and its gradient in the nine
/// parameters (U's six entries, then c): e = |d| (1 − 1/|U d|), d = h − c, the distance in
/// sample units from `h` to the surface along the ray from the centre. `None` at the centre (no
/// direction, no information).
#[inline]
pub(crate) fn radial_residual(u: &Matrix3<f64>, c: [f64; 3], h: [f64; 3]) -> Option<(f64, [f64; 9])> {
    let d = [h[0] - c[0], h[1] - c[1], h[2] - c[2]];
    let y =
        [u[(0, 0)] * d[0] + u[(0, 1)] * d[1] + u[(0, 2)] * d[2], u[(1, 1)] * d[1] + u[(1, 2)] * d[2], u[(2, 2)] * d[2]];
    let (rho, dist) = (math::norm(y), math::norm(d));
    if !(rho > 0.0) {
        return None;
    }
    // |d|/ρ is the ellipsoid's radius in the sample's direction.
    let r = dist - dist / rho;
    let w = [y[0] / rho, y[1] / rho, y[2] / rho];
    let n = [d[0] / dist, d[1] / dist, d[2] / dist];
    // ∂e/∂U_jk = |d|/ρ² · w_j d_k (j ≤ k); ∂e/∂c = −(1 − 1/ρ) n − |d|/ρ² · Uᵀw.
    let (g, f) = (dist / (rho * rho), 1.0 - 1.0 / rho);
    let utw =
        [u[(0, 0)] * w[0], u[(0, 1)] * w[0] + u[(1, 1)] * w[1], u[(0, 2)] * w[0] + u[(1, 2)] * w[1] + u[(2, 2)] * w[2]];
    Some((r, radial_gradient(d, w, n, g, f, utw)))
}

/// The symmetric matrix of an upper triangle.
pub(crate) fn symmetric(upper: &[[f64; 9]; 9]) -> SMatrix<f64, 9, 9> {
    SMatrix::<f64, 9, 9>::from_fn(|a, b| if a <= b { upper[a][b] } else { upper[b][a] })
}

/// The normal matrix `jtj` restricted to a fit kind's `k` parameters (`basis`, [`basis`]) and
/// scaled to unit diagonal, the identity outside them, with the scale (1/√ of the diagonal; 0
/// for a parameter the samples do not move): U is in 1/units and c in units, and unscaled the
/// matrix would be hopeless to factor. The form every solve on it (the refinement's steps, the
/// bias correction, the uncertainty) takes.
pub(crate) fn scaled_normal(
    jtj: &SMatrix<f64, 9, 9>,
    basis: &SMatrix<f64, 9, 9>,
    k: usize,
) -> (SMatrix<f64, 9, 9>, SVector<f64, 9>) {
    let g = basis.transpose() * jtj * basis;
    let scale =
        SVector::<f64, 9>::from_fn(|i, _| if i < k && g[(i, i)] > 0.0 { 1.0 / math::sqrt(g[(i, i)]) } else { 0.0 });
    let mut scaled = SMatrix::<f64, 9, 9>::identity();
    for i in 0..k {
        for j in 0..k {
            scaled[(i, j)] = scale[i] * g[(i, j)] * scale[j];
        }
    }
    (scaled, scale)
}

/// Sum of squared residuals, normal matrix JᵀJ and gradient Jᵀr over the samples, and their
/// count: one pass (the same sums as the prediction's first, `residuals::Normal`).
fn normal_equations(p: &Params, samples: &impl Visit) -> (f64, SMatrix<f64, 9, 9>, Params, usize) {
    let u = upper(p);
    let mut sums = samples.visit(&|| Normal::new(&u, [p[6], p[7], p[8]]));
    sums.flush();
    (sums.rss, symmetric(&sums.jtj), Params::from_column_slice(&sums.jtr), sums.n)
}

/// The ellipsoid of kind `kind` that maximises the likelihood of radial noise on `samples`
/// (visited once per step, with their indices in time order: [`crate::executor::Serial`]
/// for an iterator), from `start`. Returns `start` unchanged if it cannot improve on it.
pub fn refine(start: &Ellipsoid, kind: FitKind, samples: &impl Visit) -> Ellipsoid {
    let Some(l) = Matrix3::from_fn(|i, j| start.shape[i][j]).cholesky() else { return *start };
    let u0 = l.l().transpose();
    let p = Params::from_column_slice(&[
        u0[(0, 0)],
        u0[(0, 1)],
        u0[(0, 2)],
        u0[(1, 1)],
        u0[(1, 2)],
        u0[(2, 2)],
        start.center[0],
        start.center[1],
        start.center[2],
    ]);
    let (p, cost, n) = levenberg_marquardt(p, kind, samples);
    let k = basis(kind).1;
    let p = if n > k { p + score_bias_step(&p, kind, samples, cost / (n - k) as f64) } else { p };
    let u = upper(&p);
    let a = u.transpose() * u;
    Ellipsoid { center: [p[6], p[7], p[8]], shape: core::array::from_fn(|i| core::array::from_fn(|j| a[(i, j)])) }
}

/// Σ ψ and Σ Δψ over the samples at `p` (ψ = e ∇θe, Δ the Laplacian in the sample's
/// coordinates, in closed form: [`laplacian_lanes`]), with JᵀJ and the residuals' time inflation
/// ([`ResidualBatches::inflation`]): one pass.
fn score_sums(p: &Params, samples: &impl Visit) -> (SMatrix<f64, 9, 9>, Params, Params, f64) {
    let mut sums = samples.visit(&|| ScoreSums::new(&upper(p), [p[6], p[7], p[8]]));
    sums.flush();
    sums.batches.finish();
    let ScoreSums { normal, laplacian, batches, .. } = sums;
    (
        symmetric(&normal.jtj),
        Params::from_column_slice(&normal.jtr),
        Params::from_column_slice(&laplacian),
        batches.inflation(),
    )
}

/// The sums of [`score_sums`] over a chunk of the samples, a block of [`LANES`] at a time: the
/// normal equations' and, from the same residuals, Σ Δψ and the residuals' time batches.
struct ScoreSums {
    normal: Normal,
    /// Δψ of each of the block's samples.
    terms: [[f64; LANES]; 9],
    laplacian: [f64; 9],
    batches: ResidualBatches,
}

impl ScoreSums {
    fn new(u: &Matrix3<f64>, c: [f64; 3]) -> Self {
        Self {
            normal: Normal::new(u, c),
            terms: [[0.0; LANES]; 9],
            laplacian: [0.0; 9],
            batches: ResidualBatches::default(),
        }
    }

    fn flush(&mut self) {
        let normal = &mut self.normal;
        let n = normal.lanes.len;
        if n == 0 {
            return;
        }
        normal.add_lanes();
        let at = &normal.scratch;
        laplacian_lanes(&normal.u, normal.c, &normal.lanes.xyz, at, n, &mut self.terms);
        // A sample at the centre has no direction and adds nothing.
        for l in 0..n {
            if at.dist[l] > 0.0 {
                self.batches.push(normal.lanes.index[l], at.r[l]);
                for q in 0..9 {
                    self.laplacian[q] += self.terms[q][l];
                }
            }
        }
        normal.lanes.len = 0;
    }
}

impl Accumulate for ScoreSums {
    fn push(&mut self, index: usize, h: [f64; 3]) {
        if self.normal.lanes.push(index, h) {
            self.flush();
        }
    }
    fn push_block(&mut self, start: usize, xyz: [&[f64]; 3], outliers: Option<&[bool]>) {
        push_block_into(self, |a| &mut a.normal.lanes, Self::flush, start, xyz, outliers);
    }
    fn merge(&mut self, mut next: Self) {
        next.flush();
        next.batches.finish();
        self.normal.add_sums(&next.normal);
        for (a, b) in self.laplacian.iter_mut().zip(&next.laplacian) {
            *a += b;
        }
        self.batches.merge(&next.batches);
    }
}

/// Δψ = Δe ∇θe + 2 (∇e · ∇)∇θe of the first `n` samples of `x`, lane by lane, from their
/// residuals `at` (gradients ∇θe, y = U d and ρ), in closed form; 0 for a sample at the centre.
/// The third term of Δψ, e Δ∇θe, has mean O(σ²) (e has mean O(σ²)), so it adds O(σ⁴) to the
/// correction but noise of order σ: it is left out.
///
/// With d = h − c, s = |d|, y = U d, ρ = |y|: e = s − s/ρ, so Δe = 2/s − s (3 |Uᵀy|²/ρ² − ‖U‖²)/ρ³
/// (Δs = 2/s, ∇ρ = Uᵀy/ρ, Δρ = (‖U‖² − |Uᵀy|²/ρ²)/ρ). The gradient in h is ∇e = v = −∂e/∂c, and
/// the second term is the derivative of ∇θe along v: with α = d·v/s (the change of s) and
/// β = y·Uv/ρ (of ρ), and m = s/ρ³ (its change m′ = α/ρ³ − 3sβ/ρ⁴), ∂e/∂U_jk = m y_j d_k moves by
/// m′ y_j d_k + m ((Uv)_j d_k + y_j v_k), and ∂e/∂c = −((1 − 1/ρ) d/s + m Uᵀy) by
/// −(β/ρ² · d/s + (1 − 1/ρ)(v − α d/s)/s + m′ Uᵀy + m UᵀUv). A unit test checks both against
/// central differences of the residual.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn laplacian_lanes(
    u: &[f64; 6],
    c: [f64; 3],
    x: &[[f64; LANES]; 3],
    at: &Residuals,
    n: usize,
    terms: &mut [[f64; LANES]; 9],
) {
    let [u00, u01, u02, u11, u12, u22] = *u;
    let frobenius = u00 * u00 + u01 * u01 + u02 * u02 + u11 * u11 + u12 * u12 + u22 * u22;
    let ut = |a: [f64; 3]| [u00 * a[0], u01 * a[0] + u11 * a[1], u02 * a[0] + u12 * a[1] + u22 * a[2]];
    for l in 0..n.min(LANES) {
        let s = at.dist[l];
        let ok = s > 0.0;
        let (is, ir) = if ok { (1.0 / s, 1.0 / at.rho[l]) } else { (0.0, 0.0) };
        let d = [x[0][l] - c[0], x[1][l] - c[1], x[2][l] - c[2]];
        let y = [at.y[0][l], at.y[1][l], at.y[2][l]];
        let uty = ut(y);
        let (ir2, ir3) = (ir * ir, ir * ir * ir);
        let uty2 = uty[0] * uty[0] + uty[1] * uty[1] + uty[2] * uty[2];
        let lap_e = 2.0 * is - s * (3.0 * uty2 * ir2 - frobenius) * ir3;
        let v = [-at.j[6][l], -at.j[7][l], -at.j[8][l]];
        let uv = [u00 * v[0] + u01 * v[1] + u02 * v[2], u11 * v[1] + u12 * v[2], u22 * v[2]];
        let utuv = ut(uv);
        let alpha = (d[0] * v[0] + d[1] * v[1] + d[2] * v[2]) * is;
        let beta = (y[0] * uv[0] + y[1] * uv[1] + y[2] * uv[2]) * ir;
        let (m, dm) = (s * ir3, alpha * ir3 - 3.0 * s * beta * ir2 * ir2);
        let dir = [d[0] * is, d[1] * is, d[2] * is];
        let moved_u = |j: usize, k: usize| dm * y[j] * d[k] + m * (uv[j] * d[k] + y[j] * v[k]);
        let moved_c =
            |a: usize| -(beta * ir2 * dir[a] + (1.0 - ir) * (v[a] - alpha * dir[a]) * is + dm * uty[a] + m * utuv[a]);
        let cross = [
            moved_u(0, 0),
            moved_u(0, 1),
            moved_u(0, 2),
            moved_u(1, 1),
            moved_u(1, 2),
            moved_u(2, 2),
            moved_c(0),
            moved_c(1),
            moved_c(2),
        ];
        for q in 0..9 {
            terms[q][l] = if ok { lap_e * at.j[q][l] + 2.0 * cross[q] } else { 0.0 };
        }
    }
}

/// Levels of [`ResidualBatches`]: batches of 2⁰ to 2¹⁶ samples, at most a chunk of the passes
/// (so that no batch straddles two chunks).
const BATCH_LEVELS: usize = CHUNK.trailing_zeros() as usize + 1;

/// Batch sums of residuals in time order, over consecutive batches of 2ʲ input samples at each
/// level j (by index: a sample left out leaves its batch one short): how much more the sum over
/// the longest batches (at least 32 of them) varies than independent residuals would.
#[derive(Default)]
struct ResidualBatches {
    /// The open batch's sum at each level.
    open: [f64; BATCH_LEVELS],
    /// Σ over closed batches of their squared sums at each level.
    squares: [f64; BATCH_LEVELS],
    /// The index of the last sample pushed.
    last: Option<usize>,
    /// Residuals pushed.
    count: usize,
}

impl ResidualBatches {
    /// Adds residual `r` of sample `index` (indices rising).
    fn push(&mut self, index: usize, r: f64) {
        if let Some(last) = self.last {
            // The levels whose batch changes: those below the highest bit in which the indices differ.
            let changed = (usize::BITS - (last ^ index).leading_zeros()) as usize;
            self.close(changed.min(BATCH_LEVELS));
        }
        self.squares[0] += r * r;
        if BATCH_LEVELS > 1 {
            self.open[1] += r;
        }
        self.last = Some(index);
        self.count += 1;
    }

    /// Closes the open batches of levels 1 to `below` − 1, each sum added to the batch above.
    fn close(&mut self, below: usize) {
        for j in 1..below {
            let sum = core::mem::take(&mut self.open[j]);
            self.squares[j] += sum * sum;
            if j + 1 < BATCH_LEVELS {
                self.open[j + 1] += sum;
            }
        }
    }

    /// Closes every open batch (the end of a chunk).
    fn finish(&mut self) {
        self.close(BATCH_LEVELS);
    }

    /// Adds the closed batches of the chunk after this one.
    fn merge(&mut self, next: &Self) {
        for (s, n) in self.squares.iter_mut().zip(&next.squares) {
            *s += n;
        }
        self.count += next.count;
        self.last = next.last.or(self.last);
    }

    /// The ratio at the longest batches that leave at least 32, at least 1.
    fn inflation(&self) -> f64 {
        let j = (1..BATCH_LEVELS).take_while(|&j| self.count >> j >= 32).last().unwrap_or(0);
        if self.squares[0] > 0.0 { (self.squares[j] / self.squares[0]).max(1.0) } else { 1.0 }
    }
}

/// The step that removes the first-order bias of the estimate under isotropic noise of variance
/// `variance` per axis, from the least-squares optimum `p`, or zero where it would not help.
///
/// The score ψ = e ∇θe of a noisy sample is on average ½σ² Δψ (Δ in the sample's coordinates)
/// away from its noise-free value, so the unbiased estimating equation is Σ (ψ − ½σ² Δψ) = 0
/// (a corrected score); from Σ ψ = 0 one Gauss–Newton step solves it to first order. It is
/// taken on three conditions (one more pass for the second): the residuals must be independent
/// from sample to sample, as noise is (their sums over long batches vary less than twice as
/// much as independent ones would); the correction must be a contraction
/// (moving the parameters by one standard deviation along their least determined direction
/// moves it by less than that, or the step does not approximate the corrected root and feeds the
/// noise back in), and the bias it removes must exceed the fit's statistical error, both
/// measured as errors of |h_c| over the whole sphere.
fn score_bias_step(p: &Params, kind: FitKind, samples: &impl Visit, variance: f64) -> Params {
    let (basis, k) = basis(kind);
    let (jtj, jtr, laplacian, inflation) = score_sums(p, samples);
    // The residuals' variance is the sensor's noise only if neighbours are independent: when
    // their batch sums vary twice as much or more, at least half of it moves with time (motion,
    // a disturbance, a lack of fit), and the correction, made for noise, would not apply.
    if !(inflation < 2.0) {
        return Params::zeros();
    }
    let (a, scale) = scaled_normal(&jtj, &basis, k);
    if scale.iter().take(k).any(|&s| !(s > 0.0)) {
        return Params::zeros();
    }
    let Some(ch) = a.cholesky() else { return Params::zeros() };
    let mut inverse = ch.inverse();
    for i in k..9 {
        inverse[(i, i)] = 0.0;
    }
    let d = SMatrix::<f64, 9, 9>::from_diagonal(&scale);
    let sigma0 = basis * d * inverse * d * basis.transpose();
    let correction = |lap: &Params| sigma0 * lap * (0.5 * variance);
    let step = correction(&laplacian) - sigma0 * jtr;

    let w = sphere_weights(p);
    let bias = (step.transpose() * w * step)[(0, 0)];
    let scatter = variance * (w * sigma0).trace();
    if !(bias > scatter) {
        return Params::zeros();
    }
    let eig = nalgebra::SymmetricEigen::new(a);
    let weakest = (0..k).min_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j])).unwrap_or(0);
    let lo = eig.eigenvalues[weakest];
    if !(lo > 0.0) {
        return Params::zeros();
    }
    let shift = basis * d * eig.eigenvectors.column(weakest).into_owned() * math::sqrt(variance / lo);
    let moved = correction(&score_sums(&(p + shift), samples).2) - correction(&laplacian);
    let feedback = moved.dot(&shift) / shift.dot(&shift);
    if feedback.abs() < 1.0 { step } else { Params::zeros() }
}

/// Directions over which errors of |h_c| are averaged: a Fibonacci lattice on the whole sphere.
pub(crate) const DIRECTIONS: usize = 256;

/// ∂|U (h − c)|/∂θ at the point h = c + U⁻¹w of the ellipsoid (w a unit vector): how the
/// calibrated magnitude (over B) in direction w moves with the parameters.
pub(crate) fn magnitude_gradient(u: &Matrix3<f64>, u_inv: &Matrix3<f64>, w: [f64; 3]) -> Params {
    let w = nalgebra::Vector3::from(w);
    let d = u_inv * w;
    let utw = u.transpose() * w;
    Params::from_column_slice(&[
        w[0] * d[0],
        w[0] * d[1],
        w[0] * d[2],
        w[1] * d[1],
        w[1] * d[2],
        w[2] * d[2],
        -utw[0],
        -utw[1],
        -utw[2],
    ])
}

/// W = the mean over [`DIRECTIONS`] directions of g gᵀ (g = [`magnitude_gradient`]): δθᵀ W δθ
/// is the mean square change of |h_c|/B over the whole sphere for a change δθ.
pub(crate) fn sphere_weights(p: &Params) -> SMatrix<f64, 9, 9> {
    let u = upper(p);
    let Some(u_inv) = u.try_inverse() else { return SMatrix::zeros() };
    let mut w = SMatrix::<f64, 9, 9>::zeros();
    for i in 0..DIRECTIONS {
        let g = magnitude_gradient(&u, &u_inv, crate::metrics::fibonacci_direction(i, DIRECTIONS));
        w += g * g.transpose() / DIRECTIONS as f64;
    }
    w
}

/// True when the Gauss–Newton step of the scaled normal equations `scaled` x = `rhs` is shorter
/// than [`SETTLED`] standard errors: xᵀ `scaled` x (= xᵀ `rhs`, the cost it would remove) below
/// SETTLED² σ². False when the equations are singular.
fn settled(scaled: &SMatrix<f64, 9, 9>, rhs: &SVector<f64, 9>, variance: f64) -> bool {
    let Some(ch) = scaled.cholesky() else { return false };
    ch.solve(rhs).dot(rhs) < SETTLED * SETTLED * variance
}

/// Levenberg–Marquardt on the kind's parameters from `p`: the parameters, their cost and the
/// samples counted.
fn levenberg_marquardt(mut p: Params, kind: FitKind, samples: &impl Visit) -> (Params, f64, usize) {
    let (basis, k) = basis(kind);
    let (mut cost, mut jtj, mut jtr, n) = normal_equations(&p, samples);
    let mut lambda = 1e-3;
    for _ in 0..MAX_STEPS {
        // The kind's own normal equations, scaled to unit diagonal.
        let (scaled, scale) = scaled_normal(&jtj, &basis, k);
        let b = basis.transpose() * jtr;
        let rhs = SVector::<f64, 9>::from_fn(|i, _| if i < k { -scale[i] * b[i] } else { 0.0 });
        if n > k && settled(&scaled, &rhs, cost / (n - k) as f64) {
            break;
        }
        let mut improved = false;
        for _ in 0..MAX_REJECTED {
            let mut a = scaled;
            for i in 0..k {
                a[(i, i)] += lambda;
            }
            let Some(ch) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = basis * ch.solve(&rhs).component_mul(&scale);
            let trial = p + step;
            if [trial[0], trial[3], trial[5]].iter().any(|&d| !(d > 0.0)) {
                lambda *= 10.0;
                continue;
            }
            let (trial_cost, trial_jtj, trial_jtr, _) = normal_equations(&trial, samples);
            if trial_cost < cost {
                let converged = cost - trial_cost <= CONVERGED * cost;
                (p, cost, jtj, jtr) = (trial, trial_cost, trial_jtj, trial_jtr);
                lambda = (lambda * 0.1).max(1e-12);
                improved = !converged;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (p, cost, n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::residuals::{Lanes, residual_block, triangle};

    #[test]
    fn the_closed_form_laplacian_is_the_central_differences() {
        // A skewed ellipsoid off the origin; samples in many directions, on, inside and outside it.
        let u = Matrix3::new(1.03, 0.04, -0.02, 0.0, 0.97, 0.05, 0.0, 0.0, 1.08);
        let c = [0.1, -0.2, 0.05];
        let mut lanes = Lanes::new();
        let n = 40;
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let (ring, angle) = (math::sqrt(1.0 - z * z), 2.4 * i as f64);
            let r = 0.7 + 0.6 * (i % 5) as f64 / 4.0;
            lanes.push(i, [c[0] + r * ring * angle.cos(), c[1] + r * ring * angle.sin(), c[2] + r * z]);
        }
        lanes.push(n, c); // at the centre: no direction, nothing added
        let mut at = Residuals::new();
        let mut terms = [[f64::NAN; LANES]; 9];
        residual_block(&triangle(&u), c, &lanes.xyz, n + 1, &mut at);
        laplacian_lanes(&triangle(&u), c, &lanes.xyz, &at, n + 1, &mut terms);
        for l in 0..n {
            let h = [lanes.xyz[0][l], lanes.xyz[1][l], lanes.xyz[2][l]];
            let (e, j) = radial_residual(&u, c, h).unwrap();
            let step = 1e-4 * math::norm([h[0] - c[0], h[1] - c[1], h[2] - c[2]]);
            let (mut lap_e, mut cross) = (0.0, [0.0f64; 9]);
            for axis in 0..3 {
                let (mut plus, mut minus) = (h, h);
                plus[axis] += step;
                minus[axis] -= step;
                let ((ep, jp), (em, jm)) =
                    (radial_residual(&u, c, plus).unwrap(), radial_residual(&u, c, minus).unwrap());
                lap_e += (ep + em - 2.0 * e) / (step * step);
                for q in 0..9 {
                    cross[q] += (ep - em) / (2.0 * step) * (jp[q] - jm[q]) / (2.0 * step);
                }
            }
            let reference: [f64; 9] = core::array::from_fn(|q| lap_e * j[q] + 2.0 * cross[q]);
            let size = reference.iter().fold(0.0f64, |m, t| m.max(t.abs()));
            for q in 0..9 {
                assert!(
                    (terms[q][l] - reference[q]).abs() <= 1e-5 * size,
                    "sample {l}, term {q}: {} vs {}",
                    terms[q][l],
                    reference[q]
                );
            }
        }
        assert!((0..9).all(|q| terms[q][n] == 0.0));
    }
}
