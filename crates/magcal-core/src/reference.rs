//! Calibration against a known field: for each raw reading h_r, the field e it should have read
//! in the sensor's axes (a vehicle's attitude turning a geomagnetic model's vector into its body
//! frame, or any other reference), and M, b fitted as the vector regression
//!
//! ```text
//! h_r = A e + b + noise,        M = A⁻¹,  so that h_c = M (h_r − b) ≈ e
//! ```
//!
//! Unlike the ellipsoid fit it needs no coverage of the sphere: a flight with turns, or a slow
//! yaw on the ground, determines A and b wherever the reference varies enough; M also takes in
//! the sensor's misalignment to the reference's frame. The kinds are the ellipsoid fit's: full
//! (A any 3×3), diagonal (A diagonal) and offset (A = I: the reference's scale is trusted, as in
//! ArduPilot's and PX4's quick calibrations from a known heading).
//!
//! **Robust.** Iteratively reweighted least squares with Tukey's biweight on the residual's norm
//! |h_r − A e − b| ([`CUTOFF`] per-axis standard deviations, the scale being the RMS of the
//! residuals kept), from the ordinary least-squares fit: a magnetic disturbance or an attitude
//! glitch weighs nothing once its residual is far out.
//!
//! **Uncertainty.** The regression is linear in the twelve parameters θ = (A row by row, each
//! row followed by its b): its estimate scatters as the sandwich H⁻¹ Ω H⁻¹ (H the weighted
//! normal matrix, Ω the scatter of the scores w r z), inflated as the ellipsoid fit's is
//! ([`crate::uncertainty`]) by the ratio τ ≥ 1 of the batch sums' scatter (batches of consecutive
//! samples, at least [`crate::uncertainty::MIN_BATCHES`] of them) to the independent one: the
//! attitude's errors and a vehicle's own fields are correlated in time. A batch sum misses the
//! correlation longer than itself by a term in 1 / length to first order; the ratio at half the
//! length removes it (τ = max(R_L, 2 R_L − R_L/2, 1), Richardson's extrapolation). Its error of |h_c| over
//! the whole sphere, and the 90 % bound that acceptance is judged by, are then the ellipsoid
//! fit's figures for the same M and b (|h_c| depends on the ellipsoid only; the covariance is
//! carried over to its parameters to first order); the rotation, which only the reference
//! determines, gives the direction error ([`ReferenceFit::direction`]). What it cannot see is an
//! error the reference shares with the readings: an attitude whose heading was estimated from
//! this same magnetometer pulls the fit towards the calibration that estimate used (the front
//! ends say which heading they used).

use nalgebra::{Matrix4, SMatrix, SVector, SymmetricEigen};

use crate::choice::{FitChoice, FitKind, Method};
use crate::error::Error;
use crate::math;
use crate::metrics::fibonacci_direction;
use crate::model::Calibration;
use crate::uncertainty::{self, Affine, DIRECTIONS, Doubt, MAX_CONDITION, MIN_BATCHES, Uncertainty};

/// Half-width of the biweight, in per-axis standard deviations of the residual: a residual
/// whose norm is beyond it weighs nothing (Gaussian noise in three axes goes beyond 6σ once in
/// about 40 million samples).
pub const CUTOFF: f64 = 6.0;

/// Most reweighting rounds.
const MAX_ROUNDS: usize = 50;

/// Twelve parameters: for each axis k, A's row k then b_k (index 4k + l, l = 3 for b).
type Theta = SVector<f64, 12>;
type Square12 = SMatrix<f64, 12, 12>;

