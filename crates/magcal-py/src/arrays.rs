//! numpy arrays in: copied while the GIL is held, checked for values no fit can use, refused
//! before an allocation the process cannot have.

use numpy::{PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyMemoryError, PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::errors::CalibrationError;

/// Any array-like of readings as an (N, 3) float64 array: numeric dtypes converted, one reading
/// of shape (3,) made a row (the second value says so), other shapes refused naming `name`.
pub(crate) fn float_rows<'py>(value: &Bound<'py, PyAny>, name: &str) -> PyResult<(Bound<'py, PyArray2<f64>>, bool)> {
    let np = value.py().import("numpy")?;
    let mut a = np.call_method1("asarray", (value,))?;
    let dtype = a.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    if !matches!(kind.as_str(), "f" | "i" | "u") {
        return Err(PyTypeError::new_err(format!("{name}: expected a numeric array, got dtype {}", dtype.str()?)));
    }
    let shape: Vec<usize> = a.getattr("shape")?.extract()?;
    let one = shape == [3];
    if one {
        a = a.call_method1("reshape", (1, 3))?;
    } else if shape.len() != 2 || shape[1] != 3 {
        let shape = a.getattr("shape")?.repr()?;
        return Err(PyValueError::new_err(format!("{name}: expected shape (N, 3), got {shape}")));
    }
    if !dtype.eq(np.getattr("float64")?)? {
        a = a.call_method1("astype", (np.getattr("float64")?,))?;
    }
    Ok((a.cast_into::<PyArray2<f64>>()?, one))
}

/// The samples of an (N, 3) float64 array (any strides), copied while the GIL is held and
/// checked ([`first_out_of_range`]); as a flat slice (`as_chunks::<3>` makes it triples). The
/// work that follows runs without the GIL, when another thread may resize the array: numpy's
/// `resize(refcheck=False)` frees its buffer under any reader, a buffer export included, so only
/// a private copy is safe. A C-contiguous array is copied into a numpy array ([`numpy_copy`]),
/// read through a view nobody else can reach.
pub(crate) fn copied<'py>(samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Copied<'py>> {
    let shape = samples.shape();
    if shape[1] != 3 {
        return Err(PyValueError::new_err(format!("samples: expected shape (N, 3), got ({}, {})", shape[0], shape[1])));
    }
    // A view (np.broadcast_to) can stand for more rows than memory holds: refused before the copy.
    let copies = if samples.is_c_contiguous() { 1.0 } else { 2.0 };
    affordable("samples", shape[0] as f64 * 24.0 * copies)?;
    let copy = match numpy_copy(samples)? {
        Some(own) => Copied::Numpy(own.try_readonly()?),
        None => Copied::Rows(samples.to_owned_array().rows().into_iter().flat_map(|r| [r[0], r[1], r[2]]).collect()),
    };
    match first_out_of_range(&copy) {
        Some(i) => Err(out_of_range(i / 3, copy[i])),
        None => Ok(copy),
    }
}

/// A copy of a C-contiguous array in a new numpy array, made here while the GIL is held
/// (numpy's own copy may let the GIL go while it copies, when another thread can free the
/// buffer under it); `None` for another array. The buffer comes from numpy's allocator, which
/// asks for huge pages: a large buffer allocated here faults its pages in one by one, at about
/// four times the cost of the copy itself.
pub(crate) fn numpy_copy<'py>(samples: &Bound<'py, PyArray2<f64>>) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    if !samples.is_c_contiguous() {
        return Ok(None);
    }
    let copy = PyArray2::<f64>::zeros(samples.py(), [samples.shape()[0], 3], false);
    // Allocating and registering a borrow can run Python code (a collection, an import), and with
    // it another thread: done before the source is read. From the source's view to the end of the
    // copy no Python code runs, so nothing can move its buffer meanwhile.
    let mut into = copy.try_readwrite()?;
    let source = samples.try_readonly()?;
    match source.as_slice() {
        // Resized (or made a view) while the copy was allocated: the caller copies it as it is now.
        Ok(from) if from.len() == into.len() => into.as_slice_mut()?.copy_from_slice(from),
        _ => return Ok(None),
    }
    drop((source, into));
    Ok(Some(copy))
}

/// A private copy of an array's samples ([`copied`]), read as one flat slice.
pub(crate) enum Copied<'py> {
    /// numpy's copy of a C-contiguous array, through a read-only view.
    Numpy(numpy::PyReadonlyArray2<'py, f64>),
    /// The rows of any other array.
    Rows(Vec<f64>),
}

impl core::ops::Deref for Copied<'_> {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        match self {
            Copied::Numpy(view) => view.as_slice().expect("numpy_copy gives a C-contiguous array"),
            Copied::Rows(rows) => rows,
        }
    }
}

/// The largest value a sample may hold: 1e153, so that |h|² and its sums stay finite.
pub(crate) const LARGEST_VALUE: f64 = 1e153;

/// Where the first value of `flat` is not finite or beyond [`LARGEST_VALUE`] (the CLI refuses a
/// log with one): nothing computed from such a row would mean anything, and a NaN pushed into a
/// live session would spoil every later fit. A test of every value of a run at once (vector
/// code), then a search in the first run that fails.
pub(crate) fn first_out_of_range(flat: &[f64]) -> Option<usize> {
    let in_range = |v: &f64| v.abs() <= LARGEST_VALUE;
    let run = flat.chunks(4096).position(|run| !run.iter().fold(true, |ok, v| ok & in_range(v)))?;
    flat.iter().skip(run * 4096).position(|v| !in_range(v)).map(|i| run * 4096 + i)
}

