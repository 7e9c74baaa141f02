"""Reading a vehicle log: magcal.read_logs beside the autopilots' own Python readers, in one
process, on the same file. Each side does the same job: every magnetometer instance and the
channels magcal reads beside it (attitude, IMU, GPS, battery, actuators), as arrays with their
times (pyulog restricted to those topics; pymavlink to those message types and PARM). In each
of seven sets, one untimed call then five timed calls of each side; a set's ratio is that of its
two medians, and the figure is the median of the sets' ratios.

    pip install . pyulog==1.3.0 pymavlink==2.4.50
    python benches/vehicle_read.py FILE.ulg|FILE.bin ...
"""

import gc
import sys
import time
import warnings

import numpy as np

import magcal


SETS = 7


def timed_runs(f, runs=5):
    """The median wall time of `runs` calls of f, after one untimed call; the garbage of the
    other side (pyulog leaves hundreds of megabytes of objects) collected before each call."""
    f()
    times = []
    for _ in range(runs):
        gc.collect()
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def magcal_all(path):
    """Every instance, as the CLI's calibrate reads them; a log cut short (as two of the shared
    DataFlash logs are) read to its last whole message, as pymavlink reads it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return magcal.read_logs(path, salvage=True)


CHANNEL_TOPICS = ["vehicle_attitude", "sensor_combined", "vehicle_gps_position", "sensor_gps", "battery_status",
                  "actuator_outputs"]


def pyulog_all(path):
    from pyulog import ULog
    log = ULog(path, message_name_filter_list=["sensor_mag", "vehicle_magnetometer"] + CHANNEL_TOPICS)
    arrays = {(d.name, d.multi_id): np.column_stack([d.data[k] for k in d.data]) for d in log.data_list}
    for topic in ("sensor_mag", "vehicle_magnetometer", "sensor_combined"):
        mags = [a for (name, _), a in sorted(arrays.items()) if name == topic]
        if mags:
            return mags
    return []


def pymavlink_all(path):
    from pymavlink import DFReader
    reader = DFReader.DFReader_binary(path)
    rows = {}
    channels = {}
    while (m := reader.recv_match(type=["MAG", "MAG2", "MAG3", "PARM", "ATT", "IMU", "GPS", "BAT", "RCOU"])) is not None:
        kind = m.get_type()
        if kind.startswith("MAG"):
            rows.setdefault((kind, getattr(m, "I", 0)), []).append((m.TimeUS, m.MagX, m.MagY, m.MagZ))
        elif kind != "PARM":
            channels.setdefault((kind, getattr(m, "I", 0)), []).append(list(m.to_dict().values())[1:])
    return [np.array(r) for r in rows.values()]


def main():
    for path in sys.argv[1:]:
        ulog = open(path, "rb").read(4) == b"ULog"
        ours = magcal_all(path)
        theirs_name, theirs = ("pyulog", pyulog_all) if ulog else ("pymavlink", pymavlink_all)
        counts = [len(x.samples) for x in ours]
        assert counts == [len(x) for x in theirs(path)] or not ulog, (counts, [len(x) for x in theirs(path)])
        # Seven sets, each side in turn within a set: the load of a shared machine drifts over
        # seconds, so each set's ratio compares times taken moments apart; the figure is the
        # median of the sets' ratios.
        sets = [(timed_runs(lambda: magcal_all(path)), timed_runs(lambda: theirs(path))) for _ in range(SETS)]
        ratios = sorted(b / a for a, b in sets)
        a, b = (sorted(side)[SETS // 2] for side in zip(*sets))
        size = len(open(path, "rb").read()) / 1e6
        print(f"{path.rsplit('/', 1)[-1]} ({size:.1f} MB, instances {counts})")
        print(f"  magcal.read_logs  {1e3 * a:9.2f} ms")
        print(f"  {theirs_name:<17} {1e3 * b:9.2f} ms")
        print(f"  ratio: magcal is {ratios[SETS // 2]:.0f}x faster (sets from {ratios[0]:.0f}x to {ratios[-1]:.0f}x)")


if __name__ == "__main__":
    main()
