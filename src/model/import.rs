//! Reading trained checkpoints without Python: PyTorch zip (torch >= 1.6) and legacy pickles through
//! the `pytorch-reader` crate, safetensors directly; then finding the net in them, by name (a
//! state_dict, possibly under `state_dict` / `model` / `weights` and with `module.` prefixes) or by
//! position (the reference framework's `weights` list, in registration order).
//!
//! Memory stays bounded by the net: a checkpoint is first listed (names, dtypes, shapes, without
//! reading any tensor), the net is found in the listing and every shape checked against its plan,
//! and only then are the net's own tensors read. Other tensors (optimizer state, a 1e9-element
//! stride-0 view, ...) are never materialised.

use super::header::{read_header, widen, Header};
use super::{DType, Tensor};
use crate::error::{Error, ModelError, Result};
use crate::net::{Arch, NetConfig, Plan};
use sha2::Digest;
use std::collections::BTreeMap;
use std::io::{Read, Seek};
use std::path::Path;
use std::sync::Mutex;

/// Largest checkpoint file accepted (a Large checkpoint with Adam state is about 300 MB).
pub const MAX_CHECKPOINT_FILE: u64 = 4 << 30;

/// A listed checkpoint: every tensor's name, dtype and shape, and how to read a tensor's values.
pub struct Checkpoint {
    /// `safetensors`, `pytorch zip` or `pytorch legacy`.
    pub format: String,
    /// All tensors by their flattened name (`weights.3`, `state_dict.module.down1.weight`, ...).
    pub tensors: BTreeMap<String, RawTensor>,
    /// The safetensors `__metadata__`, if any.
    pub metadata: BTreeMap<String, String>,
    /// sha256 of the file, hex.
    pub sha256: String,
    source: Source,
}

impl std::fmt::Debug for Checkpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Checkpoint({}, {} tensors, sha256 {})", self.format, self.tensors.len(), self.sha256)
    }
}

/// Where a checkpoint's tensor values come from.
enum Source {
    Safetensors { header: Header, reader: Mutex<Box<dyn ReadSeek>> },
    Torch(pytorch_reader::PytorchReader),
}

trait ReadSeek: Read + Seek + Send {}
impl<T: Read + Seek + Send> ReadSeek for T {}

/// One tensor as listed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Dtype as the file names it (e.g. `F16`).
    pub dtype: String,
}

impl RawTensor {
    /// Elements (saturating: a hostile shape cannot overflow it).
    pub fn elements(&self) -> usize {
        self.shape.iter().fold(1usize, |n, &d| n.saturating_mul(d))
    }
}

fn err(label: &str, error: ModelError) -> Error {
    Error::Model { path: label.to_string(), error }
}

fn is_safetensors(head: &[u8]) -> bool {
    head.len() >= 9 && head[8] == b'{'
}

/// Reads any supported checkpoint file (a regular file of at most [`MAX_CHECKPOINT_FILE`] bytes):
/// its listing now, tensor values on demand.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    let label = path.display().to_string();
    let (mut file, len) = crate::files::open_regular(path)?;
    if len > MAX_CHECKPOINT_FILE {
        return Err(err(&label, ModelError::TooBig { what: "the file", found: len, max: MAX_CHECKPOINT_FILE, of: "checkpoint" }));
    }
    // One streaming pass for the hash, in blocks: the file is never held whole.
    let mut hasher = sha2::Sha256::new();
    std::io::copy(&mut file, &mut hasher).map_err(|e| Error::io(path, e))?;
    let sha256 = hex(&hasher.finalize());
    let mut head = [0u8; 9];
    file.rewind().map_err(|e| Error::io(path, e))?;
    let got = file.by_ref().take(9).read(&mut head).map_err(|e| Error::io(path, e))?;
    file.rewind().map_err(|e| Error::io(path, e))?;
    if is_safetensors(&head[..got]) {
        return safetensors_checkpoint(Box::new(std::io::BufReader::new(file)), len, sha256, &label);
    }
    // The reader opens by path: give it the file checked above, not whatever the path names now.
    let reopen = crate::files::reopenable_path(&file, path);
    torch_checkpoint(|| pytorch_reader::PytorchReader::new(&reopen), sha256, &label)
}

