"""The reference figures of README.md here, recomputed with numpy alone, independently of magcal:
the raw cv (std/mean of |h_r|) and the cv after a careful full-ellipsoid fit (a centred and scaled
algebraic fit, then the maximum-likelihood refinement under radial noise), over every sample.

    python tests/data/real/reference.py

The figures in README.md came with the files; this script reproduces them within 0.01 % (it
prints 2.81 % where the README says 2.80 % for the filtered QMC log; magcal gives 2.807 %), and
tests/real_logs.rs checks magcal against them. The two logs marked "refuse" get no "after": one
covers too little of the sphere for a full fit to mean anything, the other did not move (a fit
through its noise is not a calibration, whatever cv it reaches).
"""

import pathlib

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent

# file, rows to skip, magnetometer columns (0-based), delimiter (None = whitespace), expectation
LOGS = [
    ("qmc5883l-tomisuarez/filtered_raw_data.csv", 3, (0, 1, 2), ",", "calibrate"),
    ("qmc5883l-tomisuarez/noisy_raw_data.csv", 3, (0, 1, 2), ",", "calibrate"),
    ("ck-explorer/acc_mag_log.csv", 1, (3, 4, 5), ",", "calibrate"),
    ("broad-03/slow_rotation_C.csv", 1, (1, 2, 3), ",", "calibrate"),
    ("bazhin/mag_out.txt", 0, (0, 1, 2), None, "calibrate"),
    ("xio-fusion/sensor_data.csv", 1, (7, 8, 9), ",", "refuse"),
    ("px4-stationary/vehicle_magnetometer_0.csv", 1, (1, 2, 3), ",", "refuse"),
]


def cv(r: np.ndarray) -> float:
    return float(r.std() / r.mean())


def algebraic(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre c and shape A of the least-squares quadric through x (centred, scaled by the RMS
    spread): the smallest right singular vector of the 10-column design matrix."""
    mean = x.mean(axis=0)
    scale = np.sqrt(((x - mean) ** 2).sum(axis=1).mean())
    u, v, w = ((x - mean) / scale).T
    d = np.column_stack([u * u, v * v, w * w, 2 * u * v, 2 * u * w, 2 * v * w, 2 * u, 2 * v, 2 * w, np.ones_like(u)])
    q = np.linalg.svd(d, full_matrices=False)[2][-1]
    a = np.array([[q[0], q[3], q[4]], [q[3], q[1], q[5]], [q[4], q[5], q[2]]])
    g = q[6:9]
    centre = -np.linalg.solve(a, g)
    k = centre @ a @ centre - q[9]
    a = a / k
    if np.any(np.linalg.eigvalsh(a) <= 0):
        raise ValueError("the quadric is not an ellipsoid")
    return mean + scale * centre, a / scale**2


def refine(x: np.ndarray, centre: np.ndarray, a: np.ndarray, steps: int = 200) -> np.ndarray:
    """Levenberg-Marquardt on the radial distance to the surface, in sample units: with
    h = L (x - c) (L upper triangular, A = Lᵀ L), a point's distance is |x - c| (1 - 1/|h|)."""
    l = np.linalg.cholesky(a).T

    def residuals(p: np.ndarray) -> np.ndarray:
        c, m = p[:3], np.zeros((3, 3))
        m[np.triu_indices(3)] = p[3:]
        y = x - c
        return np.linalg.norm(y, axis=1) * (1 - 1 / np.linalg.norm(y @ m.T, axis=1))

    p = np.concatenate([centre, l[np.triu_indices(3)]])
    r, damping = residuals(p), 1e-3
    for _ in range(steps):
        eps = 1e-7 * np.maximum(np.abs(p), 1e-12)
        jac = np.column_stack([(residuals(p + e) - r) / e[i] for i, e in enumerate(np.diag(eps))])
        jtj, jtr = jac.T @ jac, jac.T @ r
        step = np.linalg.solve(jtj + damping * np.diag(np.diag(jtj)), -jtr)
        trial = residuals(p + step)
        if trial @ trial < r @ r:
            decrease = 1 - (trial @ trial) / (r @ r)
            p, r, damping = p + step, trial, damping / 3
            if decrease < 1e-12:
                break
        else:
            damping *= 4
    c, m = p[:3], np.zeros((3, 3))
    m[np.triu_indices(3)] = p[3:]
    return np.linalg.norm((x - c) @ m.T, axis=1)


def main() -> None:
    print(f"{'file':45} {'rows':>6} {'cv raw':>8} {'cv after':>9}")
    for name, skip, cols, delimiter, expect in LOGS:
        x = np.loadtxt(HERE / name, skiprows=skip, usecols=cols, delimiter=delimiter)
        raw = cv(np.linalg.norm(x, axis=1))
        after = "—"
        if expect == "calibrate":
            after = f"{100 * cv(refine(x, *algebraic(x))):.2f} %"
        print(f"{name:45} {len(x):6} {100 * raw:6.2f} % {after:>9}")


if __name__ == "__main__":
    main()
