"""Vehicle logs read as the autopilots' own tools read them: every PX4 ULog magnetometer
instance against pyulog (values, times, device ids), PX4's calibration undone where the log
holds only calibrated readings."""

import numpy as np
import pytest

import magcal

pyulog = pytest.importorskip("pyulog")


def ulogs(root):
    files = sorted((root / "tests/data/ulog").glob("*.ulg"))
    shared = root.parent / "shared/data/vehicle/ulog"
    names = {f.name for f in files}
    return files + sorted(f for f in shared.glob("*.ulg") if f.name not in names)


def px4_applied(raw, params, slot):
    """PX4's correction c = S (r - o) of CAL_MAG{slot}, as its drivers apply it."""
    get = lambda k, d: params.get(f"CAL_MAG{slot}_{k}", d)
    xo, yo, zo = get("XODIAG", 0.0), get("YODIAG", 0.0), get("ZODIAG", 0.0)
    s = np.array([[get("XSCALE", 1.0), xo, yo], [xo, get("YSCALE", 1.0), zo], [yo, zo, get("ZSCALE", 1.0)]])
    o = np.array([get("XOFF", 0.0), get("YOFF", 0.0), get("ZOFF", 0.0)])
    return (raw - o) @ s.T


def test_every_ulog_magnetometer_is_pyulogs(root):
    for path in ulogs(root):
        ref = pyulog.ULog(str(path))
        topics = {d.name for d in ref.data_list}
        source = next(t for t in ("sensor_mag", "vehicle_magnetometer", "sensor_combined") if t in topics)
        instances = sorted((d for d in ref.data_list if d.name == source), key=lambda d: d.multi_id)
        field = ["x", "y", "z"] if source == "sensor_mag" else [f"magnetometer_ga[{i}]" for i in range(3)]
        for d in instances:
            log = magcal.read_log(path, instance=d.multi_id)
            assert log.units == "G" and log.instance == d.multi_id, path.name
            expected = np.column_stack([d.data[f].astype(np.float64) for f in field])
            assert np.array_equal(np.round(log.time * 1e6).astype(np.uint64), d.data["timestamp"]), path.name
            if "device_id" in d.data:
                assert log.device_id == int(d.data["device_id"][-1]), path.name
            if source == "sensor_mag":
                assert np.array_equal(log.samples, expected), path.name
                assert log.assumed is None
            else:
                params = ref.initial_parameters
                ids = [params.get(f"CAL_MAG{n}_ID") for n in range(4)]
                slot = ids.index(log.device_id if log.device_id is not None else params["CAL_MAG_PRIME"])
                assert f"CAL_MAG{slot}'s offsets and scales were undone" in log.assumed
                # Undone and applied again, the readings are PX4's to float32 precision.
                np.testing.assert_allclose(px4_applied(log.samples, params, slot), expected, rtol=0, atol=2e-6)


def test_a_ulog_of_several_magnetometers_names_them(root):
    path = root / "tests/data/ulog/pyulog__sample_log_small.ulg"
    with pytest.raises(magcal.CalibrationError, match=r"2 magnetometers \(sensor_mag 0 \(device 589858\), "
                       r"sensor_mag 1 \(device 592905\)\); choose one with instance="):
        magcal.read_log(path)
    with pytest.raises(ValueError, match="instance=\"?7\"?: the log holds sensor_mag 0"):
        magcal.read_log(path, instance=7)
