"""The batch (`magcal-cli calibrate DIR --table`) on one core and on two, side by side in one
run, and its cost per log over calibrating each log alone (`magcal-cli calibrate LOG`, one
process per log, the loop a user would otherwise write). The logs are simulated: N logs of
5,000 samples over 80 % of the sphere (the simulator's fluxgate, one seed each). Each figure is
the median of three runs; the ratios are the result (these machines are shared and noisy).

    cargo build --release -p magcal-cli
    python benches/fleet_batch.py [N=200]
"""

import os
import statistics
import subprocess
import sys
import tempfile
import time

CLI = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(os.path.dirname(__file__), "..", "target")), "release", "magcal-cli")


def timed(f):
    start = time.perf_counter()
    f()
    return time.perf_counter() - start


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    with tempfile.TemporaryDirectory() as tmp:
        logs = os.path.join(tmp, "logs")
        os.mkdir(logs)
        paths = []
        for i in range(n):
            path = os.path.join(logs, f"log{i:04d}.csv")
            subprocess.run([CLI, "simulate", "--samples", "5000", "--coverage", "0.8", "--seed", str(i + 1), "-o", path],
                           check=True, capture_output=True)
            paths.append(path)
        table = os.path.join(tmp, "table.csv")

        def batch(jobs):
            if os.path.exists(table):
                os.remove(table)
            subprocess.run([CLI, "calibrate", logs, "--table", table, "--jobs", str(jobs), "-q"], check=True)

        def alone():
            for p in paths:
                subprocess.run([CLI, "calibrate", p, "-q", "--force"], check=True, stdout=subprocess.DEVNULL)

        def resumed():
            subprocess.run([CLI, "calibrate", logs, "--table", table, "-q"], check=True)

        one = statistics.median(timed(lambda: batch(1)) for _ in range(3))
        two = statistics.median(timed(lambda: batch(2)) for _ in range(3))
        single = statistics.median(timed(alone) for _ in range(3))
        rerun = statistics.median(timed(resumed) for _ in range(3))
    print(f"{n} logs of 5,000 samples")
    print(f"  batch, --jobs 1     {one:8.3f} s  ({1e3 * one / n:.2f} ms per log)")
    print(f"  batch, --jobs 2     {two:8.3f} s  ({1e3 * two / n:.2f} ms per log)")
    print(f"  one process per log {single:8.3f} s  ({1e3 * single / n:.2f} ms per log)")
    print(f"  rerun, nothing new  {rerun:8.3f} s  ({1e3 * rerun / n:.2f} ms per log: the hashes)")
    print(f"  two cores over one: {one / two:.2f}x; batch on one core over one process per log: {one / single:.2f}")


if __name__ == "__main__":
    main()
