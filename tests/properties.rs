//! Properties of the geometric calibration that hold for any sensor and any data:
//! units, shifts, sample order, streaming against batch, merged halves.

use magcal_core::simulation::cap_directions;
use magcal_core::{Calibration, Choice, Ellipsoid, EllipsoidAccumulator, FitKind, Options, calibrate};
use nalgebra::{DMatrix, Matrix3, Vector3};
use proptest::prelude::*;

/// A general linear sensor from `seed`: gains 0.5–2, cross terms up to ±0.1 (a rotated soft
/// iron), offsets up to 1.5 radii, a deterministic wobble of 0.1 % of the radius as noise;
/// read in `n` directions over the whole sphere.
fn case(seed: u64, n: usize, radius: f64) -> (Vec<[f64; 3]>, f64) {
    let s = |k: u64| {
        ((seed.wrapping_mul(6364136223846793005).wrapping_add(k.wrapping_mul(1442695040888963407)) >> 33) % 1000) as f64
            / 1000.0
    };
    let g = [
        [0.5 + 1.5 * s(1), 0.2 * (s(2) - 0.5), 0.2 * (s(3) - 0.5)],
        [0.0, 0.5 + 1.5 * s(4), 0.2 * (s(5) - 0.5)],
        [0.2 * (s(6) - 0.5), 0.0, 0.5 + 1.5 * s(7)],
    ];
    let b = [radius * 3.0 * (s(8) - 0.5), radius * 3.0 * (s(9) - 0.5), radius * 3.0 * (s(10) - 0.5)];
    let samples = cap_directions(1.0, n, seed)
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let wobble = 1.0 + 1e-3 * (i as f64 * 0.7).sin();
            core::array::from_fn(|r| b[r] + radius * wobble * (0..3).map(|c| g[r][c] * d[c]).sum::<f64>())
        })
        .collect();
    (samples, radius)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn same_model(a: &Calibration, b: &Calibration, scale: f64, tol: f64) -> Result<(), TestCaseError> {
    for i in 0..3 {
        prop_assert!(close(a.offset[i], b.offset[i], tol * scale), "offset {:?} vs {:?}", a.offset, b.offset);
        for j in 0..3 {
            prop_assert!(close(a.matrix[i][j], b.matrix[i][j], tol), "matrix {:?} vs {:?}", a.matrix, b.matrix);
        }
    }
    prop_assert!(close(a.field, b.field, tol * scale));
    Ok(())
}

