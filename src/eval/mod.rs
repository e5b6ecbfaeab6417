//! The SafeUAV paper's metrics on a dataset in the `safeuav synth` layout (docs/CLI.md: "Datasets").
//!
//! HVO, as the reference code computes them: per class, one-vs-rest TP / FP / FN / TN over all
//! pixels; Accuracy = (TP + TN) / all, Precision = TP / (TP + FP), Recall = TP / (TP + FN),
//! IoU = TP / (TP + FP + FN), each averaged over the three classes (the paper's "Accuracy" and
//! "mIoU"); plus plain pixel accuracy, per-class IoU and the confusion matrix. A pixel the engine
//! could not classify (a non-finite logit) is a miss for its true class and a hit for none.
//!
//! Depth: RMSE of depth divided by the model's declared factor F (the paper's "RMSE" on
//! normalised depth), mean absolute error in metres (the paper's "Meters"), AbsRel and the share
//! of pixels with max(y/t, t/y) < 1.25.

pub mod corrupt;
pub mod domain;
pub mod reliability;

use crate::engine::{EngineConfig, Output};
use crate::error::{Error, Result};
use crate::model::{Model, Task};
use serde::Serialize;
use std::path::Path;

/// A confusion matrix over H, V, O: `counts[true][predicted]`, the last column the pixels
/// predicted as unknown.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    /// `[true class][predicted class, or 3 = unknown]`.
    pub counts: [[u64; 4]; 3],
}

impl Confusion {
    /// Adds one frame: `truth` classes 0..=2 (other values are skipped: unlabelled), `predicted`
    /// 0..=2 or [`crate::frame::CLASS_UNKNOWN`].
    pub fn add(&mut self, truth: &[u8], predicted: &[u8]) -> Result<()> {
        if truth.len() != predicted.len() {
            return Err(Error::InvalidArgument(format!("{} labels for {} predictions", truth.len(), predicted.len())));
        }
        for (&t, &p) in truth.iter().zip(predicted) {
            if t <= 2 {
                // CLASS_UNKNOWN (or anything not a class) is the unknown column.
                let p = if p <= 2 { p as usize } else { 3 };
                self.counts[t as usize][p] += 1;
            }
        }
        Ok(())
    }

    /// Labelled pixels.
    pub fn total(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// One-vs-rest `(TP, FP, FN, TN)` of class `c`.
    pub fn one_vs_rest(&self, c: usize) -> (u64, u64, u64, u64) {
        let tp = self.counts[c][c];
        let fn_ = self.counts[c].iter().sum::<u64>() - tp;
        let fp = (0..3).filter(|&t| t != c).map(|t| self.counts[t][c]).sum::<u64>();
        (tp, fp, fn_, self.total() - tp - fp - fn_)
    }

    /// The metrics.
    pub fn metrics(&self) -> HvoMetrics {
        let ratio = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let per: Vec<(f64, f64, f64, f64)> = (0..3)
            .map(|c| {
                let (tp, fp, fn_, tn) = self.one_vs_rest(c);
                (ratio(tp + tn, self.total()), ratio(tp, tp + fp), ratio(tp, tp + fn_), ratio(tp, tp + fp + fn_))
            })
            .collect();
        let mean = |f: fn(&(f64, f64, f64, f64)) -> f64| per.iter().map(f).sum::<f64>() / 3.0;
        HvoMetrics {
            accuracy: mean(|p| p.0),
            precision: mean(|p| p.1),
            recall: mean(|p| p.2),
            miou: mean(|p| p.3),
            pixel_accuracy: ratio((0..3).map(|c| self.counts[c][c]).sum(), self.total()),
            iou: [per[0].3, per[1].3, per[2].3],
            confusion: self.counts,
        }
    }
}

/// HVO metrics (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HvoMetrics {
    /// Mean over classes of (TP + TN) / all: the paper's "Accuracy".
    pub accuracy: f64,
    /// Mean precision.
    pub precision: f64,
    /// Mean recall.
    pub recall: f64,
    /// Mean IoU: the paper's "mIoU".
    pub miou: f64,
    /// Share of pixels whose class is right.
    pub pixel_accuracy: f64,
    /// IoU of H, V, O.
    pub iou: [f64; 3],
    /// `[true][predicted, 3 = unknown]`.
    pub confusion: [[u64; 4]; 3],
}

