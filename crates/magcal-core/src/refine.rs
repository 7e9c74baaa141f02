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
//! which would otherwise leave the normal matrix hopeless to factor).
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
use crate::math;

/// Whether to refine.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize), serde(rename_all = "lowercase"))]
pub enum Refinement {
    /// When it can matter ([`worth_refining`]): coverage below 1, or the cv of |h_c| after the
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
const MAX_STEPS: usize = 30;
/// Rejected trial steps in a row (each a pass, the damping ten times larger) before stopping.
const MAX_REJECTED: usize = 4;
/// A step that lowers the cost by less than this fraction ends the refinement: what is left is
/// far below the statistical error of any fit.
const CONVERGED: f64 = 1e-10;

/// Parameters: the six entries of U (u00, u01, u02, u11, u12, u22) then c.
type Params = SVector<f64, 9>;

/// Which parameters a fit kind moves: the full map (9 × k) from the kind's own parameters.
fn basis(kind: FitKind) -> (SMatrix<f64, 9, 9>, usize) {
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

fn upper(p: &Params) -> Matrix3<f64> {
    Matrix3::new(p[0], p[1], p[2], 0.0, p[3], p[4], 0.0, 0.0, p[5])
}

/// Sum of squared residuals, normal matrix JᵀJ and gradient Jᵀr over the samples.
fn normal_equations<I: Iterator<Item = [f64; 3]>>(p: &Params, samples: I) -> (f64, SMatrix<f64, 9, 9>, Params) {
    let u = upper(p);
    let c = [p[6], p[7], p[8]];
    let mut jtj = [[0.0f64; 9]; 9];
    let mut jtr = [0.0f64; 9];
    let mut cost = 0.0;
    for h in samples {
        let d = [h[0] - c[0], h[1] - c[1], h[2] - c[2]];
        let y = [
            u[(0, 0)] * d[0] + u[(0, 1)] * d[1] + u[(0, 2)] * d[2],
            u[(1, 1)] * d[1] + u[(1, 2)] * d[2],
            u[(2, 2)] * d[2],
        ];
        let (rho, dist) = (math::norm(y), math::norm(d));
        if !(rho > 0.0) {
            continue; // at the centre: no direction, no information
        }
        // The radial distance to the surface along the ray from the centre, in sample units:
        // e = |d| − |d|/ρ, |d|/ρ being the ellipsoid's radius in the sample's direction.
        let r = dist - dist / rho;
        let w = [y[0] / rho, y[1] / rho, y[2] / rho];
        let n = [d[0] / dist, d[1] / dist, d[2] / dist];
        // ∂e/∂U_jk = |d|/ρ² · w_j d_k (j ≤ k); ∂e/∂c = −(1 − 1/ρ) n − |d|/ρ² · Uᵀw.
        let (g, f) = (dist / (rho * rho), 1.0 - 1.0 / rho);
        let utw = [
            u[(0, 0)] * w[0],
            u[(0, 1)] * w[0] + u[(1, 1)] * w[1],
            u[(0, 2)] * w[0] + u[(1, 2)] * w[1] + u[(2, 2)] * w[2],
        ];
        let j = [
            g * w[0] * d[0],
            g * w[0] * d[1],
            g * w[0] * d[2],
            g * w[1] * d[1],
            g * w[1] * d[2],
            g * w[2] * d[2],
            -(f * n[0] + g * utw[0]),
            -(f * n[1] + g * utw[1]),
            -(f * n[2] + g * utw[2]),
        ];
        cost += r * r;
        for a in 0..9 {
            jtr[a] += j[a] * r;
            for b in a..9 {
                jtj[a][b] += j[a] * j[b];
            }
        }
    }
    let m = SMatrix::<f64, 9, 9>::from_fn(|a, b| if a <= b { jtj[a][b] } else { jtj[b][a] });
    (cost, m, Params::from_column_slice(&jtr))
}

/// The ellipsoid of kind `kind` that maximises the likelihood of radial noise on `samples`
/// (walked once per step), from `start`. Returns `start` unchanged if it cannot improve on it.
pub fn refine<I: Iterator<Item = [f64; 3]>>(start: &Ellipsoid, kind: FitKind, samples: impl Fn() -> I) -> Ellipsoid {
    let Some(l) = Matrix3::from_fn(|i, j| start.shape[i][j]).cholesky() else { return *start };
    let u0 = l.l().transpose();
    let mut p = Params::from_column_slice(&[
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
    let (basis, k) = basis(kind);
    let (mut cost, mut jtj, mut jtr) = normal_equations(&p, samples());
    let mut lambda = 1e-3;
    for _ in 0..MAX_STEPS {
        // The kind's own normal equations, scaled to unit diagonal.
        let g = basis.transpose() * jtj * basis;
        let b = basis.transpose() * jtr;
        let scale =
            SVector::<f64, 9>::from_fn(|i, _| if i < k && g[(i, i)] > 0.0 { 1.0 / math::sqrt(g[(i, i)]) } else { 0.0 });
        let mut improved = false;
        for _ in 0..MAX_REJECTED {
            let mut a = SMatrix::<f64, 9, 9>::identity();
            for i in 0..k {
                for j in 0..k {
                    a[(i, j)] = scale[i] * g[(i, j)] * scale[j];
                }
                a[(i, i)] += lambda;
            }
            let rhs = SVector::<f64, 9>::from_fn(|i, _| if i < k { -scale[i] * b[i] } else { 0.0 });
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
            let (trial_cost, trial_jtj, trial_jtr) = normal_equations(&trial, samples());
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
    let u = upper(&p);
    let a = u.transpose() * u;
    Ellipsoid { center: [p[6], p[7], p[8]], shape: core::array::from_fn(|i| core::array::from_fn(|j| a[(i, j)])) }
}
