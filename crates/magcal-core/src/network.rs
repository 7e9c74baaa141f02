//! The paper's "AI" calibration: a 3 → 3 → 3 → 3 network with linear activations and biases,
//! trained by mini-batch gradient descent with dropout.
//!
//! With linear activations the trained network is an affine map, y = M_net x + b_net (the
//! paper's eq. 5), so it becomes an ordinary [`Calibration`] with M = M_net and
//! b = −M_net⁻¹ b_net: apply, JSON, Python and firmware need nothing new.
//!
//! # What the network is trained on ([`Targets`])
//! - [`Targets::Paper`]: the paper's eq. 3, each raw sample's closest point on the sphere of
//!   radius B (the median of the raw norms) centred at the origin. Each target keeps its raw
//!   sample's direction error, so no linear map can do much better than the raw data's shape
//!   allows; kept by name for faithfulness.
//! - [`Targets::Reprojected`]: start as `Paper`, then re-project the network's own outputs onto
//!   the sphere and retrain, round after round. Converges to the geometric optimum, slowly.
//! - [`Targets::Magnitude`] (the default): no per-sample targets; the loss is the scalar
//!   calibration objective itself, mean (|y| − B)², starting from a sphere fit. It reaches the
//!   geometric fit's spread because it minimises exactly the figure the survey needs.
//!
//! # Dropout, as implemented
//! The paper says "dropout on two neurons every 30 epochs". Our reading: on every epoch whose
//! number (from 1) is a multiple of `dropout_period` (30), `dropout_count` of the six hidden
//! neurons, drawn at random, output zero for that whole epoch; the kept neurons of a layer are
//! scaled by 3 / (neurons kept in that layer), so the expected activation is unchanged
//! (inverted dropout). Validation, early stopping and the final map use the whole network.
//!
//! The paper's setting is `dropout_count = 2`; the default is 0. A 12-parameter linear map
//! fitted to thousands of samples has nothing to regularise, and each dropout epoch kicks the
//! weights along the directions the data constrain least: measured on the simulated fluxgate at
//! 26 % coverage (σ = 0.3 nT; tests/network.rs), 2 per 30 epochs leaves a std of |h_c| of 1.05 nT
//! and a full-sphere PTP of 149 nT where no dropout reaches 0.305 nT and 0.26 nT (the geometric
//! fit: 0.305 nT, 0.77 nT).
//!
//! # Numerics
//! Inputs are normalised (mean removed, divided by the RMS spread), outputs by B (and, for
//! targets, their own mean and spread); the normalisation is folded back into M and b. The step
//! size decays geometrically from `learning_rate` to `learning_rate × final_rate_ratio` over the
//! run: a fluxgate's optimum is sharp to ~1e-7 of the field, which a constant step cannot reach.
//! Training is deterministic: the same samples, options and seed give the same bits.

use alloc::vec::Vec;

use nalgebra::Matrix3;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};

use crate::choice::{FieldReference, FitKind, Method, Tolerance};
use crate::ellipsoid::EllipsoidAccumulator;
use crate::error::Error;
use crate::fit::{self, Options};
use crate::math;
use crate::metrics::median_norm;
use crate::model::Calibration;
use crate::outliers;
use crate::outliers::Rule;
use crate::refine::Refinement;

/// What the network learns to produce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Targets {
    /// The paper's eq. 3: each sample's closest point on the origin-centred sphere.
    Paper,
    /// Paper targets, then the network's own outputs re-projected onto the sphere, each round.
    Reprojected,
    /// The loss mean (|y| − B)², from a sphere-fit start. The default.
    #[default]
    Magnitude,
}

crate::choice::choice!(Targets, "targets", { Magnitude => "magnitude", Paper => "paper", Reprojected => "reprojected" });

/// The gradient step rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Optimizer {
    /// Adam (β₁ = 0.9, β₂ = 0.999, ε = 1e-12 in normalised units). The default.
    #[default]
    Adam,
    /// Plain stochastic gradient descent with momentum 0.9.
    Sgd,
}

crate::choice::choice!(Optimizer, "optimizer", { Adam => "adam", Sgd => "sgd" });

