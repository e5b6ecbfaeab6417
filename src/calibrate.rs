//! Calibration of a model on a validation split (`safeuav calibrate`): the softmax temperature
//! that makes its class probabilities honest, and the out-of-domain guard's statistics.
//!
//! Temperature: by default the T minimising the expected calibration error (15 bins, top label:
//! the figure `eval` reports and the target) over the labelled pixels of the validation
//! frames (a sample of them: every `PIXEL_STEP`-th row and column), found on a log grid over
//! [`MIN_TEMPERATURE`, `MAX_TEMPERATURE`] then refined (the ECE is not smooth in T); or the T
//! minimising their mean negative log-likelihood, by golden-section search over log T (the NLL is
//! convex in 1/T). Measured on the shipped world-v2 HVO model: the NLL's T (0.769) left ECE 0.019
//! on v2-val and 0.018 on v1-val, the ECE's (0.72) 0.014 and 0.011. Guard: a Gaussian over the pooled features of the fitting frames
//! and a threshold refusing the asked share of the validation frames ([`crate::guard::Guard::fit`]).

use crate::engine::{softmax_at, Engine, EngineConfig, Output};
use crate::error::{Error, Result};
use crate::guard::Guard;
use crate::model::{Model, Task, MAX_TEMPERATURE, MIN_TEMPERATURE};
use std::path::Path;

/// Every this many rows and columns a pixel enters the temperature fit.
pub const PIXEL_STEP: usize = 4;

/// What the temperature minimises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Objective {
    /// The expected calibration error (15 bins, top label).
    #[default]
    Ece,
    /// The mean negative log-likelihood of the true class.
    Nll,
}

impl std::str::FromStr for Objective {
    type Err = Error;
    fn from_str(s: &str) -> Result<Objective> {
        match s {
            "ece" => Ok(Objective::Ece),
            "nll" => Ok(Objective::Nll),
            _ => Err(Error::InvalidArgument(format!("the temperature's objective must be ece or nll, found '{s}'"))),
        }
    }
}

/// Logits of sampled pixels and their true classes, for the temperature.
#[derive(Default)]
pub struct Samples {
    /// `[n, classes]`.
    pub logits: Vec<f32>,
    /// `[n]`.
    pub truth: Vec<u8>,
    /// Classes per pixel.
    pub classes: usize,
}

impl Samples {
    /// Mean negative log-likelihood of the truth at `1 / T = inv`.
    pub fn nll(&self, inv: f32) -> f64 {
        let c = self.classes;
        let mut p = [0f32; 8];
        let mut total = 0f64;
        for (l, &t) in self.logits.chunks_exact(c).zip(&self.truth) {
            p[..c].copy_from_slice(l);
            softmax_at(&mut p[..c], inv);
            total -= (p[t as usize].max(1e-12) as f64).ln();
        }
        total / self.truth.len().max(1) as f64
    }

    /// Expected calibration error (15 bins, top label) at `1 / T = inv`, as `eval` measures it.
    pub fn ece(&self, inv: f32) -> f64 {
        let c = self.classes;
        let mut p = [0f32; 8];
        let mut r = crate::eval::reliability::Reliability::default();
        for (l, &t) in self.logits.chunks_exact(c).zip(&self.truth) {
            p[..c].copy_from_slice(l);
            softmax_at(&mut p[..c], inv);
            r.add(&p[..c], t);
        }
        r.ece()
    }

    /// The temperature minimising `objective`.
    pub fn fit(&self, objective: Objective) -> Result<f32> {
        match objective {
            Objective::Nll => self.temperature(),
            Objective::Ece => self.temperature_by_ece(),
        }
    }

