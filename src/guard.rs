//! The out-of-domain guard: does a frame look like what the model was trained on?
//!
//! Per image, the per-channel (or channel-group) mean and standard deviation of three internal
//! tensors — the first conv's output, the bottleneck (input of the first transposed conv) and the
//! last decoder block (input of the final 1x1 conv) — make a feature vector; its Mahalanobis distance to a Gaussian fitted on
//! training frames is the domain score. A frame scoring above the threshold (set by `safeuav
//! calibrate` so that 1 % of validation frames are refused) is out of the model's domain: the
//! engine says so and the landing layer offers no site on it. Beside the distance, a guard can
//! carry a learnt outlier head over the same features ([`outlier`]), fitted by `calibrate
//! --outliers` against pictures that are not aerial views: a frame either refuses is out.
//!
//! Why these features: measured on synth test frames against pictures that are not aerial views
//! (`tools/guard/measure.py`, `docs/GUARD.md`), output scores (max softmax, entropy, energy) do not
//! separate them (AUROC 0.46-0.56: the net is as sure of a checkerboard as of a lawn), while the
//! pooled activations do (0.99). The first conv's tap was added when a model trained on world v2
//! (noise, haze and unrealistic-colour augmentation) let uniform noise and a flat grey card through
//! on the two deep taps alone. Cost: one pass over the three tensors per image (about 1.5 million
//! additions at 240x320 for Small, most of them the first conv's 16 channels at full resolution)
//! and a d x d quadratic form (d = 480 for Small; and the featureless test, one pass over the input).

use crate::error::{Error, ModelError, Result};
use crate::net::{Arch, Op, Plan};
use serde::Serialize;
use std::collections::BTreeMap;

pub mod outlier;
pub use outlier::Outlier;

/// Most channel groups pooled per tap (wider tensors pool neighbouring channels together).
pub const MAX_GROUPS: usize = 128;
/// What `safeuav.guard.version` says: the features and the distance.
pub const VERSION: &str = "pooled-mahalanobis-2";
/// What it says for a guard with an outlier head: another version, so that a build that knows no
/// head refuses the model instead of judging by the distance alone, whose threshold was set
/// looser to make room for the head.
pub const VERSION_WITH_OUTLIER: &str = "pooled-mahalanobis-2-outlier";
/// Feature values per channel group: the mean, the standard deviation and its logarithm.
pub const PER_GROUP: usize = 3;
/// Most feature values (three taps of at most [`MAX_GROUPS`] groups).
pub const MAX_DIM: usize = 3 * PER_GROUP * MAX_GROUPS;

/// One tensor the guard pools.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tap {
    /// Plan tensor index.
    pub tensor: usize,
    /// Its channels.
    pub channels: usize,
    /// Channel groups pooled (each `channels / groups` neighbouring channels).
    pub groups: usize,
}

impl Tap {
    /// Channels per group.
    pub fn per_group(&self) -> usize {
        self.channels / self.groups
    }
}

/// The channel groups of a tensor of `channels`: the largest divisor at most [`MAX_GROUPS`].
fn groups_of(channels: usize) -> usize {
    (1..=channels.min(MAX_GROUPS)).rev().find(|g| channels % g == 0).unwrap_or(1)
}

/// The guard's taps in a plan: the first conv's output, the bottleneck and the last decoder block.
/// The first is low-level texture and contrast (what tells sensor noise or a flat grey card from a
/// scene, which the deep taps of a net trained with noise and haze augmentation map close to its
/// training frames); the deep two are what the net makes of the scene.
pub fn taps(plan: &Plan) -> Result<Vec<Tap>> {
    let first = plan.layers.first();
    let first_tr = plan.layers.iter().find(|l| matches!(l.op, Op::ConvTranspose3x3 { .. }));
    let last = plan.layers.last();
    let (Some(f), Some(a), Some(b)) = (first, first_tr, last) else {
        return Err(Error::InvalidArgument("guard: the plan has no transposed conv or no final layer".into()));
    };
    Ok([f.output.tensor, a.input.tensor, b.input.tensor]
        .iter()
        .map(|&t| {
            let channels = plan.tensors[t].channels;
            Tap { tensor: t, channels, groups: groups_of(channels) }
        })
        .collect())
}

