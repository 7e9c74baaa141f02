//! How far to trust a calibration where its samples did not go: the predicted error of |h_c|
//! over the whole sphere of directions, and the parameters' uncertainty.
//!
//! The fit is a least-squares problem in the nine parameters θ of the ellipsoid (U upper
//! triangular, centre c; [`crate::refine`]): near the optimum its estimate scatters as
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
//! hand motion): the sums of the residuals over batches of 1, 2, 4, … consecutive samples grow
//! faster than their count when neighbours are alike. τ is the largest ratio of the batch sums'
//! mean square to the residuals' over the batch lengths that leave at least
//! [`MIN_BATCHES`] batches (at least 1); the effective number of samples is n/τ.
//!
//! The prediction is first order: it holds while the parameters' scatter is small enough for the
//! residuals to stay linear in it. Where it cannot be trusted it says so ([`Doubt`]): when JᵀJ is
//! too ill-conditioned to invert, and when a step of two standard deviations along the least
//! determined direction of θ raises the cost by a factor far from the quadratic prediction (the
//! cost is not a bowl over the range the parameters scatter in). Two passes in all: JᵀJ and the cost first, then the batch sums with the check.

use core::f64::consts::FRAC_1_SQRT_2;
use core::fmt;

use nalgebra::{Matrix3, SMatrix, SVector, SymmetricEigen};

use crate::choice::FieldReference;
use crate::choice::FitKind;
use crate::error::Error;
use crate::math;
use crate::metrics::fibonacci_direction;
use crate::refine::{self, Params};

/// Directions over which the prediction is averaged (a Fibonacci lattice on the whole sphere).
pub const DIRECTIONS: usize = refine::DIRECTIONS;
/// Fewest batches a batch length must leave for its ratio to count towards τ.
pub const MIN_BATCHES: usize = 32;
/// Longest batch length, as a power of two (2²⁵ samples).
const LEVELS: usize = 26;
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
    /// [`crate::refine`]) in the units of U and c, for [`Uncertainty::error_at`]. Not in the JSON.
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

/// The scores ψ = r ∂r/∂θ summed over batches of 2ʲ consecutive samples (by input index),
/// and for each length the sum over batches of S_bᵀ A S_b: with A = Σ₀ W Σ₀ (Σ₀ = (JᵀJ)⁻¹, W the
/// mean over directions of g gᵀ) that is the mean predicted variance of |h_c| of the sandwich
/// Σ₀ Ω Σ₀, Ω = Σ_b S_b S_bᵀ. Batches of one are the heteroscedasticity-robust sandwich; longer
/// ones take in the correlation of neighbours (batch means, in one pass and about 2 KiB).
struct BatchScores {
    a: SMatrix<f64, 9, 9>,
    open: [[f64; 9]; LEVELS],
    variance: [f64; LEVELS],
    last: Option<usize>,
}

impl BatchScores {
    fn new(a: SMatrix<f64, 9, 9>) -> Self {
        Self { a, open: [[0.0; 9]; LEVELS], variance: [0.0; LEVELS], last: None }
    }

    /// Closes the batches that sample `index` does not belong to (all, for `None`).
    fn close_until(&mut self, index: Option<usize>) {
        let Some(last) = self.last else { return };
        for j in 0..LEVELS {
            if index.is_some_and(|i| i >> j == last >> j) {
                break;
            }
            let s = SVector::<f64, 9>::from(self.open[j]);
            self.variance[j] += (s.transpose() * self.a * s)[(0, 0)];
            if j + 1 < LEVELS {
                for a in 0..9 {
                    self.open[j + 1][a] += s[a];
                }
            }
            self.open[j] = [0.0; 9];
        }
    }

    fn push(&mut self, index: usize, score: [f64; 9]) {
        self.close_until(Some(index));
        for a in 0..9 {
            self.open[0][a] += score[a];
        }
        self.last = Some(index);
    }

