"""Full-sphere accuracy at low coverage: magcal beside the peers that do best there.

A raw survey fluxgate chain (gains within ±5 %, non-orthogonality within ±3°, offsets within
±2,000 nT, a 44,000 nT field, white noise σ) is turned through a uniform spherical cap of 10, 18
or 26 % of the sphere, 20,000 samples. The sensor model is written here in numpy, independent of
magcal's simulator. Every method's calibration h_c = M (h_r - b) is then scored on noiseless
readings of 4,000 field directions spread over the whole sphere: PTP and RMS of |h_c| about its
mean (nT), i.e. the clutter a survey would see in the orientations the log did not visit. One
draw's error scatters widely (the noise picks which few directions of the fit are off), so two
methods are compared by their expected error, the RMS over seeds, not per draw.

Methods, each normalised to h_c = M (h_r - b):
- magcal: `magcal.calibrate(X)` with defaults, and with the field known (`field=44000`).
- TWOSTEP: `magyc.twostep_hsi(X, [B, 0, 0], measurement_noise_std=σ)`, M = inv(S), b = hi.
- magcc LM: `magcc.calibrate_lm(X, B)`, M = A, b = hi.
- reference: no knowledge of the field; B fixed at an algebraic fit's mean radius, then
  Gauss–Newton on |U (h - b)| - B over an upper-triangular U and b (nine parameters).

The peers are optional (`pip install magyc==1.0.0 magcc==0.1.1`, in an environment with
numpy < 2); a missing one is skipped and said so.

    pip install .
    python studies/low_coverage_peers.py [SEEDS]
"""

import sys
import warnings

import numpy as np

import magcal

FIELD = 44_000.0
SAMPLES = 20_000


def sensor(rng):
    """A raw fluxgate chain: (T, o) with reading = T h + o."""
    gains = 1.0 + rng.uniform(-0.05, 0.05, 3)
    a = np.radians(rng.uniform(-3.0, 3.0, 3))
    axes = np.array([
        [1.0, 0.0, 0.0],
        [np.sin(a[0]), np.cos(a[0]), 0.0],
        [np.sin(a[1]) * np.cos(a[2]), np.sin(a[2]), np.cos(a[1]) * np.cos(a[2])],
    ])
    return gains[:, None] * axes, rng.uniform(-2000.0, 2000.0, 3)


