"""Plots of a calibration on its samples, as the CLI's report draws them (needs matplotlib:
``pip install magcal[plot]``).

>>> from magcal.plot import report
>>> fig = report(samples, cal)          # |h| before/after, projections, coverage map
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from . import Calibration, _magcal, calibrate


def _plt() -> Any:
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("magcal.plot needs matplotlib: pip install magcal[plot]") from e
    return plt


def magnitude(samples: Any, calibration: Calibration, ax: Any = None, time: Optional[np.ndarray] = None) -> Any:
    """|h_r| and |h_c| against time (or sample number), on two y axes."""
    plt = _plt()
    x = np.asarray(samples, dtype=np.float64)
    t = np.arange(len(x)) if time is None else np.asarray(time)
    ax = ax or plt.figure(figsize=(10, 3)).gca()
    ax.plot(t, np.linalg.norm(x, axis=1), color="0.5", lw=0.6, label="|h_r| raw")
    ax2 = ax.twinx()
    ax2.plot(t, np.linalg.norm(calibration.apply(x), axis=1), color="C0", lw=0.6, label="|h_c| calibrated")
    ax.set_xlabel("time (s)" if time is not None else "sample")
    ax.set_ylabel("|h_r|")
    ax2.set_ylabel("|h_c|")
    return ax


def projections(samples: Any, calibration: Calibration, axes: Any = None) -> Any:
    """The x-y, x-z and y-z projections, raw (grey) and calibrated (blue) with the circle of radius B."""
    plt = _plt()
    x = np.asarray(samples, dtype=np.float64)
    c = calibration.apply(x)
    if axes is None:
        _, axes = plt.subplots(2, 3, figsize=(12, 8))
    circle = np.linspace(0, 2 * np.pi, 181)
    for k, (a, b) in enumerate([(0, 1), (0, 2), (1, 2)]):
        axes[0][k].plot(x[:, a], x[:, b], ".", ms=1, color="0.5")
        axes[1][k].plot(c[:, a], c[:, b], ".", ms=1, color="C0")
        axes[1][k].plot(calibration.field * np.cos(circle), calibration.field * np.sin(circle), "r-", lw=0.8)
        for row in (0, 1):
            axes[row][k].set_aspect("equal")
            axes[row][k].set_title("xyz"[a] + " - " + "xyz"[b])
    return axes


def coverage_map(samples: Any, calibration: Calibration, ax: Any = None) -> Any:
    """The report's coverage map: the 100 equal-area cells of the sphere of calibrated
    directions in the cylindrical equal-area projection (azimuth, z), shaded by their samples;
    red cells are orientations the rotation never visited. The fraction of cells hit is the
    calibration's coverage."""
    plt = _plt()
    from matplotlib.patches import Rectangle

    hits, bounds = _magcal._coverage_cells(np.ascontiguousarray(samples, dtype=np.float64), calibration=calibration)
    most = max(max(hits), 1)
    ax = ax or plt.figure(figsize=(8, 4)).gca()
    for n, (z0, z1, a0, a1) in zip(hits, bounds):
        colour = plt.cm.Blues(0.25 + 0.75 * n / most) if n else "#d62728"
        ax.add_patch(Rectangle((np.degrees(a0), z0), np.degrees(a1 - a0), z1 - z0, facecolor=colour, edgecolor="white", lw=0.5))
    ax.set_xlim(-180, 180)
    ax.set_ylim(-1, 1)
    ax.set_xlabel("azimuth (deg)")
    ax.set_ylabel("z")
    covered = sum(1 for n in hits if n) / len(hits)
    ax.set_title(f"coverage {100 * covered:.0f} % ({len(hits)} equal-area cells)")
    return ax


def report(samples: Any, calibration: Optional[Calibration] = None) -> Any:
    """All three, in one figure. Without a calibration, the default one is fitted."""
    plt = _plt()
    cal = calibration or calibrate(samples)
    fig = plt.figure(figsize=(12, 14))
    grid = fig.add_gridspec(4, 3)
    magnitude(samples, cal, ax=fig.add_subplot(grid[0, :]))
    projections(samples, cal, axes=[[fig.add_subplot(grid[1, k]) for k in range(3)], [fig.add_subplot(grid[2, k]) for k in range(3)]])
    coverage_map(samples, cal, ax=fig.add_subplot(grid[3, :]))
    fig.tight_layout()
    return fig