/// Feature values per image: a mean and a standard deviation per channel group of each tap.
pub fn dim(taps: &[Tap]) -> usize {
    taps.iter().map(|t| PER_GROUP * t.groups).sum()
}

/// The feature dimension of an arch (its taps' channels do not depend on size or channels in/out).
pub fn arch_dim(arch: Arch) -> usize {
    let tap = |c: usize| PER_GROUP * groups_of(c);
    match arch {
        Arch::Small => tap(16) + tap(128) + tap(16),
        Arch::Large => tap(64) + tap(3072) + tap(64),
    }
}

/// Pools one image of a tap: `data` is the image's `[pixels, channels]` values (NHWC, no other
/// channels); writes `3 * groups` values (the means, the standard deviations, then their
/// logarithms: `spread`) into `out`.
/// Sums each block of 64 pixels in f32 per channel (contiguous, so the compiler keeps
/// them in SIMD registers), then the blocks in f64 per group: within rounding of an f64 sum in any
/// order, at a fraction of its cost (a serial f64 sum took 9 ms of a 85 ms Small frame on 2 busy
/// cores, measured by `examples/guard_cost.rs`).
pub fn pool(data: &[f32], tap: &Tap, out: &mut [f32]) {
    let (g, per, c) = (tap.groups, tap.per_group(), tap.channels);
    let pixels = data.len() / c;
    let mut sums = [0f64; MAX_GROUPS];
    let mut squares = [0f64; MAX_GROUPS];
    // Channels in slabs of POOL_LANES, pixels in blocks of POOL_BLOCK.
    for c0 in (0..c).step_by(POOL_LANES) {
        let lanes = POOL_LANES.min(c - c0);
        for p0 in (0..pixels).step_by(POOL_BLOCK) {
            let (mut s, mut q) = ([0f32; POOL_LANES], [0f32; POOL_LANES]);
            for px in data[p0 * c..(p0 + POOL_BLOCK).min(pixels) * c].chunks_exact(c) {
                for ((a, b), &v) in s[..lanes].iter_mut().zip(&mut q[..lanes]).zip(&px[c0..c0 + lanes]) {
                    *a += v;
                    *b += v * v;
                }
            }
            for l in 0..lanes {
                let k = (c0 + l) / per;
                sums[k] += s[l] as f64;
                squares[k] += q[l] as f64;
            }
        }
    }
    let n = (pixels * per).max(1) as f64;
    for k in 0..g {
        let mean = sums[k] / n;
        out[k] = mean as f32;
        let std = (squares[k] / n - mean * mean).max(0.0).sqrt();
        (out[g + k], out[2 * g + k]) = (std as f32, spread(std));
    }
}

/// Pixels summed in f32 before their sum enters the f64 total ([`pool`]).
const POOL_BLOCK: usize = 64;
/// Channels summed side by side ([`pool`]).
const POOL_LANES: usize = 16;

/// A group's standard deviation on a log axis (floored at [`SPREAD_FLOOR`]), beside the linear one.
/// Deviations are scales spread over orders of magnitude: on the linear axis a flat grey card's
/// near-zero deviation sits a few training deviations from the mean (accepted, measured), on the
/// log axis it is far; uniform noise is far on the linear axis and near on the log one. Both are
/// kept.
fn spread(std: f64) -> f32 {
    (std + SPREAD_FLOOR).ln() as f32
}

/// Added to a deviation before its logarithm: below activation rounding (f16 steps near 1 are
/// 1e-3), so a flat picture's deviation reads as this floor on every backend.
pub const SPREAD_FLOOR: f64 = 1e-3;