    /// The T of least ECE: a grid of 1.5 % steps over log T, then steps of 0.1 % around the best.
    pub fn temperature_by_ece(&self) -> Result<f32> {
        if self.truth.is_empty() {
            return Err(Error::InvalidArgument("calibration: no labelled pixel to fit a temperature on".into()));
        }
        let (a, b) = ((MIN_TEMPERATURE as f64).ln(), (MAX_TEMPERATURE as f64).ln());
        let ece = |lt: f64| self.ece((-lt).exp() as f32);
        let best = |candidates: &mut dyn Iterator<Item = f64>, start: (f64, f64)| {
            candidates.map(|lt| (lt, ece(lt))).fold(start, |m, v| if v.1 < m.1 { v } else { m })
        };
        // T = 1 (the model as it is) is a candidate: calibration never makes the ECE worse.
        let n = ((b - a) / 0.015).ceil() as usize;
        let coarse = best(&mut (0..=n).map(|i| a + (b - a) * i as f64 / n as f64), (0.0, ece(0.0)));
        let (fine, _) = best(&mut (0..=30).map(|i| (coarse.0 - 0.015 + 0.001 * i as f64).clamp(a, b)), coarse);
        Ok(fine.exp() as f32)
    }

    /// The fitted temperature: golden-section search of the NLL over log T.
    pub fn temperature(&self) -> Result<f32> {
        if self.truth.is_empty() {
            return Err(Error::InvalidArgument("calibration: no labelled pixel to fit a temperature on".into()));
        }
        let (mut a, mut b) = ((MIN_TEMPERATURE as f64).ln(), (MAX_TEMPERATURE as f64).ln());
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let f = |lt: f64| self.nll((-lt).exp() as f32);
        let (mut x1, mut x2) = (b - g * (b - a), a + g * (b - a));
        let (mut f1, mut f2) = (f(x1), f(x2));
        for _ in 0..60 {
            if f1 < f2 {
                (b, x2, f2) = (x2, x1, f1);
                x1 = b - g * (b - a);
                f1 = f(x1);
            } else {
                (a, x1, f1) = (x1, x2, f2);
                x2 = a + g * (b - a);
                f2 = f(x2);
            }
        }
        Ok(((a + b) / 2.0).exp() as f32)
    }
}

/// What one pass over a dataset gathers: each frame's guard features, and sampled logits.
#[derive(Default)]
pub struct Pass {
    /// One feature vector per frame.
    pub features: Vec<Vec<f32>>,
    /// Where each folder's frames end in `features` (a folder is a world or split: the guard's
    /// threshold holds each to the refusal share, so a small world is not hidden by a big one).
    pub folders: Vec<usize>,
    /// Sampled pixels (class models).
    pub samples: Samples,
}

impl Pass {
    /// Adds another folder's frames and pixels (the same model, so the same classes).
    pub fn append(&mut self, mut other: Pass) {
        let start = self.features.len();
        let ends = if other.folders.is_empty() { vec![other.features.len()] } else { other.folders.clone() };
        self.folders.extend(ends.iter().map(|e| start + e));
        self.features.append(&mut other.features);
        self.samples.logits.append(&mut other.samples.logits);
        self.samples.truth.append(&mut other.samples.truth);
        self.samples.classes = self.samples.classes.max(other.samples.classes);
    }
}

/// The true classes of a frame for a class model: HVO labels, or the semantic map's codes turned
/// into the hazard classes (other / water / avoid). With semantic labels (world v2) an HVO model's
/// truth is the target it is trained for, a hazard's pixels never H ([`crate::eval::hazard_targets`]):
/// its P(H) means "horizontal and not a person, vehicle, pole, facade or tree", and the temperature
/// should make that probability honest, not the geometric label's (under which its confident V on a
/// car is a confident error; `eval` reports the ECE against both).
pub fn truth_of(task: Task, dir: &Path, name: &str, (h, w): (usize, usize), semantic: bool) -> Result<Vec<u8>> {
    let codes = || crate::eval::read_class_png(&dir.join("semantic").join(format!("{name}.png")), (h, w), 254);
    match task {
        Task::Hvo => {
            let labels = crate::eval::read_labels(&dir.join("hvo").join(format!("{name}.png")), (h, w))?;
            if !semantic {
                return Ok(labels);
            }
            Ok(crate::eval::hazard_targets(&labels, &codes()?))
        }
        Task::Hazard => Ok(codes()?.iter().map(|&c| crate::eval::hazard_class(c)).collect()),
        Task::Depth => Err(Error::InvalidArgument("a depth model has no classes".into())),
    }
}

