//! Quality figures of a calibration: statistics of |h| (the paper's PTP and variance, plus mean,
//! std and RMS error against the reference field) and the coverage of the sphere of directions.

use crate::block::Block;
use crate::math;

/// Running statistics of the field magnitude |h|, fixed memory. Sums of deviations from a
/// shift (the first value), so 50,000 nT fields with 0.1 nT noise lose no digits, with no
/// division per sample; two sets [`merge`](Self::merge) exactly as if pushed in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnitudeStats {
    count: usize,
    shift: f64,
    sum: f64,
    sum_sq: f64,
    min: f64,
    max: f64,
}

impl Default for MagnitudeStats {
    fn default() -> Self {
        Self::new()
    }
}

impl MagnitudeStats {
    /// No samples yet.
    pub const fn new() -> Self {
        Self { count: 0, shift: 0.0, sum: 0.0, sum_sq: 0.0, min: f64::INFINITY, max: f64::NEG_INFINITY }
    }

    /// Adds the magnitude of one vector.
    #[inline]
    pub fn push_vector(&mut self, h: [f64; 3]) {
        self.push(math::norm(h));
    }

    /// Adds one magnitude.
    #[inline]
    pub fn push(&mut self, magnitude: f64) {
        if self.count == 0 {
            self.shift = magnitude;
        }
        let d = magnitude - self.shift;
        self.count += 1;
        self.sum += d;
        self.sum_sq += d * d;
        self.min = self.min.min(magnitude);
        self.max = self.max.max(magnitude);
    }

    /// Adds a block of magnitudes: the same figures as pushing them one by one up to rounding,
    /// with sums in four independent lanes (in a fixed order, so the bits are reproducible).
    #[inline(always)] // into the vector kernels, compiled with their instruction sets
    pub fn push_slice(&mut self, magnitudes: &[f64]) {
        let Some(&first) = magnitudes.first() else { return };
        if self.count == 0 {
            self.shift = first;
        }
        let shift = self.shift;
        let (mut s, mut s2) = ([0.0f64; 4], [0.0f64; 4]);
        let (mut lo, mut hi) = ([f64::INFINITY; 4], [f64::NEG_INFINITY; 4]);
        let quads = magnitudes.chunks_exact(4);
        let rest = quads.remainder();
        for q in quads {
            for l in 0..4 {
                let d = q[l] - shift;
                s[l] += d;
                s2[l] += d * d;
                lo[l] = lo[l].min(q[l]);
                hi[l] = hi[l].max(q[l]);
            }
        }
        for (l, &m) in rest.iter().enumerate() {
            let d = m - shift;
            s[l] += d;
            s2[l] += d * d;
            lo[l] = lo[l].min(m);
            hi[l] = hi[l].max(m);
        }
        self.count += magnitudes.len();
        self.sum += (s[0] + s[1]) + (s[2] + s[3]);
        self.sum_sq += (s2[0] + s2[1]) + (s2[2] + s2[3]);
        self.min = self.min.min(lo[0].min(lo[1]).min(lo[2].min(lo[3])));
        self.max = self.max.max(hi[0].max(hi[1]).max(hi[2].max(hi[3])));
    }

    /// Smallest value pushed (+∞ when none).
    pub fn min(&self) -> f64 {
        self.min
    }

    /// Largest value pushed (−∞ when none).
    pub fn max(&self) -> f64 {
        self.max
    }

    /// Adds the values of `other`.
    pub fn merge(&mut self, other: &Self) {
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            *self = *other;
            return;
        }
        // Re-express other's sums about this shift: Σ(m − s) = Σ(m − s') + n (s' − s).
        let k = other.shift - self.shift;
        let n = other.count as f64;
        self.sum += other.sum + n * k;
        self.sum_sq += other.sum_sq + 2.0 * k * other.sum + n * k * k;
        self.count += other.count;
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }

    /// The figures, with the RMS error measured against `field` (same units as the samples).
    pub fn finish(&self, field: f64) -> Metrics {
        if self.count == 0 {
            return Metrics {
                count: 0,
                mean: f64::NAN,
                std: f64::NAN,
                variance: f64::NAN,
                ptp: f64::NAN,
                rms_error: f64::NAN,
            };
        }
        let n = self.count as f64;
        let mean_d = self.sum / n;
        let variance = (self.sum_sq / n - mean_d * mean_d).max(0.0);
        let mean = self.shift + mean_d;
        let bias = mean - field;
        Metrics {
            count: self.count,
            mean,
            std: math::sqrt(variance),
            variance,
            ptp: self.max - self.min,
            rms_error: math::sqrt(variance + bias * bias),
        }
    }
}