/// A calibration fitted to a reference, and how well it matches it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceFit {
    /// h_c = M (h_r − b) with B the reference's mean magnitude; its quality has the figures
    /// on the readings and the uncertainty from the regression (see the module documentation).
    pub calibration: Calibration,
    /// RMS over the readings kept of |h_c − e|, the calibrated reading's distance from the
    /// reference (sample units).
    pub residual: f64,
    /// The same before calibration: RMS of |h_r − e| (sample units).
    pub residual_before: f64,
    /// RMS over the readings kept of |h_r − A e − b|, the regression's own residual (sample
    /// units): what the kinds are compared by.
    pub residual_raw: f64,
    /// Predicted RMS over the whole sphere of the calibrated direction's error, radians: the
    /// heading error a field of inclination 0 would have, before the reference's own errors.
    pub direction: f64,
    /// Readings whose residual was beyond the biweight's reach ([`CUTOFF`]).
    pub outliers: usize,
    /// Readings used.
    pub samples: usize,
}

/// Fits the kind `choice` names to the readings and the field each should have read (sample
/// units both, in time order), and judges its predicted error against `tolerance` (sample
/// units) as the ellipsoid fit does. `Auto` is the full fit where the reference varied enough
/// to determine it within the tolerance; else the offset fit, when its predicted error is
/// smaller, with the [`Warning::Unchecked`](crate::quality::Warning::Unchecked) that the front ends refuse
/// unless forced: the sensor's gains and axes are then assumed to be the reference's, not shown
/// to be (a slow level yaw determines the horizontal offsets, not the vertical gain).
pub fn fit_reference(
    readings: &[[f64; 3]],
    expected: &[[f64; 3]],
    choice: FitChoice,
    tolerance: f64,
) -> Result<ReferenceFit, Error> {
    let kind = match choice {
        FitChoice::Auto | FitChoice::Full => FitKind::Full,
        FitChoice::Diagonal => FitKind::Diagonal,
        FitChoice::Offset => FitKind::Offset,
    };
    let fit = fit_kind(readings, expected, kind, tolerance)?;
    let full = upper(&fit);
    if choice != FitChoice::Auto || full <= tolerance {
        return Ok(fit);
    }
    let mut offsets = fit_kind(readings, expected, FitKind::Offset, tolerance)?;
    if !(upper(&offsets) < full && fits_as_well(&offsets, &fit, kind)) {
        return Ok(fit);
    }
    if let Some(q) = offsets.calibration.quality.as_mut() {
        q.warnings.push(crate::quality::Warning::Unchecked { fit: FitKind::Offset, coverage: q.coverage });
    }
    Ok(offsets)
}

/// Whether the offset fit explains the readings as well as the richer `kind` does: the
/// likelihood ratio (RSS_offset − RSS_rich) / σ², σ² the richer fit's per-component residual
/// variance and the ratio over its inflation τ, below the 99th percentile of χ² with as many
/// degrees of freedom as the richer kind has more parameters (Wilson–Hilferty).
fn fits_as_well(offsets: &ReferenceFit, rich: &ReferenceFit, kind: FitKind) -> bool {
    let count = |k: FitKind| active(k).iter().filter(|&&a| a).count();
    let (p, q) = (count(FitKind::Offset), count(kind));
    let n = rich.samples.saturating_sub(rich.outliers) as f64;
    let tau = match rich.calibration.quality.and_then(|q| q.uncertainty) {
        Some(u) if u.effective_samples > 0.0 => (u.samples as f64 / u.effective_samples).max(1.0),
        _ => 1.0,
    };
    if q <= p || !(3.0 * n > q as f64) {
        return false;
    }
    let rss = |f: &ReferenceFit| f.residual_raw * f.residual_raw * f.samples.saturating_sub(f.outliers) as f64;
    let variance = rss(rich) / (3.0 * n - q as f64);
    let ratio = (rss(offsets) - rss(rich)) / (variance * tau);
    let k = (q - p) as f64;
    let h = 2.0 / (9.0 * k);
    ratio < k * libm::pow(1.0 - h + 2.326_347_874 * math::sqrt(h), 3.0)
}

/// A fit's 90 % bound, infinite when its prediction is unknown.
fn upper(fit: &ReferenceFit) -> f64 {
    match fit.calibration.quality.and_then(|q| q.uncertainty) {
        Some(u) if u.trusted() => u.upper,
        _ => f64::INFINITY,
    }
}