/// Running sums for the depth metrics.
#[derive(Clone, Debug, Default)]
pub struct DepthSums {
    sq_norm: f64,
    abs: f64,
    rel: f64,
    within: u64,
    count: u64,
}

impl DepthSums {
    /// Adds one frame: predictions and ground truth in metres; pixels whose truth is not positive
    /// and finite are skipped. `factor` is F, the normalisation of the paper's RMSE.
    pub fn add(&mut self, predicted: &[f32], truth: &[f32], factor: f64) -> Result<()> {
        if truth.len() != predicted.len() {
            return Err(Error::InvalidArgument(format!("{} depths for {} predictions", truth.len(), predicted.len())));
        }
        for (&y, &t) in predicted.iter().zip(truth) {
            let (y, t) = (y as f64, t as f64);
            if !(t.is_finite() && t > 0.0) {
                continue;
            }
            let e = y - t;
            self.sq_norm += (e / factor) * (e / factor);
            self.abs += e.abs();
            self.rel += e.abs() / t;
            self.within += u64::from(y > 0.0 && (y / t).max(t / y) < 1.25);
            self.count += 1;
        }
        Ok(())
    }

    /// The metrics, with `factor` F and the mean ground-truth depth for scale.
    pub fn metrics(&self, factor: f64, mean_truth: f64) -> DepthMetrics {
        let n = self.count.max(1) as f64;
        DepthMetrics {
            rmse_normalised: (self.sq_norm / n).sqrt(),
            meters: self.abs / n,
            abs_rel: self.rel / n,
            delta_1_25: self.within as f64 / n,
            factor,
            mean_truth_m: mean_truth,
            pixels: self.count,
        }
    }
}

/// Depth metrics (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DepthMetrics {
    /// RMSE of depth / F: the paper's "RMSE".
    pub rmse_normalised: f64,
    /// Mean absolute error in metres: the paper's "Meters".
    pub meters: f64,
    /// Mean |y - t| / t.
    pub abs_rel: f64,
    /// Share of pixels with max(y/t, t/y) < 1.25.
    pub delta_1_25: f64,
    /// F.
    pub factor: f64,
    /// Mean ground-truth depth, metres.
    pub mean_truth_m: f64,
    /// Pixels counted.
    pub pixels: u64,
}

/// What `safeuav eval` reports.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// Frames evaluated.
    pub frames: usize,
    /// Frame size.
    pub size: (usize, usize),
    /// What it ran on.
    pub device: String,
    /// The corruption applied to every frame, if any (`blur:2`, ...).
    pub corruption: Option<String>,
    /// HVO metrics of the (last) HVO model, if any.
    pub hvo: Option<HvoMetrics>,
    /// With semantic labels, the HVO metrics against the target the shipped models are trained
    /// for: a hazard's pixels never H (people, vehicles, poles and facades V; trees O), where the
    /// geometric labels' 5x5 majority often says H ([`hazard_target`]).
    pub hvo_hazards_not_h: Option<HvoMetrics>,
    /// A hazard model's metrics over its classes (other, water, avoid: the IoU per class).
    pub hazard: Option<HvoMetrics>,
    /// The calibration of the class probabilities (single class models): ECE over 15 bins of the
    /// top label, and the bins.
    pub reliability: Option<ReliabilityReport>,
    /// With semantic labels, the same against the trained target of [`Report::hvo_hazards_not_h`]
    /// (an HVO model's P(H) is trained to mean "horizontal and not a hazard", so against the
    /// geometric labels its confident V on a car counts as a confident error).
    pub reliability_hazards_not_h: Option<ReliabilityReport>,
    /// With semantic labels (world v2), per semantic class: its pixels and the share of them the
    /// HVO model read as H (hazards and sky should be near 0).
    pub read_h_by_semantic: Option<Vec<SemanticShare>>,
    /// Depth metrics of the depth model (the first stage of a two-stage run), if any; sky pixels
    /// (semantic labels) are left out.
    pub depth: Option<DepthMetrics>,
    /// Sky pixels left out of the depth metrics.
    pub sky_pixels: u64,
    /// Seconds for the whole evaluation (reading included).
    pub seconds: f64,
    /// The engines' build warnings (a corrupt or stale tuning cache, ...).
    pub warnings: Vec<String>,
}

