//! Quality figures of a calibration: statistics of |h| (the paper's PTP and variance, plus mean,
//! std and RMS error against the reference field) and the coverage of the sphere of directions.

use crate::math;

/// Running statistics of the field magnitude |h|, fixed memory (Welford's update, so no
/// cancellation even at 50,000 nT with 0.1 nT noise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagnitudeStats {
    count: usize,
    mean: f64,
    m2: f64,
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
        Self { count: 0, mean: 0.0, m2: 0.0, min: f64::INFINITY, max: f64::NEG_INFINITY }
    }

    /// Adds the magnitude of one vector.
    pub fn push_vector(&mut self, h: [f64; 3]) {
        self.push(math::norm(h));
    }

    /// Adds one magnitude.
    pub fn push(&mut self, magnitude: f64) {
        self.count += 1;
        let delta = magnitude - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (magnitude - self.mean);
        self.min = self.min.min(magnitude);
        self.max = self.max.max(magnitude);
    }

    /// The figures, with the RMS error measured against `field` (same units as the samples).
    pub fn finish(&self, field: f64) -> Metrics {
        if self.count == 0 {
            return Metrics { count: 0, mean: f64::NAN, std: f64::NAN, variance: f64::NAN, ptp: f64::NAN, rms_error: f64::NAN };
        }
        let variance = self.m2 / self.count as f64;
        let bias = self.mean - field;
        Metrics {
            count: self.count,
            mean: self.mean,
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
        Self { edges, cells }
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
        let r = math::norm(v);
        let z = if r > 0.0 { v[2] / r } else { 1.0 };
        if z >= self.edges[0] {
            return 0;
        }
        let mut first = 1;
        for i in 0..COLLARS {
            if z >= self.edges[i + 1] {
                let phi = math::atan2(v[1], v[0]) + core::f64::consts::PI; // 0..2π
                let k = self.cells[i] as f64;
                let j = ((phi / (2.0 * core::f64::consts::PI) * k) as usize).min(self.cells[i] as usize - 1);
                return first + j;
            }
            first += self.cells[i] as usize;
        }
        COVERAGE_CELLS - 1
    }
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
        let c = self.grid.cell(v);
        self.hits[c] = self.hits[c].saturating_add(1);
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

#[cfg(test)]
mod tests {
    use super::*;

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