/// Runs `model` over the frames of the dataset in `dir` (at most `limit`), gathering features and
/// (for class models, when `sample`) sampled logits with their truth; `progress` per frame.
pub fn gather(model: &Model, dir: &Path, config: &EngineConfig, limit: usize, sample: bool, progress: &dyn Fn()) -> Result<Pass> {
    let (frames, (h, w)) = crate::eval::dataset(dir)?;
    let config = EngineConfig { height: h, width: w, batch: 1, softmax: false, features: true, ..config.clone() };
    // Calibration measures the model as it is, not as an earlier calibration scaled it.
    let mut bare = model.clone();
    bare.meta.temperature = None;
    bare.meta.guard = None;
    let mut engine = Engine::new(&bare, &config)?;
    let c = engine.output_shape().2;
    let mut out = vec![0f32; h * w * c];
    let mut pass = Pass { features: Vec::new(), folders: Vec::new(), samples: Samples { classes: c, ..Default::default() } };
    let task = model.meta.task;
    let semantic = sample && task.is_classes() && crate::eval::has_semantic(dir)?;
    for name in frames.iter().take(limit) {
        let rgb = crate::eval::read_rgb(&dir.join("rgb").join(format!("{name}.png")), (h, w))?;
        engine.infer(crate::Input::Rgb8 { data: &rgb, row_stride: w * 3 }, Output::F32(&mut out))?;
        pass.features.push(engine.features().map(<[f32]>::to_vec).unwrap_or_default());
        if sample && task.is_classes() {
            let truth = truth_of(task, dir, name, (h, w), semantic)?;
            for y in (0..h).step_by(PIXEL_STEP) {
                for x in (0..w).step_by(PIXEL_STEP) {
                    let i = y * w + x;
                    if (truth[i] as usize) < c {
                        pass.samples.logits.extend_from_slice(&out[i * c..(i + 1) * c]);
                        pass.samples.truth.push(truth[i]);
                    }
                }
            }
        }
        progress();
    }
    pass.folders.push(pass.features.len());
    Ok(pass)
}

/// The guard's features of the pictures of each `ood.json` folder of `dirs` (pictures that are not
/// aerial views: what the outlier head learns to refuse), one group per folder, at `size`
/// (resized when they differ). A picture the engine refuses whatever its features say (featureless,
/// or without colour for a colour model: [`crate::guard::MIN_CONTRAST`], [`crate::guard::MIN_CHROMA`])
/// is left out: the head need not spend itself on it. Returns the groups and how many were left out.
pub fn gather_pictures(
    model: &Model,
    dirs: &[std::path::PathBuf],
    config: &EngineConfig,
    (h, w): (usize, usize),
    progress: &dyn Fn(),
) -> Result<(Vec<Vec<Vec<f32>>>, usize)> {
    let config = EngineConfig { height: h, width: w, batch: 1, softmax: false, features: true, ..config.clone() };
    let mut bare = model.clone();
    bare.meta.temperature = None;
    bare.meta.guard = None;
    let colour = !bare.meta.gray_input();
    let mut engine = Engine::new(&bare, &config)?;
    let (_, _, c) = engine.output_shape();
    let mut out = vec![0f32; h * w * c];
    let (mut groups, mut skipped) = (Vec::new(), 0);
    for dir in dirs {
        let mut features = Vec::new();
        for (_, files) in crate::eval::domain::ood_pictures(dir)? {
            for f in files {
                progress();
                let rgb = crate::images::load(&f, h, w)?.rgb;
                if crate::guard::contrast_rgb8(&rgb, h, w, w * 3) < crate::guard::MIN_CONTRAST
                    || (colour && crate::guard::chroma_rgb8(&rgb, h, w, w * 3) < crate::guard::MIN_CHROMA)
                {
                    skipped += 1;
                    continue;
                }
                engine.infer(crate::Input::Rgb8 { data: &rgb, row_stride: w * 3 }, Output::F32(&mut out))?;
                features.push(engine.features().map(<[f32]>::to_vec).unwrap_or_default());
            }
        }
        if features.is_empty() {
            return Err(Error::InvalidArgument(format!(
                "{}: expected pictures the guard judges by their features, found none (every one featureless or without colour)",
                dir.display()
            )));
        }
        groups.push(features);
    }
    Ok((groups, skipped))
}

