//! Model files: safetensors with PyTorch state_dict names and the metadata of DESIGN.md §4.
//!
//! [`Model::from_bytes`] validates everything before anything runs: every tensor the plan names is
//! present with its shape, none is extra, all are f32 or f16 and finite, and the metadata is complete
//! and consistent.

mod convert;
mod import;
mod meta;
pub mod seeded;
mod weights;

pub use crate::numeric::DType;
pub use convert::{convert, ConvertOptions};
pub use import::{find_net, read_checkpoint, Checkpoint, Found, Layout, RawTensor};
pub use meta::{ColorOrder, InputMap, ModelMeta, Normalize, Task, FORMAT_VERSION};
pub use weights::{layer_weights, ConvWeights};

use crate::error::{Error, ModelError, Result};
use crate::net::{NetConfig, Plan};
use safetensors::tensor::{Dtype, TensorView};
use std::collections::BTreeMap;
use std::path::Path;

/// One parameter tensor, values widened to f32 (exactly, for f16 files).
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// PyTorch shape.
    pub shape: Vec<usize>,
    /// How the file stores it.
    pub dtype: DType,
    /// Row-major values.
    pub values: Vec<f32>,
}

/// A validated model: metadata plus every parameter of its net.
#[derive(Clone, Debug)]
pub struct Model {
    /// What the file declares.
    pub meta: ModelMeta,
    /// Parameters by state_dict name.
    pub tensors: BTreeMap<String, Tensor>,
}

fn model_err(path: &str, error: ModelError) -> Error {
    Error::Model { path: path.to_string(), error }
}

impl Model {
    /// Reads and validates a model file.
    pub fn load(path: impl AsRef<Path>) -> Result<Model> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Model::from_bytes(&bytes, &path.display().to_string())
    }

    /// Parses and validates a model file held in memory; `label` names it in errors.
    pub fn from_bytes(bytes: &[u8], label: &str) -> Result<Model> {
        let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| model_err(label, ModelError::Format(e.to_string())))?;
        let (_, header) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| model_err(label, ModelError::Format(e.to_string())))?;
        let map: BTreeMap<String, String> = header.metadata().clone().unwrap_or_default().into_iter().collect();
        let meta = ModelMeta::from_map(&map).map_err(|e| model_err(label, e))?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let t = read_tensor(&name, &view).map_err(|e| model_err(label, e))?;
            tensors.insert(name, t);
        }
        let model = Model { meta, tensors };
        model.validate().map_err(|e| model_err(label, e))?;
        Ok(model)
    }

    /// Builds a model from parts and validates it.
    pub fn new(meta: ModelMeta, tensors: BTreeMap<String, Tensor>) -> Result<Model, ModelError> {
        let model = Model { meta, tensors };
        model.validate()?;
        Ok(model)
    }

    /// A model with seeded weights (see [`seeded`]): runs like a trained one, predicts nothing useful.
    pub fn seeded(mut meta: ModelMeta, seed: u64, dtype: DType) -> Result<Model> {
        let plan = Plan::new(NetConfig::new(meta.arch, meta.in_channels, meta.out_channels).with_size(8, 8, 1))?;
        meta.extra.insert("safeuav.source".into(), format!("seeded weights, seed {seed}: output is meaningless"));
        let tensors = seeded::seeded_params(&plan, seed)
            .into_iter()
            .map(|(name, shape, values)| {
                let values = match dtype {
                    DType::F32 => values,
                    DType::F16 => values.into_iter().map(|v| half::f16::from_f32(v).to_f32()).collect(),
                };
                (name, Tensor { shape, dtype, values })
            })
            .collect();
        Model::new(meta, tensors).map_err(|e| model_err("<seeded>", e))
    }

    /// The plan of this model's net at a size and batch.
    pub fn plan(&self, height: usize, width: usize, batch: usize) -> Result<Plan> {
        let m = &self.meta;
        Ok(Plan::new(NetConfig::new(m.arch, m.in_channels, m.out_channels).with_size(height, width, batch))?)
    }

    /// Checks the tensors against the net the metadata names.
    pub fn validate(&self) -> Result<(), ModelError> {
        self.meta.check()?;
        let m = &self.meta;
        let config = NetConfig::new(m.arch, m.in_channels, m.out_channels).with_size(8, 8, 1);
        let plan = Plan::new(config).map_err(|e| ModelError::BadMetadata {
            key: "safeuav.in_channels / safeuav.out_channels".into(),
            expected: "channels the nets support".into(),
            found: e.to_string(),
        })?;
        for spec in plan.params() {
            let t = self
                .tensors
                .get(&spec.name)
                .ok_or_else(|| ModelError::MissingTensor { name: spec.name.clone(), expected: spec.shape.clone() })?;
            if t.shape != spec.shape {
                return Err(ModelError::ShapeMismatch { name: spec.name.clone(), expected: spec.shape.clone(), found: t.shape.clone() });
            }
            if let Some((index, &value)) = t.values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(ModelError::NonFinite { name: spec.name.clone(), index, value });
            }
        }
        if let Some((name, t)) = self.tensors.iter().find(|(n, _)| !plan.params().any(|s| &s.name == *n)) {
            return Err(ModelError::UnexpectedTensor { name: name.clone(), found: t.shape.clone(), arch: m.arch.to_string() });
        }
        Ok(())
    }

    /// A parameter by name (present after validation).
    pub fn tensor(&self, name: &str) -> &Tensor {
        &self.tensors[name]
    }

    /// Total parameter count.
    pub fn param_count(&self) -> usize {
        self.tensors.values().map(|t| t.values.len()).sum()
    }

    /// The safetensors bytes of this model, tensors stored as `dtype`.
    pub fn to_bytes(&self, dtype: DType) -> Result<Vec<u8>> {
        let data: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(name, t)| {
                let bytes = match dtype {
                    DType::F32 => t.values.iter().flat_map(|v| v.to_le_bytes()).collect(),
                    DType::F16 => t.values.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect(),
                };
                (name.clone(), t.shape.clone(), bytes)
            })
            .collect();
        let st_dtype = match dtype {
            DType::F32 => Dtype::F32,
            DType::F16 => Dtype::F16,
        };
        let views = data
            .iter()
            .map(|(n, s, b)| TensorView::new(st_dtype, s.clone(), b).map(|v| (n.clone(), v)))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::InvalidArgument(format!("cannot serialise tensors: {e}")))?;
        let meta = self.meta.to_map().into_iter().collect();
        safetensors::serialize(views, Some(meta)).map_err(|e| Error::InvalidArgument(format!("cannot serialise model: {e}")))
    }

    /// Writes the model atomically: a temporary file beside `path`, renamed over it when complete.
    pub fn save(&self, path: impl AsRef<Path>, dtype: DType) -> Result<()> {
        write_atomic(path.as_ref(), &self.to_bytes(dtype)?)
    }
}

fn read_tensor(name: &str, view: &TensorView<'_>) -> Result<Tensor, ModelError> {
    let data = view.data();
    let (dtype, values) = match view.dtype() {
        Dtype::F32 => (DType::F32, data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()),
        Dtype::F16 => (DType::F16, data.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect()),
        other => return Err(ModelError::UnsupportedDtype { name: name.into(), found: format!("{other:?}") }),
    };
    Ok(Tensor { shape: view.shape().to_vec(), dtype, values })
}

/// Writes `bytes` to `path` through a temporary file in the same folder, so a reader (or a failed
/// write) never sees a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().ok_or_else(|| Error::InvalidArgument(format!("{} is not a file path", path.display())))?;
    let tmp = dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id()));
    let result = std::fs::write(&tmp, bytes).and_then(|_| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