/// Settings of the network calibration, each with its default.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkOptions {
    /// What the network is trained on [`Targets::Magnitude`].
    pub targets: Targets,
    /// Step rule [`Optimizer::Adam`].
    pub optimizer: Optimizer,
    /// Epochs (passes over the training split) per round (default: 300).
    pub epochs: usize,
    /// Gradient steps per round at least (default: 3000): small logs get more epochs, since the
    /// optimiser needs steps, not passes.
    pub min_steps: usize,
    /// Samples per gradient step (default: 1024).
    pub batch_size: usize,
    /// Initial step size in normalised units [`None`: for Adam 1e-3 from the magnitude mode's
    /// sphere-fit start and 1e-2 from the random start of the other modes; for SGD 0.05, near
    /// the stable limit of momentum 0.9 on these normalised losses].
    pub learning_rate: Option<f64>,
    /// The step size at the end of a round, as a fraction of the initial one (default: 1e-3).
    pub final_rate_ratio: f64,
    /// Hidden neurons dropped on dropout epochs (default: 0 = no dropout; the paper: 2).
    pub dropout_count: usize,
    /// Dropout on every epoch that is a multiple of this (default: 30).
    pub dropout_period: usize,
    /// Fraction of the samples held out for validation and early stopping (default: 0.1).
    pub validation: f64,
    /// Stop a round after this many epochs without a better validation loss (default: 100); 0 = never.
    pub patience: usize,
    /// Re-projection rounds of [`Targets::Reprojected`] (default: 20).
    pub rounds: usize,
    /// Reference field B [`FieldReference::MeanRadius`]: for `Magnitude` the geometric-mean
    /// radius of the full ellipsoid fit, as the geometric method uses (the starting sphere's
    /// radius when that fit fails); for `Paper` and `Reprojected` the median of the raw norms
    /// (the paper's choice). `Value(B)` overrides both; `Median` forces the median.
    pub field: FieldReference,
    /// Moving-average window in samples applied before training; 0 or 1 = off (default: 0).
    pub window: usize,
    /// Seed of the split, the initial weights, the batch order and the dropout (default: 0).
    pub seed: u64,
    /// Train on the samples the geometric method keeps, leaving out the outliers it finds
    /// (`crate::outliers`), and measure the figures without them (default: true).
    pub reject_outliers: bool,
    /// Leave out of training a sample bit-identical to the one before it, as the geometric fit
    /// does (default: true). The figures still count every sample.
    pub skip_repeats: bool,
    /// Coverage (0..=1) below which the low-coverage warning is raised [`None`: the full fit's
    /// default, 0.5, as for the geometric method].
    pub min_coverage: Option<f64>,
    /// The predicted RMS error over the whole sphere above which the calibration is warned
    /// about (and refused by the front ends unless forced), as for the geometric method
    /// (default: 2 % of B, against the prediction's upper bound). The prediction treats the network's affine map as the ellipsoid
    /// fit it is equivalent to ([`crate::uncertainty`]).
    pub tolerance: Tolerance,
}

impl Default for NetworkOptions {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl NetworkOptions {
    /// The defaults, as a constant (the front ends show them in their help).
    pub const DEFAULT: Self = Self {
        targets: Targets::Magnitude,
        optimizer: Optimizer::Adam,
        epochs: 300,
        min_steps: 3000,
        batch_size: 1024,
        learning_rate: None,
        final_rate_ratio: 1e-3,
        dropout_count: 0,
        dropout_period: 30,
        validation: 0.1,
        patience: 100,
        rounds: 20,
        field: FieldReference::MeanRadius,
        window: 0,
        seed: 0,
        reject_outliers: true,
        skip_repeats: true,
        min_coverage: None,
        tolerance: Tolerance::DEFAULT,
    };

    /// Checks every setting; [`calibrate`] calls it first.
    pub fn validate(&self) -> Result<(), Error> {
        let ok = |c: bool, name, expected| if c { Ok(()) } else { Err(Error::InvalidOption { name, expected }) };
        ok(self.epochs >= 1, "epochs", "at least 1")?;
        ok(self.batch_size >= 1, "batch_size", "at least 1")?;
        ok(self.learning_rate.is_none_or(|r| r.is_finite() && r > 0.0), "learning_rate", "a step size > 0")?;
        ok(
            self.final_rate_ratio.is_finite() && self.final_rate_ratio > 0.0 && self.final_rate_ratio <= 1.0,
            "final_rate_ratio",
            "a fraction in (0, 1]",
        )?;
        ok(self.dropout_count <= 4, "dropout_count", "at most 4 of the 6 hidden neurons")?;
        ok(self.dropout_count == 0 || self.dropout_period >= 1, "dropout_period", "at least 1 epoch")?;
        ok((0.0..0.9).contains(&self.validation), "validation", "a fraction in [0, 0.9)")?;
        ok(self.rounds >= 1, "rounds", "at least 1")?;
        fit::validate_field(self.field)?;
        fit::validate_min_coverage(self.min_coverage)?;
        fit::validate_tolerance(self.tolerance)?;
        fit::validate_window(self.window)
    }
}

/// Progress of training, reported once per epoch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Round (from 1; always 1 but for `Reprojected`).
    pub round: usize,
    /// Rounds in all.
    pub rounds: usize,
    /// Epoch within the round (from 1).
    pub epoch: usize,
    /// Epochs of this round (`epochs`, or more to make `min_steps`).
    pub epochs: usize,
    /// Mean training loss of the epoch (normalised units).
    pub loss: f64,
    /// Validation loss after the epoch (normalised units); without a split, the epoch's mean
    /// training loss.
    pub validation_loss: f64,
}

