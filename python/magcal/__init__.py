"""magcal: in-situ calibration of three-axis magnetometers.

A sensor rotated in a constant field reads points on an ellipsoid; the calibration

    h_c = M (h_r - b)        (column vectors, M row-major, b subtracted first)

maps them onto a sphere of radius B, so that |h_c| = B in every orientation. The same Rust
core runs here, in the ``magcal-cli`` command line and in firmware.

>>> import numpy as np, magcal
>>> cal = magcal.calibrate(samples)            # samples: (N, 3) array, any units
>>> calibrated = cal.apply(samples)            # (N, 3)
>>> cal.to_json()                              # the CLI's calibration JSON
"""

from __future__ import annotations

from typing import Any, Dict, NamedTuple, Optional, Union

import numpy as np

from ._magcal import Calibration, CalibrationError, __version__
from . import _magcal

__all__ = [
    "Calibration",
    "CalibrationError",
    "Calibrator",
    "Simulation",
    "calibrate",
    "coverage",
    "metrics",
    "moving_average",
    "simulate",
    "__version__",
]

# Options of `calibrate`, named as the CLI's flags, with their defaults.
_ELLIPSOID_OPTIONS = {"matrix": "cholesky", "min_coverage": None, "skip_repeats": True, "reject_outliers": True, "refine": "auto", "units": None}
_NETWORK_OPTIONS = {
    "epochs": 300,
    "seed": 0,
    "targets": "magnitude",
    "dropout": 0,
    "optimizer": "adam",
    "batch_size": 1024,
    "learning_rate": None,
    "validation": 0.1,
    "patience": 100,
    "rounds": 20,
}