/// Features from pooled sums (the GPU's reduction): per group `(sum, sum of squares)` over
/// `count` values, into means, standard deviations and their logarithms (`spread`).
pub fn from_sums(sums: &[f32], squares: &[f32], count: usize, out: &mut [f32]) {
    let g = sums.len();
    let n = count.max(1) as f64;
    for k in 0..g {
        let mean = sums[k] as f64 / n;
        out[k] = mean as f32;
        let std = (squares[k] as f64 / n - mean * mean).max(0.0).sqrt();
        (out[g + k], out[2 * g + k]) = (std as f32, spread(std));
    }
}

/// A frame's verdict.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Domain {
    /// Mahalanobis distance of the frame's features to the training frames'.
    pub score: f32,
    /// Above this the frame is out of the domain.
    pub threshold: f32,
    /// `score <= threshold` (false when the score is not finite) and the frame not featureless.
    pub in_domain: bool,
    /// The frame's grey levels vary by less than [`MIN_CONTRAST`]: a lens cap, a dead sensor, a
    /// flat card, fog or glare that hides the scene. Nothing in it can be judged, whatever the score.
    pub featureless: bool,
    /// A colour model's frame has no colour (mean chroma below [`MIN_CHROMA`]): a monochrome or
    /// thermal camera, a greyscale picture. The model learnt from colour frames alone (its
    /// augmentation desaturates by 40 % at most), so it cannot judge one, whatever the score.
    pub colourless: bool,
    /// The outlier head's logit (above `outlier_threshold`: refused), when the guard has a head.
    pub outlier: Option<f32>,
    /// The head's threshold.
    pub outlier_threshold: Option<f32>,
}

impl Domain {
    /// Why the frame itself cannot be judged, whatever its score: featureless (nothing to see) or,
    /// for a colour model, colourless. None when neither holds.
    pub fn unjudgeable(&self) -> Option<&'static str> {
        if self.featureless {
            Some("the frame shows nothing (featureless)")
        } else if self.colourless {
            Some("the frame has no colour, and the model knows colour frames only")
        } else {
            None
        }
    }

    /// One number to rank frames by, at most 1 for an in-domain frame: the larger of the distance
    /// over its threshold and `exp(logit - head threshold)`; infinite when featureless, colourless
    /// or not finite.
    pub fn ratio(&self) -> f32 {
        if self.unjudgeable().is_some() {
            return f32::INFINITY;
        }
        let head = match (self.outlier, self.outlier_threshold) {
            (Some(l), Some(t)) => (l - t).exp(),
            _ => 0.0,
        };
        let r = (self.score / self.threshold).max(head);
        if r.is_nan() || head.is_nan() {
            f32::INFINITY
        } else {
            r
        }
    }
}

/// Least standard deviation of a frame's grey level (0-255, the mean of its colour channels over
/// its pixels) for the frame to show a scene. Measured: no frame of world v1 or v2's validation and
/// test splits (1,000) is below 3.1; a flat grey card, a black or white frame are at 0, and the
/// Mahalanobis score alone let a grey card through (21.5 against 21.97; `docs/BENCHMARKS.md`).
pub const MIN_CONTRAST: f32 = 1.0;

/// Least mean chroma (0-255: per pixel the largest of R, G, B less the smallest, averaged over the
/// frame) of a frame a colour model judges. Measured (`docs/GUARD.md`): the least of world v1 and
/// v2's validation and test splits (1,600 frames) is 4.7, of 700 training frames 3.4, of 62 real
/// aerial tiles 13.8; a greyscale picture is 0 (10 of the 28 real non-aerial pictures, which the
/// distance and the head took).
pub const MIN_CHROMA: f32 = 1.0;

/// The mean chroma of one RGB8 frame (see [`MIN_CHROMA`]), 0-255.
pub fn chroma_rgb8(rgb: &[u8], height: usize, width: usize, row_stride: usize) -> f32 {
    let mut sum = 0u64;
    for y in 0..height {
        for px in rgb[y * row_stride..][..width * 3].chunks_exact(3) {
            sum += (px[0].max(px[1]).max(px[2]) - px[0].min(px[1]).min(px[2])) as u64;
        }
    }
    (sum as f64 / (height * width).max(1) as f64) as f32
}

