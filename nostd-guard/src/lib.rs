//! Calls every no-allocation API of magcal-core once, from a `#![no_std]` staticlib with its
//! own panic handler. If magcal-core (or a dependency) pulled in std, linking would fail with a
//! duplicate `panic_impl`; if it needed an allocator without the `alloc` feature, with "no
//! global memory allocator found".
#![no_std]

use magcal_core::filter::MovingAverage;
use magcal_core::metrics::{CoverageMap, MagnitudeStats};
use magcal_core::{Calibration, EllipsoidAccumulator, FitKind, MatrixForm, Options, calibrate};

#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    loop {}
}

#[cfg(feature = "alloc")]
mod heap {
    struct Never;
    // SAFETY: never hands out memory; the guard only has to link.
    unsafe impl core::alloc::GlobalAlloc for Never {
        unsafe fn alloc(&self, _: core::alloc::Layout) -> *mut u8 {
            core::ptr::null_mut()
        }
        unsafe fn dealloc(&self, _: *mut u8, _: core::alloc::Layout) {}
    }
    #[global_allocator]
    static A: Never = Never;
}

/// Streams samples into the accumulator, fits, builds M, applies and assesses.
#[unsafe(no_mangle)]
pub extern "C" fn guard_fit(samples: *const [f64; 3], n: usize) -> f64 {
    // SAFETY: the caller passes n valid samples (this function exists to be linked, not run).
    let samples = unsafe { core::slice::from_raw_parts(samples, n) };
    let mut acc = EllipsoidAccumulator::new();
    let mut other = EllipsoidAccumulator::new();
    for (i, &x) in samples.iter().enumerate() {
        let _ = if i % 2 == 0 { acc.push(x) } else { other.push(x) };
    }
    acc.merge(&other);
    let Ok(e) = acc.fit(FitKind::Full) else { return -1.0 };
    let Ok(cal) = Calibration::from_ellipsoid(&e, FitKind::Full, MatrixForm::Symmetric, e.mean_radius()) else {
        return -1.0;
    };
    let q = cal.assess(samples.iter().copied(), None);
    let mut out = [[0.0; 3]; 4];
    let _ = cal.apply_to(&samples[..4.min(n)], &mut out[..4.min(n)]);
    q.after.std + out[0][0]
}

/// The one-call slice API.
#[unsafe(no_mangle)]
pub extern "C" fn guard_calibrate(samples: *const [f64; 3], n: usize) -> f64 {
    // SAFETY: as above.
    let samples = unsafe { core::slice::from_raw_parts(samples, n) };
    calibrate(samples, &Options::default()).map(|c| c.field).unwrap_or(-1.0)
}

/// Moving average on a caller-owned buffer, magnitude statistics and the coverage map.
#[unsafe(no_mangle)]
pub extern "C" fn guard_filters(x: f64) -> f64 {
    let Ok(mut avg) = MovingAverage::with_buffer([[0.0; 3]; 300]) else { return -1.0 };
    let mut stats = MagnitudeStats::new();
    let mut map = CoverageMap::new();
    for i in 0..1000 {
        if let Some(v) = avg.push([x, i as f64, 1.0]) {
            stats.push_vector(v);
            map.push(v);
        }
    }
    stats.finish(1.0).std + map.fraction()
}
