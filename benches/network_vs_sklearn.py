"""Training throughput of magcal's linear network beside scikit-learn's MLPRegressor, in one run.

Both train a 3 -> 3 -> 3 -> 3 network with identity activations, Adam, mean-squared error, on the
same samples and the paper's targets (each sample's closest point on the sphere of radius
median |h| about the origin), for the same number of epochs and batch size, no validation split,
no early stopping. Throughput = samples x epochs / training seconds. On a shared machine a run's
time moves with the load, so the two sides alternate, ROUNDS times (magcal's time a median of 3
runs, scikit-learn's one fit), and the ratio is the median of the rounds' ratios. One core each:
numpy's BLAS is held to one thread.

    python benches/network_vs_sklearn.py            # needs numpy and scikit-learn
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings

# Before numpy is imported: its BLAS reads these once.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import numpy as np  # noqa: E402
from sklearn.exceptions import ConvergenceWarning  # noqa: E402
from sklearn.neural_network import MLPRegressor  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGET = os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target"))
N, EPOCHS, BATCH, ROUNDS = 20_000, 100, 1024, 5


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
    # scikit-learn on normalised data (it would not converge on raw nT values).
    xs = (x - x.mean(0)) / x.std()
    ts = (t - t.mean(0)) / t.std()
    rounds = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "samples.csv")
        np.savetxt(path, x, delimiter=",", fmt="%.17g")
        for seed in range(ROUNDS):
            out = subprocess.run(
                [os.path.join(TARGET, "release", "train-throughput"), path, str(EPOCHS), str(BATCH)],
                check=True, capture_output=True, text=True,
            ).stdout
            ours = json.loads(out)["seconds"]
            net = MLPRegressor(hidden_layer_sizes=(3, 3), activation="identity", solver="adam", batch_size=BATCH,
                               max_iter=EPOCHS, shuffle=True, tol=0.0, n_iter_no_change=EPOCHS + 1,
                               early_stopping=False, random_state=seed)
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                net.fit(xs, ts)
            sk = time.perf_counter() - start
            assert net.n_iter_ == EPOCHS, net.n_iter_
            rounds.append((ours, sk))
    ours = statistics.median(o for o, _ in rounds)
    sk = statistics.median(s for _, s in rounds)
    ratios = sorted(s / o for o, s in rounds)
    print(f"{N} samples, {EPOCHS} epochs, batch {BATCH}, one core each, {ROUNDS} rounds alternating")
    print(f"  magcal        {ours * 1e3:8.1f} ms   {N * EPOCHS / ours / 1e6:7.2f} M sample-epochs/s (median)")
    print(f"  scikit-learn  {sk * 1e3:8.1f} ms   {N * EPOCHS / sk / 1e6:7.2f} M sample-epochs/s (median)")
    print(f"  ratio: magcal is {statistics.median(ratios):.1f}x scikit-learn's throughput "
          f"(median of the rounds; {ratios[0]:.1f}x to {ratios[-1]:.1f}x)")

if __name__ == "__main__":
    sys.exit(main())
