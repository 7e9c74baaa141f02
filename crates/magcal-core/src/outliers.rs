//! Outliers: samples that are not readings of the field on the data shell — spikes from a bus
//! glitch, dropouts read as zeros, a magnet passing by. Real logs have them, and one sample
//! a thousand radii out owns the fourth-power sums of the algebraic fit.
//!
//! Two steps, both run only when needed:
//! - **Residual clipping** (after every successful fit). The residual of a sample is its
//!   calibrated magnitude |h_c|. Iterated sigma clipping gives the mean μ and deviation σ of
//!   the bulk: the mean and deviation of the samples within k σ of μ, until that set no longer
//!   changes. k = [`sigmas`]`(n)` is the distance Gaussian noise alone passes, over the whole
//!   log of n samples, with probability [`FALSE_ALARMS`] (4.7σ for 300 samples, 5.8σ for 60,000,
//!   6.6σ for 2,000,000), so a clean log loses nothing.
//!
//!   A log is not one population, though: a vehicle at rest for minutes reads its noise only,
//!   the calibration rotation that follows adds motion and model errors, and the pooled σ
//!   would cut that rotation's tails. So each block of 256 consecutive samples may widen σ to
//!   its own robust deviation (1.4826 × the median absolute deviation from its median), unless
//!   the block's median itself lies outside μ ± kσ (a block taken over by a burst of garbage).
//!   A sample is an outlier when |h_c| lies more than k times its block's σ from μ. The
//!   ellipsoid is refitted on the rest, and the two steps repeat until the kept set no longer
//!   changes. The check costs nothing when the quality pass's extremes lie within μ ± kσ.
//! - **Gross screening** (only when the fit on every sample fails): samples farther from the
//!   centre of the others than [`GROSS_SPREADS`] times their RMS distance are set aside by the
//!   same iterated clipping, and the fit is tried again on the rest. Points of any ellipsoid
//!   shell lie within √3 RMS distances of their mean, so this never touches a shell that is
//!   evenly sampled; what it sets aside is judged again by the residual clipping afterwards.
//!
//! Every pass here walks the samples in order, in blocks of 256 counted from the first sample
//! (the blocks of every other pass), in no_std too.

use crate::block::{self, Block};
use crate::ellipsoid::EllipsoidAccumulator;
use crate::error::Error;
use crate::math;
use crate::metrics::MagnitudeStats;
use crate::model::Calibration;
#[cfg(feature = "alloc")]
use crate::quality::{self, Quality};
use crate::quality::{Assessment, DropOutliers};

/// Expected number of samples of pure Gaussian noise wrongly left out, per log: 0.001.
pub const FALSE_ALARMS: f64 = 1e-3;

