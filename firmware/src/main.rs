//! Runs magcal-core on a Cortex-M4F (QEMU's MPS2 AN386): the shipped QMC5883L log, in flash,
//! streamed through the f64 and the f32 accumulators, each fitted (full ellipsoid, symmetric M,
//! no allocator), and the calibrations printed with what they cost, over semihosting:
//!
//! - instructions, counted by SysTick under `qemu -icount shift=0` (one instruction per virtual
//!   nanosecond; the ticks per instruction are measured here on a loop of known length),
//! - peak stack of the fit, by painting the stack before it and finding the deepest word touched,
//! - the same for the crates.io `magcal` 0.1.0 crate's `push_sample` and `solve`, on the same samples.
//!
//! `tests/firmware.rs` (`the_firmware_under_qemu`) compares the printed calibration with the host's.
#![no_std]
#![no_main]

use cortex_m::peripheral::SYST;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use magcal_core::{Calibration, EllipsoidAccumulator, EllipsoidAccumulatorF32, FitKind, MatrixForm};

/// The sample log as little-endian f32 triples (build.rs).
static SAMPLE: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/sample.f32"));

fn sample(i: usize) -> [f32; 3] {
    core::array::from_fn(|k| {
        let at = 12 * i + 4 * k;
        f32::from_le_bytes([SAMPLE[at], SAMPLE[at + 1], SAMPLE[at + 2], SAMPLE[at + 3]])
    })
}

fn samples() -> usize {
    SAMPLE.len() / 12
}

/// SysTick ticks elapsed while `f` runs (the counter counts down from its 24-bit reload).
fn ticks<R>(f: impl FnOnce() -> R) -> (R, u32) {
    let start = SYST::get_current();
    let r = f();
    let end = SYST::get_current();
    (r, start.wrapping_sub(end) & 0x00FF_FFFF)
}

/// Instructions per SysTick tick: a loop of exactly two instructions per turn, timed.
fn instructions_per_tick() -> f64 {
    let turns: u32 = 1_000_000;
    let ((), t) = ticks(|| unsafe {
        // SAFETY: a register-only countdown loop.
        core::arch::asm!("1:", "subs {0}, #1", "bne 1b", inout(reg) turns => _, options(nomem, nostack));
    });
    2.0 * f64::from(turns) / f64::from(t)
}

const PAINT: u32 = 0x5A5A_A5A5;
/// How far below the current stack pointer the stack is painted (bytes).
const PAINTED: usize = 64 * 1024;

/// Paints the stack below the current stack pointer; returns the painted region's top.
#[inline(never)]
fn paint_stack() -> usize {
    let sp = cortex_m::register::msp::read() as usize;
    let top = sp - 256; // below this function's own frame
    for a in (top - PAINTED..top).step_by(4) {
        // SAFETY: free stack below the live frames (the linker gives RAM of 4 MiB; no interrupts).
        unsafe { core::ptr::write_volatile(a as *mut u32, PAINT) };
    }
    top
}

/// The deepest bytes below `top` that something wrote since painting.
fn stack_used(top: usize) -> usize {
    let lowest = (top - PAINTED..top)
        .step_by(4)
        // SAFETY: reads of the painted region.
        .find(|&a| unsafe { core::ptr::read_volatile(a as *const u32) } != PAINT)
        .unwrap_or(top);
    top - lowest
}

fn fit(acc: &EllipsoidAccumulator) -> Option<Calibration> {
    let e = acc.fit(FitKind::Full).ok()?;
    Calibration::from_ellipsoid(&e, FitKind::Full, MatrixForm::Symmetric, e.mean_radius()).ok()
}

fn print(name: &str, cal: &Calibration) {
    let m = cal.matrix;
    hprintln!(
        "{} matrix {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e} {:e} offset {:e} {:e} {:e} field {:e}",
        name,
        m[0][0],
        m[0][1],
        m[0][2],
        m[1][0],
        m[1][1],
        m[1][2],
        m[2][0],
        m[2][1],
        m[2][2],
        cal.offset[0],
        cal.offset[1],
        cal.offset[2],
        cal.field
    );
}

#[entry]
fn main() -> ! {
    let mut p = cortex_m::Peripherals::take().expect("peripherals");
    p.SYST.set_clock_source(SystClkSource::Core);
    p.SYST.set_reload(0x00FF_FFFF);
    p.SYST.clear_current();
    p.SYST.enable_counter();
    let per_tick = instructions_per_tick();
    let n = samples();
    hprintln!("samples {}", n);

    let (acc64, t64) = ticks(|| {
        let mut acc = EllipsoidAccumulator::new();
        for i in 0..n {
            let _ = acc.push(sample(i).map(f64::from));
        }
        acc
    });
    let (acc32, t32) = ticks(|| {
        let mut acc = EllipsoidAccumulatorF32::new();
        for i in 0..n {
            let _ = acc.push(sample(i));
        }
        acc
    });
    let (nxp, tn) = ticks(|| {
        let mut s = nxp_magcal::Solver::new();
        for i in 0..n {
            s.push_sample(sample(i).map(|v| v as i16));
        }
        s
    });
    // The loop that reads the samples alone, to take off each figure.
    let (sum, tr) = ticks(|| (0..n).map(|i| sample(i)[0]).fold(0.0f32, |a, v| a + v));

    let top = paint_stack();
    let (cal64, tf) = ticks(|| fit(&acc64));
    let stack = stack_used(top);
    let cal32 = fit(&acc32.to_f64());
    let top = paint_stack();
    let (nxp_cal, tns) = ticks(|| nxp.clone().solve());
    let nxp_stack = stack_used(top);

    let per_sample = |t: u32| (f64::from(t) - f64::from(tr)) * per_tick / n as f64;
    hprintln!("instructions per tick {:.3} (read loop {} ticks, checksum {})", per_tick, tr, sum);
    hprintln!("push f64 {:.0} instructions per sample", per_sample(t64));
    hprintln!("push f32 {:.0} instructions per sample", per_sample(t32));
    hprintln!("nxp push_sample {:.0} instructions per sample", per_sample(tn));
    hprintln!("fit {:.0} instructions, peak stack {} bytes", f64::from(tf) * per_tick, stack);
    hprintln!("nxp solve {:.0} instructions, peak stack {} bytes", f64::from(tns) * per_tick, nxp_stack);
    match (cal64, cal32) {
        (Some(a), Some(b)) => {
            print("f64", &a);
            print("f32", &b);
        }
        _ => hprintln!("error: the fit failed"),
    }
    if let Ok(c) = nxp_cal {
        hprintln!("nxp field {:e} fit error {:e} %", c.field_strength, c.fit_error_percent);
    }
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
