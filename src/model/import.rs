//! Reading trained checkpoints without Python: PyTorch zip (torch >= 1.6) and legacy pickles through
//! the `pytorch-reader` crate, safetensors directly; then finding the net in them, by name (a
//! state_dict, possibly under `state_dict` / `model` / `weights` and with `module.` prefixes) or by
//! position (the reference framework's `weights` list, in registration order).

use super::{DType, Tensor};
use crate::error::{Error, ModelError, Result};
use crate::net::{Arch, NetConfig, Plan};
use std::collections::BTreeMap;
use std::path::Path;

/// Every tensor of a checkpoint, widened to f32, with where it came from.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// `safetensors`, `pytorch zip` or `pytorch legacy`.
    pub format: String,
    /// All tensors by their flattened name (`weights.3`, `state_dict.module.down1.weight`, ...).
    pub tensors: BTreeMap<String, RawTensor>,
    /// The safetensors `__metadata__`, if any.
    pub metadata: BTreeMap<String, String>,
    /// sha256 of the file, hex.
    pub sha256: String,
}

/// One tensor as stored.
#[derive(Clone, Debug)]
pub struct RawTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Dtype as the file names it (e.g. `F16`).
    pub dtype: String,
    /// Values as f32 (`None` for dtypes that are not floats).
    pub values: Option<Vec<f32>>,
}

fn err(path: &Path, error: ModelError) -> Error {
    Error::Model { path: path.display().to_string(), error }
}

fn is_safetensors(bytes: &[u8]) -> bool {
    bytes.len() >= 10 && {
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        n < bytes.len() as u64 && bytes[8] == b'{'
    }
}

fn widen(dtype: &str, data: &[u8]) -> Option<Vec<f32>> {
    Some(match dtype {
        "F32" => data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        "F16" => data.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        "BF16" => data.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
        "F64" => data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
        _ => return None,
    })
}

/// Reads any supported checkpoint file.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    use sha2::Digest;
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let sha256 = sha2::Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect();
    let mut tensors = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    let format;
    if is_safetensors(&bytes) {
        format = "safetensors".to_string();
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| err(path, ModelError::Format(e.to_string())))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| err(path, ModelError::Format(e.to_string())))?;
        metadata = header.metadata().clone().unwrap_or_default().into_iter().collect();
        for (name, view) in st.tensors() {
            let dtype = format!("{:?}", view.dtype());
            let values = widen(&dtype, view.data());
            tensors.insert(name, RawTensor { shape: view.shape().to_vec(), dtype, values });
        }
    } else {
        let not_torch = |e: pytorch_reader::PytorchError| {
            err(path, ModelError::Checkpoint(format!("neither safetensors nor a readable PyTorch checkpoint: {e}")))
        };
        // A reader bug on a hostile file must not take the process down: contain any panic.
        let parsed = std::panic::catch_unwind(move || pytorch_reader::PytorchReader::from_bytes(bytes, None))
            .map_err(|_| err(path, ModelError::Checkpoint("the PyTorch reader failed on this file (corrupted?)".into())))?;
        let reader = parsed.map_err(not_torch)?;
        format = if reader.metadata().is_legacy_format() { "pytorch legacy" } else { "pytorch zip" }.to_string();
        for (name, t) in reader.tensors() {
            let dtype = format!("{:?}", t.dtype()).to_uppercase();
            let data = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| t.read()))
                .map_err(|_| err(path, ModelError::Checkpoint(format!("tensor '{name}': the PyTorch reader failed (corrupted?)"))))?
                .map_err(|e| err(path, ModelError::Checkpoint(format!("tensor '{name}': {e}"))))?;
            let values = widen(&dtype, &data);
            tensors.insert(name.clone(), RawTensor { shape: t.shape().to_vec(), dtype, values });
        }
    }
    Ok(Checkpoint { format, tensors, metadata, sha256 })
}

/// Where in a checkpoint the net was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Layout {
    /// By state_dict names under this prefix (e.g. `state_dict.module.`; empty at the root).
    Named(String),
    /// By position in the reference framework's `weights` list.
    Positional,
}

/// The net found in a checkpoint: which arch, channels, and its tensors by state_dict name.
#[derive(Clone, Debug)]
pub struct Found {
    /// Net.
    pub arch: Arch,
    /// Input channels (from the first conv's weight).
    pub in_channels: usize,
    /// Output channels (from the head's weight).
    pub out_channels: usize,
    /// How the tensors were located.
    pub layout: Layout,
    /// Tensors by state_dict name.
    pub tensors: BTreeMap<String, Tensor>,
}

fn plan_names(arch: Arch) -> Vec<String> {
    let plan = Plan::new(NetConfig::new(arch, 3, 1).with_size(8, 8, 1)).expect("reference config is valid");
    plan.params().map(|p| p.name.clone()).collect()
}

/// Prefixes under which trainers keep a state_dict.
const PREFIXES: [&str; 6] = ["", "state_dict.", "model.", "weights.", "model_state.", "net."];

fn to_tensor(name: &str, raw: &RawTensor) -> Result<Tensor, ModelError> {
    let values = raw.values.clone().ok_or_else(|| ModelError::UnsupportedDtype { name: name.into(), found: raw.dtype.clone() })?;
    let dtype = if raw.dtype == "F16" { DType::F16 } else { DType::F32 };
    Ok(Tensor { shape: raw.shape.clone(), dtype, values })
}