def cap(rng, coverage, n):
    """n directions uniform over the cap z >= 1 - 2 coverage (its area is `coverage` of the sphere)."""
    z = 1.0 - 2.0 * coverage * rng.uniform(size=n)
    phi = 2.0 * np.pi * rng.uniform(size=n)
    s = np.sqrt(1.0 - z * z)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def sphere(n):
    """n Fibonacci directions over the whole sphere."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    s = np.sqrt(1.0 - z * z)
    return np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def score(m, b, t, o):
    """PTP and RMS of |M (T h + o - b)| about its mean over the whole sphere, nT."""
    raw = FIELD * sphere(4000) @ t.T + o
    r = np.linalg.norm((raw - b) @ np.asarray(m).T, axis=1)
    return r.max() - r.min(), np.sqrt(np.mean((r - r.mean()) ** 2))


def reference(x):
    """Algebraic quadric fit for a start, then Gauss–Newton on |U (h - b)| - B with B fixed."""
    c = x.mean(axis=0)
    y = (x - c) / FIELD
    a, bb, cc = y[:, 0], y[:, 1], y[:, 2]
    d = np.column_stack([a * a, bb * bb, cc * cc, 2 * a * bb, 2 * a * cc, 2 * bb * cc, 2 * a, 2 * bb, 2 * cc])
    v, *_ = np.linalg.lstsq(d, np.ones(len(y)), rcond=None)
    q = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    centre = -np.linalg.solve(q, v[6:9])
    q = q / (1.0 + centre @ q @ centre)
    radius = np.linalg.det(q) ** (-1.0 / 6.0)
    u = np.linalg.cholesky(q).T * radius  # upper triangular, |u y| = radius on the quadric
    b = centre
    upper = np.triu_indices(3)
    for _ in range(50):
        h = y - b
        z = h @ u.T
        n = np.linalg.norm(z, axis=1)
        r = n - radius
        ju = (z[:, upper[0]] * h[:, upper[1]]) / n[:, None]
        jb = -(z @ u) / n[:, None]
        j = np.hstack([ju, jb])
        step, *_ = np.linalg.lstsq(j, -r, rcond=None)
        u[upper] += step[:6]
        b = b + step[6:]
        if np.linalg.norm(step) < 1e-13:
            break
    return u, c + b * FIELD  # |h_c| = the algebraic mean radius, in nT


def methods(sigma):
    """(name, function X -> (M, b)) for every method that can be run here."""
    out = [
        ("magcal", lambda x: (lambda k: (k.matrix, k.offset))(magcal.calibrate(x, force=True))),
        ("magcal --field", lambda x: (lambda k: (k.matrix, k.offset))(magcal.calibrate(x, field=FIELD, force=True))),
    ]
    try:
        import magyc

        def twostep(x):
            hi, s, *_ = magyc.twostep_hsi(
                x, reference_magnetic_field=np.array([FIELD, 0.0, 0.0]), max_iterations=2000,
                measurement_noise_std=sigma)
            return np.linalg.inv(s), np.ravel(hi)

        out.append(("TWOSTEP (magyc)", twostep))
    except ImportError:
        print("magyc not installed: TWOSTEP skipped (pip install magyc==1.0.0)")
    try:
        from magcc import magcc as mc

        def lm(x):
            hi, a, *_ = mc.calibrate_lm(x, FIELD, max_iter=100)
            return a, np.ravel(hi)

        out.append(("magcc LM", lm))
    except ImportError:
        print("magcc not installed: its LM skipped (pip install magcc==0.1.1)")
    out.append(("reference GN", reference))
    return out


def main():
    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    warnings.simplefilter("ignore")
    print(f"raw fluxgate chain, {SAMPLES} samples, B {FIELD:.0f} nT, {seeds} seeds: over the whole")
    print("sphere, median PTP of |h_c| / expected error (RMS over seeds of the RMS of |h_c| about")
    print("its mean), nT; * = a method failed on some seed")
    for sigma in (0.1, 0.3):
        names = [name for name, _ in methods(sigma)]
        print(f"\nσ {sigma} nT")
        print(f"{'coverage':>9} " + " ".join(f"{n:>18}" for n in names))
        for coverage in (0.10, 0.18, 0.26):
            rows = {n: [] for n in names}
            for seed in range(seeds):
                rng = np.random.default_rng(1000 * seed + int(coverage * 100) + int(sigma * 10))
                t, o = sensor(rng)
                x = FIELD * cap(rng, coverage, SAMPLES) @ t.T + o + rng.normal(0.0, sigma, (SAMPLES, 3))
                for name, fit in methods(sigma):
                    try:
                        m, b = fit(x)
                        rows[name].append(score(m, b, t, o))
                    except Exception as e:  # a peer that fails on a case counts as failed
                        rows[name].append((np.nan, np.nan))
                        print(f"  {name} failed on seed {seed}: {type(e).__name__}: {e}")
            cells = []
            for n in names:
                a = np.array(rows[n])
                cells.append(f"{np.nanmedian(a[:, 0]):8.3f} / {np.sqrt(np.nanmean(a[:, 1] ** 2)):6.3f}"
                             + ("" if np.all(np.isfinite(a)) else "*"))
            print(f"{coverage:>8.0%} " + " ".join(f"{c:>18}" for c in cells))
            expected = {n: np.sqrt(np.nanmean(np.array(rows[n])[:, 1] ** 2)) for n in names}
            best = min(expected[n] for n in names if not n.startswith("magcal"))
            print(f"{'':>9} magcal's expected error / the best peer's: {expected['magcal'] / best:.3f}")


if __name__ == "__main__":
    main()
