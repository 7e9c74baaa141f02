//! The calibration model h_c = M (h_r − b): the [`Calibration`], its construction from an
//! ellipsoid or from constants, and applying it.
//!
//! Conventions, everywhere a number leaves this crate: column vectors; `matrix` is M stored
//! row-major (`matrix[i][j]` multiplies component j of the input to give component i); the
//! offset b is subtracted before M is applied; all quantities are in the units of the samples.

use nalgebra::{Matrix3, SymmetricEigen};

use crate::choice::{FieldReference, FitKind, MatrixForm, Method};
use crate::ellipsoid::Ellipsoid;
use crate::error::Error;
use crate::executor::{self, Samples};
use crate::math;
use crate::quality::{self, Quality};
use crate::uncertainty::{self, Affine, Uncertainty};

/// A calibration in single precision, for firmware whose FPU is f32 only: h_c = M (h_r − b),
/// M row-major, b and B in sample units. Build it from constants in flash with [`new`](Self::new),
/// or from a fitted [`Calibration`] with [`Calibration::to_f32`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationF32 {
    /// M, row-major, applied to column vectors.
    pub matrix: [[f32; 3]; 3],
    /// b, subtracted before M (sample units).
    pub offset: [f32; 3],
    /// B (sample units).
    pub field: f32,
}

impl CalibrationF32 {
    /// A calibration from its constants.
    pub const fn new(matrix: [[f32; 3]; 3], offset: [f32; 3], field: f32) -> Self {
        Self { matrix, offset, field }
    }

    /// h_c = M (h_r − b) for one sample, in f32.
    #[inline]
    pub fn apply(&self, raw: [f32; 3]) -> [f32; 3] {
        let y = [raw[0] - self.offset[0], raw[1] - self.offset[1], raw[2] - self.offset[2]];
        let m = &self.matrix;
        [
            m[0][0] * y[0] + m[0][1] * y[1] + m[0][2] * y[2],
            m[1][0] * y[0] + m[1][1] * y[1] + m[1][2] * y[2],
            m[2][0] * y[0] + m[2][1] * y[1] + m[2][2] * y[2],
        ]
    }
}

/// A magnetometer calibration: h_c = M (h_r − b), with |h_c| = B in every orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// M, row-major, applied to column vectors.
    pub matrix: [[f64; 3]; 3],
    /// b, the hard-iron offset, subtracted before M (sample units).
    pub offset: [f64; 3],
    /// B, the field magnitude the calibrated vectors have (sample units).
    pub field: f64,
    /// How it was found.
    pub method: Method,
    /// The ellipsoid kind fitted.
    pub fit: FitKind,
    /// Figures on the calibration data; `None` when built from constants or an ellipsoid.
    pub quality: Option<Quality>,
}

impl Calibration {
    /// A calibration from its constants (say, stored in flash): M row-major, b and B in sample
    /// units; method ellipsoid, full fit, no figures.
    pub const fn new(matrix: [[f64; 3]; 3], offset: [f64; 3], field: f64) -> Self {
        Self { matrix, offset, field, method: Method::Ellipsoid, fit: FitKind::Full, quality: None }
    }

    /// The same model in f32 for [`CalibrationF32::apply`] (each number rounded to nearest).
    pub fn to_f32(&self) -> CalibrationF32 {
        CalibrationF32::new(self.matrix.map(|r| r.map(|v| v as f32)), self.offset.map(|v| v as f32), self.field as f32)
    }

    /// The identity calibration (M = I, b = 0) for a field of magnitude `field`.
    pub const fn identity(field: f64) -> Self {
        Self::new([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], [0.0; 3], field)
    }

