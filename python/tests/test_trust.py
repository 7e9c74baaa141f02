"""How far to trust a calibration, from Python: the predicted error over the whole sphere, the
guidance, the automatic fit kind, acceptance by tolerance and cross-validation, the same as the
CLI's."""

import json
import subprocess

import numpy as np
import pytest

import magcal


@pytest.fixture(scope="module")
def cap(tmp_path_factory):
    """A 26 % cap of a simulated survey fluxgate (the paper's situation), as CSV in nT."""
    sim = magcal.simulate(coverage=0.26, samples=4000, noise=0.3, seed=7)
    path = tmp_path_factory.mktemp("trust") / "cap.csv"
    with open(path, "w") as f:
        f.write("x_nT,y_nT,z_nT\n")
        for row in sim.samples:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return path, sim.samples


def test_python_and_the_cli_give_the_same_uncertainty(cli, cap):
    path, x = cap
    out = subprocess.run([cli, "calibrate", str(path), "-q"], capture_output=True, text=True, check=True)
    from_cli = json.loads(out.stdout)["uncertainty"]
    cal = magcal.calibrate(x, units="nT")
    u = cal.uncertainty
    assert u is not None and u["doubt"] is None
    for key in ("rms", "upper", "p95", "noise", "effective_samples"):
        assert u[key] == pytest.approx(from_cli[key], rel=1e-12), key
    for key in ("offset", "gains", "nonorthogonality"):
        assert u[key] == pytest.approx(from_cli[key], rel=1e-12), key
    # The paper's cap is accepted: its predicted error's upper bound is far within 2 % of B.
    assert u["rms"] <= u["upper"] < 0.02 * cal.field and cal.tolerance == pytest.approx(0.02 * cal.field)
    assert any(w.startswith("low coverage") for w in cal.warnings)


def test_guidance_names_orientations_in_the_sensors_axes(cap):
    _, x = cap
    guidance = magcal.calibrate(x).guidance
    assert 1 <= len(guidance) <= 3
    for turn in guidance:
        assert turn["advice"].startswith("point the sensor")
        assert sum(c * c for c in turn["direction"]) == pytest.approx(1.0)
    # Each turn lowers the predicted error further.
    after = [t["predicted_after"] for t in guidance]
    assert after == sorted(after, reverse=True)


def test_a_tight_tolerance_is_refused_unless_forced_with_the_clis_message(cli, cap):
    path, x = cap
    with pytest.raises(magcal.CalibrationError) as refusal:
        magcal.calibrate(x, tolerance="0.001nT", units="nT")
    assert "predicted error too large" in str(refusal.value)
    out = subprocess.run([cli, "calibrate", str(path), "-q", "--tolerance", "0.001nT"], capture_output=True, text=True)
    # One refusal text, each front end naming its own samples and its own way to force it.
    reason = str(refusal.value).split(" (force=True")[0].removeprefix("the samples: ")
    assert reason.startswith("refused: ") and out.returncode == 1 and f"{path}: {reason} (--force" in out.stderr, out.stderr
    forced = magcal.calibrate(x, tolerance="0.001nT", units="nT", force=True)
    assert forced.tolerance == pytest.approx(0.001)
    with pytest.raises(ValueError):
        magcal.calibrate(x, tolerance="1nT")  # no units to convert from


def test_the_automatic_fit_says_why_and_validation_reports_held_out_figures(cap):
    _, x = cap
    cal = magcal.calibrate(x, validate=True)
    sel = cal.selection
    assert sel is not None and [c["fit"] for c in sel["candidates"] if c] == ["offset", "diagonal", "full"]
    assert cal.fit in ("offset", "diagonal", "full")
    v = cal.validation
    assert v["folds"] == 5 and v["samples"] > 0 and v["rms_error"] > 0
    assert magcal.calibrate(x, fit="full").selection is None
    with pytest.raises(ValueError):
        magcal.calibrate(x, method="network", epochs=2, validate=True)


def test_location_gives_the_cli_s_field_and_its_source(root, cli):
    log = magcal.read_log(root / "data/sample.mcap")
    args = ["--location", "48.8566,2.3522,35", "--date", "2026-06-01"]
    doc = json.loads(subprocess.run([cli, "calibrate", str(root / "data/sample.mcap"), "-q", *args],
                                    capture_output=True, check=True).stdout)
    for location in ((48.8566, 2.3522, 35), "48.8566,2.3522,35"):
        cal = magcal.calibrate(log.samples, units=log.units, location=location, date="2026-06-01")
        assert cal.field == doc["field"] and cal.field_source == doc["field_source"]
        assert cal.field_source.startswith("World Magnetic Model 2025 at 48.8566°, 2.3522°, 35 m")
        assert np.array_equal(cal.matrix, np.array(doc["matrix"]))
    with pytest.raises(ValueError, match="field= and location= both"):
        magcal.calibrate(log.samples, units=log.units, location=(0, 0), field=5e-5)
    with pytest.raises(ValueError, match="give units="):
        magcal.calibrate(log.samples, location=(0, 0))
    with pytest.raises(ValueError, match="location="):
        magcal.calibrate(log.samples, units="T", location="north")
    with pytest.raises(ValueError, match="date= is the date for location="):
        magcal.calibrate(log.samples, units="T", date="2026-06-01")