/// The same for one normalised f32 image `[H, W, channels]` whose first three channels are the
/// frame's colours in \[0, 1\], 0-255 (NaN stays NaN: not colourless by this test).
pub fn chroma_f32(x: &[f32], channels: usize) -> f32 {
    let (mut sum, mut n) = (0f64, 0usize);
    for px in x.chunks_exact(channels.max(3)) {
        let (hi, lo) = (px[0].max(px[1]).max(px[2]), px[0].min(px[1]).min(px[2]));
        // f32::max ignores NaN: a NaN channel makes the whole sum NaN instead.
        sum += if px[..3].iter().any(|c| c.is_nan()) { f64::NAN } else { (hi - lo) as f64 * 255.0 };
        n += 1;
    }
    (sum / n.max(1) as f64) as f32
}

/// The standard deviation of one RGB8 frame's grey level (mean of R, G, B), 0-255.
pub fn contrast_rgb8(rgb: &[u8], height: usize, width: usize, row_stride: usize) -> f32 {
    let (mut sum, mut squares) = (0f64, 0f64);
    for y in 0..height {
        for px in rgb[y * row_stride..][..width * 3].chunks_exact(3) {
            let v = (px[0] as u32 + px[1] as u32 + px[2] as u32) as f64 / 3.0;
            sum += v;
            squares += v * v;
        }
    }
    std_of(sum, squares, (height * width) as f64) as f32
}

/// The same for one normalised f32 image `[H, W, channels]` whose first `colour` channels are
/// the frame's colours in \[0, 1\] (both normalisations of a model's input), 0-255.
pub fn contrast_f32(x: &[f32], channels: usize, colour: usize) -> f32 {
    let (mut sum, mut squares) = (0f64, 0f64);
    let n = x.len() / channels.max(1);
    for px in x.chunks_exact(channels.max(1)) {
        let v = px[..colour.min(channels)].iter().map(|&c| c as f64).sum::<f64>() / colour.max(1) as f64 * 255.0;
        sum += v;
        squares += v * v;
    }
    // NaN (a non-finite input) stays NaN: not featureless by this test; the score says infinite.
    std_of(sum, squares, n as f64) as f32
}

fn std_of(sum: f64, squares: f64, n: f64) -> f64 {
    if n <= 0.0 {
        return 0.0;
    }
    let mean = sum / n;
    (squares / n - mean * mean).max(0.0).sqrt()
}

/// The fitted guard: a Gaussian over the features, and the threshold.
#[derive(Clone, Debug, PartialEq)]
pub struct Guard {
    /// Feature dimension.
    pub dim: usize,
    /// Mean of the training frames' features.
    pub mean: Vec<f32>,
    /// Inverse of their (shrunk) covariance, `dim x dim`, row-major, symmetric.
    pub precision: Vec<f32>,
    /// Distance above which a frame is out of the domain.
    pub threshold: f32,
    /// Provenance of the fit (dataset, frames, refusal rate), free-form JSON.
    pub fit: String,
    /// The learnt outlier head over the same features (`calibrate --outliers`), when fitted.
    pub outlier: Option<Outlier>,
}

/// Metadata keys of the guard.
pub const KEYS: [&str; 6] = [
    "safeuav.guard.version",
    "safeuav.guard.dim",
    "safeuav.guard.mean",
    "safeuav.guard.precision",
    "safeuav.guard.threshold",
    "safeuav.guard.fit",
];

fn bad(key: &str, expected: impl Into<String>, found: impl Into<String>) -> ModelError {
    ModelError::BadMetadata { key: key.into(), expected: expected.into(), found: found.into() }
}