/// The smallest value keeping a share `1 - refuse` of `scores` at or below it (infinite when a
/// score is NaN and would have to be kept).
fn keeping(mut scores: Vec<f32>, refuse: f64) -> f32 {
    if scores.is_empty() {
        return f32::MIN;
    }
    scores.iter_mut().filter(|v| v.is_nan()).for_each(|v| *v = f32::INFINITY);
    scores.sort_by(f32::total_cmp);
    let keep = ((1.0 - refuse) * scores.len() as f64).ceil() as usize;
    scores[keep.clamp(1, scores.len()) - 1]
}

/// Sets the guard's thresholds so that no validation folder has more than `refuse` of its frames
/// refused by the two tests together: each test is set to refuse a share `s` of every folder
/// (the largest of the folders' thresholds: pooled, the refusals allowed could all fall on one
/// world, and the other would be refused more often than asked), `s` lowered from `refuse` in twentieths until the
/// union is within it (the same as the distance alone at `refuse` without an outlier head).
fn set_thresholds(guard: &mut Guard, val: &Pass, refuse: f64) {
    // A pass without folder ends is one folder.
    let ends = if val.folders.is_empty() { vec![val.features.len()] } else { val.folders.clone() };
    let folders: Vec<&[Vec<f32>]> = {
        let mut start = 0;
        ends.iter()
            .map(|&end| {
                let part = &val.features[start.min(end)..end.min(val.features.len())];
                start = end;
                part
            })
            .filter(|p| !p.is_empty())
            .collect()
    };
    let mut share = refuse;
    loop {
        let distance = folders.iter().map(|p| keeping(p.iter().map(|f| guard.distance(f)).collect(), share)).fold(f32::MIN, f32::max);
        guard.threshold = distance.max(f32::MIN_POSITIVE);
        if let Some(o) = guard.outlier.clone() {
            let logit =
                folders.iter().map(|p| keeping(p.iter().map(|f| o.logit(&guard.mean, f)).collect(), share)).fold(f32::MIN, f32::max);
            guard.outlier.as_mut().expect("checked").threshold = logit;
        }
        let within = |p: &&[Vec<f32>]| p.iter().filter(|f| !guard.judge(f).in_domain).count() as f64 / p.len() as f64 <= refuse + 1e-12;
        if share <= 0.0 || folders.iter().all(within) {
            return;
        }
        share = (share - refuse / 20.0).max(0.0);
    }
}

/// The share of each validation folder's frames the guard refuses.
fn refused_per_folder(guard: &Guard, val: &Pass) -> Vec<f64> {
    let mut start = 0;
    let mut shares = Vec::new();
    for &end in &val.folders {
        let part = &val.features[start.min(end)..end.min(val.features.len())];
        shares.push(part.iter().filter(|f| !guard.judge(f).in_domain).count() as f64 / part.len().max(1) as f64);
        start = end;
    }
    shares
}