/// The three layers' weights (row-major 3×3) and biases, flattened: layer l holds
/// `[12 l .. 12 l + 9]` weights and `[12 l + 9 .. 12 l + 12]` biases.
type Params = [f64; 36];

#[inline]
fn layer(p: &Params, l: usize, x: [f64; 3]) -> [f64; 3] {
    let w = &p[12 * l..12 * l + 12];
    [
        w[0] * x[0] + w[1] * x[1] + w[2] * x[2] + w[9],
        w[3] * x[0] + w[4] * x[1] + w[5] * x[2] + w[10],
        w[6] * x[0] + w[7] * x[1] + w[8] * x[2] + w[11],
    ]
}

/// The whole network as an affine map A x + c.
fn affine(p: &Params) -> (Matrix3<f64>, [f64; 3]) {
    let w = |l: usize| Matrix3::from_fn(|i, j| p[12 * l + 3 * i + j]);
    let a = w(2) * w(1) * w(0);
    let c = layer(p, 2, layer(p, 1, [p[9], p[10], p[11]]));
    (a, c)
}

/// Training data in normalised units.
struct Problem {
    x: Vec<[f64; 3]>,
    /// Per-sample targets (normalised), or empty for the magnitude loss.
    t: Vec<[f64; 3]>,
}

impl Problem {
    /// Loss of one output and its gradient with respect to the output.
    #[inline]
    fn loss(&self, i: usize, y: [f64; 3]) -> (f64, [f64; 3]) {
        if self.t.is_empty() {
            let r = math::norm(y);
            let e = r - 1.0;
            let k = if r > 0.0 { 2.0 * e / r } else { 0.0 };
            (e * e, [k * y[0], k * y[1], k * y[2]])
        } else {
            let t = self.t[i];
            let d = [y[0] - t[0], y[1] - t[1], y[2] - t[2]];
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2], [2.0 * d[0], 2.0 * d[1], 2.0 * d[2]])
        }
    }

    fn mean_loss(&self, p: &Params, idx: &[usize]) -> f64 {
        if idx.is_empty() {
            return f64::NAN;
        }
        let s: f64 = idx.iter().map(|&i| self.loss(i, layer(p, 2, layer(p, 1, layer(p, 0, self.x[i])))).0).sum();
        s / idx.len() as f64
    }
}

/// Samples computed side by side (vector code), each lane with sums of its own.
const TILE: usize = 16;

/// One lane per sample of a tile: three values each.
type Lanes3 = [[f64; TILE]; 3];

/// A 3 × 4 matrix acting on x̃ = (x, 1): an affine map as one matrix.
type Affine34 = [[f64; 4]; 3];

/// The network with its hidden-layer masks as affine maps of its input: the hidden layers
/// h1 = P1 x̃ and h2 = P2 x̃, and the output y = Y x̃. A network of linear layers is one affine
/// map, so its gradient needs of each sample only the output's gradient g and x̃.
struct Unrolled {
    p1: Affine34,
    p2: Affine34,
    y: Affine34,
}

impl Unrolled {
    fn new(p: &Params, m1: [f64; 3], m2: [f64; 3]) -> Self {
        // Layer l after a map `input` of x̃ (a mask on its outputs): W_l input + b_l e₄ᵀ.
        let after = |l: usize, input: &Affine34, mask: [f64; 3]| -> Affine34 {
            let w = &p[12 * l..12 * l + 12];
            core::array::from_fn(|r| {
                core::array::from_fn(|c| {
                    let bias = if c == 3 { w[9 + r] } else { 0.0 };
                    mask[r] * (w[3 * r] * input[0][c] + w[3 * r + 1] * input[1][c] + w[3 * r + 2] * input[2][c] + bias)
                })
            })
        };
        let identity: Affine34 = core::array::from_fn(|r| core::array::from_fn(|c| f64::from(u8::from(r == c))));
        let p1 = after(0, &identity, m1);
        let p2 = after(1, &p1, m2);
        let y = after(2, &p2, [1.0; 3]);
        Self { p1, p2, y }
    }
}

