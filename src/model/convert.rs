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
    /// Input maps, e.g. `rgb,depth`.
    pub inputs: Option<String>,
    /// Colour order.
    pub color_order: Option<ColorOrder>,
    /// Normalisation.
    pub normalize: Option<Normalize>,
    /// Metres per output unit (depth models).
    pub depth_scale: Option<f32>,
}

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
    // A safetensors input may already carry our metadata: it is the default for every option.
    let prior = ModelMeta::from_map(&ck.metadata).ok();
    let task = match (opts.task, &prior) {
        (Some(t), _) => t,
        (None, Some(p)) => p.task,
        (None, None) => match found.out_channels {
            1 => Task::Depth,
            3 => Task::Hvo,
            n => return Err(e(bad("safeuav.task", "--task depth (1 output channel) or hvo (3)".into(), format!("{n} output channels")))),
        },
    };
    if task.out_channels() != found.out_channels {
        return Err(e(ModelError::ShapeMismatch {
            name: "finalConv.weight".into(),
            expected: vec![task.out_channels(), found.tensors["finalConv.weight"].shape[1], 1, 1],
            found: found.tensors["finalConv.weight"].shape.clone(),
        }));
    }
    let mut meta = prior
        .clone()
        .filter(|p| p.arch == found.arch && p.in_channels == found.in_channels)
        .unwrap_or_else(|| ModelMeta::new(found.arch, task, found.in_channels));
    meta.task = task;
    meta.out_channels = task.out_channels();
    if let Some(inputs) = &opts.inputs {
        meta.inputs = inputs
            .split(',')
            .map(|s| match s.trim() {
                "rgb" => Ok(InputMap::Rgb),
                "gray" => Ok(InputMap::Gray),
                "depth" => Ok(InputMap::Depth),
                "hvo" => Ok(InputMap::Hvo),
                other => Err(e(bad("safeuav.inputs", "maps from rgb, gray, depth, hvo".into(), other.into()))),
            })
            .collect::<Result<_>>()?;
    }
    if let Some(c) = opts.color_order {
        meta.color_order = c;
    }
    if let Some(n) = opts.normalize {
        meta.normalize = n;
    }
    meta.depth_scale = match task {
        Task::Hvo => None,
        Task::Depth => match opts.depth_scale.or(prior.as_ref().and_then(|p| p.depth_scale)) {
            Some(s) if s.is_finite() && s > 0.0 => Some(s),
            Some(s) => return Err(e(bad("safeuav.depth_scale", "a positive number of metres per output unit".into(), s.to_string()))),
            None => return Err(e(ModelError::MissingMetadata {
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
    let mut extra: BTreeMap<String, String> = meta.extra.clone();
    extra.insert("safeuav.source".into(), std::path::Path::new(source).file_name().map_or(source.into(), |f| f.to_string_lossy().into()));
    extra.insert("safeuav.source_sha256".into(), ck.sha256.clone());
    extra.insert("safeuav.source_format".into(), format!("{}, {layout}", ck.format));
    extra.insert("safeuav.converter".into(), format!("safeuav convert {}", env!("CARGO_PKG_VERSION")));
    meta.extra = extra;
    Model::new(meta, found.tensors).map_err(e)
}