/// Statistics of |h| over a set of samples, in the samples' units.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Metrics {
    /// Number of samples.
    pub count: usize,
    /// Mean of |h|.
    pub mean: f64,
    /// Standard deviation of |h| (population, divided by `count`).
    pub std: f64,
    /// Variance of |h| (population), units squared. The paper's second figure.
    pub variance: f64,
    /// Peak-to-peak of |h|: max − min. The paper's first figure.
    pub ptp: f64,
    /// Root mean square of |h| − B, where B is the calibration's reference field.
    pub rms_error: f64,
}

impl Metrics {
    /// Coefficient of variation std / mean (dimensionless).
    pub fn cv(&self) -> f64 {
        self.std / self.mean
    }
}

/// Number of cells of the coverage grid.
pub const COVERAGE_CELLS: usize = 100;
/// Collars between the two polar caps of the grid (fixed by [`COVERAGE_CELLS`], see [`SphereGrid`]).
const COLLARS: usize = 8;

/// An equal-area partition of the unit sphere into [`COVERAGE_CELLS`] cells: two polar caps and
/// latitude collars, each collar split evenly in longitude (the "recursive zonal" construction).
/// Every cell has area 4π/100 sr, about 20° × 20°, so the fraction of cells hit is the fraction of
/// the sphere's area with samples nearby.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereGrid {
    /// z = cos(colatitude) of the lower edge of the north cap and of each collar, descending.
    edges: [f64; COLLARS + 1],
    /// Cells in each collar.
    cells: [u16; COLLARS],
    /// Index of the first cell of each collar.
    first: [u16; COLLARS],
}

impl Default for SphereGrid {
    fn default() -> Self {
        Self::new()
    }
}

impl SphereGrid {
    /// Builds the 100-cell partition.
    pub fn new() -> Self {
        let n = COVERAGE_CELLS as f64;
        let cap_theta = libm::acos(1.0 - 2.0 / n);
        let collar_height = (core::f64::consts::PI - 2.0 * cap_theta) / COLLARS as f64;
        // Ideal cell count of each collar from its area, rounded with the error carried on so
        // that the collars hold exactly N − 2 cells.
        let mut cells = [0u16; COLLARS];
        let mut carry = 0.0;
        for (i, c) in cells.iter_mut().enumerate() {
            let top = cap_theta + collar_height * i as f64;
            let area = 2.0 * core::f64::consts::PI * (libm::cos(top) - libm::cos(top + collar_height));
            let ideal = area / (4.0 * core::f64::consts::PI / n) + carry;
            let rounded = libm::round(ideal);
            carry = ideal - rounded;
            *c = rounded as u16;
        }
        // Collar edges placed so that each collar's area is exactly its cells × the cell area.
        let mut edges = [0.0; COLLARS + 1];
        let mut above = 1.0; // cells above the edge: the north cap
        edges[0] = 1.0 - 2.0 / n;
        for i in 0..COLLARS {
            above += cells[i] as f64;
            edges[i + 1] = 1.0 - 2.0 * above / n;
        }
        let mut first = [0u16; COLLARS];
        let mut next = 1;
        for i in 0..COLLARS {
            first[i] = next;
            next += cells[i];
        }
        Self { edges, cells, first }
    }