/// [`Report::reliability`].
#[derive(Clone, Debug, Serialize)]
pub struct ReliabilityReport {
    /// Expected calibration error.
    pub ece: f64,
    /// The model's temperature (1 when it declares none).
    pub temperature: f32,
    /// `(mean confidence, accuracy, pixels)` per non-empty bin.
    pub bins: Vec<(f64, f64, u64)>,
}

/// [`Report::read_h_by_semantic`].
#[derive(Clone, Debug, Serialize)]
pub struct SemanticShare {
    /// The semantic class.
    pub class: String,
    /// Its labelled pixels.
    pub pixels: u64,
    /// Share of them read H.
    pub read_h: f64,
}

/// How to evaluate.
#[derive(Clone, Debug, Default)]
pub struct EvalOptions {
    /// Corrupt every frame before the net sees it.
    pub corruption: Option<corrupt::Corruption>,
}

/// Whether a dataset has semantic labels (world v2's `semantic/`), with the codes this engine knows.
pub fn has_semantic(dir: &Path) -> Result<bool> {
    let path = dir.join("dataset.json");
    let bytes = crate::files::read_limited(&path, 64 << 20)?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| Error::InvalidArgument(format!("{}: {e}", path.display())))?;
    match v.get("semantic_classes") {
        None | Some(serde_json::Value::Null) => Ok(false),
        Some(names) => {
            let want: Vec<serde_json::Value> = crate::synth::semantic::NAMES.iter().map(|n| serde_json::json!(n)).collect();
            if names.as_array() != Some(&want) {
                return Err(Error::InvalidArgument(format!(
                    "{}: 'semantic_classes' {names}, expected {:?} (the codes of this engine's synth)",
                    path.display(),
                    crate::synth::semantic::NAMES
                )));
            }
            Ok(true)
        }
    }
}

/// The frames of a dataset folder (its `dataset.json`) and their size. The size must be one the
/// nets run at (a multiple of 8 up to 4096), checked before anything is allocated for it, and a
/// `count` must agree with the frames listed.
pub fn dataset(dir: &Path) -> Result<(Vec<String>, (usize, usize))> {
    let path = dir.join("dataset.json");
    let bytes = crate::files::read_limited(&path, 64 << 20)?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .map_err(|e| Error::InvalidArgument(format!("{}: not a dataset description ({e})", path.display())))?;
    let bad = |what: &str| Error::InvalidArgument(format!("{}: expected {what}", path.display()));
    let dim = |k: &str| -> Result<usize> {
        let d = v[k].as_u64().ok_or_else(|| bad(&format!("a number '{k}'")))?;
        if !(8..=crate::net::MAX_SIDE as u64).contains(&d) || d % 8 != 0 {
            return Err(bad(&format!("'{k}' a multiple of 8 in 8..={} (a size the nets run at), found {d}", crate::net::MAX_SIDE)));
        }
        Ok(d as usize)
    };
    let size = (dim("height")?, dim("width")?);
    let frames = v["frames"]
        .as_array()
        .ok_or_else(|| bad("a list 'frames'"))?
        .iter()
        .map(|f| f.as_str().map(str::to_string).filter(|s| !s.is_empty() && !s.contains(['/', '\\'])).ok_or_else(|| bad("frame names")))
        .collect::<Result<Vec<_>>>()?;
    if frames.is_empty() || frames.len() > crate::synth::MAX_FRAMES {
        return Err(bad(&format!("1..={} frames", crate::synth::MAX_FRAMES)));
    }
    match v.get("count") {
        None | Some(serde_json::Value::Null) => {}
        Some(c) if c.as_u64() == Some(frames.len() as u64) => {}
        Some(c) => return Err(bad(&format!("'count' to agree with the {} frames listed, found {c}", frames.len()))),
    }
    Ok((frames, size))
}

