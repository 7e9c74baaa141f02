"""Reading a vehicle log's magnetometers: magcal.read_log beside the autopilots' own Python
readers, in one process, on the same file. Each side does the same job: every magnetometer
instance as arrays, with its times (pyulog restricted to the magnetometer topic and
parameters; pymavlink reading the compass and PARM messages). One untimed call, then five
timed calls of each side; the ratio of the medians is the figure.

    pip install . pyulog==1.3.0 pymavlink==2.4.50
    python benches/vehicle_read.py FILE.ulg|FILE.bin ...
"""

import sys
import time
import warnings

import numpy as np

import magcal


def timed_runs(f, runs=5):
    f()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return sorted(times)[len(times) // 2]


def magcal_all(path):
    """Every instance, as the CLI's calibrate reads them."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return magcal.read_logs(path)


def pyulog_all(path):
    from pyulog import ULog
    for topic in ("sensor_mag", "vehicle_magnetometer", "sensor_combined"):
        log = ULog(path, message_name_filter_list=[topic])
        if log.data_list:
            return [np.column_stack([d.data["timestamp"]] + [d.data[k] for k in d.data if k != "timestamp"][:4])
                    for d in log.data_list]
    return []


def pymavlink_all(path):
    from pymavlink import DFReader
    reader = DFReader.DFReader_binary(path)
    rows = {}
    while (m := reader.recv_match(type=["MAG", "MAG2", "MAG3", "PARM"])) is not None:
        if m.get_type() != "PARM":
            rows.setdefault((m.get_type(), getattr(m, "I", 0)), []).append((m.TimeUS, m.MagX, m.MagY, m.MagZ))
    return [np.array(r) for r in rows.values()]


def main():
    for path in sys.argv[1:]:
        ulog = open(path, "rb").read(4) == b"ULog"
        ours = magcal_all(path)
        theirs_name, theirs = ("pyulog", pyulog_all) if ulog else ("pymavlink", pymavlink_all)
        counts = [len(x.samples) for x in ours]
        assert counts == [len(x) for x in theirs(path)] or not ulog, (counts, [len(x) for x in theirs(path)])
        a, b = timed_runs(lambda: magcal_all(path)), timed_runs(lambda: theirs(path))
        size = len(open(path, "rb").read()) / 1e6
        print(f"{path.rsplit('/', 1)[-1]} ({size:.1f} MB, instances {counts})")
        print(f"  magcal.read_logs  {1e3 * a:9.2f} ms")
        print(f"  {theirs_name:<17} {1e3 * b:9.2f} ms")
        print(f"  ratio: magcal is {b / a:.0f}x faster")


if __name__ == "__main__":
    main()
