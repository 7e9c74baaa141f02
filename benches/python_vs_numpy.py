"""magcal.calibrate on a (2,000,000, 3) float64 array beside the common numpy ellipsoid fit
(the 9-column design matrix of Petrov's "ellipsoid fit", solved with np.linalg.lstsq), in one
process, on the same array. Three sets; in each, one untimed call then five timed calls of each
side (the untimed call lets the other side's aftermath pass: numpy's BLAS threads keep spinning
on the cores for tens of milliseconds after a call, and its temporaries evict the array from
cache). The ratio of the medians is the figure to compare; the per-set ratios show the spread.
One read of the array (numpy's sum of all its values, a memory-bound pass; its sum along axis 0
is ten times slower) is timed beside them: the least any calibration of it costs.

    pip install .        # magcal itself
    python benches/python_vs_numpy.py [N]
"""

import sys
import time

import numpy as np

import magcal


def numpy_ellipsoid_fit(x):
    """The widely copied approach: x^2 + y^2 + z^2 + 2xy + ... = 1 by least squares."""
    a, b, c = x[:, 0], x[:, 1], x[:, 2]
    d = np.column_stack([a * a, b * b, c * c, 2 * a * b, 2 * a * c, 2 * b * c, 2 * a, 2 * b, 2 * c])
    v, *_ = np.linalg.lstsq(d, np.ones(len(x)), rcond=None)
    q = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    return -np.linalg.solve(q, v[6:9])


def timed_runs(f, runs):
    """Wall times of `runs` calls of f, after one untimed call."""
    f()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return times


def median(times):
    return sorted(times)[len(times) // 2]


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000
    x = magcal.simulate(samples=n, noise=0.1, seed=1).samples
    assert x.dtype == np.float64 and x.flags.c_contiguous and x.shape == (n, 3)
    sets, runs = 3, 5
    ours, theirs, reads, per_set = [], [], [], []
    for _ in range(sets):
        a, b = timed_runs(lambda: magcal.calibrate(x), runs), timed_runs(lambda: numpy_ellipsoid_fit(x), runs)
        # One read of the array: the least a calibration of it can cost (a memory-bound pass).
        reads += timed_runs(lambda: x.sum(), runs)
        ours += a
        theirs += b
        per_set.append(median(b) / median(a))
    cal = magcal.calibrate(x)
    print(f"({n}, 3) float64, median of {sets} sets x {runs} runs, numpy {np.__version__}")
    print(f"  magcal.calibrate (fit, M, metrics, coverage)   {1e3 * median(ours):8.1f} ms")
    print(f"  numpy 9-column lstsq (centre only)             {1e3 * median(theirs):8.1f} ms")
    print(f"  one read of the array (x.sum())                {1e3 * median(reads):8.1f} ms")
    print(f"  magcal.calibrate is {median(ours) / median(reads):.1f}x one read")
    print(f"  ratio: magcal is {median(theirs) / median(ours):.1f}x faster (sets: {', '.join(f'{r:.1f}x' for r in per_set)})")
    print(f"  offsets {cal.offset} vs {numpy_ellipsoid_fit(x)}")


if __name__ == "__main__":
    main()