/// Half-width of the band of kept |h_c| for `n` samples, in standard deviations: the k with
/// n · P(|Z| > k) = [`FALSE_ALARMS`] for a standard normal Z.
pub fn sigmas(n: usize) -> f64 {
    let p = FALSE_ALARMS / (n.max(1) as f64);
    // P(|Z| > k) = erfc(k / √2) falls monotonically: bisect.
    let (mut lo, mut hi) = (0.0, 40.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if libm::erfc(mid / core::f64::consts::SQRT_2) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Distance from the centre of the others, in RMS distances, beyond which the gross screening
/// sets a sample aside: 5 (an ellipsoid shell's own points lie within √3).
pub const GROSS_SPREADS: f64 = 5.0;

/// Clipping rounds before giving up on convergence (each is one pass over the samples).
const MAX_CLIP_PASSES: usize = 30;
/// Refits of the residual clipping.
const MAX_REFITS: usize = 5;

/// Which samples are outliers under the calibration it was measured with (see the module
/// documentation): those whose |h_c| lies more than `k` times their block's σ from `centre`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rule {
    /// μ, the mean |h_c| of the bulk (sample units).
    pub centre: f64,
    /// σ, the standard deviation of the bulk's |h_c| (sample units); a block may widen it.
    pub sigma: f64,
    /// The band's half-width in deviations, [`sigmas`] of the log's length.
    pub k: f64,
}

impl Rule {
    /// The residuals of `block` under `cal` into `r`; marks its outliers in `out`, returns
    /// how many.
    pub(crate) fn mark(
        &self,
        cal: &Calibration,
        block: &Block,
        r: &mut [f64; block::LEN],
        out: &mut [bool; block::LEN],
    ) -> usize {
        let n = block.len();
        if n == 0 {
            return 0;
        }
        for (i, ri) in r.iter_mut().enumerate().take(n) {
            *ri = math::norm(cal.apply(block.get(i)));
        }
        let mut scratch = [0.0; block::LEN];
        scratch[..n].copy_from_slice(&r[..n]);
        let median = median_of(&mut scratch[..n]);
        for (d, ri) in scratch.iter_mut().zip(r.iter()).take(n) {
            *d = (ri - median).abs();
        }
        let local = 1.482_6 * median_of(&mut scratch[..n]);
        let own = (median - self.centre).abs() <= self.k * self.sigma;
        let sigma = if own { local.max(self.sigma) } else { self.sigma };
        let half = self.k * sigma;
        let mut count = 0;
        for (o, ri) in out.iter_mut().zip(r.iter()).take(n) {
            // Not `<=`: a NaN residual is an outlier too.
            *o = !((ri - self.centre).abs() <= half);
            count += *o as usize;
        }
        count
    }
}

/// The median of `v` (the upper middle value for an even count); reorders `v`.
fn median_of(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// Whether the figures of a quality pass (count, mean, std, extremes of |h_c| over every
/// sample) hold a sample outside μ ± kσ: the cheap test that decides if clipping runs at all.
pub(crate) fn any_outside(count: usize, mean: f64, std: f64, min: f64, max: f64) -> bool {
    let half = sigmas(count) * std;
    // Written so that figures made NaN or infinite by a sample too large to square say "yes".
    !(min >= mean - half && max <= mean + half)
}

/// Calls `f` with every block of 256 consecutive samples (the last may be shorter).
fn for_blocks<I: Iterator<Item = [f64; 3]>>(mut samples: I, mut f: impl FnMut(&Block)) {
    let mut block = Block::new();
    while block.fill(&mut samples) > 0 {
        f(&block);
    }
}

/// The rule under `cal`: μ and σ of the bulk by iterated sigma clipping, then the block rule.
/// Returns it with the number of samples it keeps.
pub(crate) fn clip<I: Iterator<Item = [f64; 3]>>(
    cal: &Calibration,
    total: usize,
    samples: &impl Fn() -> I,
) -> (Rule, usize) {
    let k = sigmas(total);
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut inside = usize::MAX;
    let mut bulk = MagnitudeStats::new().finish(0.0);
    for _ in 0..MAX_CLIP_PASSES {
        let mut stats = MagnitudeStats::new();
        for h in samples() {
            let r = math::norm(cal.apply(h));
            // A magnitude that overflows is no part of the bulk, whatever the band.
            if r.is_finite() && lo <= r && r <= hi {
                stats.push(r);
            }
        }
        let m = stats.finish(0.0);
        if m.count == 0 {
            break;
        }
        bulk = m;
        if m.count == inside {
            break;
        }
        inside = m.count;
        (lo, hi) = (m.mean - k * m.std, m.mean + k * m.std);
    }
    let rule = Rule { centre: bulk.mean, sigma: bulk.std, k };
    let (mut r, mut out) = ([0.0; block::LEN], [false; block::LEN]);
    let mut kept = 0;
    for_blocks(samples(), |b| kept += b.len() - rule.mark(cal, b, &mut r, &mut out));
    (rule, kept)
}

/// Power sums of the samples `rule` keeps under `selector`, repeats of the previous sample
/// skipped when asked. Returns the accumulator and the number of repeats left out.
pub(crate) fn accumulate_kept<I: Iterator<Item = [f64; 3]>>(
    samples: I,
    selector: &Calibration,
    rule: &Rule,
    skip_repeats: bool,
) -> (EllipsoidAccumulator, usize) {
    let mut r = [0.0; block::LEN];
    accumulate_unmarked(samples, skip_repeats, |b, out| {
        rule.mark(selector, b, &mut r, out);
    })
}

/// Power sums of the samples that `mark` leaves unmarked (it marks a block's samples to leave
/// out), repeats skipped when asked (as in the first pass, a repeat is a sample equal to the
/// one before it in the input). Returns the accumulator and the number of repeats left out.
fn accumulate_unmarked<I: Iterator<Item = [f64; 3]>>(
    samples: I,
    skip_repeats: bool,
    mut mark: impl FnMut(&Block, &mut [bool; block::LEN]),
) -> (EllipsoidAccumulator, usize) {
    let mut acc = EllipsoidAccumulator::new();
    let mut kept = Block::new();
    let (mut previous, mut repeats) = (None, 0);
    let mut out = [false; block::LEN];
    for_blocks(samples, |b| {
        mark(b, &mut out);
        for (i, &left_out) in out.iter().enumerate().take(b.len()) {
            let h = b.get(i);
            let repeat = previous == Some(h);
            previous = Some(h);
            if left_out {
                continue;
            }
            if skip_repeats && repeat {
                repeats += 1;
                continue;
            }
            if kept.push(h) {
                // Samples are finite here: the first pass refused any that were not.
                let _ = acc.add_block(&kept);
                kept.truncate(0);
            }
        }
    });
    let _ = acc.add_block(&kept);
    (acc, repeats)
}

/// The samples `rule` keeps under `selector` (all of them without a rule), in order, as an
/// iterator (no allocation; its callers, the median field and the network, need a heap).
#[cfg(feature = "alloc")]
pub fn kept<'a, I: Iterator<Item = [f64; 3]> + 'a>(
    samples: I,
    selector: &'a Calibration,
    rule: Option<&'a Rule>,
) -> impl Iterator<Item = [f64; 3]> + 'a {
    kept_indexed(samples, selector, rule).map(|(_, h)| h)
}

/// [`kept`], each sample with its index in the input.
pub fn kept_indexed<'a, I: Iterator<Item = [f64; 3]> + 'a>(
    samples: I,
    selector: &'a Calibration,
    rule: Option<&'a Rule>,
) -> impl Iterator<Item = (usize, [f64; 3])> + 'a {
    let mut samples = samples;
    let mut block = Block::new();
    let (mut r, mut out) = ([0.0; block::LEN], [false; block::LEN]);
    let (mut next, mut start) = (0, 0);
    core::iter::from_fn(move || {
        loop {
            if next == block.len() {
                start += block.len();
                if block.fill(&mut samples) == 0 {
                    return None;
                }
                if let Some(rule) = rule {
                    rule.mark(selector, &block, &mut r, &mut out);
                }
                next = 0;
            }
            let i = next;
            next += 1;
            if !out[i] {
                return Some((start + i, block.get(i)));
            }
        }
    })
}

