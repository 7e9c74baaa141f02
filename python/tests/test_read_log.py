"""magcal.read_log: the CLI's readers from Python, with salvage=True for cut files."""

import json
import subprocess
import warnings

import numpy as np
import pytest

import magcal


def test_reads_the_samples_the_cli_calibrates(root, cli):
    for name in ("data/sample.csv", "data/sample.mcap"):
        log = magcal.read_log(root / name)
        assert log.samples.shape[1] == 3 and len(log.samples) > 20_000
        cal = magcal.calibrate(log.samples, units=log.units)
        doc = json.loads(subprocess.run([cli, "calibrate", str(root / name), "-q"], capture_output=True,
                                        check=True).stdout)
        assert np.array_equal(cal.matrix, np.array(doc["matrix"])) and cal.field == doc["field"]
        assert log.salvaged is None
    csv = magcal.read_log(root / "data/sample.csv")
    assert csv.columns == ("mx", "my", "mz") and csv.declared_rate == 50.0 and csv.time is None
    mcap = magcal.read_log(root / "data/sample.mcap")
    assert mcap.units == "T" and mcap.topic is not None and len(mcap.time) == len(mcap.samples)
    assert np.all(np.diff(mcap.time) >= 0)


def test_a_cut_file_is_refused_or_salvaged(root, tmp_path):
    for name, cut in (("sample.csv", 200_003), ("sample.mcap", 1_500_000)):
        data = (root / "data" / name).read_bytes()
        path = tmp_path / name
        path.write_bytes(data[:cut])
        with pytest.raises(magcal.CalibrationError, match="salvage=True"):
            magcal.read_log(path)
        log = magcal.read_log(path, salvage=True)
        assert log.salvaged.startswith("salvaged: the file ends inside")
        whole = magcal.read_log(root / "data" / name)
        assert np.array_equal(log.samples, whole.samples[:len(log.samples)])


def test_what_the_file_does_not_say_is_warned_and_kept(tmp_path):
    rows = "\n".join(f"{20 * i},{np.cos(i / 9):.6f},{np.sin(i / 9):.6f},0.1" for i in range(200))
    unitless = tmp_path / "millis.csv"
    unitless.write_text("time,x,y,z\n" + rows + "\n")
    with pytest.warns(UserWarning, match="millis.csv: the time column \"time\" does not say its unit"):
        log = magcal.read_log(unitless)
    # Steps of 20 are 50 Hz in milliseconds, a reading every 20 s in seconds: milliseconds.
    assert "read as milliseconds" in log.assumed and log.time[1] == pytest.approx(0.02)
    said = tmp_path / "said.csv"
    said.write_text("time (ms),x,y,z\n" + rows + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = magcal.read_log(said)
    assert log.assumed is None and log.time[1] == pytest.approx(0.02)


def test_bad_input_is_one_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="cannot read .*missing.csv"):
        magcal.read_log(tmp_path / "missing.csv")
    with pytest.raises(IsADirectoryError, match="cannot read"):
        magcal.read_log(tmp_path)
    (tmp_path / "two.csv").write_text("a,b\n1,2\n3,4\n")
    with pytest.raises(magcal.LogError, match="no numeric rows"):
        magcal.read_log(tmp_path / "two.csv")
    (tmp_path / "four.csv").write_text("a,b,c,d\n1,2,3,4\n5,6,7,8\n9,1,2,3\n")
    with pytest.raises(magcal.LogError, match="columns= \"a,b\": expected three"):
        magcal.read_log(tmp_path / "four.csv", columns="a,b")
    # A table without magnetometer names asks for the keyword, never for a command-line flag.
    with pytest.raises(magcal.LogError, match="choose with columns=") as no_names:
        magcal.read_log(tmp_path / "four.csv")
    assert "--" not in str(no_names.value)
    # A LogError is a CalibrationError and a ValueError: what callers caught before still works.
    assert issubclass(magcal.LogError, magcal.CalibrationError) and issubclass(magcal.LogError, ValueError)


def test_units_are_spelled_as_the_readers_spell_them(root):
    x = magcal.read_log(root / "data/sample.csv").samples
    for given, units in (("ut", "uT"), ("nanotesla", "nT"), ("adc", "adc")):
        assert magcal.calibrate(x, units=given).units == units
        live = magcal.LiveCalibrator(units=given, tolerance="5%")
        live.push(x)
        live.refit()
        assert live.calibration(force=True).units == units
