"""The package offers every option of a calibration request, as the command line does: the list
is the log library's (`request::OPTIONS`, read through `_magcal._request_options`), which the
CLI's definition is checked against too (crates/magcal-cli/src/main.rs, `mod options`)."""

import inspect

import magcal
from magcal import _magcal


def keywords(function):
    return {name for name in inspect.signature(function).parameters if name not in ("samples", "self")}


def test_calibrate_takes_every_option_of_a_request_and_no_other():
    assert keywords(magcal.calibrate) == set(_magcal._request_options())


def test_the_live_calibrator_takes_every_option_of_an_ellipsoid_session():
    # A live session fits the ellipsoid; force is asked for per calibration, validation after.
    every, network = set(_magcal._request_options()), set(_magcal._request_options("network"))
    assert keywords(magcal.LiveCalibrator.__init__) == every - network - {"method", "validate", "force"}
    assert "force" in keywords(magcal.LiveCalibrator.calibration)