/// What an assessment leaves out under `rule` measured with `cal`: the samples the rule marks
/// (nothing without a rule).
pub(crate) fn drop_marked(cal: &Calibration, rule: Option<Rule>) -> impl DropOutliers + '_ {
    move |block: &mut Block, index: usize, a: &mut Assessment| {
        let Some(rule) = rule else { return };
        a.sigmas = rule.k;
        let (mut r, mut out) = ([0.0; block::LEN], [false; block::LEN]);
        rule.mark(cal, block, &mut r, &mut out);
        let mut kept = 0;
        for (i, &outlier) in out.iter().enumerate().take(block.len()) {
            if outlier {
                a.outliers += 1;
                a.first_outlier = a.first_outlier.or(Some(index + i));
            } else {
                (block.x[kept], block.y[kept], block.z[kept]) = (block.x[i], block.y[i], block.z[i]);
                kept += 1;
            }
        }
        block.truncate(kept);
    }
}

/// The outlier rule of `samples` under `cal` (iterated sigma clipping of |h_c|, then the block
/// rule), and the figures of `cal` on the samples it keeps, with the outliers counted and warned
/// about (coverage threshold `min_coverage`, or the fit kind's default). The rule is `None` when
/// it keeps every sample. Three passes over the samples, or more while the clipping settles.
#[cfg(feature = "alloc")]
pub fn assess_without_outliers(
    cal: &Calibration,
    samples: &[[f64; 3]],
    min_coverage: Option<f64>,
) -> (Option<Rule>, Quality) {
    let (rule, kept) = clip(cal, samples.len(), &|| samples.iter().copied());
    let rule = (kept < samples.len()).then_some(rule);
    let a = quality::assess_indexed(cal.matrix, cal.offset, samples, &drop_marked(cal, rule));
    (rule, a.quality(cal.fit, cal.field, min_coverage))
}