/// f32 values as base64 of their little-endian bytes (metadata values are strings).
pub fn encode(values: &[f32]) -> String {
    use base64::Engine as _;
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn decode(key: &str, text: &str, len: usize) -> std::result::Result<Vec<f32>, ModelError> {
    use base64::Engine as _;
    let short = |s: &str| if s.len() > 40 { format!("{}... ({} characters)", &s[..40], s.len()) } else { s.to_string() };
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(text)
        .map_err(|e| bad(key, format!("base64 of {len} little-endian f32 values"), format!("{} ({e})", short(text))))?;
    if bytes.len() != len * 4 {
        return Err(bad(key, format!("{len} f32 values ({} bytes)", len * 4), format!("{} bytes", bytes.len())));
    }
    let values: Vec<f32> = bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad(key, "finite values", format!("{} at index {i}", values[i])));
    }
    Ok(values)
}

impl Guard {
    /// The guard a metadata map declares for `arch`: None when it has no `safeuav.guard.*` key;
    /// an error naming the key when one is missing, misshaped or not finite.
    pub fn from_map(map: &BTreeMap<String, String>, arch: Arch) -> std::result::Result<Option<Guard>, ModelError> {
        if !KEYS.iter().chain(&outlier::KEYS).any(|k| map.contains_key(*k)) {
            return Ok(None);
        }
        let get = |key: &'static str, expected: &'static str| {
            map.get(key).map(String::as_str).ok_or(ModelError::MissingMetadata { key, expected })
        };
        let version = get("safeuav.guard.version", VERSION)?;
        if version != VERSION && version != VERSION_WITH_OUTLIER {
            return Err(bad("safeuav.guard.version", format!("{VERSION} or {VERSION_WITH_OUTLIER}"), version));
        }
        let want = arch_dim(arch);
        let dim_text = get("safeuav.guard.dim", "the feature dimension")?;
        let dim: usize = dim_text.parse().map_err(|_| bad("safeuav.guard.dim", "an integer", dim_text))?;
        if dim != want {
            return Err(bad("safeuav.guard.dim", format!("{want} for the {arch} net"), dim_text));
        }
        let mean = decode("safeuav.guard.mean", get("safeuav.guard.mean", "base64 f32 values")?, dim)?;
        let precision = decode("safeuav.guard.precision", get("safeuav.guard.precision", "base64 f32 values")?, dim * dim)?;
        for i in 0..dim {
            if precision[i * dim + i] <= 0.0 {
                return Err(bad(
                    "safeuav.guard.precision",
                    "a positive definite matrix (positive diagonal)",
                    format!("{} at ({i}, {i})", precision[i * dim + i]),
                ));
            }
            for j in 0..i {
                let (a, b) = (precision[i * dim + j], precision[j * dim + i]);
                if (a - b).abs() > 1e-4 * (a.abs() + b.abs()).max(1e-12) {
                    return Err(bad("safeuav.guard.precision", "a symmetric matrix", format!("{a} at ({i}, {j}), {b} at ({j}, {i})")));
                }
            }
        }
        let t = get("safeuav.guard.threshold", "a positive distance")?;
        let threshold = match t.parse::<f32>() {
            Ok(v) if v.is_finite() && v > 0.0 => v,
            _ => return Err(bad("safeuav.guard.threshold", "a positive finite distance", t)),
        };
        let fit = map.get("safeuav.guard.fit").cloned().unwrap_or_default();
        let outlier = Outlier::from_map(map, dim)?;
        match (version == VERSION_WITH_OUTLIER, outlier.is_some()) {
            (true, false) => {
                return Err(ModelError::MissingMetadata { key: outlier::KEYS[0], expected: "the outlier head its version declares" })
            }
            (false, true) => return Err(bad("safeuav.guard.version", VERSION_WITH_OUTLIER, format!("{version}, with an outlier head"))),
            _ => {}
        }
        Ok(Some(Guard { dim, mean, precision, threshold, fit, outlier }))
    }

    /// Its metadata keys.
    pub fn to_map(&self, map: &mut BTreeMap<String, String>) {
        map.insert("safeuav.guard.version".into(), if self.outlier.is_some() { VERSION_WITH_OUTLIER } else { VERSION }.into());
        map.insert("safeuav.guard.dim".into(), self.dim.to_string());
        map.insert("safeuav.guard.mean".into(), encode(&self.mean));
        map.insert("safeuav.guard.precision".into(), encode(&self.precision));
        map.insert("safeuav.guard.threshold".into(), self.threshold.to_string());
        map.insert("safeuav.guard.fit".into(), self.fit.clone());
        if let Some(o) = &self.outlier {
            o.to_map(map);
        }
    }