/// [`CalibrationError`] (a `ValueError`) naming sample `row`, which holds `value`.
pub(crate) fn out_of_range(row: usize, value: f64) -> PyErr {
    CalibrationError::new_err(if value.is_finite() {
        format!(
            "sample {row} holds {value:e}: expected values of at most {LARGEST_VALUE:e} in magnitude (whose squares are finite)"
        )
    } else {
        format!("sample {row} is not finite ({value}): expected finite numbers")
    })
}

/// `MemoryError` when `bytes` are more than this process can have now, before they are asked for
/// (an allocation the system over-commits is not refused but killed later, without a word; one
/// beyond `ulimit -v` aborts). On Linux: the kernel's MemAvailable, and the address-space limit
/// less what the process maps; elsewhere no bound is known and none is applied.
pub(crate) fn affordable(what: &str, bytes: f64) -> PyResult<()> {
    let available = available_memory().unwrap_or(f64::INFINITY);
    if bytes > available {
        return Err(PyMemoryError::new_err(format!(
            "{what}: about {:.1} GB needed, {:.1} GB available: expected less data (fewer samples)",
            bytes / 1e9,
            available / 1e9
        )));
    }
    Ok(())
}

/// The bytes this process may still allocate, where Linux says (see [`affordable`]).
pub(crate) fn available_memory() -> Option<f64> {
    // The first number after `key` on its line of `file`.
    let field = |file: &str, key: &str| -> Option<f64> {
        let text = std::fs::read_to_string(file).ok()?;
        let line = text.lines().find(|l| l.starts_with(key))?;
        line[key.len()..].split_whitespace().next()?.parse::<f64>().ok()
    };
    let system = field("/proc/meminfo", "MemAvailable:").map(|kib| kib * 1024.0);
    // "Max address space  LIMIT  HARD  bytes": a number, or "unlimited" (which does not parse).
    let limit = field("/proc/self/limits", "Max address space");
    let mapped = field("/proc/self/status", "VmSize:").map(|kib| kib * 1024.0);
    let process = limit.map(|l| l - mapped.unwrap_or(0.0));
    match (system, process) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

/// Samples a worker thread owns ([`crate::signals::interruptible`]), copied into memory of
/// their own: in huge pages where the kernel gives them, as numpy's copy is. A fit walks its
/// samples about twenty times, and over small pages the TLB's misses cost about half again
/// (2,000,000 samples from Python: 192 ms against 108 ms, with a plain `Vec`).
pub(crate) struct OwnedRows {
    map: Option<memmap2::MmapMut>,
    heap: Vec<[f64; 3]>,
    len: usize,
}

impl OwnedRows {
    /// A checked copy of an (N, 3) float64 array, as [`copied`] makes one: a C-contiguous
    /// array is copied once, here, while the GIL is held and no Python code runs (so nothing can
    /// move its buffer meanwhile); another through [`copied`].
    pub(crate) fn of_array(samples: &Bound<'_, PyArray2<f64>>) -> PyResult<Self> {
        let shape = samples.shape();
        if shape[1] != 3 {
            return Err(PyValueError::new_err(format!(
                "samples: expected shape (N, 3), got ({}, {})",
                shape[0], shape[1]
            )));
        }
        if !samples.is_c_contiguous() {
            let copy = copied(samples)?;
            return Ok(Self::copy_of(copy.as_chunks::<3>().0));
        }
        affordable("samples", shape[0] as f64 * 24.0)?;
        let view = samples.try_readonly()?;
        let owned = match view.as_slice() {
            Ok(flat) => Self::copy_of(flat.as_chunks::<3>().0),
            // Made a view meanwhile: copied as it is now.
            Err(_) => {
                drop(view);
                let copy = copied(samples)?;
                return Ok(Self::copy_of(copy.as_chunks::<3>().0));
            }
        };
        drop(view);
        match first_out_of_range(owned.rows().as_flattened()) {
            Some(i) => Err(out_of_range(i / 3, owned.rows().as_flattened()[i])),
            None => Ok(owned),
        }
    }

    /// A copy of `rows`.
    pub(crate) fn copy_of(rows: &[[f64; 3]]) -> Self {
        // Huge pages are 2 MiB: a smaller copy has nothing to gain from them.
        if cfg!(target_os = "linux")
            && rows.len() * 24 >= 2 << 20
            && let Ok(mut map) = memmap2::MmapMut::map_anon(rows.len() * 24)
        {
            // Advice before the first touch, so that the faults take huge pages; advice only.
            let _ = map.advise(memmap2::Advice::HugePage);
            if let Ok(into) = bytemuck::try_cast_slice_mut::<u8, [f64; 3]>(&mut map[..]) {
                into.copy_from_slice(rows);
                return Self { map: Some(map), heap: Vec::new(), len: rows.len() };
            }
        }
        Self { map: None, heap: rows.to_vec(), len: rows.len() }
    }

    /// The samples.
    pub(crate) fn rows(&self) -> &[[f64; 3]] {
        match &self.map {
            Some(map) => bytemuck::cast_slice(&map[..self.len * 24]),
            None => &self.heap,
        }
    }
}