/// Every file `eval` reads in a dataset (its description and each frame's files of the kinds
/// given, e.g. `["rgb", "hvo"]`), for the output check.
pub fn dataset_files(dir: &Path, frames: &[String], kinds: &[&str]) -> Vec<std::path::PathBuf> {
    let mut files = vec![dir.join("dataset.json")];
    for name in frames {
        for kind in kinds {
            let ext = match *kind {
                "depth" => "npy",
                "camera" => "json",
                _ => "png",
            };
            files.push(dir.join(kind).join(format!("{name}.{ext}")));
        }
    }
    files
}

/// A dataset frame's RGB, which must have the dataset's size (a frame of another size is a wrong
/// file, not one to resize: its labels would not match).
pub fn read_rgb(path: &Path, (h, w): (usize, usize)) -> Result<Vec<u8>> {
    let frame = crate::images::load(path, h, w)?;
    if let Some((fh, fw)) = frame.resized_from {
        return Err(Error::InvalidArgument(format!("{}: a {fh}x{fw} frame in a {h}x{w} dataset", path.display())));
    }
    Ok(frame.rgb)
}

/// The hazard (no-land) class of a semantic code of `safeuav synth` (world v2's `semantic/*.png`):
/// water is 1; roads, rail, vehicles and people are 2 (avoid); every other surface is 0 (other);
/// [`UNLABELLED`] stays unlabelled. (See [`crate::model::HAZARD_CLASSES`].)
pub fn hazard_class(code: u8) -> u8 {
    use crate::synth::semantic::*;
    match code {
        WATER => 1,
        ROAD | RAIL | VEHICLE | PERSON => 2,
        UNLABELLED => UNLABELLED,
        _ => 0,
    }
}

/// The HVO training target of a pixel of class `hvo` and semantic code `code` (world v2): a
/// hazard's pixel the label calls H becomes V (people, vehicles, poles and the like, facades) or
/// O (trees, hedges); every other label stays. `tools/train/train.py` trains on the same rule.
pub fn hazard_target(hvo: u8, code: u8) -> u8 {
    use crate::synth::semantic::*;
    if hvo != crate::synth::H {
        return hvo;
    }
    match code {
        PERSON | VEHICLE | OTHER | FACADE => crate::synth::V,
        VEGETATION => crate::synth::O,
        _ => hvo,
    }
}

/// [`hazard_target`] of every pixel of a frame: its HVO labels and semantic codes.
pub fn hazard_targets(hvo: &[u8], codes: &[u8]) -> Vec<u8> {
    hvo.iter().zip(codes).map(|(&t, &c)| hazard_target(t, c)).collect()
}

/// Class of a label pixel that is not labelled (left out of every count).
pub const UNLABELLED: u8 = 255;

/// Ground-truth classes of a frame (`hvo/NAME.png`: an 8-bit single-channel PNG of 0 = H, 1 = V,
/// 2 = O and 255 = unlabelled), checked against the size. Anything else is refused with the file
/// named: a 16-bit or colour PNG (read as gray it would be all H), JPEG bytes, another value.
pub fn read_labels(path: &Path, (h, w): (usize, usize)) -> Result<Vec<u8>> {
    read_class_png(path, (h, w), 2)
}

