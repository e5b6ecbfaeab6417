//! Checkpoint to model file: the net found in the checkpoint, metadata from the options (or from a
//! safetensors input's own metadata), provenance, full validation.

use super::import::{find_net, Checkpoint, Layout};
use super::{ColorOrder, InputMap, Model, ModelMeta, Normalize, Task};
use crate::error::{Error, ModelError, Result};
use crate::net::Arch;
use std::collections::BTreeMap;

/// What `safeuav convert` may say about the model; `None` = inferred from the file.
#[derive(Clone, Debug, Default)]
pub struct ConvertOptions {
    /// Net (must match the file).
    pub arch: Option<Arch>,
    /// Task (its output channels must match the file).
    pub task: Option<Task>,
    /// Input channels (must match the file).
    pub in_channels: Option<usize>,
    /// Input maps, e.g. `rgb,depth` (see [`InputMap::parse_list`]).
    pub inputs: Option<String>,
    /// Colour order.
    pub color_order: Option<ColorOrder>,
    /// Normalisation.
    pub normalize: Option<Normalize>,
    /// Metres per output unit (depth models).
    pub depth_scale: Option<f32>,
    /// Provenance to record (training command, datasets, validation metrics, ...): any key but the
    /// engine's own (`safeuav.arch`, ...) and the converter's (`safeuav.source`, ...).
    pub metadata: BTreeMap<String, String>,
}

/// The provenance keys `convert` writes itself.
const CONVERTER_KEYS: [&str; 4] = ["safeuav.source", "safeuav.source_sha256", "safeuav.source_format", "safeuav.converter"];

fn bad(key: &str, expected: String, found: String) -> ModelError {
    ModelError::BadMetadata { key: key.into(), expected, found }
}