/// The calibrated copy of `model`: temperature (class models) and guard, with provenance.
pub struct Calibrated {
    /// The model with `safeuav.temperature` and `safeuav.guard.*` set.
    pub model: Model,
    /// The fitted temperature (None for depth models).
    pub temperature: Option<f32>,
    /// NLL of the validation sample before and after.
    pub nll: Option<(f64, f64)>,
    /// ECE of the validation sample before and after.
    pub ece: Option<(f64, f64)>,
    /// Share of validation frames the guard refuses.
    pub refused: f64,
    /// The same per validation folder (each at most the share asked).
    pub refused_per_folder: Vec<f64>,
}

/// What a calibration is fitted on, each set by its role. Named, as `inliers` and `outliers`
/// have one type and a call that swapped them would compile and fit the head backwards.
pub struct Sets<'a> {
    /// The fitting frames: the guard's Gaussian.
    pub fit: &'a Pass,
    /// The validation frames: the thresholds and the temperature.
    pub val: &'a Pass,
    /// Real aerial frames' features in groups, on the inside of the outlier head's fit.
    pub inliers: &'a [Vec<Vec<f32>>],
    /// Non-aerial pictures' features in groups of equal weight, on its outside.
    pub outliers: &'a [Vec<Vec<f32>>],
}

