"""Calibrating a 2,000,000-message ROS 2 MagneticField MCAP: magcal-cli against the Python route
(mcap + mcap-ros2-support decoding, then numpy least squares on the 9-column ellipsoid design
matrix), side by side in one run, wall time of each whole route.

    pip install numpy mcap==1.6.0 mcap-ros2-support==0.6.0
    python benches/mcap_vs_python.py [MESSAGES]
"""

import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CLI = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "release", "magcal-cli")


def python_route(path):
    """Decode every message with the official readers, then the common numpy ellipsoid fit."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        xyz = np.array([(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z)
                        for _, _, _, m in reader.iter_decoded_messages(topics=["/imu/mag"])])
    x, y, z = xyz.T
    d = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    v, *_ = np.linalg.lstsq(d, np.ones(len(x)), rcond=None)
    a = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    centre = -np.linalg.solve(a, v[6:9])
    return len(x), centre


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "magcal-cli"], cwd=ROOT, check=True)
    with tempfile.TemporaryDirectory() as tmp:
        log = os.path.join(tmp, "big.mcap")
        subprocess.run([CLI, "simulate", "--samples", str(n), "--noise", "0.1", "-o", log], check=True, capture_output=True)
        size = os.path.getsize(log)
        times = []
        for _ in range(3):
            start = time.perf_counter()
            subprocess.run([CLI, "calibrate", log, "-q", "-o", os.path.join(tmp, "cal.json")], check=True)
            times.append(time.perf_counter() - start)
        ours = sorted(times)[1]
        start = time.perf_counter()
        count, centre = python_route(log)
        theirs = time.perf_counter() - start
    assert count == n, count
    print(f"{n} MagneticField messages ({size / 1e6:.0f} MB, zstd)")
    print(f"  magcal-cli calibrate           {ours:8.2f} s   (median of 3, whole process)")
    print(f"  mcap-ros2-support + numpy      {theirs:8.2f} s   (centre {centre})")
    print(f"  ratio: magcal-cli is {theirs / ours:.0f}x faster")


if __name__ == "__main__":
    main()