/// One gradient of the mean loss over `batch`, with the hidden-layer masks. Per sample only
/// the output y = Y x̃, the loss and its gradient g go lane by lane; G = Σ g x̃ᵀ is summed, and
/// every layer's gradient follows from G by the chain rule through the unrolled maps:
/// ∂/∂[W₃|b₃] = G P2ᵀ, g₂ = M2 W₃ᵀ g so ∂/∂[W₂|b₂] = (M2 W₃ᵀ G) P1ᵀ, and ∂/∂[W₁|b₁] =
/// M1 W₂ᵀ M2 W₃ᵀ G. The sums go in lanes of [`TILE`], added in lane order at the end: the same
/// bits whichever vector unit runs it.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512vl", "x86_64+avx2"))]
fn gradient(p: &Params, prob: &Problem, batch: &[usize], m1: [f64; 3], m2: [f64; 3], g: &mut Params) -> f64 {
    let net = Unrolled::new(p, m1, m2);
    let (mut sums, mut losses) = ([[[0.0; TILE]; 4]; 3], [0.0; TILE]);
    for tile in batch.chunks(TILE) {
        tile_sums(&net.y, prob, tile, &mut sums, &mut losses);
    }
    let lane_sum = |v: &[f64; TILE]| v.iter().fold(0.0, |a, &b| a + b);
    let total = lane_sum(&losses);
    let g3: Affine34 = core::array::from_fn(|r| core::array::from_fn(|c| lane_sum(&sums[r][c])));
    // Back through a layer: Mᵀ-masked Wᵀ G, the gradient of the layer's input in x̃ terms.
    let back = |l: usize, upper: &Affine34, mask: [f64; 3]| -> Affine34 {
        let w = &p[12 * l..12 * l + 9];
        core::array::from_fn(|r| {
            core::array::from_fn(|c| mask[r] * (w[r] * upper[0][c] + w[3 + r] * upper[1][c] + w[6 + r] * upper[2][c]))
        })
    };
    let g2 = back(2, &g3, m2);
    let g1 = back(1, &g2, m1);
    let inv = 1.0 / batch.len() as f64;
    // Layer l's weights and biases from the gradient `upper` of its output and the map `input`
    // of its input (x̃ itself for the first layer).
    let mut set = |l: usize, upper: &Affine34, input: Option<&Affine34>| {
        for r in 0..3 {
            for c in 0..3 {
                let term = match input {
                    Some(m) => (0..4).fold(0.0, |a, k| a + upper[r][k] * m[c][k]),
                    None => upper[r][c],
                };
                g[12 * l + 3 * r + c] = term * inv;
            }
            g[12 * l + 9 + r] = upper[r][3] * inv;
        }
    };
    set(2, &g3, Some(&net.p2));
    set(1, &g2, Some(&net.p1));
    set(0, &g1, None);
    total * inv
}

/// Adds a tile's samples (up to [`TILE`] of `prob`'s by index) to the lanes' sums: the loss,
/// and g x̃ᵀ with g its gradient at the output y = `y` x̃. Lanes past the tile repeat its first
/// sample, with weight 0. Plain loops over the lanes, which the compiler makes vector code.
#[inline(always)]
fn tile_sums(y: &Affine34, prob: &Problem, tile: &[usize], sums: &mut [[[f64; TILE]; 4]; 3], losses: &mut [f64; TILE]) {
    let mut index = [tile[0]; TILE];
    index[..tile.len()].copy_from_slice(tile);
    let weight: [f64; TILE] = core::array::from_fn(|t| f64::from(u8::from(t < tile.len())));
    let mut x: Lanes3 = [[0.0; TILE]; 3];
    for t in 0..TILE {
        let s = prob.x[index[t]];
        for a in 0..3 {
            x[a][t] = s[a];
        }
    }
    let mut out: Lanes3 = [[0.0; TILE]; 3];
    for r in 0..3 {
        for t in 0..TILE {
            out[r][t] = y[r][0] * x[0][t] + y[r][1] * x[1][t] + y[r][2] * x[2][t] + y[r][3];
        }
    }
    let mut gy: Lanes3 = [[0.0; TILE]; 3];
    for t in 0..TILE {
        let (loss, g) = prob.loss(index[t], [out[0][t], out[1][t], out[2][t]]);
        losses[t] += loss * weight[t];
        for a in 0..3 {
            gy[a][t] = g[a] * weight[t];
        }
    }
    for r in 0..3 {
        for c in 0..3 {
            for t in 0..TILE {
                sums[r][c][t] += gy[r][t] * x[c][t];
            }
        }
        for t in 0..TILE {
            sums[r][3][t] += gy[r][t];
        }
    }
}