    /// The bounds of cell `index` in (z, azimuth): `[z_low, z_high, azimuth_low, azimuth_high]`,
    /// z the direction's z-component, azimuth atan2(y, x) in radians (−π..π). In the
    /// cylindrical equal-area projection (azimuth, z) every cell is a rectangle of equal area.
    pub fn bounds(&self, index: usize) -> [f64; 4] {
        let pi = core::f64::consts::PI;
        if index == 0 {
            return [self.edges[0], 1.0, -pi, pi];
        }
        if index >= COVERAGE_CELLS - 1 {
            return [-1.0, self.edges[COLLARS], -pi, pi];
        }
        let mut first = 1;
        for i in 0..COLLARS {
            let k = self.cells[i] as usize;
            if index < first + k {
                let j = (index - first) as f64;
                let w = 2.0 * pi / k as f64;
                return [self.edges[i + 1], self.edges[i], -pi + j * w, -pi + (j + 1.0) * w];
            }
            first += k;
        }
        unreachable!("index below COVERAGE_CELLS")
    }

    /// The cell of a direction (any non-zero vector; it need not be a unit vector).
    pub fn cell(&self, v: [f64; 3]) -> usize {
        self.cell_of(v, math::norm(v))
    }

    /// The cell of `v`, whose norm `r` is known. Branch-free in the collar search: random
    /// directions would defeat a branch predictor.
    #[inline]
    pub fn cell_of(&self, v: [f64; 3], r: f64) -> usize {
        // Edges above the direction's z = v[2] / r, compared as v[2] < e r (no division):
        // 0 = north cap, COLLARS + 1 = south cap, k = collar k − 1.
        let above = self.edges.iter().map(|&e| (v[2] < e * r) as usize).sum::<usize>();
        if above == 0 {
            return 0;
        }
        if above > COLLARS {
            return COVERAGE_CELLS - 1;
        }
        let collar = above - 1;
        let k = self.cells[collar] as usize;
        let j = ((azimuth_turns(v[0], v[1]) * k as f64) as usize).min(k - 1);
        self.first[collar] as usize + j
    }

    /// [`cell_of`](Self::cell_of) of the first `n` directions of a block, one array per axis
    /// with their norms `r`: the same cells, lane by lane (vector code where the CPU has it).
    pub(crate) fn cells_of(&self, v: [&[f64; LEN]; 3], r: &[f64; LEN], n: usize, out: &mut [u8; LEN]) {
        cells_lanes(self, v, r, n, out);
    }
}

/// Lanes of a block kernel.
const LEN: usize = crate::block::LEN;
// A cell index fits a byte.
const _: () = assert!(COVERAGE_CELLS <= 256);

impl SphereGrid {
    /// The cells of a block's calibrated directions M (h − b): [`cell`](Self::cell) of each,
    /// with M (h − b) and its norm in `Calibration::apply`'s arithmetic.
    pub(crate) fn cells_of_calibrated(&self, m: &[[f64; 3]; 3], b: [f64; 3], block: &Block, out: &mut [u8; LEN]) {
        let (mut v, mut r) = (Block::new(), [0.0; LEN]);
        calibrate_lanes(m, b, block, &mut v, &mut r);
        self.cells_of([&v.x, &v.y, &v.z], &r, block.len(), out);
    }
}

/// [`Block::calibrate_into`] as a vector kernel of its own.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn calibrate_lanes(m: &[[f64; 3]; 3], b: [f64; 3], block: &Block, v: &mut Block, r: &mut [f64; LEN]) {
    block.calibrate_into(m, b, v, r);
}

/// [`SphereGrid::cells_of`]: `cell_of`'s arithmetic with its branches and table lookups made
/// selects over the collars (in 32-bit integers, which the vector units convert and compare),
/// so that the loop is one vector loop.
#[inline(never)]
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn cells_lanes(grid: &SphereGrid, v: [&[f64; LEN]; 3], r: &[f64; LEN], n: usize, out: &mut [u8; LEN]) {
    // Whole numbers are kept as floats and read from the bits of x + 2^52 (the low bits of its
    // mantissa): float-to-integer conversions, which must saturate, do not vectorise.
    const WHOLE: f64 = 4_503_599_627_370_496.0;
    let cells = grid.cells.map(f64::from);
    let first = grid.first.map(f64::from);
    for l in 0..n.min(LEN) {
        let (z, rl) = (v[2][l], r[l]);
        let above = grid.edges.iter().map(|&e| (z < e * rl) as i32).sum::<i32>();
        let (mut k, mut start) = (cells[0], first[0]);
        for c in 1..COLLARS {
            if above - 1 == c as i32 {
                (k, start) = (cells[c], first[c]);
            }
        }
        // `cell_of`'s (turns k) as usize, at most k − 1: clamped (NaN to 0), then floored, as
        // q ≥ 0 rounded to the nearest whole number less one where that rounded up.
        let q = (azimuth_turns(v[0][l], v[1][l]) * k).max(0.0).min(k - 1.0);
        let nearest = (q + WHOLE) - WHOLE;
        let j = nearest - f64::from(u8::from(nearest > q));
        let cell = if above == 0 {
            0.0
        } else if above > COLLARS as i32 {
            (COVERAGE_CELLS - 1) as f64
        } else {
            start + j
        };
        out[l] = (cell + WHOLE).to_bits() as u8;
    }
}