/// An 8-bit single-channel PNG of class numbers `0..=max` (or [`UNLABELLED`]) of size `(h, w)`.
pub fn read_class_png(path: &Path, (h, w): (usize, usize), max: u8) -> Result<Vec<u8>> {
    let bytes = crate::files::read_limited(path, 256 << 20)?;
    let bad = |m: String| Error::Image { path: path.into(), message: m };
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Err(bad("expected a PNG of class numbers, found another format (a label map must be lossless)".into()));
    }
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| bad(e.to_string()))?;
    if img.color() != image::ColorType::L8 {
        return Err(bad(format!("expected an 8-bit single-channel (L8) PNG of class numbers, found {:?}", img.color())));
    }
    if (img.height() as usize, img.width() as usize) != (h, w) {
        return Err(Error::InvalidArgument(format!("{}: {}x{} labels, the dataset is {h}x{w}", path.display(), img.height(), img.width())));
    }
    let labels = img.into_luma8().into_raw();
    if let Some(i) = labels.iter().position(|&c| c > max && c != UNLABELLED) {
        return Err(bad(format!(
            "pixel ({}, {}) is {}: expected class numbers 0..={max} or {UNLABELLED} (unlabelled), not a colour-coded picture",
            i % w,
            i / w,
            labels[i]
        )));
    }
    Ok(labels)
}