/// [`fit_reference`] of one kind.
fn fit_kind(
    readings: &[[f64; 3]],
    expected: &[[f64; 3]],
    kind: FitKind,
    tolerance: f64,
) -> Result<ReferenceFit, Error> {
    if readings.len() != expected.len() {
        return Err(Error::LengthMismatch { input: readings.len(), output: expected.len() });
    }
    if let Some(index) = (0..readings.len()).find(|&i| !math::is_finite3(readings[i]) || !math::is_finite3(expected[i]))
    {
        return Err(Error::NonFinite { index });
    }
    let n = readings.len();
    let need = 1 + active(kind).iter().filter(|&&a| a).count() / 3;
    if n < need {
        return Err(Error::TooFewSamples { got: n, need, fit: kind });
    }
    let pairs = || readings.iter().zip(expected).map(|(h, e)| (*h, *e));

    let mut theta = start(kind);
    let mut scale = f64::INFINITY;
    let mut condition = 1.0;
    for _ in 0..MAX_ROUNDS {
        let (next, cond) = solve(kind, &theta, scale, pairs())?;
        condition = cond;
        let moved = (next - theta).amax();
        theta = next;
        let next_scale = inlier_scale(&theta, scale, pairs());
        let settled = moved <= 1e-12 * theta.amax().max(1.0) && (next_scale - scale).abs() <= 1e-9 * next_scale;
        scale = next_scale;
        if settled {
            break;
        }
    }
    if !(scale > 0.0) {
        // An exact fit (noise-free data): keep every reading.
        scale = f64::INFINITY;
    }

    let (a, b) = unpack(&theta);
    let a_inv = a.try_inverse().ok_or(Error::SolverFailed { step: "the reference fit (A is singular)" })?;
    let field = pairs().map(|(_, e)| math::norm(e)).sum::<f64>() / n as f64;
    if !(field > 0.0) {
        return Err(Error::InvalidOption { name: "expected field", expected: "a reference field that is not zero" });
    }
    // (+ 0.0 writes an exact zero, an inverse's −0, as 0.)
    let matrix: [[f64; 3]; 3] = core::array::from_fn(|i| core::array::from_fn(|j| a_inv[(i, j)] + 0.0));
    let offset = [b[0], b[1], b[2]];
    let mut calibration =
        Calibration { method: Method::Reference, fit: kind, ..Calibration::new(matrix, offset, field) };

    let scores = Scores::gather(kind, &theta, &a_inv, scale, pairs());
    let ill = (!(condition <= MAX_CONDITION)).then_some(Doubt::IllConditioned { condition });
    let (sigma, tau) = scores.covariance(kind, &a_inv, field);
    let direction = math::sqrt((direction_weights(&a_inv, field) * sigma).trace().max(0.0));
    let kept = n - scores.outliers;
    let u = uncertainty::of_affine(&calibration.affine(), &sigma_of_ellipsoid(&theta, &sigma, field), ill, kept, tau);

    // The figures on the readings: no coverage threshold, which the reference does not need.
    let mut quality = calibration.assess(readings.iter().copied(), Some(0.0));
    quality.uncertainty = u.ok().map(|u| Uncertainty { noise: scores.calibrated_rms(), ..u });
    crate::fit::warn_of_predicted_error(&mut quality, tolerance);
    calibration.quality = Some(quality);
    Ok(ReferenceFit {
        calibration,
        residual: scores.calibrated_rms(),
        residual_raw: scores.raw_rms(),
        residual_before: math::sqrt(pairs().map(|(h, e)| sq(sub(h, e))).sum::<f64>() / n as f64),
        direction,
        outliers: scores.outliers,
        samples: n,
    })
}

/// The parameters a kind fits (index 4k + l; l = 3 is b_k).
fn active(kind: FitKind) -> [bool; 12] {
    core::array::from_fn(|p| {
        let (k, l) = (p / 4, p % 4);
        match kind {
            FitKind::Full => true,
            FitKind::Diagonal => l == k || l == 3,
            FitKind::Offset => l == 3,
        }
    })
}

