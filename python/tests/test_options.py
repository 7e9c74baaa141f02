"""Every option of `calibrate`, through the CLI and through Python: the same calibration JSON,
byte for byte (both front ends hand the core's options to the same code and write the JSON with
the core's one writer)."""

import json
import subprocess

import numpy as np
import pytest

import magcal


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A 70 % cap of a simulated fluxgate, with repeated samples and one spike, as CSV (the
    numbers written in full, so that the CLI reads the very values Python is given)."""
    sim = magcal.simulate(coverage=0.7, samples=3000, noise=2.0, seed=4)
    x = sim.samples.copy()
    x[100:140:2] = x[99:139:2]  # repeats: a log written faster than the sensor updates
    x[1500] *= 1.5  # a spike
    path = tmp_path_factory.mktemp("options") / "log.csv"
    with open(path, "w") as f:
        f.write("x,y,z\n")
        for row in x:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return path, x


# (Python keyword arguments, CLI flags): each option at a value other than its default.
CASES = [
    ({}, []),
    ({"fit": "offset"}, ["--fit", "offset"]),
    ({"fit": "diagonal"}, ["--fit", "diagonal"]),
    ({"fit": "full"}, ["--fit", "full"]),
    ({"matrix": "symmetric"}, ["--matrix", "symmetric"]),
    ({"field": "median"}, ["--field", "median"]),
    ({"field": "mean-radius"}, ["--field", "mean-radius"]),
    ({"field": 44012.5}, ["--field", "44012.5"]),
    ({"window": 0.1, "rate": 25.0}, ["--window", "0.1", "--rate", "25"]),
    ({"window": 0.03, "rate": 250.0}, ["--window", "0.03", "--rate", "250"]),
    ({"min_coverage": 0.95}, ["--min-coverage", "0.95"]),
    ({"min_coverage": 0.0}, ["--min-coverage", "0"]),
    ({"fit": "auto"}, ["--fit", "auto"]),
    ({"tolerance": "0.1%"}, ["--tolerance", "0.1%"]),
    ({"tolerance": 5.0}, ["--tolerance", "5"]),
    ({"tolerance": "2nT", "units": "nT"}, ["--tolerance", "2nT", "--units", "nT"]),
    ({"validate": True}, ["--validate"]),
    ({"skip_repeats": False}, ["--keep-repeats"]),
    ({"reject_outliers": False}, ["--keep-outliers"]),
    ({"refine": "always"}, ["--refine", "always"]),
    ({"refine": "off"}, ["--refine", "off"]),
    ({"refine": False}, ["--refine", "off"]),
    ({"method": "network", "epochs": 5}, ["--method", "network", "--epochs", "5"]),
    ({"method": "network", "epochs": 5, "seed": 3, "dropout": 2}, ["--method", "network", "--epochs", "5", "--seed", "3", "--dropout", "2"]),
    ({"method": "network", "epochs": 5, "targets": "paper", "optimizer": "sgd"},
     ["--method", "network", "--epochs", "5", "--targets", "paper", "--optimizer", "sgd"]),
    ({"method": "network", "epochs": 3, "targets": "reprojected", "rounds": 2},
     ["--method", "network", "--epochs", "3", "--targets", "reprojected", "--rounds", "2"]),
    ({"method": "network", "epochs": 5, "batch_size": 256, "learning_rate": 0.002, "validation": 0.2, "patience": 3},
     ["--method", "network", "--epochs", "5", "--batch-size", "256", "--learning-rate", "0.002", "--validation", "0.2", "--patience", "3"]),
    ({"method": "network", "epochs": 5, "field": "median", "min_coverage": 0.95},
     ["--method", "network", "--epochs", "5", "--field", "median", "--min-coverage", "0.95"]),
    ({"method": "network", "epochs": 5, "window": 0.1, "rate": 25.0}, ["--method", "network", "--epochs", "5", "--window", "0.1", "--rate", "25"]),
    ({"method": "network", "epochs": 5, "skip_repeats": False, "reject_outliers": False},
     ["--method", "network", "--epochs", "5", "--keep-repeats", "--keep-outliers"]),
]


@pytest.mark.parametrize("kwargs,flags", CASES, ids=[" ".join(f) or "defaults" for _, f in CASES])
def test_every_option_gives_the_same_calibration_in_the_cli_and_python(cli, log, kwargs, flags):
    path, x = log
    out = subprocess.run([cli, "calibrate", str(path), "-q", "--force", *flags], capture_output=True, text=True)
    if out.returncode != 0:
        # Unfit data (averaging 8 scattered orientations leaves no shell): the same refusal.
        with pytest.raises(magcal.CalibrationError) as refusal:
            magcal.calibrate(x, force=True, **kwargs)
        assert out.stdout == "" and str(refusal.value) in out.stderr, (refusal.value, out.stderr)
        return
    cal = magcal.calibrate(x, force=True, **kwargs)
    assert cal.to_json() == out.stdout


def test_the_network_honours_min_coverage(cli, log):
    path, x = log
    strict = magcal.calibrate(x, method="network", epochs=5, min_coverage=0.95, force=True)
    assert any(w.startswith("low coverage") for w in strict.warnings), strict.warnings
    lenient = magcal.calibrate(x, method="network", epochs=5, min_coverage=0.5)
    assert not any(w.startswith("low coverage") for w in lenient.warnings), lenient.warnings
    # A warning, not a refusal: the gate is the predicted error (--tolerance).
    warned = subprocess.run([cli, "calibrate", str(path), "--method", "network", "--epochs", "5", "--min-coverage", "0.95"],
                            capture_output=True, text=True)
    assert warned.returncode == 0 and "warning: low coverage" in warned.stderr, warned.stderr


def test_window_lengths_agree_at_a_half_sample(cli, tmp_path):
    # 0.1 s at 25 Hz is 2.5 samples: both front ends round it the core's way, to 3.
    run = magcal.simulate(duration=40.0, rate=25.0, rotation=0.2, noise=1.0, seed=3)
    cal = magcal.calibrate(run.samples, window=0.1, rate=25.0)
    assert cal.samples == len(run.samples) - 3 + 1
    path = tmp_path / "tumble.csv"
    np.savetxt(path, run.samples, delimiter=",", header="x,y,z", comments="", fmt="%.17g")
    out = subprocess.run([cli, "calibrate", str(path), "-q", "--window", "0.1", "--rate", "25"], check=True,
                         capture_output=True, text=True)
    assert json.loads(out.stdout)["samples"] == cal.samples


def test_an_option_of_the_other_method_is_an_error(cli, log):
    path, x = log
    with pytest.raises(ValueError, match="fit= applies to method=\"ellipsoid\" only, not to method=\"network\""):
        magcal.calibrate(x, method="network", fit="diagonal")
    with pytest.raises(ValueError, match="epochs= applies to method=\"network\" only"):
        magcal.calibrate(x, epochs=3)
    with pytest.raises(ValueError, match="unknown fit: expected one of auto, offset, diagonal, full"):
        magcal.calibrate(x, fit="ful")
    for flags, message in [(["--method", "network", "--fit", "diagonal"], "--fit applies to --method ellipsoid only"),
                           (["--epochs", "3"], "--epochs applies to --method network only")]:
        run = subprocess.run([cli, "calibrate", str(path), "-q", *flags], capture_output=True, text=True)
        assert run.returncode == 1 and message in run.stderr, run.stderr
        assert run.stdout == ""


def test_the_json_blocks_of_network_and_simulation(log):
    _, x = log
    doc = json.loads(magcal.calibrate(x, method="network", epochs=5).to_json())
    assert doc["network"]["epochs"] == 5 and doc["network"]["layers"].startswith("3-3-3-3")
    truth = json.loads(magcal.simulate(samples=500).truth.to_json())
    assert truth["simulation"]["trajectory"] == {"kind": "coverage", "coverage": 1.0, "samples": 500}