    /// The Mahalanobis distance of `features` (`dim` values); infinite if any is missing or not finite.
    pub fn distance(&self, features: &[f32]) -> f32 {
        let d = self.dim;
        // A missing or non-finite feature is as far as can be: out of domain, never in. (NaN would
        // also pass through `max(0.0)` below as 0, the nearest possible score.)
        if features.len() != d || features.iter().any(|f| !f.is_finite()) {
            return f32::INFINITY;
        }
        let mut total = 0f64;
        let mut diff = [0f64; MAX_DIM];
        for (k, (f, m)) in features.iter().zip(&self.mean).enumerate() {
            diff[k] = *f as f64 - *m as f64;
        }
        for i in 0..d {
            let row = &self.precision[i * d..(i + 1) * d];
            let mut s = 0f64;
            for j in 0..d {
                s += row[j] as f64 * diff[j];
            }
            total += diff[i] * s;
        }
        if total.is_nan() {
            return f32::INFINITY;
        }
        total.max(0.0).sqrt() as f32
    }

    /// The verdict on one image's features.
    pub fn judge(&self, features: &[f32]) -> Domain {
        let score = self.distance(features);
        // A non-finite distance means a missing or non-finite feature: the head is not consulted.
        let outlier = self.outlier.as_ref().map(|o| if score.is_finite() { o.logit(&self.mean, features) } else { f32::NAN });
        let head_ok = match (outlier, &self.outlier) {
            (Some(l), Some(o)) => l <= o.threshold,
            _ => true,
        };
        Domain {
            score,
            threshold: self.threshold,
            in_domain: score.is_finite() && score <= self.threshold && head_ok,
            featureless: false,
            colourless: false,
            outlier,
            outlier_threshold: self.outlier.as_ref().map(|o| o.threshold),
        }
    }

    /// The verdict on one image's features, its contrast ([`contrast_rgb8`]) and, for a colour
    /// model, its chroma ([`chroma_rgb8`]; None for a grey model).
    pub fn judge_frame(&self, features: &[f32], contrast: f32, chroma: Option<f32>) -> Domain {
        let mut d = self.judge(features);
        d.featureless = contrast < MIN_CONTRAST;
        d.colourless = chroma.is_some_and(|c| c < MIN_CHROMA);
        d.in_domain &= !d.featureless && !d.colourless;
        d
    }

    /// The smallest threshold refusing at most a share `refuse` of `val` (infinite when a frame
    /// there has non-finite features and would have to be kept).
    pub fn threshold_refusing(&self, val: &[Vec<f32>], refuse: f64) -> f32 {
        let mut scores: Vec<f32> = val.iter().map(|f| self.distance(f)).collect();
        if scores.is_empty() {
            return f32::MIN_POSITIVE;
        }
        scores.sort_by(f32::total_cmp);
        let keep = ((1.0 - refuse) * scores.len() as f64).ceil() as usize;
        scores[keep.clamp(1, scores.len()) - 1].max(f32::MIN_POSITIVE)
    }