/// A = I, b = 0: the start, and the value of the parameters a kind does not fit.
fn start(_kind: FitKind) -> Theta {
    Theta::from_fn(|p, _| if p % 4 == p / 4 { 1.0 } else { 0.0 })
}

fn unpack(theta: &Theta) -> (nalgebra::Matrix3<f64>, [f64; 3]) {
    (nalgebra::Matrix3::from_fn(|k, l| theta[4 * k + l]), [theta[3], theta[7], theta[11]])
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn sq(v: [f64; 3]) -> f64 {
    v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
}

/// h_r − A e − b.
fn residual(theta: &Theta, h: [f64; 3], e: [f64; 3]) -> [f64; 3] {
    core::array::from_fn(|k| {
        h[k] - theta[4 * k] * e[0] - theta[4 * k + 1] * e[1] - theta[4 * k + 2] * e[2] - theta[4 * k + 3]
    })
}

/// Tukey's biweight of a residual of norm² `r2` at per-axis scale `scale` (1 when infinite).
fn weight(r2: f64, scale: f64) -> f64 {
    if scale == f64::INFINITY {
        return 1.0;
    }
    let t = r2 / (CUTOFF * CUTOFF * scale * scale);
    if t < 1.0 { (1.0 - t) * (1.0 - t) } else { 0.0 }
}

/// The weighted least-squares parameters under the weights of `theta` at `scale`, and the
/// worst condition number of the axes' normal matrices (scaled to unit diagonal).
fn solve(
    kind: FitKind,
    theta: &Theta,
    scale: f64,
    pairs: impl Iterator<Item = ([f64; 3], [f64; 3])>,
) -> Result<(Theta, f64), Error> {
    let act = active(kind);
    let fixed = start(kind);
    let mut h = [Matrix4::<f64>::zeros(); 3];
    let mut g = [nalgebra::Vector4::<f64>::zeros(); 3];
    for (reading, e) in pairs {
        let w = weight(sq(residual(theta, reading, e)), scale);
        if w == 0.0 {
            continue;
        }
        let z = nalgebra::Vector4::new(e[0], e[1], e[2], 1.0);
        for k in 0..3 {
            // The target less what the fixed parameters explain.
            let y = reading[k] - (0..3).filter(|&l| !act[4 * k + l]).map(|l| fixed[4 * k + l] * e[l]).sum::<f64>();
            h[k] += z * z.transpose() * w;
            g[k] += z * (w * y);
        }
    }
    let mut out = fixed;
    let mut worst = 1.0f64;
    for k in 0..3 {
        let mask = |l: usize| act[4 * k + l];
        let hk = Matrix4::from_fn(|i, j| match (mask(i), mask(j)) {
            (true, true) => h[k][(i, j)],
            _ if i == j => 1.0,
            _ => 0.0,
        });
        let gk = nalgebra::Vector4::from_fn(|i, _| if mask(i) { g[k][i] } else { 0.0 });
        let d = nalgebra::Vector4::from_fn(|i, _| {
            let x = hk[(i, i)];
            if x > 0.0 { 1.0 / math::sqrt(x) } else { 0.0 }
        });
        if d.iter().any(|&x| x == 0.0) {
            return Err(Error::SolverFailed { step: "the reference fit (no reading weighs anything)" });
        }
        let scaled = Matrix4::from_fn(|i, j| hk[(i, j)] * d[i] * d[j]);
        let eig = SymmetricEigen::new(scaled).eigenvalues;
        let (lo, hi) = (eig.min(), eig.max());
        worst = worst.max(if lo > 0.0 { hi / lo } else { f64::INFINITY });
        let x = hk.cholesky().map(|c| c.solve(&gk));
        let Some(x) = x else {
            worst = f64::INFINITY;
            continue;
        };
        for l in 0..4 {
            if mask(l) {
                out[4 * k + l] = x[l];
            }
        }
    }
    Ok((out, worst))
}

/// The per-axis RMS of the residuals within reach of the biweight at the previous `scale`.
fn inlier_scale(theta: &Theta, scale: f64, pairs: impl Iterator<Item = ([f64; 3], [f64; 3])>) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for (h, e) in pairs {
        let r2 = sq(residual(theta, h, e));
        if weight(r2, scale) > 0.0 {
            sum += r2;
            count += 1;
        }
    }
    if count == 0 { 0.0 } else { math::sqrt(sum / (3 * count) as f64) }
}