/// Residual clipping from a first calibration of `total` samples (with `repeats` left out of
/// its fit). Returns the final calibration (with what `refit` returned beside it), its rule and the
/// repeats left out of its fit, or `None` when the clipping keeps every sample. `refit` turns
/// the power sums of the kept samples into a calibration (fit kind, matrix form and field
/// reference as asked); it is given the rule and the calibration that selected them. Should a
/// refit fail (the kept samples no longer hold an ellipsoid), the last good one stands.
pub(crate) fn reject<I: Iterator<Item = [f64; 3]>, T: Copy>(
    first: (Calibration, T),
    total: usize,
    repeats: usize,
    samples: &impl Fn() -> I,
    skip_repeats: bool,
    refit: impl Fn(&EllipsoidAccumulator, Rule, &Calibration) -> Result<(Calibration, T), Error>,
) -> Option<((Calibration, T), Rule, usize)> {
    let mut cal = first;
    let (mut rule, mut kept) = clip(&cal.0, total, samples);
    if kept >= total {
        return None;
    }
    let mut repeats = repeats;
    for _ in 0..MAX_REFITS {
        let selector = cal.0;
        let (acc, r) = accumulate_kept(samples(), &selector, &rule, skip_repeats);
        let Ok(next) = refit(&acc, rule, &selector) else { break };
        let (next_rule, next_kept) = clip(&next.0, total, samples);
        let settled = next_kept == kept;
        (cal, repeats, rule, kept) = (next, r, next_rule, next_kept);
        if settled {
            break;
        }
    }
    Some((cal, rule, repeats))
}

/// Gross screening: the power sums of the samples within [`GROSS_SPREADS`] RMS distances of
/// the centre of the others (found by iterated clipping from the plain mean); `None` when no
/// sample was set aside.
pub(crate) fn screen_gross<I: Iterator<Item = [f64; 3]>>(
    samples: &impl Fn() -> I,
    skip_repeats: bool,
) -> Option<EllipsoidAccumulator> {
    // Centre and RMS distance of the samples inside the current ball; the first ball holds all.
    let (mut centre, mut radius) = ([0.0; 3], f64::INFINITY);
    let (mut kept, mut total) = (usize::MAX, 0);
    for pass in 0..MAX_CLIP_PASSES {
        // Sums about the first kept sample, so large offsets lose no digits.
        let (mut n, mut origin, mut s, mut s2) = (0usize, [0.0; 3], [0.0; 3], 0.0);
        for h in samples() {
            total += usize::from(pass == 0);
            let d = [h[0] - centre[0], h[1] - centre[1], h[2] - centre[2]];
            // `<` against the first, infinite, radius: a sample whose distance overflows (|x| ~
            // 1e155 and beyond) cannot be measured with the others and is set aside at once.
            if !(math::norm(d) < radius) {
                continue;
            }
            if n == 0 {
                origin = h;
            }
            let y = [h[0] - origin[0], h[1] - origin[1], h[2] - origin[2]];
            n += 1;
            for k in 0..3 {
                s[k] += y[k];
            }
            s2 += y[0] * y[0] + y[1] * y[1] + y[2] * y[2];
        }
        if n == 0 || n == kept {
            break;
        }
        kept = n;
        let nf = n as f64;
        let mean_y = [s[0] / nf, s[1] / nf, s[2] / nf];
        let rms =
            math::sqrt((s2 / nf - (mean_y[0] * mean_y[0] + mean_y[1] * mean_y[1] + mean_y[2] * mean_y[2])).max(0.0));
        centre = [origin[0] + mean_y[0], origin[1] + mean_y[1], origin[2] + mean_y[2]];
        radius = GROSS_SPREADS * rms;
    }
    if kept >= total {
        return None;
    }
    let far = |h: [f64; 3]| !(math::norm([h[0] - centre[0], h[1] - centre[1], h[2] - centre[2]]) <= radius);
    let (acc, _) = accumulate_unmarked(samples(), skip_repeats, |b, out| {
        for (i, o) in out.iter_mut().enumerate().take(b.len()) {
            *o = far(b.get(i));
        }
    });
    Some(acc)
}