/// The optimiser's state.
struct Stepper {
    kind: Optimizer,
    m: Params,
    v: Params,
    t: i32,
}

impl Stepper {
    fn new(kind: Optimizer) -> Self {
        Self { kind, m: [0.0; 36], v: [0.0; 36], t: 0 }
    }

    fn step(&mut self, p: &mut Params, g: &Params, rate: f64) {
        self.t += 1;
        match self.kind {
            Optimizer::Adam => {
                let (b1, b2) = (0.9, 0.999);
                let (c1, c2) = (1.0 - libm::pow(b1, self.t as f64), 1.0 - libm::pow(b2, self.t as f64));
                for k in 0..36 {
                    self.m[k] = b1 * self.m[k] + (1.0 - b1) * g[k];
                    self.v[k] = b2 * self.v[k] + (1.0 - b2) * g[k] * g[k];
                    p[k] -= rate * (self.m[k] / c1) / (math::sqrt(self.v[k] / c2) + 1e-12);
                }
            }
            Optimizer::Sgd => {
                for k in 0..36 {
                    self.m[k] = 0.9 * self.m[k] + g[k];
                    p[k] -= rate * self.m[k];
                }
            }
        }
    }
}

/// Trains one round; returns the parameters with the best validation loss.
#[allow(clippy::too_many_arguments)]
fn train_round(
    mut p: Params,
    prob: &Problem,
    train: &mut [usize],
    valid: &[usize],
    o: &NetworkOptions,
    rng: &mut StdRng,
    round: usize,
    progress: &mut dyn FnMut(Progress),
) -> Params {
    // Adam's steps are about the rate itself: small from a warm start (the sphere fit), larger
    // from a random one. SGD's are the rate times the gradient, which is small here.
    let rate0 = o.learning_rate.unwrap_or(match (o.optimizer, o.targets) {
        (Optimizer::Adam, Targets::Magnitude) => 1e-3,
        (Optimizer::Adam, _) => 1e-2,
        (Optimizer::Sgd, _) => 0.05,
    });
    let steps_per_epoch = train.len().div_ceil(o.batch_size).max(1);
    let epochs = o.epochs.max(o.min_steps.div_ceil(steps_per_epoch));
    let total = (epochs * steps_per_epoch) as f64;
    let decay = libm::pow(o.final_rate_ratio, 1.0 / total.max(1.0));
    let mut rate = rate0;
    let mut stepper = Stepper::new(o.optimizer);
    let mut g = [0.0; 36];
    let judge = if valid.is_empty() { &*train } else { valid };
    let mut best = (prob.mean_loss(&p, judge), p);
    let mut stale = 0;
    for epoch in 1..=epochs {
        let (m1, m2) = if o.dropout_count > 0 && epoch % o.dropout_period == 0 {
            dropout_masks(o.dropout_count, rng)
        } else {
            ([1.0; 3], [1.0; 3])
        };
        train.shuffle(rng);
        let mut sum = 0.0;
        for batch in train.chunks(o.batch_size) {
            sum += gradient(&p, prob, batch, m1, m2, &mut g) * batch.len() as f64;
            stepper.step(&mut p, &g, rate);
            rate *= decay;
        }
        let loss = sum / train.len() as f64;
        // Without a split the epoch's own training loss judges (no second pass over the data).
        let validation_loss = if valid.is_empty() { loss } else { prob.mean_loss(&p, valid) };
        progress(Progress {
            round,
            rounds: if o.targets == Targets::Reprojected { o.rounds } else { 1 },
            epoch,
            epochs,
            loss,
            validation_loss,
        });
        if validation_loss < best.0 {
            best = (validation_loss, p);
            stale = 0;
        } else {
            stale += 1;
            if o.patience > 0 && stale >= o.patience {
                break;
            }
        }
    }
    best.1
}

/// Masks of the two hidden layers with `count` of the six neurons dropped, kept ones rescaled.
fn dropout_masks(count: usize, rng: &mut StdRng) -> ([f64; 3], [f64; 3]) {
    let mut order = [0usize, 1, 2, 3, 4, 5];
    order.shuffle(rng);
    let mut keep = [1.0; 6];
    for &k in &order[..count] {
        keep[k] = 0.0;
    }
    let scale = |m: &[f64]| {
        let kept = m.iter().sum::<f64>();
        let s = if kept > 0.0 { 3.0 / kept } else { 0.0 };
        [m[0] * s, m[1] * s, m[2] * s]
    };
    (scale(&keep[..3]), scale(&keep[3..]))
}