/// The batch fit, written independently: the N×10 design matrix of the normalised samples and
/// its smallest right singular vector.
fn batch_fit(samples: &[[f64; 3]]) -> Ellipsoid {
    let n = samples.len() as f64;
    let mean: [f64; 3] = core::array::from_fn(|k| samples.iter().map(|x| x[k]).sum::<f64>() / n);
    let scale = (samples.iter().map(|x| (0..3).map(|k| (x[k] - mean[k]).powi(2)).sum::<f64>()).sum::<f64>() / n).sqrt();
    let d = DMatrix::from_fn(samples.len(), 10, |r, c| {
        let z: [f64; 3] = core::array::from_fn(|k| (samples[r][k] - mean[k]) / scale);
        [z[0] * z[0], z[1] * z[1], z[2] * z[2], z[0] * z[1], z[0] * z[2], z[1] * z[2], z[0], z[1], z[2], 1.0][c]
    });
    let svd = d.svd(false, true);
    let (k, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).unwrap();
    let v = svd.v_t.unwrap().row(k).transpose();
    let mut q = Matrix3::new(v[0], v[3] / 2.0, v[4] / 2.0, v[3] / 2.0, v[1], v[5] / 2.0, v[4] / 2.0, v[5] / 2.0, v[2]);
    let mut p = Vector3::new(v[6], v[7], v[8]) / 2.0;
    let mut r = v[9];
    if q.trace() < 0.0 {
        (q, p, r) = (-q, -p, -r);
    }
    let zc = -q.try_inverse().unwrap() * p;
    let kk = -p.dot(&zc) - r;
    let a = q / (kk * scale * scale);
    Ellipsoid {
        center: core::array::from_fn(|i| mean[i] + scale * zc[i]),
        shape: core::array::from_fn(|i| core::array::from_fn(|j| a[(i, j)])),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn a_change_of_units_scales_offset_and_field_and_keeps_the_shape(seed in 0u64..10_000, exp in -6i32..=6) {
        let (samples, r) = case(seed, 400, 50.0);
        let k = 10f64.powi(exp) * 1.37;
        let scaled: Vec<[f64; 3]> = samples.iter().map(|x| [x[0] * k, x[1] * k, x[2] * k]).collect();
        let a = calibrate(&samples, &Options::default()).unwrap();
        let b = calibrate(&scaled, &Options::default()).unwrap();
        let a_in_k = Calibration { offset: a.offset.map(|v| v * k), field: a.field * k, ..a };
        same_model(&a_in_k, &b, r * k, 1e-8)?;
    }

    #[test]
    fn units_far_from_any_sensor_s_fit_as_well_or_are_refused(seed in 0u64..10_000, exp in -290i32..=290) {
        // Powers of two up to 2^±290 (1e±87): inside the spread range the same model to 1e-8 (the
        // determinant behind B once fell into subnormals near 1e50); outside it, refused by name.
        let (samples, r) = case(seed, 400, 50.0);
        let k = 2f64.powi(exp);
        let scaled: Vec<[f64; 3]> = samples.iter().map(|x| [x[0] * k, x[1] * k, x[2] * k]).collect();
        let a = calibrate(&samples, &Options::default()).unwrap();
        let [low, high] = magcal_core::SPREAD_RANGE;
        match calibrate(&scaled, &Options::default()) {
            Ok(b) => {
                let a_in_k = Calibration { offset: a.offset.map(|v| v * k), field: a.field * k, ..a };
                same_model(&a_in_k, &b, r * k, 1e-8)?;
            }
            Err(e) => {
                prop_assert!(matches!(e, magcal_core::Error::OutOfRange { .. }), "{e}");
                prop_assert!(!(low * 1e3..=high * 1e-3).contains(&(r * k)), "refused at radius {}: {e}", r * k);
            }
        }
        if (low * 1e3..=high * 1e-3).contains(&(r * k)) {
            prop_assert!(calibrate(&scaled, &Options::default()).is_ok(), "radius {}", r * k);
        }
    }

    #[test]
    fn a_shift_moves_the_offset(seed in 0u64..10_000, dx in -100.0f64..100.0, dy in -100.0f64..100.0, dz in -100.0f64..100.0) {
        // Shifts up to 100 field radii.
        let (samples, r) = case(seed, 400, 50.0);
        let d = [dx * r, dy * r, dz * r];
        let moved: Vec<[f64; 3]> = samples.iter().map(|x| [x[0] + d[0], x[1] + d[1], x[2] + d[2]]).collect();
        let a = calibrate(&samples, &Options::default()).unwrap();
        let b = calibrate(&moved, &Options::default()).unwrap();
        let a_moved = Calibration { offset: core::array::from_fn(|i| a.offset[i] + d[i]), ..a };
        same_model(&a_moved, &b, r, 1e-7)?;
    }

    #[test]
    fn sample_order_does_not_matter(seed in 0u64..10_000, rot in 1usize..399) {
        let (samples, r) = case(seed, 400, 50.0);
        let mut reordered = samples.clone();
        reordered.reverse();
        reordered.rotate_left(rot);
        let a = calibrate(&samples, &Options::default()).unwrap();
        let b = calibrate(&reordered, &Options::default()).unwrap();
        same_model(&a, &b, r, 1e-9)?;
    }

    #[test]
    fn streaming_equals_batch(seed in 0u64..10_000) {
        let (samples, r) = case(seed, 300, 50.0);
        let mut acc = EllipsoidAccumulator::new();
        for x in &samples {
            acc.push(*x).unwrap();
        }
        let s = acc.fit(FitKind::Full).unwrap();
        let b = batch_fit(&samples);
        for i in 0..3 {
            prop_assert!(close(s.center[i], b.center[i], 1e-8 * r), "{:?} vs {:?}", s.center, b.center);
            for j in 0..3 {
                prop_assert!(close(s.shape[i][j] * r * r, b.shape[i][j] * r * r, 1e-8));
            }
        }
    }

    #[test]
    fn merged_halves_equal_the_whole(seed in 0u64..10_000, cut in 1usize..499) {
        let (samples, r) = case(seed, 500, 50.0);
        let mut whole = EllipsoidAccumulator::new();
        whole.extend(&samples).unwrap();
        let (mut left, mut right) = (EllipsoidAccumulator::new(), EllipsoidAccumulator::new());
        left.extend(&samples[..cut]).unwrap();
        right.extend(&samples[cut..]).unwrap();
        left.merge(&right);
        prop_assert_eq!(left.count(), whole.count());
        for &kind in FitKind::ALL {
            let (a, b) = (left.fit(kind).unwrap(), whole.fit(kind).unwrap());
            // A sphere fitted to a 4:1 ellipsoid may put its centre thousands of radii away:
            // agreement is judged relative to the size of what is compared.
            let size = r.max(b.center.iter().fold(0.0f64, |m, c| m.max(c.abs())));
            for i in 0..3 {
                prop_assert!(close(a.center[i], b.center[i], 1e-9 * size), "{kind}: {:?} vs {:?}", a.center, b.center);
                for j in 0..3 {
                    prop_assert!(close(a.shape[i][j] * r * r, b.shape[i][j] * r * r, 1e-9));
                }
            }
        }
    }
}