/// As [`read_checkpoint`], for a checkpoint held in memory (`label` names it in errors).
pub fn read_checkpoint_bytes(bytes: &[u8], label: &str) -> Result<Checkpoint> {
    let sha256 = hex(&sha2::Sha256::digest(bytes));
    if is_safetensors(bytes) {
        return safetensors_checkpoint(Box::new(std::io::Cursor::new(bytes.to_vec())), bytes.len() as u64, sha256, label);
    }
    let owned = bytes.to_vec();
    torch_checkpoint(move || pytorch_reader::PytorchReader::from_bytes(owned, None), sha256, label)
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn safetensors_checkpoint(mut reader: Box<dyn ReadSeek>, len: u64, sha256: String, label: &str) -> Result<Checkpoint> {
    let header = read_header(&mut reader, len).map_err(|e| err(label, e))?;
    let tensors = header
        .tensors
        .iter()
        .map(|(name, info)| (name.clone(), RawTensor { shape: info.shape.clone(), dtype: format!("{:?}", info.dtype) }))
        .collect();
    let metadata = header.metadata.clone();
    Ok(Checkpoint {
        format: "safetensors".into(),
        tensors,
        metadata,
        sha256,
        source: Source::Safetensors { header, reader: Mutex::new(reader) },
    })
}

fn torch_checkpoint(
    open: impl FnOnce() -> std::result::Result<pytorch_reader::PytorchReader, pytorch_reader::PytorchError>,
    sha256: String,
    label: &str,
) -> Result<Checkpoint> {
    // A reader bug on a hostile file must not take the process down: contain any panic.
    let reader = crate::contain::contained(open)
        .map_err(|p| err(label, ModelError::Checkpoint(format!("the PyTorch reader failed on this file (corrupted?): {p}"))))?
        .map_err(|e| err(label, ModelError::Checkpoint(format!("neither safetensors nor a readable PyTorch checkpoint: {e}"))))?;
    let format = if reader.metadata().is_legacy_format() { "pytorch legacy" } else { "pytorch zip" }.to_string();
    let tensors = reader
        .tensors()
        .iter()
        .map(|(name, t)| (name.clone(), RawTensor { shape: t.shape().to_vec(), dtype: format!("{:?}", t.dtype()).to_uppercase() }))
        .collect();
    Ok(Checkpoint { format, tensors, metadata: BTreeMap::new(), sha256, source: Source::Torch(reader) })
}

impl Checkpoint {
    /// The values of one tensor as f32 (`None` for dtypes that are not floats). It reads the
    /// tensor's bytes now: call it only for tensors whose shape was checked.
    pub fn read(&self, name: &str) -> Result<Option<Vec<f32>>, ModelError> {
        let raw = self.tensors.get(name).ok_or_else(|| ModelError::Checkpoint(format!("no tensor '{name}'")))?;
        match &self.source {
            Source::Safetensors { header, reader } => {
                let info = &header.tensors[name];
                let mut r = reader.lock().unwrap_or_else(|p| p.into_inner());
                Ok(widen(info.dtype, &header.read(&mut *r, info)?))
            }
            Source::Torch(reader) => {
                let Some(dtype) = torch_float(&raw.dtype) else { return Ok(None) };
                let t = reader.get(name).ok_or_else(|| ModelError::Checkpoint(format!("no tensor '{name}'")))?;
                let data = crate::contain::contained(|| t.read())
                    .map_err(|p| ModelError::Checkpoint(format!("tensor '{name}': the PyTorch reader failed (corrupted?): {p}")))?
                    .map_err(|e| ModelError::Checkpoint(format!("tensor '{name}': {e}")))?;
                Ok(widen(dtype, &data))
            }
        }
    }
}

/// The safetensors dtype with the same bytes as a float dtype of the PyTorch reader.
fn torch_float(dtype: &str) -> Option<safetensors::Dtype> {
    Some(match dtype {
        "F32" => safetensors::Dtype::F32,
        "F16" => safetensors::Dtype::F16,
        "BF16" => safetensors::Dtype::BF16,
        "F64" => safetensors::Dtype::F64,
        _ => return None,
    })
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

/// Where the net's tensors are in a checkpoint's listing, found without reading any of them.
struct Located {
    arch: Arch,
    layout: Layout,
    /// `(state_dict name, name in the file)` in registration order.
    names: Vec<(String, String)>,
}

impl Located {
    /// The plan of the located net, with the channels its first conv and head are listed with (so
    /// a misshapen tensor is reported against the shape this file's net needs).
    fn plan(&self, ck: &Checkpoint) -> Plan {
        let dim = |i: usize, d: usize| self.names.get(i).and_then(|(_, f)| ck.tensors.get(f)).and_then(|t| t.shape.get(d).copied());
        let head = self.names.iter().position(|(n, _)| n == "finalConv.weight").unwrap_or(0);
        let cin = dim(0, 1).unwrap_or(3).clamp(1, 8);
        let cout = dim(head, 0).unwrap_or(1).clamp(1, 64);
        Plan::new(NetConfig::new(self.arch, cin, cout).with_size(8, 8, 1)).expect("channels clamped into range")
    }
}

/// Finds the net in a checkpoint's listing: by state_dict names (the arch and prefix under which
/// most of a net's names exist), else by position in a `weights` list.
fn locate(ck: &Checkpoint, archs: &[Arch]) -> Result<Located, ModelError> {
    let mut best: Option<(usize, Arch, String)> = None;
    for &a in archs {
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
    if let Some((_, arch, prefix)) = best {
        let names = plan_names(arch);
        for spec in &names {
            if !ck.tensors.contains_key(&format!("{prefix}{spec}")) {
                let plan = Located { arch, layout: Layout::Named(prefix.clone()), names: located_names(&names, &prefix) }.plan(ck);
                let expected = plan.params().find(|p| &p.name == spec).map(|p| p.shape.clone()).unwrap_or_default();
                return Err(ModelError::MissingTensor { name: spec.clone(), expected });
            }
        }
        // Other tensors under the same prefix that look like parameters are not ours.
        if let Some(extra) = ck.tensors.keys().filter_map(|k| k.strip_prefix(prefix.as_str())).find(|k| {
            (k.ends_with(".weight") || k.ends_with(".bias"))
                && !names.iter().any(|n| n == k)
                && (prefix.is_empty() || !k.contains("state."))
        }) {
            let shape = ck.tensors[&format!("{prefix}{extra}")].shape.clone();
            return Err(ModelError::UnexpectedTensor { name: extra.to_string(), found: shape, arch: arch.to_string() });
        }
        let names = located_names(&names, &prefix);
        return Ok(Located { arch, layout: Layout::Named(prefix), names });
    }
    let mut list: Vec<(usize, &String)> =
        ck.tensors.keys().filter_map(|k| k.strip_prefix("weights.").and_then(|i| i.parse::<usize>().ok()).map(|i| (i, k))).collect();
    list.sort_by_key(|(i, _)| *i);
    if list.is_empty() {
        let sample: Vec<&str> = ck.tensors.keys().take(5).map(String::as_str).collect();
        return Err(ModelError::Checkpoint(format!(
            "no SafeUAV net found: no state_dict names of {} and no reference `weights` list; tensors start with {sample:?}",
            archs.iter().map(|a| a.name()).collect::<Vec<_>>().join(" or ")
        )));
    }
    // Positional: the reference framework's list, weight then bias in registration order.
    let Some(&arch) = archs.iter().find(|&&a| plan_names(a).len() == list.len()) else {
        let counts = archs.iter().map(|&a| format!("{} {}", a.name(), plan_names(a).len())).collect::<Vec<_>>().join(", ");
        return Err(ModelError::Checkpoint(format!("the `weights` list holds {} tensors; the nets have {counts}", list.len())));
    };
    let names = plan_names(arch).into_iter().zip(list).map(|(n, (_, k))| (n, k.clone())).collect();
    Ok(Located { arch, layout: Layout::Positional, names })
}

fn located_names(names: &[String], prefix: &str) -> Vec<(String, String)> {
    names.iter().map(|n| (n.clone(), format!("{prefix}{n}"))).collect()
}

/// Finds the net in a checkpoint; `arch` (when given) must be what the file holds. Every shape is
/// checked against the net's plan before a tensor is read, and only the net's tensors are read.
pub fn find_net(ck: &Checkpoint, arch: Option<Arch>) -> Result<Found, ModelError> {
    if let Some(wanted) = arch {
        // Found as the other net? Then the option contradicts the file: say what each has.
        if let Ok(other) = locate(ck, &[Arch::Large, Arch::Small]) {
            if other.arch != wanted {
                let plan = other.plan(ck);
                let (name, file) = &other.names[0];
                let expected = plan_names(wanted)[0].clone();
                return Err(ModelError::BadMetadata {
                    key: "--arch".into(),
                    expected: format!("a {wanted} net (e.g. '{expected}')"),
                    found: format!(
                        "a {} {}->{} net ({} tensors, e.g. '{name}' {:?})",
                        other.arch,
                        plan.config.in_channels,
                        plan.config.out_channels,
                        other.names.len(),
                        ck.tensors[file].shape
                    ),
                });
            }
        }
    }
    let archs: Vec<Arch> = arch.map_or(vec![Arch::Large, Arch::Small], |a| vec![a]);
    let located = locate(ck, &archs)?;
    let plan = located.plan(ck);
    let mut tensors = BTreeMap::new();
    for (spec, (name, file)) in plan.params().zip(&located.names) {
        let raw = &ck.tensors[file];
        if raw.shape != spec.shape {
            return Err(ModelError::ShapeMismatch { name: name.clone(), expected: spec.shape.clone(), found: raw.shape.clone() });
        }
        let values = ck.read(file)?.ok_or_else(|| ModelError::UnsupportedDtype { name: name.clone(), found: raw.dtype.clone() })?;
        let dtype = if raw.dtype == "F16" { DType::F16 } else { DType::F32 };
        tensors.insert(name.clone(), Tensor { shape: raw.shape.clone(), dtype, values });
    }
    finish(located.arch, located.layout, tensors)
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
