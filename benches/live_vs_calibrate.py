"""The live path's cost per sample: 10,000,000 samples piped at full speed into
``magcal-cli live -`` against ``magcal-cli calibrate`` on the same CSV, side by side in one run,
several rounds (each route in a fresh process), medians.

Measured for each route:
- live: the time until the session has consumed the whole stream (its final line, "the source
  ended after X s": the reader at the end of the pipe and every sample in the session, with the
  fits it made on the way), and the wall time of the whole run (the final calibration included);
- calibrate: the wall time of the whole run, and its reader alone (`magcal_io::log::read`
  in-process, by the `read-throughput` benchmark binary: the whole file read, sniffed, parsed).

The tolerance is one no log reaches (1e-9 nT), with --force, so live reads to the end.

    python benches/live_vs_calibrate.py [SAMPLES] [ROUNDS]
"""

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
CLI = os.path.join(TARGET, "release", "magcal-cli")
READ = os.path.join(TARGET, "release", "read-throughput")
READER = "calibrate's reader"
OPTIONS = ["--tolerance", "1e-9", "--force", "-q"]


def write_csv(path, n):
    """A full-sphere fluxgate log in nT, two decimals, written in blocks."""
    rng = np.random.default_rng(1)
    with open(path, "w") as f:
        f.write("x (nT),y (nT),z (nT)\n")
        for start in range(0, n, 1_000_000):
            m = min(1_000_000, n - start)
            d = rng.normal(size=(m, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            x = d * [44_100.0, 43_900.0, 44_050.0] + [120.0, -340.0, 75.0] + rng.normal(scale=1.0, size=(m, 3))
            np.savetxt(f, x, fmt="%.2f", delimiter=",")


def live(path, output):
    """`cat path | magcal-cli live -`: a pipe, as a logger's."""
    start = time.perf_counter()
    cat = subprocess.Popen(["cat", path], stdout=subprocess.PIPE)
    out = subprocess.run([CLI, "live", "-", *OPTIONS[:-1], "-o", output], stdin=cat.stdout,
                         capture_output=True, text=True, check=True)
    cat.stdout.close()
    cat.wait()
    wall = time.perf_counter() - start
    consumed = float(re.search(r"the source ended after ([0-9.]+) s", out.stderr).group(1))
    return consumed, wall


def calibrate(path, output):
    start = time.perf_counter()
    subprocess.run([CLI, "calibrate", path, *OPTIONS, "-o", output], check=True)
    return time.perf_counter() - start


def reader(path):
    out = subprocess.run([READ, path], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)["seconds"]


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 10_000_000
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "magcal-cli", "-p", "magcal-bench", "--bin", "magcal-cli",
                    "--bin", "read-throughput"], cwd=ROOT, check=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "big.csv")
        write_csv(path, n)
        size = os.path.getsize(path)
        rows = {"live consumed": [], "live wall": [], "calibrate wall": [], READER: []}
        for _ in range(rounds):
            consumed, wall = live(path, os.path.join(tmp, "live.json"))
            rows["live consumed"].append(consumed)
            rows["live wall"].append(wall)
            rows["calibrate wall"].append(calibrate(path, os.path.join(tmp, "calibrate.json")))
            rows[READER].append(reader(path))
        print(f"{n:,} samples, {size / 2**20:.0f} MiB of CSV, {rounds} rounds (medians):")
        med = {k: statistics.median(v) for k, v in rows.items() if v}
        for k, v in med.items():
            print(f"  {k:20s} {v:7.2f} s  ({n / v / 1e6:.2f} M samples/s)")
        print(f"  calibrate's reader / live consumed: {med[READER] / med['live consumed']:.2f}")
        print(f"  calibrate wall / live wall: {med['calibrate wall'] / med['live wall']:.2f}")
        with open(os.path.join(tmp, "live.json")) as a, open(os.path.join(tmp, "calibrate.json")) as b:
            print(f"  the same calibration: {a.read() == b.read()}")


if __name__ == "__main__":
    main()