    /// The calibration that maps `ellipsoid` onto the sphere of radius `field`.
    pub fn from_ellipsoid(ellipsoid: &Ellipsoid, fit: FitKind, form: MatrixForm, field: f64) -> Result<Self, Error> {
        let a = Matrix3::from_fn(|i, j| ellipsoid.shape[i][j]);
        let unit = match form {
            // With A = L Lᵀ, U = Lᵀ is upper triangular and |U y|² = yᵀ A y.
            MatrixForm::Cholesky => a
                .cholesky()
                .ok_or(Error::SolverFailed { step: "the Cholesky factor of the ellipsoid" })?
                .l()
                .transpose(),
            MatrixForm::Symmetric => {
                let s = square_root(a);
                // Symmetric to the last bit, not only to rounding.
                (s + s.transpose()) * 0.5
            }
        };
        let m = unit * field;
        let matrix = core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)]));
        Ok(Self { fit, ..Self::new(matrix, ellipsoid.center, field) })
    }

    /// M in symmetric form: S = (MᵀM)^½, the polar factor of M, with |S y| = |M y| for every y.
    /// It equals M up to a rotation of the calibrated frame, and is the form autopilots take
    /// (ArduPilot's and PX4's soft-iron matrices are symmetric).
    pub fn symmetric_matrix(&self) -> [[f64; 3]; 3] {
        let m = Matrix3::from_fn(|i, j| self.matrix[i][j]);
        let s = square_root(m.transpose() * m);
        core::array::from_fn(|i| core::array::from_fn(|j| s[(i, j)]))
    }

    /// h_c = M (h_r − b) for one sample.
    #[inline]
    pub fn apply(&self, raw: [f64; 3]) -> [f64; 3] {
        let y = [raw[0] - self.offset[0], raw[1] - self.offset[1], raw[2] - self.offset[2]];
        let m = &self.matrix;
        [
            m[0][0] * y[0] + m[0][1] * y[1] + m[0][2] * y[2],
            m[1][0] * y[0] + m[1][1] * y[1] + m[1][2] * y[2],
            m[2][0] * y[0] + m[2][1] * y[1] + m[2][2] * y[2],
        ]
    }

    /// Calibrates `raw` into `out`, without allocating. Both slices must be as long: otherwise
    /// [`Error::LengthMismatch`] and `out` is untouched.
    pub fn apply_to(&self, raw: &[[f64; 3]], out: &mut [[f64; 3]]) -> Result<(), Error> {
        if raw.len() != out.len() {
            return Err(Error::LengthMismatch { input: raw.len(), output: out.len() });
        }
        for (o, &r) in out.iter_mut().zip(raw) {
            *o = self.apply(r);
        }
        Ok(())
    }

    /// Calibrates every sample in place.
    pub fn apply_in_place(&self, samples: &mut [[f64; 3]]) {
        for s in samples {
            *s = self.apply(*s);
        }
    }

    /// The predicted error over the whole sphere and the parameters' uncertainty, from the
    /// samples it was fitted on with their indices in time order (outliers left out), B as
    /// `field` says, their directions covering `coverage` (0..=1) of the sphere
    /// ([`crate::uncertainty`]). Two passes over the samples.
    pub fn uncertainty<I: Iterator<Item = (usize, [f64; 3])>>(
        &self,
        field: FieldReference,
        coverage: f64,
        samples: impl Fn() -> I,
    ) -> Result<Uncertainty, Error> {
        uncertainty::estimate(&self.affine(), field, coverage, &executor::Serial(samples))
    }

    /// [`uncertainty`](Self::uncertainty) from samples visited chunk by chunk
    /// ([`executor::Serial`], or [`executor::Chunked`] on all cores): the same bits either way.
    pub fn uncertainty_of(
        &self,
        field: FieldReference,
        coverage: f64,
        samples: &impl executor::Visit,
    ) -> Result<Uncertainty, Error> {
        uncertainty::estimate(&self.affine(), field, coverage, samples)
    }

    /// M, b, B and the fit kind, without the figures.
    pub fn affine(&self) -> Affine {
        Affine { matrix: self.matrix, offset: self.offset, field: self.field, fit: self.fit }
    }

    /// Measures this calibration on `samples`: |h| before and after, coverage, and the
    /// coverage warning for the fit kind (threshold `min_coverage`, or the kind's default).
    pub fn assess<I: IntoIterator<Item = [f64; 3]>>(&self, samples: I, min_coverage: Option<f64>) -> Quality {
        let a = quality::assess_iter(self.matrix, self.offset, samples.into_iter(), &quality::keep_all);
        a.quality(self.fit, self.field, min_coverage)
    }

    /// [`assess`](Self::assess) on random-access samples, chunks on all cores with `std`; the
    /// same result to the bit.
    pub fn assess_samples<S: Samples + ?Sized>(&self, samples: &S, min_coverage: Option<f64>) -> Quality {
        let a = quality::assess_indexed(self.matrix, self.offset, samples, &quality::keep_all);
        a.quality(self.fit, self.field, min_coverage)
    }
}

/// The square root of a symmetric positive semi-definite matrix, by its eigen-decomposition
/// (eigenvalues below 0 by rounding taken as 0).
fn square_root(a: Matrix3<f64>) -> Matrix3<f64> {
    let eig = SymmetricEigen::new(a);
    let root = eig.eigenvalues.map(|l| math::sqrt(l.max(0.0)));
    eig.eigenvectors * Matrix3::from_diagonal(&root) * eig.eigenvectors.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_symmetric_form_keeps_magnitudes() {
        let m = [[1.2, 0.1, -0.05], [0.0, 0.9, 0.2], [0.0, 0.0, 1.05]];
        let s = Calibration::new(m, [0.0; 3], 1.0).symmetric_matrix();
        assert!((s[0][1] - s[1][0]).abs() < 1e-12 && (s[1][2] - s[2][1]).abs() < 1e-12);
        for y in [[1.0, 0.0, 0.0], [0.3, -0.7, 0.2], [0.0, 0.5, 0.5]] {
            let n = |a: &[[f64; 3]; 3]| {
                math::sqrt((0..3).map(|i| (0..3).map(|j| a[i][j] * y[j]).sum::<f64>().powi(2)).sum::<f64>())
            };
            assert!((n(&m) - n(&s)).abs() < 1e-12);
        }
    }
}