/// Calibrates raw samples with the linear network.
///
/// `progress` is called once per epoch (a no-op closure is fine). The result's quality figures
/// are measured over every sample, as for the geometric method.
pub fn calibrate(
    samples: &[[f64; 3]],
    options: &NetworkOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<Calibration, Error> {
    options.validate()?;
    if let Some(i) = samples.iter().position(|x| !math::is_finite3(*x)) {
        return Err(Error::NonFinite { index: i });
    }
    let smoothed;
    let samples = if options.window > 1 {
        smoothed = crate::filter::smooth(samples, options.window)?;
        &smoothed[..]
    } else {
        samples
    };
    let all = samples;
    let (training, rule) = training_samples(all, options);
    let samples = &training[..];
    // The network has 36 weights but its map only 12 unknowns; a general ellipsoid needs 9.
    let need = FitKind::Full.unknowns();
    if samples.len() < need + 1 {
        return Err(Error::TooFewSamples { got: samples.len(), need: need + 1, fit: FitKind::Full });
    }
    // The sphere fit gives the start of the magnitude loss, B by default, and the geometry checks.
    let mut acc = EllipsoidAccumulator::new();
    acc.extend(samples)?;
    let sphere = acc.fit(FitKind::Offset)?;
    let sphere_radius = 1.0 / math::sqrt(sphere.shape[0][0]);
    let field = match (options.field, options.targets) {
        (FieldReference::Value(b), _) => b,
        (FieldReference::MeanRadius, Targets::Magnitude) => {
            acc.fit(FitKind::Full).map_or(sphere_radius, |e| e.mean_radius())
        }
        _ => median_norm(samples.iter().copied()),
    };

    let n = samples.len();
    let (mean, spread) = centre_and_spread(samples);
    let x: Vec<[f64; 3]> = samples.iter().map(|s| core::array::from_fn(|k| (s[k] - mean[k]) / spread)).collect();

    let mut rng = StdRng::seed_from_u64(options.seed);
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rng);
    let held = ((n as f64 * options.validation) as usize).min(n - need);
    let (valid, train) = order.split_at(held);
    let (valid, mut train) = (valid.to_vec(), train.to_vec());

    // Output units: y_phys = B ỹ (+ target mean for per-sample targets).
    let (mut p, mut out_mean, mut out_scale) = match options.targets {
        Targets::Magnitude => {
            (sphere_start(spread / sphere_radius, mean, sphere.center, sphere_radius), [0.0; 3], field)
        }
        _ => (random_params(&mut rng), [0.0; 3], 1.0),
    };
    let mut prob = Problem { x, t: Vec::new() };
    let rounds = if options.targets == Targets::Reprojected { options.rounds } else { 1 };
    for round in 1..=rounds {
        if options.targets != Targets::Magnitude {
            // Targets on the origin-centred sphere of radius B: the raw samples' directions in
            // round 1, the network's own outputs' directions after.
            let directions: Vec<[f64; 3]> = if round == 1 {
                samples.to_vec()
            } else {
                let (a, c) = affine(&p);
                prob.x
                    .iter()
                    .map(|&xn| {
                        core::array::from_fn(|k| {
                            out_mean[k] + out_scale * ((a * nalgebra::Vector3::from(xn))[k] + c[k])
                        })
                    })
                    .collect()
            };
            let (t, tm, ts) = sphere_targets(&directions, field);
            if round > 1 {
                // Keep the map while the output normalisation changes: ỹ' = (s ỹ + μ − μ') / s'.
                rescale_output(&mut p, out_scale, out_mean, ts, tm);
            }
            prob.t = t;
            out_mean = tm;
            out_scale = ts;
        }
        p = train_round(p, &prob, &mut train, &valid, options, &mut rng, round, progress);
    }

    // Fold the normalisations back: y = out_scale (A (x − mean)/spread + c) + out_mean.
    let (a, c) = affine(&p);
    let m_net = a * (out_scale / spread);
    let b_net: [f64; 3] =
        core::array::from_fn(|k| out_scale * c[k] + out_mean[k] - (m_net * nalgebra::Vector3::from(mean))[k]);
    let inv = m_net.try_inverse().ok_or(Error::SolverFailed { step: "inverting the trained network's matrix" })?;
    let offset = core::array::from_fn(|k| -(inv * nalgebra::Vector3::from(b_net))[k]);
    let matrix = core::array::from_fn(|i| core::array::from_fn(|j| m_net[(i, j)]));
    let cal = Calibration { method: Method::Network, ..Calibration::new(matrix, offset, field) };
    measured(cal, all, rule, options)
}