    /// Fits the Gaussian on `fit` (one feature vector per frame), shrinking the covariance towards
    /// its diagonal by `shrink` (few frames for many dimensions), and sets the threshold so that a
    /// share `refuse` of the `val` frames score above it.
    pub fn fit(fit: &[Vec<f32>], val: &[Vec<f32>], shrink: f64, refuse: f64, provenance: String) -> Result<Guard> {
        let dim = fit.first().map_or(0, Vec::len);
        if dim == 0 || dim > MAX_DIM || fit.len() < 2 || val.is_empty() || fit.iter().chain(val).any(|f| f.len() != dim) {
            return Err(Error::InvalidArgument(format!(
                "guard fit: expected at least 2 fitting and 1 validation feature vectors of one dimension (1..={}), found {} and {}",
                MAX_DIM,
                fit.len(),
                val.len()
            )));
        }
        let n = fit.len() as f64;
        let mut mean = vec![0f64; dim];
        for f in fit {
            for (m, v) in mean.iter_mut().zip(f) {
                *m += *v as f64 / n;
            }
        }
        let mut cov = vec![0f64; dim * dim];
        for f in fit {
            for i in 0..dim {
                let di = f[i] as f64 - mean[i];
                for j in 0..=i {
                    cov[i * dim + j] += di * (f[j] as f64 - mean[j]) / (n - 1.0);
                }
            }
        }
        for i in 0..dim {
            for j in 0..i {
                let v = cov[i * dim + j] * (1.0 - shrink);
                cov[i * dim + j] = v;
                cov[j * dim + i] = v;
            }
            // A floor on the variance: a feature constant over the fit (a dead channel) would
            // otherwise make any change infinitely far.
            cov[i * dim + i] = cov[i * dim + i].max(1e-8) + 1e-6;
        }
        let precision = invert_spd(&cov, dim)
            .ok_or_else(|| Error::InvalidArgument("guard fit: the features' covariance is not positive definite".into()))?;
        let mut guard = Guard {
            dim,
            mean: mean.iter().map(|&v| v as f32).collect(),
            precision: precision.iter().map(|&v| v as f32).collect(),
            threshold: 1.0,
            fit: provenance,
            outlier: None,
        };
        guard.threshold = guard.threshold_refusing(val, refuse);
        if !guard.threshold.is_finite() {
            return Err(Error::InvalidArgument("guard fit: a validation frame's features are not finite".into()));
        }
        Ok(guard)
    }
}

