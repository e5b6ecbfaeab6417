//! Model files: safetensors with PyTorch state_dict names and the metadata of DESIGN.md §4.
//!
//! [`Model::load`] validates everything before anything runs: the metadata is complete and
//! consistent, every tensor the plan names is present with its shape and dtype (f32 or f16), none
//! is extra, and only then are the tensors' values read (only those the net has) and checked finite.
//! Memory is bounded by the net, whatever the file holds; only regular files are read.

mod convert;
mod header;
mod import;
mod meta;
pub mod seeded;
mod weights;

pub use crate::numeric::DType;
pub use convert::{convert, ConvertOptions};
pub use import::{find_net, read_checkpoint, read_checkpoint_bytes, Checkpoint, Found, Layout, RawTensor, MAX_CHECKPOINT_FILE};
pub use meta::{
    temperature, ColorOrder, InputMap, ModelMeta, Normalize, Task, FORMAT_VERSION, HAZARD_CLASSES, MAX_TEMPERATURE, MIN_TEMPERATURE,
};
pub use weights::{layer_weights, ConvWeights};

use crate::error::{Error, ModelError, Result};
use crate::net::{NetConfig, Plan};
use safetensors::tensor::{Dtype, TensorView};
use std::collections::BTreeMap;
use std::io::{Read, Seek};
use std::path::Path;

/// Largest model file accepted: Large in f32 with the most channels is under 100 MiB.
pub const MAX_MODEL_FILE: u64 = 1 << 30;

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
    /// Reads and validates a model file (a regular file of at most [`MAX_MODEL_FILE`] bytes).
    pub fn load(path: impl AsRef<Path>) -> Result<Model> {
        let path = path.as_ref();
        let label = path.display().to_string();
        let (mut file, len) = crate::files::open_regular(path)?;
        Model::read_from(&mut std::io::BufReader::new(&mut file), len, &label)
    }

    /// Parses and validates a model file held in memory; `label` names it in errors.
    pub fn from_bytes(bytes: &[u8], label: &str) -> Result<Model> {
        Model::read_from(&mut std::io::Cursor::new(bytes), bytes.len() as u64, label)
    }

    /// Header, metadata and the net's tensor names, shapes and dtypes first; then the values of the
    /// net's tensors alone.
    fn read_from(r: &mut (impl Read + Seek), len: u64, label: &str) -> Result<Model> {
        let err = |e| model_err(label, e);
        let header = header::read_header(r, len).map_err(err)?;
        let meta = ModelMeta::from_map(&header.metadata).map_err(err)?;
        let plan = meta_plan(&meta).map_err(err)?;
        for spec in plan.params() {
            let info = header
                .tensors
                .get(&spec.name)
                .ok_or_else(|| err(ModelError::MissingTensor { name: spec.name.clone(), expected: spec.shape.clone() }))?;
            if info.shape != spec.shape {
                return Err(err(ModelError::ShapeMismatch {
                    name: spec.name.clone(),
                    expected: spec.shape.clone(),
                    found: info.shape.clone(),
                }));
            }
            if !matches!(info.dtype, Dtype::F32 | Dtype::F16) {
                return Err(err(ModelError::UnsupportedDtype { name: spec.name.clone(), found: format!("{:?}", info.dtype) }));
            }
        }
        if let Some((name, info)) = header.tensors.iter().find(|(n, _)| !plan.params().any(|s| &s.name == *n)) {
            return Err(err(ModelError::UnexpectedTensor { name: name.clone(), found: info.shape.clone(), arch: meta.arch.to_string() }));
        }
        // Only the net's tensors are read, so this is a sanity cap, after the specific checks.
        if len > MAX_MODEL_FILE {
            return Err(err(ModelError::TooBig { what: "the file", found: len, max: MAX_MODEL_FILE, of: "model file" }));
        }
        let mut tensors = BTreeMap::new();
        for spec in plan.params() {
            let info = &header.tensors[&spec.name];
            let data = header.read(r, info).map_err(err)?;
            let dtype = if info.dtype == Dtype::F16 { DType::F16 } else { DType::F32 };
            let values = header::widen(info.dtype, &data).unwrap_or_default();
            tensors.insert(spec.name.clone(), Tensor { shape: info.shape.clone(), dtype, values });
        }
        let model = Model { meta, tensors };
        model.validate().map_err(err)?;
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

    /// How the file stores its tensors: f16 when any tensor is f16, else f32 (so a rewrite, e.g.
    /// by `safeuav calibrate`, keeps the file's precision).
    pub fn dtype(&self) -> DType {
        if self.tensors.values().any(|t| t.dtype == DType::F16) {
            DType::F16
        } else {
            DType::F32
        }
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
        let plan = meta_plan(m)?;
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

    /// Tensors with non-zero values that f16 stores as zero (below 2^-25 in magnitude): per tensor,
    /// its name, how many, and the first such value with its flat index. Not an error (such
    /// weights matter little), but a conversion should say so.
    pub fn f16_underflows(&self) -> Vec<(String, usize, usize, f32)> {
        self.tensors
            .iter()
            .filter_map(|(name, t)| {
                let lost = |v: &f32| *v != 0.0 && half::f16::from_f32(*v).to_f32() == 0.0;
                let n = t.values.iter().filter(|v| lost(v)).count();
                let (i, v) = t.values.iter().enumerate().find(|(_, v)| lost(v))?;
                Some((name.clone(), n, i, *v))
            })
            .collect()
    }

    /// The safetensors bytes of this model, tensors stored as `dtype`. A value that `dtype` cannot
    /// hold (beyond f16's range, where it would become infinite) is an error naming it: the file is
    /// validated after narrowing, not before.
    pub fn to_bytes(&self, dtype: DType) -> Result<Vec<u8>> {
        for (name, t) in &self.tensors {
            if let Some((index, &value)) = t.values.iter().enumerate().find(|(_, v)| v.abs() > dtype.max()) {
                let error = ModelError::OutOfRange { name: name.clone(), index, value, dtype: dtype.name(), max: dtype.max() };
                return Err(model_err("<model>", error));
            }
        }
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

    /// Writes the model atomically: a temporary file beside `path`, renamed over it when complete
    /// (see [`crate::files::write_atomic`]: never over anything but a regular file).
    pub fn save(&self, path: impl AsRef<Path>, dtype: DType) -> Result<()> {
        let path = path.as_ref();
        let bytes = self.to_bytes(dtype).map_err(|e| match e {
            Error::Model { error, .. } => model_err(&path.display().to_string(), error),
            e => e,
        })?;
        crate::files::write_atomic(path, &bytes)
    }
}

/// The plan of the net the metadata names (at a token size: only its parameters are used).
fn meta_plan(m: &ModelMeta) -> Result<Plan, ModelError> {
    Plan::new(NetConfig::new(m.arch, m.in_channels, m.out_channels).with_size(8, 8, 1)).map_err(|e| ModelError::BadMetadata {
        key: "safeuav.in_channels / safeuav.out_channels".into(),
        expected: "channels the nets support".into(),
        found: e.to_string(),
    })
}

#[cfg(test)]
mod tests;