/// Ground-truth depth of a frame (`depth/NAME.npy`, float32 `[H, W]` metres, C order).
pub fn read_depth(path: &Path, (h, w): (usize, usize)) -> Result<Vec<f32>> {
    // A float32 map of the largest frame (4096 x 4096) and a header.
    let bytes = crate::files::read_limited(path, (4096 * 4096 * 4 + 4096) as u64)?;
    let bad = |m: String| Error::InvalidArgument(format!("{}: {m}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| bad(format!("not a .npy file ({e})")))?;
    if npy.shape() != [h as u64, w as u64] {
        return Err(bad(format!("shape {:?}, expected [{h}, {w}]", npy.shape())));
    }
    if npy.order() != npyz::Order::C {
        return Err(bad("Fortran (column-major) order: expected C order (row-major), as numpy.save writes a C array".into()));
    }
    let depth = npy.into_vec::<f32>().map_err(|e| bad(format!("not float32 ({e})")))?;
    if !depth.iter().any(|d| d.is_finite() && *d > 0.0) {
        return Err(bad("no pixel has a finite positive depth: nothing to measure against".into()));
    }
    Ok(depth)
}

/// Evaluates `model` (and `second`, fed with its output) on the dataset in `dir`; `progress` is
/// called after each frame.
pub fn evaluate(
    model: &Model,
    second: Option<&Model>,
    dir: &Path,
    config: &EngineConfig,
    options: &EvalOptions,
    progress: &dyn Fn(),
) -> Result<Report> {
    use crate::synth::semantic;
    let start = std::time::Instant::now();
    let (frames, (h, w)) = dataset(dir)?;
    let semantic_labels = has_semantic(dir)?;
    let last = second.unwrap_or(model);
    let (first_task, last_task) = (model.meta.task, last.meta.task);
    if last_task == Task::Hazard && !semantic_labels {
        return Err(Error::InvalidArgument(format!(
            "{}: a hazard model is measured on semantic labels (world v2's semantic/)",
            dir.display()
        )));
    }
    // A single class model runs with its (calibrated) softmax: the class is the argmax either way,
    // and the probabilities give the reliability.
    let probabilities = second.is_none() && first_task.is_classes();
    let config = EngineConfig { height: h, width: w, batch: 1, softmax: probabilities, ..config.clone() };
    let depth_factor = |m: &Model| m.meta.depth_scale.map(f64::from).unwrap_or(1.0);
    let (mut confusion, mut depth, mut truth_sum, mut truth_n) = (Confusion::default(), DepthSums::default(), 0.0, 0u64);
    let mut reliability = reliability::Reliability::default();
    let mut reliability_target = reliability::Reliability::default();
    let mut hazard_confusion = Confusion::default();
    let mut by_semantic = [[0u64; 2]; semantic::NAMES.len()];
    let mut sky_pixels = 0u64;
    let mut classes = vec![0u8; h * w];
    if second.is_some() && !last_task.is_classes() {
        return Err(Error::InvalidArgument("--stage2 evaluates a class model second; this one is a depth model".into()));
    }
    let mut chain = crate::Chain::new(model, second, &config)?;
    let (device, warnings) = (chain.device().to_string(), chain.warnings());
    let mut first_out = vec![0.0f32; h * w * model.meta.out_channels];
    for (index, name) in frames.iter().enumerate() {
        let mut rgb = read_rgb(&dir.join("rgb").join(format!("{name}.png")), (h, w))?;
        if let Some(c) = &options.corruption {
            c.apply(&mut rgb, (h, w), index as u64)?;
        }
        if chain.is_two() {
            chain.run_rgb8(&rgb, w * 3, Output::Classes(&mut classes))?;
        } else {
            chain.run_rgb8(&rgb, w * 3, Output::F32(&mut first_out))?;
            if first_task.is_classes() {
                classes.iter_mut().zip(crate::frame::classes(&first_out, 3)).for_each(|(d, k)| *d = k);
            }
        }
        // The first model's output: in the chain with two, in `first_out` with one.
        let first = chain.first_output().unwrap_or(&first_out);
        let sem = if semantic_labels {
            Some(read_class_png(&dir.join("semantic").join(format!("{name}.png")), (h, w), (semantic::NAMES.len() - 1) as u8)?)
        } else {
            None
        };
        if last_task.is_classes() {
            let truth = match last_task {
                Task::Hazard => sem.as_ref().map(|s| s.iter().map(|&c| hazard_class(c)).collect()).unwrap_or_default(),
                _ => read_labels(&dir.join("hvo").join(format!("{name}.png")), (h, w))?,
            };
            confusion.add(&truth, &classes)?;
            let target: Option<Vec<u8>> = match (last_task, &sem) {
                (Task::Hvo, Some(sem)) => Some(hazard_targets(&truth, sem)),
                _ => None,
            };
            if let Some(target) = &target {
                hazard_confusion.add(target, &classes)?;
            }
            if probabilities {
                for (p, &t) in first.chunks_exact(3).zip(&truth) {
                    reliability.add(p, t);
                }
                for (p, &t) in first.chunks_exact(3).zip(target.iter().flatten()) {
                    reliability_target.add(p, t);
                }
            }
            if let (Task::Hvo, Some(sem)) = (last_task, &sem) {
                for (&c, &k) in sem.iter().zip(&classes) {
                    if let Some(row) = by_semantic.get_mut(c as usize) {
                        row[0] += 1;
                        row[1] += u64::from(k == crate::synth::H);
                    }
                }
            }
        }
        if first_task == Task::Depth {
            let mut truth = read_depth(&dir.join("depth").join(format!("{name}.npy")), (h, w))?;
            if let Some(sem) = &sem {
                // The sky has no surface: its stored depth (the cap) is no distance to measure against.
                for (t, &c) in truth.iter_mut().zip(sem) {
                    if c == semantic::SKY {
                        *t = f32::NAN;
                        sky_pixels += 1;
                    }
                }
            }
            let f = depth_factor(model);
            let metres: Vec<f32> = first.iter().map(|&v| (v as f64 * f) as f32).collect();
            depth.add(&metres, &truth, f)?;
            for &t in truth.iter().filter(|t| t.is_finite() && **t > 0.0) {
                truth_sum += t as f64;
                truth_n += 1;
            }
        }
        progress();
    }
    if last_task.is_classes() && confusion.total() == 0 {
        return Err(Error::InvalidArgument(format!(
            "{}: no frame has a labelled pixel (every label is {UNLABELLED}): nothing to measure against",
            dir.display()
        )));
    }
    let metrics = last_task.is_classes().then(|| confusion.metrics());
    let report = |r: &reliability::Reliability| ReliabilityReport {
        ece: r.ece(),
        temperature: crate::model::temperature(&model.meta),
        bins: r.bins(),
    };
    Ok(Report {
        frames: frames.len(),
        size: (h, w),
        device,
        corruption: options.corruption.map(|c| c.to_string()),
        hvo: metrics.clone().filter(|_| last_task == Task::Hvo),
        hvo_hazards_not_h: (semantic_labels && last_task == Task::Hvo).then(|| hazard_confusion.metrics()),
        hazard: metrics.filter(|_| last_task == Task::Hazard),
        reliability: probabilities.then(|| report(&reliability)),
        reliability_hazards_not_h: (probabilities && semantic_labels && last_task == Task::Hvo).then(|| report(&reliability_target)),
        read_h_by_semantic: (semantic_labels && last_task == Task::Hvo).then(|| {
            semantic::NAMES
                .iter()
                .zip(&by_semantic)
                .map(|(n, r)| SemanticShare { class: n.to_string(), pixels: r[0], read_h: r[1] as f64 / r[0].max(1) as f64 })
                .collect()
        }),
        depth: (first_task == Task::Depth).then(|| depth.metrics(depth_factor(model), truth_sum / truth_n.max(1) as f64)),
        sky_pixels,
        seconds: start.elapsed().as_secs_f64(),
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::CLASS_UNKNOWN;

    /// A case small enough to work out by hand: 10 pixels.
    #[test]
    fn metrics_of_a_hand_computed_case() {
        // truth:     H H H H V V V O O O
        // predicted: H H H V V V O O O unknown
        let truth = [0, 0, 0, 0, 1, 1, 1, 2, 2, 2];
        let pred = [0, 0, 0, 1, 1, 1, 2, 2, 2, CLASS_UNKNOWN];
        let mut c = Confusion::default();
        c.add(&truth, &pred).unwrap();
        // H: TP 3, FP 0, FN 1, TN 6. V: TP 2, FP 1, FN 1, TN 6. O: TP 2, FP 1, FN 1, TN 6.
        assert_eq!(c.one_vs_rest(0), (3, 0, 1, 6));
        assert_eq!(c.one_vs_rest(1), (2, 1, 1, 6));
        assert_eq!(c.one_vs_rest(2), (2, 1, 1, 6));
        let m = c.metrics();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
        assert!(close(m.accuracy, (0.9 + 0.8 + 0.8) / 3.0), "{m:?}");
        assert!(close(m.precision, (1.0 + 2.0 / 3.0 + 2.0 / 3.0) / 3.0));
        assert!(close(m.recall, (0.75 + 2.0 / 3.0 + 2.0 / 3.0) / 3.0));
        assert!(close(m.miou, (0.75 + 0.5 + 0.5) / 3.0));
        assert!(close(m.pixel_accuracy, 0.7));
        let mut d = DepthSums::default();
        d.add(&[10.0, 12.0, 30.0, 5.0], &[10.0, 10.0, 20.0, f32::NAN], 100.0).unwrap();
        let dm = d.metrics(100.0, 13.3);
        assert!(close(dm.meters, 4.0) && close(dm.abs_rel, (0.0 + 0.2 + 0.5) / 3.0) && close(dm.delta_1_25, 2.0 / 3.0));
        assert!(close(dm.rmse_normalised, ((0.0 + 0.02f64 * 0.02 + 0.1 * 0.1) / 3.0).sqrt()));
        assert_eq!(dm.pixels, 3);
    }
}