/// The inverse of a symmetric positive definite matrix by Cholesky, or None if it is not one.
fn invert_spd(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                let d = a[i * n + i] - s;
                if !(d > 0.0) {
                    return None;
                }
                l[i * n + i] = d.sqrt();
            } else {
                l[i * n + j] = (a[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    // L^-1 by forward substitution, then A^-1 = L^-T L^-1.
    let mut li = vec![0f64; n * n];
    for c in 0..n {
        for i in c..n {
            let s: f64 = (c..i).map(|k| l[i * n + k] * li[k * n + c]).sum();
            li[i * n + c] = (if i == c { 1.0 } else { 0.0 } - s) / l[i * n + i];
        }
    }
    let mut inv = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (i.max(j)..n).map(|k| li[k * n + i] * li[k * n + j]).sum();
            inv[i * n + j] = s;
            inv[j * n + i] = s;
        }
    }
    Some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooled_features_are_means_and_deviations() {
        let tap = Tap { tensor: 0, channels: 4, groups: 2 };
        // Two pixels: channels (1, 3 | 5, 7) and (3, 5 | 7, 9): group 0 holds 1, 3, 3, 5.
        let mut out = [0f32; 6];
        pool(&[1.0, 3.0, 5.0, 7.0, 3.0, 5.0, 7.0, 9.0], &tap, &mut out);
        assert_eq!(&out[..2], &[3.0, 7.0]);
        assert!((out[2] - 2f32.sqrt()).abs() < 1e-6 && (out[3] - 2f32.sqrt()).abs() < 1e-6, "{out:?}");
        let log_std = (2f64.sqrt() + SPREAD_FLOOR).ln() as f32;
        assert!((out[4] - log_std).abs() < 1e-6 && (out[5] - log_std).abs() < 1e-6, "{out:?}");
        let mut again = [0f32; 6];
        from_sums(&[12.0, 28.0], &[44.0, 204.0], 4, &mut again);
        assert!(out.iter().zip(&again).all(|(a, b)| (a - b).abs() < 1e-6), "{again:?}");
        assert_eq!(groups_of(3072), 128);
        assert_eq!(groups_of(16), 16);
        assert_eq!((arch_dim(Arch::Small), arch_dim(Arch::Large)), (480, 768));
    }

    /// The blocked f32 sums agree with a plain f64 sum, for a narrow tap (one channel a group)
    /// and a wide one (24 channels a group, 3072 channels: Large's bottleneck), pixel counts that
    /// are and are not a multiple of the block.
    #[test]
    fn blocked_pooling_matches_an_f64_sum() {
        let mut state = 11u64;
        let mut rnd = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 40) as f32 / (1u64 << 24) as f32) * 6.0 - 1.0
        };
        for (channels, groups, pixels) in [(16, 16, 1000), (3072, 128, 70), (48, 16, 64)] {
            let tap = Tap { tensor: 0, channels, groups };
            let data: Vec<f32> = (0..channels * pixels).map(|_| rnd()).collect();
            let mut out = vec![0f32; 3 * groups];
            pool(&data, &tap, &mut out);
            let per = channels / groups;
            for k in 0..groups {
                let vals = data.chunks_exact(channels).flat_map(|px| px[k * per..(k + 1) * per].iter().map(|&v| v as f64));
                let (n, sum, sq) = vals.fold((0.0, 0.0, 0.0), |(n, s, q), v| (n + 1.0, s + v, q + v * v));
                let (mean, std) = (sum / n, (sq / n - (sum / n).powi(2)).sqrt());
                assert!((out[k] as f64 - mean).abs() < 1e-5 && (out[groups + k] as f64 - std).abs() < 1e-5, "{channels} ch, group {k}");
            }
        }
    }

    #[test]
    fn the_fit_inverts_the_covariance_and_sets_the_threshold() {
        // Two correlated features: points along a line are near, off it far.
        let mut state = 7u64;
        let mut rnd = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        let fit: Vec<Vec<f32>> = (0..500)
            .map(|_| {
                let t = rnd();
                vec![t, t + 0.05 * rnd()]
            })
            .collect();
        let val: Vec<Vec<f32>> = (0..200)
            .map(|_| {
                let t = rnd();
                vec![t, t + 0.05 * rnd()]
            })
            .collect();
        let g = Guard::fit(&fit, &val, 0.0, 0.01, "{}".into()).unwrap();
        let refused = val.iter().filter(|f| !g.judge(f).in_domain).count();
        assert!(refused <= 2, "{refused} of 200 validation frames refused at 1 %");
        assert!(g.judge(&[0.0, 0.0]).in_domain);
        assert!(!g.judge(&[0.3, -0.3]).in_domain, "off the line: {}", g.distance(&[0.3, -0.3]));
        assert!(!g.judge(&[f32::NAN, 0.0]).in_domain);
        // Through metadata and back, exactly.
        let mut map = BTreeMap::new();
        let d = arch_dim(Arch::Small);
        let g2 =
            Guard { dim: d, mean: vec![0.5; d], precision: (0..d * d).map(|i| if i % (d + 1) == 0 { 2.0 } else { 0.0 }).collect(), ..g };
        g2.to_map(&mut map);
        assert_eq!(Guard::from_map(&map, Arch::Small).unwrap(), Some(g2.clone()));
        let e = Guard::from_map(&map, Arch::Large).unwrap_err().to_string();
        assert!(e.contains("safeuav.guard.dim") && e.contains("768"), "{e}");
        let mut broken = map.clone();
        broken.insert("safeuav.guard.mean".into(), encode(&vec![f32::NAN; d]));
        assert!(Guard::from_map(&broken, Arch::Small).unwrap_err().to_string().contains("safeuav.guard.mean"));
        let mut broken = map.clone();
        broken.insert("safeuav.guard.mean".into(), encode(&[0.0; 7]));
        assert!(Guard::from_map(&broken, Arch::Small).unwrap_err().to_string().contains("480 f32 values"));
        let mut broken = map.clone();
        broken.remove("safeuav.guard.threshold");
        assert!(Guard::from_map(&broken, Arch::Small).unwrap_err().to_string().contains("safeuav.guard.threshold"));
        assert_eq!(Guard::from_map(&BTreeMap::new(), Arch::Small).unwrap(), None);
    }
}
