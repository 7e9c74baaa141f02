"""The Python API: shapes, dtypes, errors, JSON and pickling, the estimator, the helpers."""

import json
import pickle

import numpy as np
import pytest

import magcal


@pytest.fixture(scope="module")
def run():
    return magcal.simulate(coverage=1.0, samples=20_000, noise=0.3, seed=3)


def test_calibrate_reaches_the_noise_and_apply_shapes(run):
    cal = magcal.calibrate(run.samples)
    assert cal.method == "ellipsoid" and cal.fit == "full"
    assert cal.matrix.shape == (3, 3) and cal.offset.shape == (3,)
    assert abs(cal.after["std"] / 0.3 - 1) < 0.03
    assert cal.before["ptp"] > 100 * cal.after["ptp"] / 10
    assert cal.coverage == 1.0 and cal.warnings == []
    one = cal.apply(run.samples[0])
    many = cal.apply(run.samples)
    assert one.shape == (3,) and many.shape == (20_000, 3)
    assert np.allclose(one, many[0], rtol=0, atol=1e-9)
    # The documented model, computed by numpy.
    assert np.allclose(many, (run.samples - cal.offset) @ cal.matrix.T, rtol=1e-12, atol=1e-9)
    assert np.allclose(np.linalg.norm(many, axis=1).mean(), cal.field, rtol=1e-6)


def test_dtypes_and_memory_orders_give_the_same_calibration(run):
    cal = magcal.calibrate(run.samples)
    assert magcal.calibrate(np.asfortranarray(run.samples)) == cal
    assert magcal.calibrate(run.samples[::1].copy(order="C")) == cal
    f32 = magcal.calibrate(run.samples.astype(np.float32))
    assert np.allclose(f32.offset, cal.offset, atol=0.5)
    ints = np.round(run.samples).astype(np.int64)
    assert magcal.calibrate(ints) == magcal.calibrate(ints.astype(np.float64))
    strided = np.zeros((20_000, 6))
    strided[:, ::2] = run.samples
    assert magcal.calibrate(strided[:, ::2]) == cal


def test_errors_are_clear(run):
    with pytest.raises(ValueError, match=r"expected shape \(N, 3\), got \(10, 2\)"):
        magcal.calibrate(np.zeros((10, 2)))
    with pytest.raises(TypeError, match="numeric"):
        magcal.calibrate(np.array([["a", "b", "c"]]))
    with pytest.raises(magcal.CalibrationError, match="too few samples: 5 distinct samples given, the full fit needs at least 9"):
        magcal.calibrate(run.samples[:5])
    bad = run.samples.copy()
    bad[123, 1] = np.nan
    with pytest.raises(magcal.CalibrationError, match="sample 123 is not finite"):
        magcal.calibrate(bad)
    planar = np.column_stack([np.cos(np.arange(300) * 0.1), np.sin(np.arange(300) * 0.1), np.ones(300)])
    with pytest.raises(magcal.CalibrationError, match="lie in a plane"):
        magcal.calibrate(planar)
    assert issubclass(magcal.CalibrationError, ValueError)
    with pytest.raises(TypeError, match="unexpected keyword argument .epoch."):
        magcal.calibrate(run.samples, epoch=3)
    with pytest.raises(ValueError, match="window"):
        magcal.calibrate(run.samples, window=0.1)


def test_a_predicted_error_above_the_tolerance_is_refused_unless_forced_as_in_the_cli():
    cap = magcal.simulate(coverage=0.15, samples=3000, seed=4)
    with pytest.raises(magcal.CalibrationError, match=r"refused: predicted error too large.*force=True calibrates anyway"):
        magcal.calibrate(cap.samples, fit="offset", tolerance=1e-3)
    cal = magcal.calibrate(cap.samples, fit="offset", tolerance=1e-3, force=True)
    assert cal.coverage < 0.2 and cal.tolerance == 1e-3
    assert any(w.startswith("predicted error too large") for w in cal.warnings), cal.warnings
    # Coverage below the kind's usual threshold is a warning, no longer a refusal.
    low = magcal.calibrate(magcal.simulate(coverage=0.3, samples=3000, seed=4).samples, min_coverage=0.5)
    assert any(w.startswith("low coverage") for w in low.warnings), low.warnings


