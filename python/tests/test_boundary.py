"""The Python boundary under hostile use: any shape, dtype, memory layout and value gives a result
or an Exception (never a crash, never a BaseException that `except Exception` misses), the same
numbers whatever the layout, and an array another thread resizes meanwhile is never read freed."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import magcal

SHELL = magcal.simulate(samples=400, seed=3).samples

dtypes = st.sampled_from([np.float64, np.float32, np.float16, np.int8, np.int16, np.int32, np.int64, np.uint16,
                          np.uint64, np.bool_, np.complex128, np.object_, "U3", "datetime64[s]"])


def arrays(draw_dtype=dtypes):
    """Arrays of 0-3 dimensions, up to 12 per side, of any dtype and values (NaN, inf, huge)."""
    return draw_dtype.flatmap(lambda dt: hnp.arrays(
        dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=12),
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64) if dt in (np.float64, np.object_)
        else None))


def only_exceptions(f, *args, **kwargs):
    """Calls f: returns its value, or None when it raised an Exception; anything else propagates."""
    try:
        return f(*args, **kwargs)
    except Exception:
        return None


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(arrays())
def test_any_array_gives_a_result_or_an_exception(a):
    only_exceptions(magcal.calibrate, a, force=True)
    only_exceptions(magcal.metrics, a)
    only_exceptions(magcal.coverage, a)
    only_exceptions(magcal.moving_average, a, 3)
    cal = magcal.calibrate(SHELL)
    only_exceptions(cal.apply, a)


@st.composite
def layouts(draw):
    """The shell's samples in another memory layout: C or Fortran order, every k-th row of a
    larger array, rows reversed, a transposed (3, N) array's view, an interleaved column."""
    x = SHELL.copy()
    kind = draw(st.sampled_from(["fortran", "strided", "reversed", "transposed", "interleaved"]))
    if kind == "fortran":
        return np.asfortranarray(x)
    if kind == "strided":
        k = draw(st.integers(2, 4))
        big = np.zeros((len(x) * k, 3))
        big[::k] = x
        return big[::k]
    if kind == "reversed":
        return x[::-1]
    if kind == "transposed":
        return np.ascontiguousarray(x.T).T
    wide = np.zeros((len(x), 6))
    wide[:, ::2] = x
    return wide[:, ::2]


@settings(max_examples=40, deadline=None)
@given(layouts(), st.sampled_from([np.float64, np.float32, np.int32]))
def test_every_layout_and_dtype_gives_the_contiguous_float64_result(x, dtype):
    x = x.astype(dtype) if dtype is not np.float64 else x
    reference = np.ascontiguousarray(x, dtype=np.float64)
    a, b = magcal.calibrate(x, force=True), magcal.calibrate(reference, force=True)
    assert np.array_equal(a.matrix, b.matrix) and np.array_equal(a.offset, b.offset) and a.field == b.field
    assert np.array_equal(a.apply(x), b.apply(reference))
    assert magcal.metrics(x) == magcal.metrics(reference)
    assert np.array_equal(magcal.moving_average(x, 4), magcal.moving_average(reference, 4))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 6), st.floats(1e-300, 1e300), st.integers(0, 2**32 - 1))
def test_a_calibration_that_comes_back_is_finite(n_spikes, spike, seed):
    rng = np.random.default_rng(seed)
    x = SHELL.copy()
    rows = rng.integers(0, len(x), n_spikes)
    x[rows] = spike * rng.choice([-1.0, 1.0], (n_spikes, 3))
    cal = only_exceptions(magcal.calibrate, x, force=True)
    if cal is not None:
        assert np.all(np.isfinite(cal.matrix)) and np.all(np.isfinite(cal.offset)) and np.isfinite(cal.field)
        assert cal.field > 0


def test_an_array_resized_by_another_thread_meanwhile_is_never_read_freed():
    # numpy's resize(refcheck=False) frees the buffer under any reader; the binding must have
    # copied it before releasing the GIL. A crash would kill the interpreter, hence a subprocess.
    script = textwrap.dedent("""
        import sys, threading, numpy as np, magcal
        sys.setswitchinterval(1e-5)  # switch threads often: the race shows within a few calls
        X = magcal.simulate(samples=50_000, seed=1).samples.copy()
        stop = False
        def resizer():
            while not stop:
                for shape in ((10, 3), (50_000, 3)):
                    X.resize(shape, refcheck=False)
        t = threading.Thread(target=resizer)
        t.start()
        outcomes = set()
        for _ in range(8):
            for f in (lambda: magcal.calibrate(X, force=True), lambda: magcal.metrics(X),
                      lambda: magcal.moving_average(X, 5), lambda: magcal.coverage(X)):
                try:
                    f()
                    outcomes.add("ok")
                except Exception as e:
                    outcomes.add(type(e).__name__)
        stop = True
        t.join()
        print(sorted(outcomes))
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"exit {out.returncode}: {out.stderr[-2000:]}"
    assert "ok" in out.stdout


@pytest.mark.parametrize("bad", [np.array([1 + 2j, 3, 4]), np.array(["1", "2", "3"]), np.array([None, 1, 2], dtype=object)])
def test_apply_refuses_what_calibrate_refuses(bad):
    cal = magcal.calibrate(SHELL)
    for x in (bad, np.stack([bad, bad])):
        with pytest.raises(TypeError):
            magcal.calibrate(x)
        with pytest.raises(TypeError):
            cal.apply(x)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 1e200])
def test_a_row_out_of_range_is_refused_by_every_function_that_takes_samples(value):
    """As the CLI refuses such a log: apply, metrics and a live session name the row instead of
    passing NaN through, giving a std of 0, or failing every later fit."""
    cal = magcal.calibrate(SHELL)
    bad = SHELL.copy()
    bad[7, 2] = value
    for call in (cal.apply, magcal.metrics, magcal.calibrate, magcal.coverage, lambda x: magcal.moving_average(x, 3)):
        with pytest.raises(ValueError, match="sample 7 "):
            call(bad)
    live = magcal.LiveCalibrator()
    with pytest.raises(ValueError, match="sample 7 "):
        live.push(bad)
    assert len(live) == 0, "a refused push leaves nothing behind"
    live.push(SHELL)
    live.refit()
    assert live.latest is not None and live.error is None, live.error


def test_more_rows_than_memory_holds_is_a_memory_error():
    """A broadcast view stands for 24 GB it does not hold; a simulation asked for more than the
    machine has: MemoryError before the allocation, never an abort or the kernel's kill."""
    huge = np.broadcast_to(np.ones(3), (10**12, 3))
    for call in (magcal.metrics, magcal.calibrate, magcal.calibrate(SHELL).apply):
        with pytest.raises(MemoryError):
            call(huge)
    # 10^8 samples need about 11 GB: under a 4 GB address-space limit, a MemoryError.
    script = "import magcal\ntry:\n    magcal.simulate(samples=10**8)\nexcept MemoryError as e:\n    print('refused:', e)\n"
    out = subprocess.run(["sh", "-c", f'ulimit -v 4000000 && exec "{sys.executable}" -c "$0"', script],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "refused: simulate: about" in out.stdout, out.stderr[-2000:]