/// Finds the net in a checkpoint; `arch` (when given) must be what the file holds.
pub fn find_net(ck: &Checkpoint, arch: Option<Arch>) -> Result<Found, ModelError> {
    if let Some(wanted) = arch {
        // Found as the other net? Then the option contradicts the file: say what each has.
        if let Ok(other) = find_net(ck, None) {
            if other.arch != wanted {
                let (name, t) = other.tensors.iter().next().expect("a net has tensors");
                let expected = plan_names(wanted)[0].clone();
                return Err(ModelError::BadMetadata {
                    key: "--arch".into(),
                    expected: format!("a {wanted} net (e.g. '{expected}')"),
                    found: format!(
                        "a {} {}->{} net ({} tensors, e.g. '{name}' {:?})",
                        other.arch,
                        other.in_channels,
                        other.out_channels,
                        other.tensors.len(),
                        t.shape
                    ),
                });
            }
        }
    }
    let archs: Vec<Arch> = arch.map_or(vec![Arch::Large, Arch::Small], |a| vec![a]);
    // Named: the (arch, prefix) under which the most of the net's names exist.
    let mut best: Option<(usize, Arch, String)> = None;
    for &a in &archs {
        let names = plan_names(a);
        for p in PREFIXES {
            for m in ["", "module."] {
                let prefix = format!("{p}{m}");
                let hits = names.iter().filter(|n| ck.tensors.contains_key(&format!("{prefix}{n}"))).count();
                if hits > 0 && best.as_ref().is_none_or(|b| hits > b.0) {
                    best = Some((hits, a, prefix));
                }
            }
        }
    }
    let list: Vec<(usize, &RawTensor)> = {
        let mut l: Vec<_> = ck
            .tensors
            .iter()
            .filter_map(|(k, t)| k.strip_prefix("weights.").and_then(|i| i.parse::<usize>().ok()).map(|i| (i, t)))
            .collect();
        l.sort_by_key(|(i, _)| *i);
        l
    };
    if let Some((_, a, prefix)) = best {
        // Channels from the first conv and the head where present, so a missing tensor's expected
        // shape is the one this file's net needs.
        let names = plan_names(a);
        let dim = |name: &str, i: usize| ck.tensors.get(&format!("{prefix}{name}")).and_then(|t| t.shape.get(i).copied());
        let cin = dim(&names[0], 1).unwrap_or(3).clamp(1, 8);
        let cout = dim("finalConv.weight", 0).unwrap_or(1).clamp(1, 64);
        let plan = Plan::new(NetConfig::new(a, cin, cout).with_size(8, 8, 1)).expect("channels clamped into range");
        let mut tensors = BTreeMap::new();
        for spec in plan.params() {
            let raw = ck
                .tensors
                .get(&format!("{prefix}{}", spec.name))
                .ok_or_else(|| ModelError::MissingTensor { name: spec.name.clone(), expected: spec.shape.clone() })?;
            tensors.insert(spec.name.clone(), to_tensor(&spec.name, raw)?);
        }
        // Other tensors under the same prefix that look like parameters are not ours.
        if let Some(extra) = ck.tensors.keys().filter_map(|k| k.strip_prefix(prefix.as_str())).find(|k| {
            (k.ends_with(".weight") || k.ends_with(".bias"))
                && !names.iter().any(|n| n == k)
                && (prefix.is_empty() || !k.contains("state."))
        }) {
            let shape = ck.tensors[&format!("{prefix}{extra}")].shape.clone();
            return Err(ModelError::UnexpectedTensor { name: extra.to_string(), found: shape, arch: a.to_string() });
        }
        return finish(a, Layout::Named(prefix), tensors);
    }
    if list.is_empty() {
        let sample: Vec<&str> = ck.tensors.keys().take(5).map(String::as_str).collect();
        return Err(ModelError::Checkpoint(format!(
            "no SafeUAV net found: no state_dict names of {} and no reference `weights` list; tensors start with {sample:?}",
            archs.iter().map(|a| a.name()).collect::<Vec<_>>().join(" or ")
        )));
    }
    // Positional: the reference framework's list, weight then bias in registration order.
    let by_count: Vec<Arch> = archs.iter().copied().filter(|&a| plan_names(a).len() == list.len()).collect();
    let Some(&a) = by_count.first() else {
        let counts = archs.iter().map(|&a| format!("{} {}", a.name(), plan_names(a).len())).collect::<Vec<_>>().join(", ");
        return Err(ModelError::Checkpoint(format!("the `weights` list holds {} tensors; the nets have {counts}", list.len())));
    };
    let names = plan_names(a);
    let mut tensors = BTreeMap::new();
    for (n, (_, raw)) in names.iter().zip(&list) {
        tensors.insert(n.clone(), to_tensor(n, raw)?);
    }
    finish(a, Layout::Positional, tensors)
}

fn finish(arch: Arch, layout: Layout, tensors: BTreeMap<String, Tensor>) -> Result<Found, ModelError> {
    let first = plan_names(arch)[0].clone();
    let shape = &tensors[&first].shape;
    let head = &tensors["finalConv.weight"].shape;
    if shape.len() != 4 || head.len() != 4 {
        return Err(ModelError::ShapeMismatch { name: first, expected: vec![0, 0, 3, 3], found: shape.clone() });
    }
    Ok(Found { arch, in_channels: shape[1], out_channels: head[0], layout, tensors })
}
