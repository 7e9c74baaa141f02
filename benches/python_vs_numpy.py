"""magcal.calibrate on a (2,000,000, 3) float64 array beside the common numpy ellipsoid fit
(the 9-column design matrix of Petrov's "ellipsoid fit", solved with np.linalg.lstsq), in one
process, on the same array. Median of 5 runs each; the ratio is the figure to compare.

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


def median_time(f, runs=5):
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return sorted(times)[runs // 2]


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2_000_000
    x = magcal.simulate(samples=n, noise=0.1, seed=1).samples
    assert x.dtype == np.float64 and x.flags.c_contiguous and x.shape == (n, 3)
    ours = median_time(lambda: magcal.calibrate(x))
    theirs = median_time(lambda: numpy_ellipsoid_fit(x))
    cal = magcal.calibrate(x)
    print(f"({n}, 3) float64, median of 5 runs, numpy {np.__version__}")
    print(f"  magcal.calibrate (fit, M, metrics, coverage)   {ours * 1e3:8.1f} ms")
    print(f"  numpy 9-column lstsq (centre only)             {theirs * 1e3:8.1f} ms")
    print(f"  ratio: magcal is {theirs / ours:.1f}x faster; offsets {cal.offset} vs {numpy_ellipsoid_fit(x)}")


if __name__ == "__main__":
    main()