/// The scores of the final fit: their independent and batch-summed scatter, and the bread.
struct Scores {
    bread: Square12,
    independent: Square12,
    /// The batch sums' outer products at the longest batches and at half their length.
    batches: [Square12; 2],
    groups: [usize; 2],
    outliers: usize,
    calibrated_sum: f64,
    raw_sum: f64,
    kept: usize,
}

impl Scores {
    fn gather(
        kind: FitKind,
        theta: &Theta,
        a_inv: &nalgebra::Matrix3<f64>,
        scale: f64,
        pairs: impl Iterator<Item = ([f64; 3], [f64; 3])> + Clone,
    ) -> Self {
        let act = active(kind);
        let n = pairs.clone().count();
        // The longest power-of-two batches that leave at least MIN_BATCHES of them.
        let mut length = 1usize;
        while n / (2 * length) >= MIN_BATCHES {
            length *= 2;
        }
        let mut s = Scores {
            bread: Square12::zeros(),
            independent: Square12::zeros(),
            batches: [Square12::zeros(); 2],
            groups: [0; 2],
            outliers: 0,
            calibrated_sum: 0.0,
            raw_sum: 0.0,
            kept: 0,
        };
        let half = (length / 2).max(1);
        let (mut batch, mut short) = (Theta::zeros(), Theta::zeros());
        for (i, (h, e)) in pairs.enumerate() {
            let r = residual(theta, h, e);
            let w = weight(sq(r), scale);
            if w == 0.0 {
                s.outliers += 1;
            } else {
                let rc = a_inv * nalgebra::Vector3::from(r);
                s.calibrated_sum += rc.norm_squared();
                s.raw_sum += sq(r);
                s.kept += 1;
                let z = [e[0], e[1], e[2], 1.0];
                let psi = Theta::from_fn(|p, _| if act[p] { w * r[p / 4] * z[p % 4] } else { 0.0 });
                for p in 0..12 {
                    for q in 0..12 {
                        if act[p] && act[q] && p / 4 == q / 4 {
                            s.bread[(p, q)] += w * z[p % 4] * z[q % 4];
                        }
                    }
                }
                s.independent += psi * psi.transpose();
                batch += psi;
                short += psi;
            }
            if (i + 1) % length == 0 || i + 1 == n {
                s.batches[0] += batch * batch.transpose();
                batch = Theta::zeros();
                s.groups[0] += 1;
            }
            if (i + 1) % half == 0 || i + 1 == n {
                s.batches[1] += short * short.transpose();
                short = Theta::zeros();
                s.groups[1] += 1;
            }
        }
        for p in 0..12 {
            if !act[p] {
                s.bread[(p, p)] = 1.0;
            }
        }
        s
    }

    /// RMS of |h_r − A e − b| over the readings kept.
    fn raw_rms(&self) -> f64 {
        if self.kept == 0 { 0.0 } else { math::sqrt(self.raw_sum / self.kept as f64) }
    }

    /// RMS of |h_c − e| over the readings kept.
    fn calibrated_rms(&self) -> f64 {
        if self.kept == 0 { 0.0 } else { math::sqrt(self.calibrated_sum / self.kept as f64) }
    }

