//! The out-of-domain guard measured (`eval --ood DIR`): the model's domain scores on a dataset's
//! frames (in the domain) and on folders of pictures that are not (`tools/guard/make_ood.py`,
//! `examples/ood_views.rs`: an `ood.json` listing files by kind): the share refused of each, and
//! the AUROC of the score ([`crate::guard::Domain::ratio`]) between the dataset and each kind and all of them.

use crate::engine::{Engine, EngineConfig, Output};
use crate::error::{Error, Result};
use crate::model::Model;
use serde::Serialize;
use std::path::Path;

/// What `eval --ood` reports.
#[derive(Clone, Debug, Serialize)]
pub struct DomainReport {
    /// The guard's threshold (from the model's metadata).
    pub threshold: f32,
    /// Its outlier head's logit threshold, when it has a head.
    pub outlier_threshold: Option<f32>,
    /// Frames of the dataset, and the share the guard refused.
    pub frames: usize,
    /// Share of the dataset's frames refused (false refusals).
    pub refused: f64,
    /// Per kind of picture that is not an aerial view: `(kind, pictures, share refused, AUROC)`.
    pub kinds: Vec<(String, usize, f64, f64)>,
    /// AUROC over every such picture against the dataset's frames.
    pub auroc: f64,
}

/// P(an out-of-domain score > an in-domain score), ties counted half.
pub fn auroc(inside: &[f32], outside: &[f32]) -> f64 {
    let mut sorted = inside.to_vec();
    sorted.sort_by(f32::total_cmp);
    let mut total = 0f64;
    for &o in outside {
        let below = sorted.partition_point(|&v| v < o);
        let equal = sorted[below..].partition_point(|&v| v <= o);
        total += below as f64 + 0.5 * equal as f64;
    }
    total / (inside.len().max(1) * outside.len().max(1)) as f64
}

/// The pictures of an `ood.json` folder by kind.
pub fn ood_pictures(dir: &Path) -> Result<Vec<(String, Vec<std::path::PathBuf>)>> {
    let path = dir.join("ood.json");
    let bytes = crate::files::read_limited(&path, 16 << 20)?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| Error::InvalidArgument(format!("{}: {e}", path.display())))?;
    let kinds = v["kinds"].as_object().ok_or_else(|| Error::InvalidArgument(format!("{}: expected an object 'kinds'", path.display())))?;
    kinds
        .iter()
        .map(|(k, files)| {
            let files = files
                .as_array()
                .ok_or_else(|| Error::InvalidArgument(format!("{}: '{k}': expected a list of files", path.display())))?
                .iter()
                .map(|f| {
                    f.as_str().map(|s| dir.join(s)).ok_or_else(|| Error::InvalidArgument(format!("{}: '{k}': file names", path.display())))
                })
                .collect::<Result<Vec<_>>>()?;
            Ok((k.clone(), files))
        })
        .collect()
}

/// Scores the dataset in `data` and every folder of `ood`; `progress` per picture.
pub fn evaluate(
    model: &Model,
    data: &Path,
    ood: &[std::path::PathBuf],
    config: &EngineConfig,
    progress: &dyn Fn(),
) -> Result<DomainReport> {
    if model.meta.guard.is_none() {
        return Err(Error::InvalidArgument(
            "--ood measures the out-of-domain guard: the model has none (safeuav calibrate fits one)".into(),
        ));
    }
    let (frames, (h, w)) = super::dataset(data)?;
    let mut engine = Engine::new(model, &EngineConfig { height: h, width: w, batch: 1, softmax: false, ..config.clone() })?;
    let mut out = vec![0f32; h * w * model.meta.out_channels];
    let mut score = |rgb: &[u8]| -> Result<crate::guard::Domain> {
        engine.infer(crate::Input::Rgb8 { data: rgb, row_stride: w * 3 }, Output::F32(&mut out))?;
        Ok(engine.domain().map(|d| d[0]).unwrap_or_default())
    };
    let mut inside = Vec::with_capacity(frames.len());
    let mut refused = 0;
    for name in &frames {
        let d = score(&super::read_rgb(&data.join("rgb").join(format!("{name}.png")), (h, w))?)?;
        inside.push(effective(&d));
        refused += usize::from(!d.in_domain);
        progress();
    }
    let mut kinds = Vec::new();
    let mut every = Vec::new();
    let threshold = model.meta.guard.as_ref().map_or(0.0, |g| g.threshold);
    for dir in ood {
        for (kind, files) in ood_pictures(dir)? {
            let mut scores = Vec::with_capacity(files.len());
            let mut out_refused = 0;
            for f in &files {
                // Pictures of any size are resized to the net's, as `infer` and `land` do.
                let d = score(&crate::images::load(f, h, w)?.rgb)?;
                scores.push(effective(&d));
                out_refused += usize::from(!d.in_domain);
                progress();
            }
            kinds.push((kind, files.len(), out_refused as f64 / files.len().max(1) as f64, auroc(&inside, &scores)));
            every.extend(scores);
        }
    }
    Ok(DomainReport {
        threshold,
        outlier_threshold: model.meta.guard.as_ref().and_then(|g| g.outlier.as_ref()).map(|o| o.threshold),
        frames: frames.len(),
        refused: refused as f64 / frames.len() as f64,
        kinds,
        auroc: auroc(&inside, &every),
    })
}

/// The score a frame ranks by: [`crate::guard::Domain::ratio`] (the distance over its threshold,
/// or the outlier head's odds over its threshold's when larger; infinite when featureless).
fn effective(d: &crate::guard::Domain) -> f32 {
    d.ratio()
}

#[cfg(test)]
mod tests {
    #[test]
    fn auroc_counts_pairs() {
        assert_eq!(super::auroc(&[1.0, 2.0], &[3.0, 4.0]), 1.0);
        assert_eq!(super::auroc(&[3.0, 4.0], &[1.0, 2.0]), 0.0);
        assert_eq!(super::auroc(&[1.0, 3.0], &[2.0, 3.0]), (1.0 + 1.5) / 4.0);
    }
}