    /// The mean variance from the longest batches that leave at least [`MIN_BATCHES`] of `n`
    /// samples (batches of one when there are fewer samples).
    fn longest(mut self, n: usize) -> f64 {
        self.close_until(None);
        let j = (1..LEVELS).take_while(|&j| n >> j >= MIN_BATCHES).last().unwrap_or(0);
        self.variance[j]
    }
}

/// The parameters (U, c) of a calibration: the ellipsoid it maps onto the sphere of radius B.
fn parameters(cal: &Affine) -> Result<Params, Error> {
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
pub fn estimate<I: Iterator<Item = (usize, [f64; 3])>>(
    cal: &Affine,
    field: FieldReference,
    coverage: f64,
    samples: impl Fn() -> I,
) -> Result<Uncertainty, Error> {
    let p = parameters(cal)?;
    let (basis, k) = refine::basis(cal.fit);
    let u = refine::upper(&p);
    let u_inv = u.try_inverse().ok_or(Error::SolverFailed { step: "the uncertainty (U is singular)" })?;
    let c = [p[6], p[7], p[8]];

    // Pass 1: the cost and JᵀJ.
    let (mut jtj, mut jtr) = ([[0.0f64; 9]; 9], [0.0f64; 9]);
    let (mut rss, mut n, mut extent) = (0.0, 0usize, 0.0f64);
    for (_, h) in samples() {
        let Some((r, j)) = refine::radial_residual(&u, c, h) else { continue };
        rss += r * r;
        n += 1;
        extent = extent.max(math::norm([h[0] - c[0], h[1] - c[1], h[2] - c[2]]));
        refine::add_normal(&mut jtj, &mut jtr, r, &j);
    }
    if n <= k {
        return Err(Error::TooFewSamples { got: n, need: k + 1, fit: cal.fit });
    }
    let s2 = rss / (n - k) as f64;
    // The scores' mean (zero at the least-squares optimum, not after the bias step), left out
    // of the batch sums.
    let mean_score = jtr.map(|x| x / n as f64);

    // The kind's normal matrix scaled to unit diagonal, and its inverse by eigenvectors (the
    // inactive block is the identity; its eigenvectors have no active components).
    let g = basis.transpose() * refine::symmetric(&jtj) * basis;
    let scale =
        SVector::<f64, 9>::from_fn(|i, _| if i < k && g[(i, i)] > 0.0 { 1.0 / math::sqrt(g[(i, i)]) } else { 0.0 });
    let mut scaled = SMatrix::<f64, 9, 9>::identity();
    for i in 0..k {
        for j in 0..k {
            scaled[(i, j)] = scale[i] * g[(i, j)] * scale[j];
        }
    }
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
    let mut doubt = (!(condition <= MAX_CONDITION) || scale.iter().take(k).any(|&s| !(s > 0.0)))
        .then_some(Doubt::IllConditioned { condition });
    if doubt.is_some() {
        inverse.fill(0.0);
    }
    // Σ₀ = (JᵀJ)⁻¹ in θ, zero outside the kind's parameters.
    let d = SMatrix::<f64, 9, 9>::from_diagonal(&scale);
    let sigma0 = basis * d * inverse * d * basis.transpose();

    // W, the mean over the directions of g gᵀ (g = B ∂|U (h − c)|/∂θ).
    let w = refine::sphere_weights(&p) * (cal.field * cal.field);
    let independent = s2 * (w * sigma0).trace();

    // Pass 2: the batch sums of the scores, and the cost two standard deviations either way
    // along the least determined direction (the linearisation check).
    let step = basis * d * eig.eigenvectors.column(lo_at).into_owned() * (2.0 * math::sqrt(s2 / lo));
    let (plus, minus) = (p + step, p - step);
    let (u_plus, u_minus) = (refine::upper(&plus), refine::upper(&minus));
    let (c_plus, c_minus) = ([plus[6], plus[7], plus[8]], [minus[6], minus[7], minus[8]]);
    let mut batches = BatchScores::new(sigma0 * w * sigma0);
    let (mut cost_plus, mut cost_minus) = (0.0, 0.0);
    for (i, h) in samples() {
        let Some((r, j)) = refine::radial_residual(&u, c, h) else { continue };
        batches.push(i, core::array::from_fn(|a| j[a] * r - mean_score[a]));
        if doubt.is_none() {
            cost_plus += refine::radial_residual(&u_plus, c_plus, h).map_or(0.0, |(r, _)| r * r);
            cost_minus += refine::radial_residual(&u_minus, c_minus, h).map_or(0.0, |(r, _)| r * r);
        }
    }
    // At least 1: batch sums smaller than independent ones are within the estimate's own scatter
    // (about 25 % with 32 batches), and n / τ must not exceed n.
    let tau = if independent > 0.0 { (batches.longest(n) / independent).max(1.0) } else { 1.0 };
    // Residuals at the rounding level of the samples (noise-free data): nothing to check, the
    // cost's rise is rounding too, and the error predicted is as small as it is.
    let rounding = 1e4 * f64::EPSILON * extent;
    if doubt.is_none() && s2 > rounding * rounding {
        // At ±2σ the cost rises 4 s² above its minimum if it is quadratic there.
        let ratio = 0.5 * (cost_plus + cost_minus - 2.0 * rss) / (4.0 * s2);
        if !(1.0 / MAX_CURVATURE_RATIO..=MAX_CURVATURE_RATIO).contains(&ratio) {
            doubt = Some(Doubt::Nonlinear { ratio });
        }
    }
    let sigma = sigma0 * (s2 * tau);
    // A visit: as many samples as the log has per cell of the coverage grid it reached.
    let cells = libm::round(coverage * crate::metrics::COVERAGE_CELLS as f64).max(1.0);
    let visit = n as f64 / cells;
    let guidance = guide(&u, &u_inv, c, sigma0, w, s2 * tau, visit);

    // The predicted error of |h_c| over the whole sphere.
    let mut spread = [0.0f64; DIRECTIONS];
    for (i, s) in spread.iter_mut().enumerate() {
        let grad = refine::magnitude_gradient(&u, &u_inv, fibonacci_direction(i, DIRECTIONS)) * cal.field;
        *s = math::sqrt((grad.transpose() * sigma * grad)[(0, 0)].max(0.0));
    }
    spread.sort_unstable_by(f64::total_cmp);
    let p95 = spread[(DIRECTIONS * 95).div_ceil(100) - 1];

    let sd = |a: usize| math::sqrt(sigma[(a, a)].max(0.0));
    // A ratio x/y: its variance to first order from the covariance of x and y.
    let ratio_sd = |x: usize, y: usize| {
        let (px, py) = (p[x], p[y]);
        let (gx, gy) = (1.0 / py, -px / (py * py));
        math::sqrt((gx * gx * sigma[(x, x)] + 2.0 * gx * gy * sigma[(x, y)] + gy * gy * sigma[(y, y)]).max(0.0))
    };
    let field_sd = match field {
        // B = (u00 u11 u22)^(−1/3) in the units of U.
        FieldReference::MeanRadius => {
            let grad = Params::from_fn(|a, _| if [0, 3, 5].contains(&a) { -cal.field / (3.0 * p[a]) } else { 0.0 });
            Some(math::sqrt((grad.transpose() * sigma * grad)[(0, 0)].max(0.0)))
        }
        _ => None,
    };
    Ok(Uncertainty {
        rms: math::sqrt((independent * tau).max(0.0)),
        p95,
        offset: [sd(6), sd(7), sd(8)],
        gains: [sd(0) / p[0], sd(3) / p[3], sd(5) / p[5]],
        nonorthogonality: [ratio_sd(1, 0), ratio_sd(2, 0), ratio_sd(4, 3)],
        field: field_sd,
        lack_of_fit: 0.0,
        noise: math::sqrt(rss / n as f64),
        samples: n,
        effective_samples: n as f64 / tau,
        doubt,
        guidance,
        covariance: core::array::from_fn(|i| core::array::from_fn(|j| sigma[(i, j)])),
    })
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