/// Fits the guard on `sets.fit` (and its outlier head against `sets.outliers` when there are any,
/// with `sets.inliers` on the inside: [`crate::guard::Outlier::fit`]), its thresholds and the
/// temperature on `sets.val`.
pub fn calibrate(model: &Model, sets: Sets, refuse: f64, objective: Objective, provenance: serde_json::Value) -> Result<Calibrated> {
    let Sets { fit, val, inliers, outliers } = sets;
    if !(0.0..0.5).contains(&refuse) {
        return Err(Error::InvalidArgument(format!("calibration: the share refused must be in [0, 0.5), found {refuse}")));
    }
    // Shrinkage of the covariance towards its diagonal, by how few frames there are for the
    // dimensions (d / (d + n): about 0.14 for 320 features over 2,000 frames, nearly diagonal
    // for a few dozen), as a covariance estimated from fewer frames than dimensions is singular.
    let d = fit.features.first().map_or(1, Vec::len) as f64;
    let shrink = (d / (d + fit.features.len() as f64)).clamp(0.05, 1.0);
    let mut guard = Guard::fit(&fit.features, &val.features, shrink, refuse, String::new())?;
    if outliers.iter().any(|g| !g.is_empty()) {
        guard.outlier = Some(crate::guard::Outlier::fit(&fit.features, inliers, outliers, crate::guard::outlier::LAMBDA)?);
    }
    set_thresholds(&mut guard, val, refuse);
    if !guard.threshold.is_finite() || guard.outlier.as_ref().is_some_and(|o| !o.threshold.is_finite()) {
        return Err(Error::InvalidArgument(
            "calibration: a validation frame's features are not finite, so no threshold keeps it: check the --data frames".into(),
        ));
    }
    let per_folder = refused_per_folder(&guard, val);
    let refused = val.features.iter().filter(|f| !guard.judge(f).in_domain).count() as f64 / val.features.len() as f64;
    let mut out = model.clone();
    let (temperature, nll, ece) = if model.meta.task.is_classes() {
        let t = val.samples.fit(objective)?;
        let s = &val.samples;
        (Some(t), Some((s.nll(1.0), s.nll(1.0 / t))), Some((s.ece(1.0), s.ece(1.0 / t))))
    } else {
        (None, None, None)
    };
    let mut prov = provenance;
    prov["fit_frames"] = serde_json::json!(fit.features.len());
    prov["shrinkage"] = serde_json::json!(shrink);
    prov["val_frames"] = serde_json::json!(val.features.len());
    prov["outlier_pictures"] = serde_json::json!(outliers.iter().map(Vec::len).sum::<usize>());
    prov["outlier_pictures_per_folder"] = serde_json::json!(outliers.iter().map(Vec::len).collect::<Vec<_>>());
    prov["inlier_pictures_per_folder"] = serde_json::json!(inliers.iter().map(Vec::len).collect::<Vec<_>>());
    prov["val_refused"] = serde_json::json!(refused);
    prov["val_refused_per_folder"] = serde_json::json!(per_folder);
    if let (Some(t), Some((a, b)), Some((c, d))) = (temperature, nll, ece) {
        prov["temperature"] = serde_json::json!(t);
        prov["temperature_objective"] = serde_json::json!(if objective == Objective::Ece { "ece" } else { "nll" });
        prov["val_nll_before"] = serde_json::json!(a);
        prov["val_nll_after"] = serde_json::json!(b);
        prov["val_ece_before"] = serde_json::json!(c);
        prov["val_ece_after"] = serde_json::json!(d);
    }
    guard.fit = prov.to_string();
    out.meta.temperature = temperature;
    out.meta.guard = Some(guard);
    Ok(Calibrated { model: out, temperature, nll, ece, refused, refused_per_folder: per_folder })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small world among a big one: pooled, the 1 % of refusals allowed all fall on the small
    /// world's frames (here a tenth of it); per folder, neither refuses more than asked.
    #[test]
    fn each_validation_folder_refuses_at_most_the_share_asked() {
        let frame = |x: f32, y: f32| vec![x, y];
        let fit: Vec<Vec<f32>> = (0..400).map(|i| frame((i % 20) as f32 / 10.0 - 1.0, (i / 20) as f32 / 10.0 - 1.0)).collect();
        let mut val = Pass::default();
        let big: Vec<Vec<f32>> = (0..1000).map(|i| frame(((i % 7) as f32 - 3.0) * 0.1, ((i % 5) as f32 - 2.0) * 0.1)).collect();
        let small: Vec<Vec<f32>> = (0..50).map(|i| frame(1.5 + (i % 5) as f32 * 0.1, 1.5)).collect();
        val.append(Pass { features: big, ..Default::default() });
        val.append(Pass { features: small, ..Default::default() });
        assert_eq!(val.folders, vec![1000, 1050]);
        let mut guard = Guard::fit(&fit, &val.features, 0.0, 0.01, "{}".into()).unwrap();
        let pooled = refused_per_folder(&guard, &val);
        assert!(pooled[1] > 0.1, "pooled threshold: {pooled:?}");
        set_thresholds(&mut guard, &val, 0.01);
        let shares = refused_per_folder(&guard, &val);
        assert!(shares.iter().all(|&s| s <= 0.01), "{shares:?}");
    }

    /// With an outlier head refusing other frames than the distance does, each test alone at 1 %
    /// would refuse about 2 %: the thresholds are raised together until the union is within 1 %.
    #[test]
    fn the_distance_and_the_head_together_refuse_at_most_the_share_asked() {
        let mut rng = crate::model::seeded::SplitMix64(5);
        let mut rnd = || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        let fit: Vec<Vec<f32>> = (0..500).map(|_| vec![rnd(), rnd()]).collect();
        let mut val = Pass::default();
        val.append(Pass { features: (0..1000).map(|_| vec![rnd(), rnd()]).collect(), ..Default::default() });
        let mut guard = Guard::fit(&fit, &val.features, 0.0, 0.01, "{}".into()).unwrap();
        // A head that reads the first feature only, a direction the distance shares with the second.
        guard.outlier = Some(crate::guard::Outlier { weights: vec![-1.0, 0.0], bias: 0.0, threshold: 0.0 });
        set_thresholds(&mut guard, &val, 0.01);
        let refused = refused_per_folder(&guard, &val)[0];
        assert!((0.005..=0.01).contains(&refused), "{refused}");
        let o = guard.outlier.as_ref().unwrap();
        let head_alone = val.features.iter().filter(|f| o.logit(&guard.mean, f) > o.threshold).count();
        assert!(head_alone > 0, "the head refuses nothing: its threshold {}", o.threshold);
    }
}
