"""Live calibration: magcal.LiveCalibrator driven as a notebook or a ROS 2 node would, and
``magcal-cli live`` following an MCAP file while the official Python writer (mcap-ros2-support)
writes it."""

import json
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

import magcal

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "tests" / "data" / "mcap"))
from make_fixtures import MAGFIELD, magfield  # noqa: E402  (the MCAP fixtures' ROS 2 definition and message)


def tumbling(seconds=60.0, seed=3):
    """A hand-like tumbling run of the simulated fluxgate, 1 nT noise, 100 Hz (nT)."""
    return magcal.simulate(duration=seconds, rate=100.0, noise=1.0, seed=seed).samples


def test_pushes_until_done_and_ends_with_calibrates_calibration():
    x = tumbling()
    live = magcal.LiveCalibrator(tolerance="2nT", units="nT")
    assert not live.done and live.latest is None and live.guidance == [] and live.uncertainty is None
    rng = np.random.default_rng(1)
    at, fits = 0, 0
    while not live.done:
        assert at < len(x), "never done"
        n = int(rng.integers(1, 40))
        fits += live.push(x[at:at + n])
        at += n
    # Done on every sample pushed: the latest fit was made on all of them.
    assert live.fitted == len(live) == at
    assert live.uncertainty is not None and live.uncertainty["rms"] <= 2.0
    assert live.guidance and "point the sensor" in live.guidance[0]["advice"]
    cal = live.calibration()
    assert cal == magcal.calibrate(x[:at], tolerance="2nT", units="nT")
    assert cal == live.latest
    # The fitting grows geometrically, not once a push.
    assert fits < 60, fits
    np.testing.assert_array_equal(live.samples, x[:at])


def test_single_readings_too_few_samples_and_refusals():
    x = tumbling(seconds=30, seed=4)
    live = magcal.LiveCalibrator(tolerance=1e-6)
    for v in x[:5]:
        live.push(v)
    assert len(live) == 5 and live.fitted == 0
    with pytest.raises(magcal.CalibrationError):
        live.calibration()
    assert live.error is not None
    live.push(x[5:])
    live.refit()
    assert live.fitted == len(x) and not live.done
    with pytest.raises(magcal.CalibrationError, match="refused: predicted error too large"):
        live.calibration()
    assert live.calibration(force=True) == magcal.calibrate(x, tolerance=1e-6, force=True)
    with pytest.raises(ValueError, match="shape"):
        live.push(np.zeros((4, 2)))


def write_slowly(path, x, *, batch, pause, chunk_size):
    """Writes x (nT) as ROS 2 MagneticField messages (tesla) with the official writer, flushing
    every `batch` messages and pausing `pause` seconds, then finishes the file (its footer)."""
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=chunk_size)
        schema = writer.register_msgdef("sensor_msgs/msg/MagneticField", MAGFIELD)
        for i, v in enumerate(x):
            t = 1_700_000_000_000_000_000 + i * 10_000_000
            writer.write_message("/imu/mag", schema, magfield(t, v * 1e-9, "mag"), log_time=t, sequence=i)
            if i % batch == batch - 1:
                f.flush()
                time.sleep(pause)
        writer.finish()


@pytest.mark.parametrize("tolerance, stops", [("2nT", True), ("1e-6nT", False)])
def test_follows_a_growing_mcap_from_the_official_writer(cli, tmp_path, tolerance, stops):
    x = tumbling(seconds=40, seed=5)
    path, record = tmp_path / "growing.mcap", tmp_path / "raw.csv"
    # The file exists before live starts, as a recorder's does.
    live = None
    try:
        path.write_bytes(b"")
        live = subprocess.Popen(
            [cli, "live", str(path), "--tolerance", tolerance, "--record", str(record), "--force"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # Chunks of about 40 messages, compressed: live sees each as the writer closes it.
        write_slowly(path, x, batch=40, pause=0.05, chunk_size=8192)
        out, err = live.communicate(timeout=60)
    finally:
        if live is not None and live.poll() is None:
            live.kill()
    assert live.returncode == 0, err
    recorded = np.loadtxt(record, delimiter=",", skiprows=1)
    if stops:
        assert "the predicted error is within the tolerance" in err
        assert len(recorded) < len(x)
    else:
        # To the footer: every message, then the calibration (forced) of them all.
        assert "the source ended" in err
        assert len(recorded) == len(x)
    np.testing.assert_array_equal(recorded, x[:len(recorded)] * 1e-9)
    again = subprocess.run([cli, "calibrate", str(record), "-q", "--tolerance", tolerance, "--force"],
                           check=True, capture_output=True, text=True)
    assert json.loads(out) == json.loads(again.stdout)
    assert out == again.stdout