/// The samples the network trains on, and the geometric calibration and outlier rule that chose
/// them. Outliers: the geometric method finds them (when it can calibrate at all); the network
/// is trained on the rest, and its figures are measured without them. Repeats of the sample
/// before are left out of training, as out of the geometric fit.
fn training_samples(all: &[[f64; 3]], options: &NetworkOptions) -> (Vec<[f64; 3]>, Option<Screen>) {
    let pre_pass = Options {
        fit: FitKind::Full.into(),
        skip_repeats: options.skip_repeats,
        refine: Refinement::Off,
        ..Options::default()
    };
    let rule = match options.reject_outliers {
        true => {
            fit::calibrate_with_outliers(all, &pre_pass).ok().and_then(|(geometric, rule)| Some((geometric, rule?)))
        }
        false => None,
    };
    let repeat = |i: usize, h: [f64; 3]| options.skip_repeats && i > 0 && all[i - 1] == h;
    let training = match &rule {
        Some((geometric, rule)) => outliers::kept_indexed(all.iter().copied(), geometric, Some(rule))
            .filter(|&(i, h)| !repeat(i, h))
            .map(|(_, h)| h)
            .collect(),
        None => all.iter().enumerate().filter(|&(i, &h)| !repeat(i, h)).map(|(_, &h)| h).collect(),
    };
    (training, rule)
}

/// The geometric calibration that screened the samples, and the outlier rule it settled on.
type Screen = (Calibration, Rule);

/// The targets on the origin-centred sphere of radius `field` along `directions`, normalised
/// (less their mean, over their spread), with that mean and spread.
fn sphere_targets(directions: &[[f64; 3]], field: f64) -> (Vec<[f64; 3]>, [f64; 3], f64) {
    let t: Vec<[f64; 3]> = directions
        .iter()
        .map(|d| {
            let r = math::norm(*d);
            d.map(|v| field * v / r)
        })
        .collect();
    let (tm, ts) = centre_and_spread(&t);
    (t.iter().map(|v| core::array::from_fn(|k| (v[k] - tm[k]) / ts)).collect(), tm, ts)
}

/// The weights that start the magnitude loss as the sphere fit (centre `centre`, radius
/// `radius`): ỹ = y / B with y = (B / r)(x − c), i.e. ỹ = (s / r) x̃ + (mean − c) / r, `scale` = s / r.
fn sphere_start(scale: f64, mean: [f64; 3], centre: [f64; 3], radius: f64) -> Params {
    let mut p = identity_params();
    for i in 0..3 {
        p[24 + 4 * i] = scale;
        p[33 + i] = (mean[i] - centre[i]) / radius;
    }
    p
}

/// The mean of `v` and its RMS distance from it.
fn centre_and_spread(v: &[[f64; 3]]) -> ([f64; 3], f64) {
    let n = v.len() as f64;
    let mean: [f64; 3] = core::array::from_fn(|k| v.iter().map(|x| x[k]).sum::<f64>() / n);
    let spread =
        math::sqrt(v.iter().map(|x| (0..3).map(|k| (x[k] - mean[k]) * (x[k] - mean[k])).sum::<f64>()).sum::<f64>() / n);
    (mean, spread)
}

/// The trained calibration with its figures and prediction over every sample, `all` (the
/// outliers that `rule` found left out, found again in this calibration's |h_c|).
fn measured(
    mut cal: Calibration,
    all: &[[f64; 3]],
    rule: Option<Screen>,
    options: &NetworkOptions,
) -> Result<Calibration, Error> {
    let (rule, mut quality) = match rule {
        // The outliers again, in this calibration's |h_c|.
        Some(_) => outliers::assess_without_outliers(&cal, all, options.min_coverage),
        None => (None, cal.assess_samples(all, options.min_coverage)),
    };
    // As for the geometric method: magnitudes spread as much as a solid ball's explain nothing.
    if !(quality.after.cv() < fit::SOLID_BALL_CV) {
        return Err(Error::NotAShell { coverage: quality.coverage, spread: quality.after.cv() });
    }
    quality.uncertainty = cal
        .uncertainty(options.field, quality.coverage, || {
            outliers::kept_indexed(all.iter().copied(), &cal, rule.as_ref())
        })
        .ok();
    // That prediction is the statistical error of the ellipsoid the network is equivalent to; a
    // network that stopped short of it, or diverged, spreads |h_c| more than the full ellipsoid
    // fit of the same samples does, and that excess is a lack of fit the prediction must carry.
    if let Some(u) = quality.uncertainty.as_mut() {
        let full = Options { fit: FitKind::Full.into(), field: options.field, ..Options::default() };
        if let Ok(reference) = fit::calibrate(all, &full)
            && let Some(q) = reference.quality
        {
            let excess = quality.after.std * quality.after.std - q.after.std * q.after.std;
            fit::add_lack_of_fit(u, math::sqrt(excess.max(0.0)), 0.0);
        }
    }
    fit::warn_of_predicted_error(&mut quality, options.tolerance.of(cal.field));
    cal.quality = Some(quality);
    Ok(cal)
}