    /// Σ of θ and the inflation τ (≥ 1) of the batch sums over independent scores, judged on the
    /// error of |h_c| over the sphere.
    fn covariance(&self, kind: FitKind, a_inv: &nalgebra::Matrix3<f64>, field: f64) -> (Square12, f64) {
        let Some(inverse) = self.bread.try_inverse() else { return (Square12::from_element(f64::NAN), 1.0) };
        let k = active(kind).iter().filter(|&&a| a).count();
        let independent = inverse * self.independent * inverse;
        let w = magnitude_weights(a_inv, field);
        let ratio = |level: usize| {
            let groups = self.groups[level] as f64;
            let correction = if self.groups[level] > k { groups / (groups - k as f64) } else { f64::INFINITY };
            let batches = inverse * self.batches[level] * inverse * correction;
            let i = (w * independent).trace();
            if i > 0.0 { (w * batches).trace() / i } else { 1.0 }
        };
        // Batch sums miss the correlation longer than a batch: to first order their scatter
        // falls short by a term in 1 / length, which the two lengths remove (Richardson).
        let (long, short) = (ratio(0), ratio(1));
        let tau = long.max(2.0 * long - short).max(1.0);
        (independent * tau, tau)
    }
}

/// The calibrated error for a true field B u: M (δA e + δb) = G(u) δθ, with G[j][4k + l] =
/// M[j][k] z_l, z = (B u, 1).
fn error_map(a_inv: &nalgebra::Matrix3<f64>, field: f64, u: [f64; 3]) -> SMatrix<f64, 3, 12> {
    let z = [field * u[0], field * u[1], field * u[2], 1.0];
    SMatrix::<f64, 3, 12>::from_fn(|j, p| a_inv[(j, p / 4)] * z[p % 4])
}

/// The mean over the sphere of g gᵀ, g = G(u)ᵀ u: the error of |h_c|.
fn magnitude_weights(a_inv: &nalgebra::Matrix3<f64>, field: f64) -> Square12 {
    let mut w = Square12::zeros();
    for i in 0..DIRECTIONS {
        let u = fibonacci_direction(i, DIRECTIONS);
        let g = error_map(a_inv, field, u).transpose() * nalgebra::Vector3::from(u);
        w += g * g.transpose() / DIRECTIONS as f64;
    }
    w
}

/// The mean over the sphere of G(u)ᵀ (I − u uᵀ) G(u) / B²: the error of the calibrated
/// direction, radians².
fn direction_weights(a_inv: &nalgebra::Matrix3<f64>, field: f64) -> Square12 {
    let mut w = Square12::zeros();
    for i in 0..DIRECTIONS {
        let u = nalgebra::Vector3::from(fibonacci_direction(i, DIRECTIONS));
        let g = error_map(a_inv, field, [u[0], u[1], u[2]]);
        let across = nalgebra::Matrix3::identity() - u * u.transpose();
        w += g.transpose() * across * g / (field * field * DIRECTIONS as f64);
    }
    w
}

/// Σ carried over to the ellipsoid's nine parameters (U, c; see [`crate::refine`]) by central
/// differences of their map from θ.
fn sigma_of_ellipsoid(theta: &Theta, sigma: &Square12, field: f64) -> SMatrix<f64, 9, 9> {
    let ellipsoid = |t: &Theta| -> Option<SVector<f64, 9>> {
        let (a, b) = unpack(t);
        let m = a.try_inverse()?;
        let matrix = core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)]));
        uncertainty::parameters(&Affine { matrix, offset: b, field, fit: FitKind::Full }).ok()
    };
    let mut jacobian = SMatrix::<f64, 9, 12>::zeros();
    for p in 0..12 {
        let step = 1e-6 * theta[p].abs().max(if p % 4 == 3 { field } else { 1.0 });
        let mut up = *theta;
        let mut down = *theta;
        up[p] += step;
        down[p] -= step;
        let (Some(hi), Some(lo)) = (ellipsoid(&up), ellipsoid(&down)) else {
            return SMatrix::from_element(f64::NAN);
        };
        jacobian.set_column(p, &((hi - lo) / (2.0 * step)));
    }
    jacobian * sigma * jacobian.transpose()
}