def test_spikes_and_dropouts_are_left_out_unless_kept(run):
    x = run.samples.copy()
    x[1234] = [1e7, -1e7, 1e7]
    x[5000:20_000:2500] = 0.0
    cal = magcal.calibrate(x)
    assert cal.outliers == 7 and cal.samples == 20_000 and cal.after["count"] == 19_993
    assert any(w.startswith("outliers: 7 of 20000 samples") and "sample 1234" in w for w in cal.warnings), cal.warnings
    assert abs(cal.after["std"] / 0.3 - 1) < 0.03
    assert json.loads(cal.to_json())["outliers"] == 7
    clean = magcal.calibrate(run.samples)
    assert clean.outliers == 0 and clean.repeats == 0
    assert np.allclose(cal.offset, clean.offset, atol=0.05)
    with pytest.raises(magcal.CalibrationError):
        magcal.calibrate(x, reject_outliers=False)


def test_refinement_runs_on_partial_coverage_and_can_be_chosen(run):
    assert not magcal.calibrate(run.samples).refined       # σ = 0.3 nT all round: not worth it
    assert magcal.calibrate(run.samples, refine=True).refined
    assert magcal.calibrate(run.samples, refine="always").refined
    cap = magcal.simulate(coverage=0.4, samples=5_000, noise=400.0, seed=2)
    refined = magcal.calibrate(cap.samples, force=True)
    algebraic = magcal.calibrate(cap.samples, refine="off", force=True)
    assert refined.refined and not algebraic.refined
    assert json.loads(refined.to_json())["refined"] is True
    # Judged against the truth over the whole sphere: the refined fit is closer.
    directions = np.random.default_rng(0).normal(size=(20_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    truth = cap.truth
    raw = directions * truth.field @ np.linalg.inv(truth.matrix).T + truth.offset
    errors = [np.abs(np.linalg.norm(c.apply(raw), axis=1) - truth.field).max() for c in (algebraic, refined)]
    assert errors[1] < errors[0], errors
    with pytest.raises(ValueError):
        magcal.calibrate(run.samples, refine="sometimes")


def test_json_round_trip_and_pickle(run):
    cal = magcal.calibrate(run.samples, matrix="symmetric", field="median")
    doc = json.loads(cal.to_json())
    assert doc["format"] == "magcal/1" and doc["model"] == "h_c = M (h_r - b)"
    assert doc["matrix"] == cal.matrix.tolist() and doc["offset"] == cal.offset.tolist() and doc["field"] == cal.field
    again = magcal.Calibration.from_json(cal.to_json())
    assert again == cal
    assert np.array_equal(again.apply(run.samples[:5]), cal.apply(run.samples[:5]))
    assert pickle.loads(pickle.dumps(cal)) == cal
    assert "h_c = M (h_r - b)" in repr(cal) and "ellipsoid" in repr(cal)
    with pytest.raises(magcal.CalibrationError, match="not a magcal calibration JSON"):
        magcal.Calibration.from_json("{}")


def test_field_and_window_options(run):
    given = magcal.calibrate(run.samples, field=44_000.0)
    assert given.field == 44_000.0 and abs(given.after["mean"] - 44_000.0) < 1.0
    with pytest.raises(ValueError, match="field="):
        magcal.calibrate(run.samples, field="mean")
    tumble = magcal.simulate(duration=60, rotation=0.1, rate=1000, noise=1.0, seed=5)
    smooth = magcal.calibrate(tumble.samples, rate=1000, window=0.01)
    assert smooth.samples == len(tumble.samples) - 9
    assert smooth.after["std"] < magcal.calibrate(tumble.samples).after["std"]


def test_network_is_deterministic_and_close_to_geometric(run):
    geo = magcal.calibrate(run.samples)
    a = magcal.calibrate(run.samples, method="network", seed=7)
    b = magcal.calibrate(run.samples, method="network", seed=7)
    assert a.method == "network" and a == b
    assert a.after["std"] < 1.1 * geo.after["std"]
    paper = magcal.calibrate(run.samples, method="network", targets="paper", epochs=50)
    assert paper.after["std"] > 10 * geo.after["std"]


def test_helpers(run):
    m = magcal.metrics(run.samples)
    norms = np.linalg.norm(run.samples, axis=1)
    assert m["count"] == 20_000
    assert np.isclose(m["mean"], norms.mean(), rtol=1e-12) and np.isclose(m["std"], norms.std(), rtol=1e-9)
    assert np.isclose(m["ptp"], np.ptp(norms), rtol=1e-12)
    assert magcal.coverage(run.samples) == 1.0
    cap = magcal.simulate(coverage=0.3, samples=5000, seed=6)
    assert abs(magcal.coverage(cap.samples, cap.truth) - 0.3) < 0.08
    avg = magcal.moving_average(run.samples, 4)
    assert avg.shape == (19_997, 3) and np.allclose(avg[0], run.samples[:4].mean(axis=0), rtol=1e-12)
    with pytest.raises(ValueError):
        magcal.moving_average(run.samples, 0)


def test_simulate_returns_truth(run):
    assert run.samples.shape == (20_000, 3) and run.time.shape == (20_000,) and run.directions.shape == (20_000, 3)
    assert run.truth.method == "truth"
    clean = magcal.simulate(samples=500, noise=0.0, seed=3)
    assert np.allclose(np.linalg.norm(clean.truth.apply(clean.samples), axis=1), 44_000.0, rtol=1e-12)


def test_calibrator_is_shaped_like_scikit_learn(run):
    est = magcal.Calibrator(fit="full")
    out = est.fit_transform(run.samples)
    assert out.shape == run.samples.shape
    assert np.array_equal(est.matrix_, est.calibration_.matrix) and est.field_ == est.calibration_.field
    assert est.get_params() == {"fit": "full"}
    assert "Calibrator(fit='full')" == repr(est)
    with pytest.raises(RuntimeError, match="not fitted"):
        magcal.Calibrator().transform(run.samples)


def test_the_coverage_cells_are_the_reports_map(run):
    # magcal.plot draws these: the 100 equal-area cells whose hit fraction is the coverage.
    cap = magcal.simulate(coverage=0.4, samples=4000, seed=2)
    cal = magcal.calibrate(cap.samples, min_coverage=0.0)
    hits, bounds = magcal._magcal._coverage_cells(cap.samples, calibration=cal)
    assert len(hits) == len(bounds) == 100 and sum(hits) == len(cap.samples)
    assert sum(1 for n in hits if n) / 100 == cal.coverage
    area = sum((z1 - z0) * (a1 - a0) for z0, z1, a0, a1 in bounds)
    assert abs(area - 4 * np.pi) < 1e-9  # equal-area cells tile the (azimuth, z) rectangle


def test_sizes_are_bounded_before_anything_is_allocated(run):
    # Each once killed the interpreter or raised pyo3's PanicException (not an Exception).
    with pytest.raises(magcal.CalibrationError, match="window of 1000000000000 samples is longer than the log"):
        magcal.moving_average(run.samples, 10**12)
    with pytest.raises(magcal.CalibrationError, match="longer than the log"):
        magcal.calibrate(run.samples, window=1e9, rate=1e9)
    with pytest.raises(magcal.CalibrationError, match="100,000,000 samples"):
        magcal.simulate(samples=10**10)
    with pytest.raises(magcal.CalibrationError, match="100,000,000 samples"):
        magcal.simulate(duration=1e9, rate=1e3)


def test_a_still_sensor_is_refused_by_every_fit_kind():
    rng = np.random.default_rng(3)
    still = np.array([21_000.0, -3_000.0, 38_000.0]) + rng.normal(scale=0.1, size=(4000, 3))
    for fit in ("offset", "diagonal", "full"):
        with pytest.raises(magcal.CalibrationError, match="do not lie on an ellipsoid shell"):
            magcal.calibrate(still, fit=fit, force=True)