/// (atan2(y, x) + π) / 2π in [0, 1), to about 1e-6 turn: a cell index needs no more, and it
/// costs a fraction of `atan2`.
#[inline]
fn azimuth_turns(x: f64, y: f64) -> f64 {
    use core::f64::consts::{FRAC_PI_2, PI};
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    let t = lo / hi.max(f64::MIN_POSITIVE); // 0..=1; 0 at the origin
    // atan(t) on [0, 1] (Abramowitz & Stegun 4.4.49, error below 1e-5 rad), then the octant
    // folded back by arithmetic rather than branches, which random directions would mispredict.
    let t2 = t * t;
    let mut a = t * (0.999_866_0 + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))));
    a += ((ax < ay) as u8 as f64) * (FRAC_PI_2 - 2.0 * a);
    a += ((x < 0.0) as u8 as f64) * (PI - 2.0 * a);
    a *= 1.0 - 2.0 * ((y < 0.0) as u8 as f64);
    (a + PI) * (0.5 / PI)
}

/// Which cells of the [`SphereGrid`] the directions of a set of vectors hit, with counts.
/// Fixed memory (400 bytes).
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageMap {
    grid: SphereGrid,
    hits: [u32; COVERAGE_CELLS],
}

impl Default for CoverageMap {
    fn default() -> Self {
        Self::new()
    }
}

impl CoverageMap {
    /// An empty map.
    pub fn new() -> Self {
        Self { grid: SphereGrid::new(), hits: [0; COVERAGE_CELLS] }
    }

    /// Records the direction of `v` (a calibrated vector, centred on the fitted offset).
    pub fn push(&mut self, v: [f64; 3]) {
        self.push_with_norm(v, math::norm(v));
    }

    /// [`push`](Self::push) for a vector whose norm is known.
    #[inline]
    pub fn push_with_norm(&mut self, v: [f64; 3], norm: f64) {
        let c = self.grid.cell_of(v, norm);
        self.hits[c] = self.hits[c].saturating_add(1);
    }

    /// Records directions by their cells ([`SphereGrid::cells_of`]).
    pub(crate) fn add_cells(&mut self, cells: &[u8]) {
        for &c in cells {
            let h = &mut self.hits[usize::from(c)];
            *h = h.saturating_add(1);
        }
    }

    /// Adds the hits of `other`.
    pub fn merge(&mut self, other: &Self) {
        for (a, b) in self.hits.iter_mut().zip(other.hits.iter()) {
            *a = a.saturating_add(*b);
        }
    }

    /// True when every cell holds a direction: more samples cannot change [`fraction`](Self::fraction).
    pub fn is_full(&self) -> bool {
        self.hits.iter().all(|&h| h > 0)
    }

    /// Fraction of the sphere's area (0..=1) holding at least one direction.
    pub fn fraction(&self) -> f64 {
        self.hits.iter().filter(|&&h| h > 0).count() as f64 / COVERAGE_CELLS as f64
    }

    /// Samples per cell, for a coverage map plot.
    pub fn hits(&self) -> &[u32; COVERAGE_CELLS] {
        &self.hits
    }

    /// The grid the cells belong to (for their bounds).
    pub fn grid(&self) -> &SphereGrid {
        &self.grid
    }
}

/// Median of |h| (the mean of the two middle values for an even count; NaN for none).
#[cfg(feature = "alloc")]
pub fn median_norm<I: Iterator<Item = [f64; 3]>>(samples: I) -> f64 {
    let mut norms: alloc::vec::Vec<f64> = samples.map(math::norm).collect();
    let n = norms.len();
    if n == 0 {
        return f64::NAN;
    }
    let (_, &mut upper, _) = norms.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        upper
    } else {
        let lower = norms[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lower + upper)
    }
}

