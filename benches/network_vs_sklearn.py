"""Training throughput of magcal's linear network beside scikit-learn's MLPRegressor, in one run.

Both train a 3 -> 3 -> 3 -> 3 network with identity activations, Adam, mean-squared error, on the
same samples and the paper's targets (each sample's closest point on the sphere of radius
median |h| about the origin), for the same number of epochs and batch size, no validation split,
no early stopping. Throughput = samples x epochs / training seconds (median of 3 runs each).

    python benches/network_vs_sklearn.py            # needs numpy and scikit-learn
"""

import json
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
N, EPOCHS, BATCH = 20_000, 100, 1024


def fluxgate_samples(n, rng):
    """A fluxgate with 0.5 % gain errors, small cross terms, 10 nT offsets, 0.3 nT noise."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    g = np.diag(1 + rng.uniform(-0.005, 0.005, 3)) + np.tril(rng.uniform(-0.01, 0.01, (3, 3)), -1)
    return 44_000.0 * d @ g.T + rng.uniform(-10, 10, 3) + rng.normal(scale=0.3, size=(n, 3))


def main():
    rng = np.random.default_rng(1)
    x = fluxgate_samples(N, rng)
    b = np.median(np.linalg.norm(x, axis=1))
    t = b * x / np.linalg.norm(x, axis=1, keepdims=True)

    subprocess.run(["cargo", "build", "--release", "-q", "-p", "magcal-bench", "--bin", "train-throughput"], cwd=ROOT, check=True)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "samples.csv")
        np.savetxt(path, x, delimiter=",", fmt="%.17g")
        out = subprocess.run(
            [os.path.join(ROOT, "target", "release", "train-throughput"), path, str(EPOCHS), str(BATCH)],
            check=True, capture_output=True, text=True,
        ).stdout
    ours = json.loads(out)

    # scikit-learn on normalised data too (it would not converge on raw nT values).
    xs = (x - x.mean(0)) / x.std()
    ts = (t - t.mean(0)) / t.std()
    times = []
    for seed in range(3):
        net = MLPRegressor(hidden_layer_sizes=(3, 3), activation="identity", solver="adam", batch_size=BATCH,
                           max_iter=EPOCHS, shuffle=True, tol=0.0, n_iter_no_change=EPOCHS + 1,
                           early_stopping=False, random_state=seed)
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            net.fit(xs, ts)
        times.append(time.perf_counter() - start)
        assert net.n_iter_ == EPOCHS, net.n_iter_
    sk = sorted(times)[1]
    sk_throughput = N * EPOCHS / sk
    print(f"{N} samples, {EPOCHS} epochs, batch {BATCH}, one core each")
    print(f"  magcal        {ours['seconds'] * 1e3:8.1f} ms   {ours['throughput'] / 1e6:7.2f} M sample-epochs/s")
    print(f"  scikit-learn  {sk * 1e3:8.1f} ms   {sk_throughput / 1e6:7.2f} M sample-epochs/s")
    print(f"  ratio: magcal is {ours['throughput'] / sk_throughput:.1f}x scikit-learn's throughput")


if __name__ == "__main__":
    sys.exit(main())