fn identity_params() -> Params {
    let mut p = [0.0; 36];
    for l in 0..3 {
        for i in 0..3 {
            p[12 * l + 4 * i] = 1.0;
        }
    }
    p
}

/// Glorot-uniform weights (limit 1 for 3 → 3), zero biases.
fn random_params(rng: &mut StdRng) -> Params {
    let mut p = [0.0; 36];
    for l in 0..3 {
        for k in 0..9 {
            p[12 * l + k] = rng.random::<f64>() * 2.0 - 1.0;
        }
    }
    p
}

/// Changes the last layer so that the physical output is unchanged when the output
/// normalisation goes from (scale s, mean μ) to (s', μ').
fn rescale_output(p: &mut Params, s: f64, mu: [f64; 3], s2: f64, mu2: [f64; 3]) {
    let k = s / s2;
    for i in 0..9 {
        p[24 + i] *= k;
    }
    for i in 0..3 {
        p[33 + i] = p[33 + i] * k + (mu[i] - mu2[i]) / s2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The gradient by backpropagation through the three layers, one sample at a time.
    fn backpropagated(p: &Params, prob: &Problem, batch: &[usize], m1: [f64; 3], m2: [f64; 3]) -> (Params, f64) {
        let (mut g, mut total) = ([0.0; 36], 0.0);
        let mask = |v: [f64; 3], m: [f64; 3]| [v[0] * m[0], v[1] * m[1], v[2] * m[2]];
        for &i in batch {
            let x = prob.x[i];
            let h1 = mask(layer(p, 0, x), m1);
            let h2 = mask(layer(p, 1, h1), m2);
            let (loss, gy) = prob.loss(i, layer(p, 2, h2));
            total += loss;
            let mut gout = gy;
            for (l, input, m) in [(2, h2, Some(m2)), (1, h1, Some(m1)), (0, x, None)] {
                for r in 0..3 {
                    for c in 0..3 {
                        g[12 * l + 3 * r + c] += gout[r] * input[c];
                    }
                    g[12 * l + 9 + r] += gout[r];
                }
                if let Some(m) = m {
                    let w = |r: usize, c: usize| p[12 * l + 3 * r + c];
                    gout = mask(core::array::from_fn(|c| (0..3).map(|r| w(r, c) * gout[r]).sum()), m);
                }
            }
        }
        let n = batch.len() as f64;
        (g.map(|v| v / n), total / n)
    }

    #[test]
    fn the_unrolled_gradient_is_backpropagation_s() {
        let mut rng = StdRng::seed_from_u64(7);
        let x: Vec<[f64; 3]> = (0..203).map(|_| core::array::from_fn(|_| rng.random::<f64>() * 2.0 - 1.0)).collect();
        let t: Vec<[f64; 3]> = x.iter().map(|v| v.map(|c| 0.9 * c + 0.05)).collect();
        let batch: Vec<usize> = (0..203).rev().collect();
        let p = random_params(&mut rng);
        let p = core::array::from_fn(|k| p[k] + if k % 12 >= 9 { 0.1 * k as f64 / 36.0 } else { 0.0 });
        for targets in [t, Vec::new()] {
            let prob = Problem { x: x.clone(), t: targets };
            for (m1, m2) in [([1.0; 3], [1.0; 3]), ([1.5, 0.0, 1.5], [0.0, 3.0, 0.0])] {
                let mut g = [0.0; 36];
                let loss = gradient(&p, &prob, &batch, m1, m2, &mut g);
                let (want, want_loss) = backpropagated(&p, &prob, &batch, m1, m2);
                let scale = want.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                for k in 0..36 {
                    assert!((g[k] - want[k]).abs() <= 1e-13 * scale, "term {k}: {} against {}", g[k], want[k]);
                }
                assert!((loss - want_loss).abs() <= 1e-14 * want_loss, "{loss} against {want_loss}");
            }
        }
    }
}
