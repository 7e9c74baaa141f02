//! The moving average the paper applies before fitting (0.1 s at 3 kHz = 300 samples).
//!
//! Fixed memory: the window lives in a buffer the caller chooses, an array on a microcontroller
//! (`MovingAverage::with_buffer([[0.0; 3]; 300])`) or a `Vec` with `alloc`
//! (`MovingAverage::new(300)`). The running sum is recomputed from the buffer once per window
//! length, so rounding errors cannot build up over millions of samples; the cost stays O(1)
//! per sample.

use crate::error::Error;

/// Boxcar average of the last `window` vectors.
#[derive(Debug, Clone)]
pub struct MovingAverage<B> {
    buf: B,
    head: usize,
    filled: usize,
    sum: [f64; 3],
    since_refresh: usize,
}

/// Window length in samples for a window of `seconds` at `rate_hz`, rounded to the nearest
/// sample; refused below two samples (a window of one averages nothing, and a time base read in
/// the wrong unit would pass unseen).
pub fn window_samples(seconds: f64, rate_hz: f64) -> Result<usize, Error> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(Error::InvalidOption { name: "window", expected: "a duration > 0 s" });
    }
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(Error::InvalidOption { name: "rate", expected: "a sample rate > 0 Hz" });
    }
    let samples = libm::round(seconds * rate_hz);
    if samples < 2.0 {
        return Err(Error::InvalidOption {
            name: "window",
            expected: "a window of at least two samples at the sample rate (a longer window, or check the log's time unit)",
        });
    }
    Ok(samples as usize)
}

impl<B: AsRef<[[f64; 3]]> + AsMut<[[f64; 3]]>> MovingAverage<B> {
    /// A moving average whose window is the whole of `buf` (its contents are ignored).
    /// Fails on an empty buffer.
    pub fn with_buffer(buf: B) -> Result<Self, Error> {
        if buf.as_ref().is_empty() {
            return Err(Error::InvalidOption { name: "window", expected: "at least 1 sample" });
        }
        Ok(Self { buf, head: 0, filled: 0, sum: [0.0; 3], since_refresh: 0 })
    }

    /// Window length in samples.
    pub fn window(&self) -> usize {
        self.buf.as_ref().len()
    }

    /// Adds one sample; returns the mean of the last `window` samples once that many were pushed.
    pub fn push(&mut self, x: [f64; 3]) -> Option<[f64; 3]> {
        let n = self.window();
        let slot = &mut self.buf.as_mut()[self.head];
        if self.filled == n {
            for k in 0..3 {
                self.sum[k] -= slot[k];
            }
        } else {
            self.filled += 1;
        }
        *slot = x;
        for k in 0..3 {
            self.sum[k] += x[k];
        }
        self.head = (self.head + 1) % n;
        self.since_refresh += 1;
        if self.since_refresh >= n {
            // Exact re-summation bounds the drift of the add/subtract updates.
            self.since_refresh = 0;
            self.sum = [0.0; 3];
            for v in &self.buf.as_ref()[..self.filled] {
                for k in 0..3 {
                    self.sum[k] += v[k];
                }
            }
        }
        (self.filled == n).then(|| {
            let inv = 1.0 / n as f64;
            [self.sum[0] * inv, self.sum[1] * inv, self.sum[2] * inv]
        })
    }

    /// Forgets every sample.
    pub fn reset(&mut self) {
        self.head = 0;
        self.filled = 0;
        self.sum = [0.0; 3];
        self.since_refresh = 0;
    }
}

#[cfg(feature = "alloc")]
impl MovingAverage<alloc::vec::Vec<[f64; 3]>> {
    /// A moving average over `window` samples on the heap.
    pub fn new(window: usize) -> Result<Self, Error> {
        Self::with_buffer(alloc::vec![[0.0; 3]; window])
    }
}

/// Refuses a window longer than the `samples` it would average (before its buffer is allocated).
pub fn check_window(window: usize, samples: usize) -> Result<(), Error> {
    if window > samples { Err(Error::WindowTooLong { window, samples }) } else { Ok(()) }
}

/// The moving average of a whole series: one output per full window, `len − window + 1` in all
/// (empty when the series is shorter than the window).
#[cfg(feature = "alloc")]
pub fn smooth(samples: &[[f64; 3]], window: usize) -> Result<alloc::vec::Vec<[f64; 3]>, Error> {
    check_window(window, samples.len())?;
    let mut avg = MovingAverage::new(window)?;
    Ok(samples.iter().filter_map(|&x| avg.push(x)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_the_last_window() {
        let mut m = MovingAverage::with_buffer([[0.0; 3]; 3]).unwrap();
        assert_eq!(m.push([1.0, 0.0, 0.0]), None);
        assert_eq!(m.push([2.0, 0.0, 0.0]), None);
        assert_eq!(m.push([3.0, 3.0, 0.0]), Some([2.0, 1.0, 0.0]));
        assert_eq!(m.push([7.0, 0.0, 3.0]), Some([4.0, 1.0, 1.0]));
    }

    #[test]
    fn no_drift_over_millions_of_samples() {
        // Large offset, small alternating signal: add/subtract updates alone would drift.
        let mut m = MovingAverage::with_buffer([[0.0; 3]; 300]).unwrap();
        let mut last = None;
        for i in 0..3_000_000u64 {
            let v = 44_000.0 + if i % 2 == 0 { 0.1 } else { -0.1 } + (i % 7) as f64 * 1e-3;
            last = m.push([v, -v, 0.5 * v]);
        }
        // Exact mean of the last 300 samples, computed afresh.
        let mut exact = 0.0;
        for i in (3_000_000u64 - 300)..3_000_000 {
            exact += 44_000.0 + if i % 2 == 0 { 0.1 } else { -0.1 } + (i % 7) as f64 * 1e-3;
        }
        exact /= 300.0;
        let got = last.unwrap();
        assert!((got[0] - exact).abs() < 1e-10, "{} vs {}", got[0], exact);
        assert!((got[2] - 0.5 * exact).abs() < 1e-10);
    }

    #[test]
    fn window_from_duration() {
        assert_eq!(window_samples(0.1, 3000.0).unwrap(), 300);
        assert!(window_samples(0.001, 10.0).is_err(), "one sample would average nothing");
        assert!(window_samples(0.0, 10.0).is_err());
        assert!(window_samples(0.1, f64::NAN).is_err());
    }
}