/// Builds a validated model from a checkpoint. `source` names the file in the provenance.
pub fn convert(ck: &Checkpoint, source: &str, opts: &ConvertOptions) -> Result<Model> {
    let e = |error| Error::Model { path: source.to_string(), error };
    let found = find_net(ck, opts.arch).map_err(e)?;
    if let Some(cin) = opts.in_channels {
        if cin != found.in_channels {
            let name = if found.arch == Arch::Large { "downBlock1.conv1.weight".to_string() } else { "down1.weight".to_string() };
            return Err(e(ModelError::ShapeMismatch {
                expected: vec![found.tensors[&name].shape[0], cin, 3, 3],
                found: found.tensors[&name].shape.clone(),
                name,
            }));
        }
    }
    // A safetensors input may already carry our metadata: each of its keys is the default for its
    // option. A malformed key that no option replaces is an error naming it, never dropped.
    let prior = &ck.metadata;
    fn parsed<T: std::str::FromStr>(key: &str, value: &str, expected: &str) -> Result<T, ModelError> {
        value.parse().map_err(|_| bad(key, expected.into(), value.into()))
    }
    let task = match (opts.task, prior.get("safeuav.task")) {
        (Some(t), _) => t,
        (None, Some(v)) => parsed("safeuav.task", v, "depth, hvo or hazard (or give --task)").map_err(e)?,
        (None, None) => match found.out_channels {
            1 => Task::Depth,
            3 => Task::Hvo,
            n => {
                return Err(e(bad(
                    "safeuav.task",
                    "--task depth (1 output channel), hvo or hazard (3)".into(),
                    format!("{n} output channels"),
                )))
            }
        },
    };
    if task.out_channels() != found.out_channels {
        return Err(e(ModelError::ShapeMismatch {
            name: "finalConv.weight".into(),
            expected: vec![task.out_channels(), found.tensors["finalConv.weight"].shape[1], 1, 1],
            found: found.tensors["finalConv.weight"].shape.clone(),
        }));
    }
    let mut meta = ModelMeta::new(found.arch, task, found.in_channels);
    meta.inputs = match (&opts.inputs, prior.get("safeuav.inputs")) {
        (Some(v), _) | (None, Some(v)) => InputMap::parse_list(v).map_err(e)?,
        (None, None) => meta.inputs,
    };
    meta.color_order = match (opts.color_order, prior.get("safeuav.color_order")) {
        (Some(c), _) => c,
        (None, Some(v)) => parsed("safeuav.color_order", v, "rgb or bgr (or give --color-order)").map_err(e)?,
        (None, None) => meta.color_order,
    };
    meta.normalize = match (opts.normalize, prior.get("safeuav.normalize")) {
        (Some(n), _) => n,
        (None, Some(v)) => parsed("safeuav.normalize", v, "div255 or minmax-frame (or give --normalize)").map_err(e)?,
        (None, None) => meta.normalize,
    };
    let positive = |s: f32| {
        if s.is_finite() && s > 0.0 {
            Ok(s)
        } else {
            Err(e(bad("safeuav.depth_scale", "a positive number of metres per output unit".into(), s.to_string())))
        }
    };
    meta.depth_scale = match task {
        Task::Hvo | Task::Hazard => {
            if let Some(s) = opts.depth_scale {
                return Err(e(bad(
                    "--depth-scale",
                    format!("no depth scale: it applies to depth models, and this is a {} model", task.name()),
                    s.to_string(),
                )));
            }
            None
        }
        Task::Depth => match (opts.depth_scale, prior.get("safeuav.depth_scale")) {
            (Some(s), _) => Some(positive(s)?),
            (None, Some(v)) => Some(positive(
                parsed("safeuav.depth_scale", v, "a positive number of metres per output unit (or give --depth-scale)").map_err(e)?,
            )?),
            (None, None) => return Err(e(ModelError::MissingMetadata {
                key: "safeuav.depth_scale",
                expected:
                    "--depth-scale X: metres per output unit, which checkpoints do not store (e.g. 323.485 for the full SafeUAV dataset)",
            })),
        },
    };
    let layout = match &found.layout {
        Layout::Named(p) if p.is_empty() => "state_dict names".to_string(),
        Layout::Named(p) => format!("state_dict names under '{p}'"),
        Layout::Positional => "reference `weights` list, by registration order".to_string(),
    };
    let mut extra: BTreeMap<String, String> = super::meta::extra_keys(prior);
    extra.insert("safeuav.source".into(), std::path::Path::new(source).file_name().map_or(source.into(), |f| f.to_string_lossy().into()));
    extra.insert("safeuav.source_sha256".into(), ck.sha256.clone());
    extra.insert("safeuav.source_format".into(), format!("{}, {layout}", ck.format));
    extra.insert("safeuav.converter".into(), format!("safeuav convert {}", env!("CARGO_PKG_VERSION")));
    for (k, v) in &opts.metadata {
        let reserved =
            super::meta::KEYS.contains(&k.as_str()) || crate::guard::KEYS.contains(&k.as_str()) || k.starts_with("safeuav.guard.");
        if reserved || CONVERTER_KEYS.contains(&k.as_str()) || k.is_empty() {
            return Err(e(bad(
                k,
                "a provenance key other than the engine's own (safeuav.arch, the calibration's safeuav.temperature and \
                 safeuav.guard.*, ...) and the converter's (safeuav.source, ...), which convert and calibrate set"
                    .into(),
                format!("--meta {k}"),
            )));
        }
        extra.insert(k.clone(), v.clone());
    }
    meta.extra = extra;
    // A calibrated model file re-converted (another dtype, colour order...) keeps its calibration
    // when its net is the same; a checkpoint has none.
    if let Ok(prior_meta) = super::meta::ModelMeta::from_map(prior) {
        if (prior_meta.arch, prior_meta.in_channels, prior_meta.out_channels, prior_meta.task)
            == (meta.arch, meta.in_channels, meta.out_channels, meta.task)
        {
            meta.temperature = prior_meta.temperature;
            meta.guard = prior_meta.guard;
        }
    }
    Model::new(meta, found.tensors).map_err(e)
}
