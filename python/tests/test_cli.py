"""The same result as the CLI on the same file, and the CLI's MCAP output read by the official
Python readers (mcap + mcap-ros2-support)."""

import json
import subprocess

import numpy as np
import pytest

import magcal


def cli_calibrate(cli, path, *args):
    out = subprocess.run([cli, "calibrate", str(path), "-q", *args], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def assert_same(doc, cal):
    assert np.allclose(cal.matrix, np.array(doc["matrix"]), rtol=0, atol=1e-12 * np.abs(doc["matrix"]).max())
    assert np.allclose(cal.offset, np.array(doc["offset"]), rtol=1e-12, atol=0)
    assert abs(cal.field - doc["field"]) <= 1e-12 * doc["field"]
    assert cal.coverage == doc["coverage"]
    for side in ("before", "after"):
        for key in ("ptp", "variance", "std", "mean"):
            assert abs(getattr(cal, side)[key] - doc[side][key]) <= 1e-12 * abs(doc[side][key])


def test_same_calibration_as_the_cli_on_the_csv_sample(cli, root):
    sample = root / "data" / "sample.csv"
    x = np.loadtxt(sample, delimiter=",", skiprows=3)
    doc = cli_calibrate(cli, sample)
    cal = magcal.calibrate(x)
    assert_same(doc, cal)
    # To the last bit, in fact: both run the same core on the same numbers.
    assert cal.matrix.tolist() == doc["matrix"] and cal.offset.tolist() == doc["offset"]


@pytest.mark.parametrize("fit", ["offset", "diagonal", "full"])
def test_same_calibration_as_the_cli_on_real_logs(cli, root, fit):
    path = root / "tests" / "data" / "real" / "ck-explorer" / "acc_mag_log.csv"
    x = np.loadtxt(path, delimiter=",", skiprows=1)[:, 3:6]
    # Forced: a sphere or an axis-aligned ellipsoid fits this sensor badly, and both front ends
    # refuse it for its predicted error.
    assert_same(cli_calibrate(cli, path, "--fit", fit, "--force"), magcal.calibrate(x, fit=fit, force=True))


def test_same_calibration_as_the_cli_on_the_mcap_sample(cli, root):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    sample = root / "data" / "sample.mcap"
    with open(sample, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        x = np.array([(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z) for _, _, _, m in reader.iter_decoded_messages()])
    assert_same(cli_calibrate(cli, sample), magcal.calibrate(x, units="T"))


def test_cli_mcap_output_reads_with_the_official_readers(cli, root, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    sample = root / "data" / "sample.mcap"
    cal_path, out = tmp_path / "cal.json", tmp_path / "out.mcap"
    subprocess.run([cli, "calibrate", str(sample), "-q", "-o", str(cal_path)], check=True)
    subprocess.run([cli, "apply", str(cal_path), str(sample), "-o", str(out), "-q"], check=True)
    cal = magcal.Calibration.from_json(cal_path.read_text())
    with open(sample, "rb") as f:
        source = [(m.log_time, (d.magnetic_field.x, d.magnetic_field.y, d.magnetic_field.z))
                  for _, _, m, d in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    fields, magnitudes = [], []
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            if channel.topic == "/magcal/magnetic_field":
                assert schema.name == "sensor_msgs/msg/MagneticField"
                fields.append((message.log_time, decoded.header.frame_id, (decoded.magnetic_field.x, decoded.magnetic_field.y, decoded.magnetic_field.z)))
            else:
                assert channel.topic == "/magcal/field_magnitude" and schema.name == "std_msgs/msg/Float64"
                magnitudes.append(decoded.data)
    assert len(fields) == len(source) == len(magnitudes)
    assert [t for t, _, _ in fields] == [t for t, _ in source], "time stamps kept"
    assert all(frame == "imu_link" for _, frame, _ in fields)
    expected = cal.apply(np.array([v for _, v in source]))
    assert np.allclose(np.array([v for _, _, v in fields]), expected, rtol=1e-12, atol=0)
    assert np.allclose(magnitudes, np.linalg.norm(expected, axis=1), rtol=1e-12)
