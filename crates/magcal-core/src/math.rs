//! Scalar math that works with and without std. With std the native functions are used;
//! without it, `libm` (the results agree to the last bit for `sqrt`, to an ulp elsewhere).

#[cfg(feature = "std")]
mod imp {
    pub fn sqrt(x: f64) -> f64 {
        x.sqrt()
    }
    pub fn cbrt(x: f64) -> f64 {
        x.cbrt()
    }
}

#[cfg(not(feature = "std"))]
mod imp {
    pub fn sqrt(x: f64) -> f64 {
        libm::sqrt(x)
    }
    pub fn cbrt(x: f64) -> f64 {
        libm::cbrt(x)
    }
}

pub(crate) use imp::*;

/// Euclidean norm of a 3-vector.
#[inline]
pub(crate) fn norm(v: [f64; 3]) -> f64 {
    sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
}

#[inline]
pub(crate) fn is_finite3(v: [f64; 3]) -> bool {
    v[0].is_finite() && v[1].is_finite() && v[2].is_finite()
}