def _samples(samples: Any, name: str = "samples") -> np.ndarray:
    """An (N, 3) float64 view of `samples` (no copy for float64 arrays, C or F order)."""
    a = np.asarray(samples)
    if a.dtype != np.float64:
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise TypeError(f"{name}: expected a numeric array, got dtype {a.dtype}")
        a = a.astype(np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {a.shape}")
    return a


def _window(window: Optional[float], rate: Optional[float]) -> int:
    if window is None:
        return 0
    if rate is None:
        raise ValueError("window (seconds) needs rate (Hz)")
    if not (window > 0 and rate > 0):
        raise ValueError(f"window={window}, rate={rate}: expected both > 0")
    return max(1, round(window * rate))


def calibrate(
    samples: Any,
    *,
    method: str = "ellipsoid",
    fit: str = "full",
    field: Union[None, float, str] = None,
    rate: Optional[float] = None,
    window: Optional[float] = None,
    **options: Any,
) -> Calibration:
    """Calibrate raw magnetometer samples.

    samples: (N, 3) array of raw readings, any units (float64 is read without a copy; float32
        and integer arrays are converted).
    method: "ellipsoid" (the geometric fit) or "network" (the paper's 3-3-3-3 linear network).
    fit: "full", "diagonal" or "offset" (ellipsoid method).
    field: the radius B: None = the fitted ellipsoid's mean radius, "median" = the median of the
        raw norms (the paper's choice), or a number in the samples' units.
    rate, window: a moving average of `window` seconds at `rate` Hz before fitting.
    options: matrix ("cholesky" | "symmetric"), min_coverage, skip_repeats, reject_outliers (leave
        out, with a warning, samples whose |h_c| lies farther from the others' than Gaussian
        noise goes: spikes, dropouts), refine ("auto" | "always" | "off", or a bool: the
        maximum-likelihood refinement of the algebraic fit; "auto" when the cv of |h_c| exceeds
        1/sqrt(N)), units; for the
        network: epochs, seed, targets ("magnitude" | "paper" | "reprojected"), dropout,
        optimizer ("adam" | "sgd"), batch_size, learning_rate, validation, patience, rounds.

    Raises CalibrationError (a ValueError) for unfit data, with the reason.
    """
    known = dict(_ELLIPSOID_OPTIONS, **_NETWORK_OPTIONS)
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise TypeError(f"calibrate() got unknown options {unknown}; known: {sorted(known)}")
    o = dict(known, **options)
    if isinstance(field, str):
        if field not in ("median", "mean-radius"):
            raise ValueError(f"field={field!r}: expected None, a number, 'median' or 'mean-radius'")
        value, field_from = None, field
    else:
        value, field_from = (None if field is None else float(field)), "mean-radius"
    return _magcal._calibrate(
        _samples(samples), method, fit, value, field_from, _window(window, rate), o["matrix"], o["min_coverage"],
        bool(o["skip_repeats"]), bool(o["reject_outliers"]), _refine(o["refine"]), int(o["epochs"]), int(o["seed"]), o["targets"], int(o["dropout"]), o["optimizer"],
        int(o["batch_size"]), o["learning_rate"], float(o["validation"]), int(o["patience"]), int(o["rounds"]), o["units"],
    )


def _refine(value: Any) -> str:
    if value is True or value is False:
        return "always" if value else "off"
    return str(value)


def _apply(self: Calibration, samples: Any) -> np.ndarray:
    """h_c = M (h_r - b) for one sample (shape (3,)) or many (shape (N, 3))."""
    a = np.asarray(samples, dtype=np.float64)
    if a.shape == (3,):
        return self._apply(a.reshape(1, 3))[0]
    return self._apply(_samples(a))


Calibration.apply = _apply  # type: ignore[attr-defined]


def metrics(samples: Any) -> Dict[str, float]:
    """Statistics of |h| of (N, 3) samples: count, mean, std, variance, ptp, rms_error (about the mean)."""
    return _magcal._metrics(_samples(samples))


def coverage(samples: Any, calibration: Optional[Calibration] = None) -> float:
    """Fraction (0..1) of the sphere's area covered by the directions of the samples, measured
    after removing the offset: the calibration's, or a sphere fit's when none is given."""
    return _magcal._coverage(_samples(samples), calibration)


def moving_average(samples: Any, window: int) -> np.ndarray:
    """Boxcar average over `window` samples: shape (N - window + 1, 3)."""
    if int(window) < 1:
        raise ValueError(f"window={window}: expected at least 1 sample")
    return _magcal._moving_average(_samples(samples), int(window))


class Simulation(NamedTuple):
    """A simulated run: times (s), raw samples (nT), true field directions and the true calibration."""

    time: np.ndarray
    samples: np.ndarray
    directions: np.ndarray
    truth: Calibration


def simulate(
    *,
    coverage: float = 1.0,
    samples: int = 20_000,
    duration: Optional[float] = None,
    rotation: float = 1.0,
    noise: float = 0.1,
    rate: float = 250.0,
    bandwidth: Optional[float] = None,
    lsb: Optional[float] = None,
    field: float = 44_000.0,
    seed: int = 1,
) -> Simulation:
    """Simulate a paper-typical fluxgate (gains within 0.5 %, axes within 1 deg, offsets within
    10 nT) in a field of `field` nT: a uniform low-discrepancy cap of `coverage` of the sphere
    with `samples` samples, or, with `duration` (s), hand-like tumbling at `rotation` rev/s.
    noise: sigma per axis (nT); rate: ADC Hz; bandwidth: first-order sensor cut-off (Hz);
    lsb: quantisation step (nT). Same seed, same samples."""
    t, x, d, truth = _magcal._simulate(float(coverage), int(samples), duration, float(rotation), float(noise),
                                       float(rate), bandwidth, lsb, float(field), int(seed))
    return Simulation(t, x, d, truth)


class Calibrator:
    """scikit-learn shaped: ``Calibrator(**options).fit(X).transform(X)`` (no scikit-learn needed).

    The options are those of `calibrate`. After `fit`: ``calibration_``, ``matrix_``,
    ``offset_``, ``field_``.
    """

    def __init__(self, **options: Any) -> None:
        self.options = options

    def get_params(self, deep: bool = True) -> Dict[str, Any]:
        return dict(self.options)

    def set_params(self, **params: Any) -> "Calibrator":
        self.options.update(params)
        return self

    def fit(self, X: Any, y: Any = None) -> "Calibrator":
        self.calibration_ = calibrate(X, **self.options)
        self.matrix_ = self.calibration_.matrix
        self.offset_ = self.calibration_.offset
        self.field_ = self.calibration_.field
        return self

    def transform(self, X: Any) -> np.ndarray:
        if not hasattr(self, "calibration_"):
            raise RuntimeError("Calibrator is not fitted yet: call fit(X) first")
        return self.calibration_.apply(X)

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        return self.fit(X).transform(X)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"Calibrator({args})"