/// Direction `i` of `n` on a Fibonacci lattice: unit vectors spread evenly over the whole sphere,
/// each standing for an equal area.
pub fn fibonacci_direction(i: usize, n: usize) -> [f64; 3] {
    let golden = core::f64::consts::PI * (3.0 - math::sqrt(5.0));
    let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
    let r = math::sqrt(1.0 - z * z);
    let p = golden * i as f64;
    [r * libm::cos(p), r * libm::sin(p), z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_cells_are_the_cells_one_by_one() {
        // Directions on a fine lattice, on the collar edges and the seams of the azimuth, the
        // poles and the origin, scaled and offset: the block kernel must pick the same cells.
        let g = SphereGrid::new();
        let (m, b) = ([[2.0, 0.1, -0.3], [0.0, 0.5, 0.2], [0.0, 0.0, 1.5]], [3.0, -1.0, 0.5]);
        let mut directions: alloc::vec::Vec<[f64; 3]> = (0..5000).map(|i| fibonacci_direction(i, 5000)).collect();
        for &z in &g.edges {
            let s = libm::sqrt(1.0 - z * z);
            directions.extend((0..24).map(|k| {
                let a = k as f64 * core::f64::consts::PI / 12.0;
                [s * libm::cos(a), s * libm::sin(a), z]
            }));
        }
        directions.extend([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.0; 3], [-1.0, 0.0, 0.0], [-1.0, -0.0, 0.0]]);
        // Raw samples whose calibrated directions are those.
        let inverse = nalgebra::Matrix3::from_fn(|i, j| m[i][j]).try_inverse().expect("invertible");
        let raw: alloc::vec::Vec<[f64; 3]> = directions
            .iter()
            .map(|d| {
                let h = inverse * nalgebra::Vector3::from(*d) * 7.0;
                [h[0] + b[0], h[1] + b[1], h[2] + b[2]]
            })
            .collect();
        for part in raw.chunks(LEN) {
            let mut block = Block::new();
            block.fill(&mut part.iter().copied());
            let mut cells = [0u8; LEN];
            g.cells_of_calibrated(&m, b, &block, &mut cells);
            for (h, &c) in part.iter().zip(&cells) {
                let d = [h[0] - b[0], h[1] - b[1], h[2] - b[2]];
                let v = core::array::from_fn(|i| m[i][0] * d[0] + m[i][1] * d[1] + m[i][2] * d[2]);
                assert_eq!(usize::from(c), g.cell(v), "{h:?}");
            }
        }
    }

    #[test]
    fn block_cells_on_the_azimuth_seams_and_of_nan_are_cell_of_s() {
        // Directions whose azimuth times a collar's cell count is a whole number (the axes,
        // the diagonals, at every collar's height) and ones with NaN components: the kernel's
        // floor of a float must agree with `cell_of`'s conversion, NaN giving its cell too.
        let g = SphereGrid::new();
        let mut directions: alloc::vec::Vec<[f64; 3]> = alloc::vec::Vec::new();
        for z in g.edges.iter().flat_map(|&e| [e, e - 1e-3, e + 1e-3]).chain([0.0]) {
            for (x, y) in [(1.0, 0.0), (-1.0, 0.0), (-1.0, -0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 1.0), (-1.0, -1.0)] {
                directions.push([x, y, z]);
            }
        }
        directions.extend([[f64::NAN, 0.0, 0.1], [0.3, f64::NAN, -0.2], [0.3, 0.2, f64::NAN], [f64::NAN; 3]]);
        for part in directions.chunks(LEN) {
            let mut v = [[0.0; LEN]; 3];
            let mut r = [0.0; LEN];
            for (l, d) in part.iter().enumerate() {
                for k in 0..3 {
                    v[k][l] = d[k];
                }
                r[l] = math::norm(*d);
            }
            let mut cells = [0u8; LEN];
            g.cells_of([&v[0], &v[1], &v[2]], &r, part.len(), &mut cells);
            for (d, &c) in part.iter().zip(&cells) {
                assert_eq!(usize::from(c), g.cell(*d), "{d:?}");
            }
        }
    }

    #[test]
    fn grid_has_100_cells_of_equal_area() {
        let g = SphereGrid::new();
        let total: usize = g.cells.iter().map(|&c| c as usize).sum::<usize>() + 2;
        assert_eq!(total, COVERAGE_CELLS);
        // Last collar edge must land on the south cap: z = −1 + 2/N.
        assert!((g.edges[COLLARS] - (-1.0 + 2.0 / COVERAGE_CELLS as f64)).abs() < 1e-12);
        // Collar edges descend.
        assert!(g.edges.windows(2).all(|w| w[0] > w[1]));
    }

    #[test]
    fn bounds_contain_their_cells() {
        let g = SphereGrid::new();
        for index in 0..COVERAGE_CELLS {
            let [z0, z1, a0, a1] = g.bounds(index);
            let (z, a) = (0.5 * (z0 + z1), 0.5 * (a0 + a1));
            let r = libm::sqrt(1.0 - z * z);
            assert_eq!(g.cell([r * libm::cos(a), r * libm::sin(a), z]), index);
        }
    }

    #[test]
    fn uniform_directions_hit_cells_in_proportion_to_area() {
        // A Fibonacci lattice is uniform in area: each cell gets close to N/100 points.
        let g = SphereGrid::new();
        let n = 100_000;
        let mut hits = [0u32; COVERAGE_CELLS];
        let golden = core::f64::consts::PI * (3.0 - libm::sqrt(5.0));
        for i in 0..n {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = libm::sqrt(1.0 - z * z);
            let phi = golden * i as f64;
            hits[g.cell([r * libm::cos(phi), r * libm::sin(phi), z])] += 1;
        }
        for (c, &h) in hits.iter().enumerate() {
            assert!((h as f64 - 1000.0).abs() < 30.0, "cell {c} holds {h} of 100000");
        }
    }

    #[test]
    fn fast_azimuth_matches_atan2() {
        for i in 0..10_000 {
            let a = -core::f64::consts::PI + i as f64 * core::f64::consts::TAU / 10_000.0;
            let (x, y) = (libm::cos(a) * 3.0, libm::sin(a) * 3.0);
            let exact = (libm::atan2(y, x) + core::f64::consts::PI) / (2.0 * core::f64::consts::PI);
            assert!((azimuth_turns(x, y) - exact).abs() < 3e-6, "{a}: {} vs {exact}", azimuth_turns(x, y));
        }
        assert_eq!(azimuth_turns(0.0, 0.0), 0.5);
    }

    #[test]
    fn merged_stats_equal_the_whole() {
        let xs: [f64; 7] = [44_000.1, 43_999.9, 44_000.3, 43_999.7, 44_000.0, 51_000.0, 12.5];
        let mut whole = MagnitudeStats::new();
        xs.iter().for_each(|&x| whole.push(x));
        let (mut a, mut b) = (MagnitudeStats::new(), MagnitudeStats::new());
        xs[..3].iter().for_each(|&x| a.push(x));
        xs[3..].iter().for_each(|&x| b.push(x));
        a.merge(&b);
        let (w, m) = (whole.finish(44_000.0), a.finish(44_000.0));
        assert_eq!(w.count, m.count);
        assert!((w.mean - m.mean).abs() < 1e-9 && (w.variance - m.variance).abs() < 1e-6 && w.ptp == m.ptp);
    }

    #[test]
    fn stats_match_two_pass_figures() {
        let xs = [44_000.1, 43_999.9, 44_000.3, 43_999.7, 44_000.0];
        let mut s = MagnitudeStats::new();
        xs.iter().for_each(|&x| s.push(x));
        let m = s.finish(44_000.0);
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / 5.0;
        assert!((m.mean - mean).abs() < 1e-9);
        assert!((m.variance - var).abs() < 1e-9);
        assert!((m.ptp - 0.6).abs() < 1e-9);
        let rms = libm::sqrt(xs.iter().map(|x| (x - 44_000.0) * (x - 44_000.0)).sum::<f64>() / 5.0);
        assert!((m.rms_error - rms).abs() < 1e-9);
    }
}
