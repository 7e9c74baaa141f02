//! A small ground-truth generator shared by the end-to-end tests and the benchmarks, until the
//! core's simulator takes its place: a fluxgate with gains, non-orthogonal axes, an offset and
//! white noise, read in a constant field.

use magcal_core::Calibration;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal, UnitSphere};

/// A linear three-axis sensor: h_r = G h + b + noise.
#[derive(Debug, Clone)]
pub struct Sensor {
    /// G: gains and non-orthogonality, row-major.
    pub gain: [[f64; 3]; 3],
    /// b, in the field's units.
    pub offset: [f64; 3],
    /// White noise σ per axis.
    pub noise: f64,
}

impl Sensor {
    /// A paper-typical fluxgate drawn at random: gains within ±0.5 %, non-orthogonality angles
    /// below 1°, offsets up to 50 nT.
    pub fn fluxgate(seed: u64, noise: f64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut u = |a: f64| (rng.random::<f64>() * 2.0 - 1.0) * a;
        let g = [1.0 + u(0.005), 1.0 + u(0.005), 1.0 + u(0.005)];
        let deg = core::f64::consts::PI / 180.0;
        let (v12, v13, v23) = (u(1.0) * deg, u(1.0) * deg, u(1.0) * deg);
        // Axis 1 along x; axis 2 tilted by v12 in the x-y plane; axis 3 tilted by v13 and v23.
        let axes = [
            [1.0, 0.0, 0.0],
            [v12.sin(), v12.cos(), 0.0],
            [v13.sin(), v23.sin(), (1.0 - v13.sin().powi(2) - v23.sin().powi(2)).sqrt()],
        ];
        let gain = core::array::from_fn(|i| core::array::from_fn(|j| g[i] * axes[i][j]));
        Self { gain, offset: [u(50.0), u(50.0), u(50.0)], noise }
    }

    /// The reading of field vector `h` without noise.
    pub fn read_exact(&self, h: [f64; 3]) -> [f64; 3] {
        core::array::from_fn(|i| (0..3).map(|j| self.gain[i][j] * h[j]).sum::<f64>() + self.offset[i])
    }

    /// Readings of a field of magnitude `field` along each direction, with noise.
    pub fn read_all(&self, field: f64, directions: &[[f64; 3]], seed: u64) -> Vec<[f64; 3]> {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
        let normal = Normal::new(0.0, self.noise.max(f64::MIN_POSITIVE)).unwrap();
        directions
            .iter()
            .map(|d| {
                let r = self.read_exact([d[0] * field, d[1] * field, d[2] * field]);
                if self.noise > 0.0 { core::array::from_fn(|i| r[i] + normal.sample(&mut rng)) } else { r }
            })
            .collect()
    }
}

/// `n` directions drawn uniformly on the sphere.
pub fn uniform_directions(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n).map(|_| UnitSphere.sample(&mut rng)).collect()
}

/// `n` directions in a Fibonacci lattice: evenly spread over the whole sphere.
pub fn fibonacci_directions(n: usize) -> Vec<[f64; 3]> {
    let golden = core::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let p = golden * i as f64;
            [r * p.cos(), r * p.sin(), z]
        })
        .collect()
}

/// The full-sphere error of `cal` on `sensor`: PTP of |h_c| over 20,000 directions covering
/// the whole sphere, noise-free. What a survey suffers, whatever the calibration data covered.
pub fn full_sphere_ptp(cal: &Calibration, sensor: &Sensor, field: f64) -> f64 {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for d in fibonacci_directions(20_000) {
        let c = cal.apply(sensor.read_exact([d[0] * field, d[1] * field, d[2] * field]));
        let m = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
        lo = lo.min(m);
        hi = hi.max(m);
    }
    hi - lo
}

/// `n` directions along a spherical spiral from +z to −z with even spacing: consecutive
/// directions are neighbours, as in a slow continuous rotation.
pub fn spiral_directions(n: usize) -> Vec<[f64; 3]> {
    let mut phi: f64 = 0.0;
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            phi += 3.6 / (n as f64 * (1.0 - z * z)).sqrt();
            [r * phi.cos(), r * phi.sin(), z]
        })
        .collect()
}
