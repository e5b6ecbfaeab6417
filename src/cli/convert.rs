//! `safeuav convert`: a trained checkpoint (PyTorch zip/legacy, the reference framework's .pkl,
//! safetensors) into a validated model file, written atomically.

use super::out;
use safeuav::model::{convert, read_checkpoint, ColorOrder, ConvertOptions, DType, Normalize, Task};
use safeuav::{Arch, Error, Result};
use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The checkpoint: .pth/.pt (torch >= 1.6 zip or legacy), the reference framework's .pkl, or .safetensors.
    input: PathBuf,
    /// Where to write the model file.
    #[arg(short, long)]
    out: PathBuf,
    /// large or small (default: inferred from the tensors).
    #[arg(long)]
    arch: Option<Arch>,
    /// depth or hvo (default: from the output channels).
    #[arg(long)]
    task: Option<Task>,
    /// Input channels (default: from the first conv).
    #[arg(long)]
    in_channels: Option<usize>,
    /// Storage type of the model file: f32 or f16 (every value must fit: a weight beyond f16's
    /// range is an error, not an infinity).
    #[arg(long, default_value = "f32")]
    dtype: DType,
    /// Input maps, e.g. rgb or rgb,depth (default: rgb plus one depth map per extra channel).
    #[arg(long)]
    inputs: Option<String>,
    /// Colour order of the frames the model was trained on: rgb or bgr.
    #[arg(long)]
    color_order: Option<ColorOrder>,
    /// Normalisation of 8-bit frames: div255 or minmax-frame.
    #[arg(long)]
    normalize: Option<Normalize>,
    /// Metres per output unit (required for depth models, refused for hvo ones; e.g. 323.485 for
    /// the full dataset).
    #[arg(long, allow_negative_numbers = true)]
    depth_scale: Option<f32>,
    /// Provenance to record, KEY=VALUE (repeatable), e.g. train.command="...".
    #[arg(long = "meta", value_name = "KEY=VALUE")]
    meta: Vec<String>,
    /// Provenance from a JSON object of keys to strings or numbers (what tools/train/train.py --meta writes).
    #[arg(long, value_name = "FILE")]
    meta_json: Option<PathBuf>,
}

/// At most this much provenance JSON (a safetensors header is at most 16 MiB, tensors included).
const META_JSON_LIMIT: u64 = 1 << 20;

fn metadata(a: &Args) -> Result<BTreeMap<String, String>> {
    let mut map = BTreeMap::new();
    if let Some(path) = &a.meta_json {
        let bad = |found: String| {
            Error::InvalidArgument(format!(
                "--meta-json {}: expected a JSON object of keys to strings or numbers, found {found}",
                path.display()
            ))
        };
        let file = std::fs::File::open(path).map_err(|err| Error::io(path, err))?;
        let mut text = String::new();
        file.take(META_JSON_LIMIT + 1).read_to_string(&mut text).map_err(|err| Error::io(path, err))?;
        if text.len() as u64 > META_JSON_LIMIT {
            return Err(bad(format!("more than {META_JSON_LIMIT} bytes")));
        }
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|err| bad(format!("invalid JSON ({err})")))?;
        let serde_json::Value::Object(object) = value else { return Err(bad("another JSON value".into())) };
        for (k, v) in object {
            let v = match v {
                serde_json::Value::String(s) => s,
                serde_json::Value::Number(n) => n.to_string(),
                serde_json::Value::Bool(b) => b.to_string(),
                other => return Err(bad(format!("key '{k}' holding {other}"))),
            };
            map.insert(k, v);
        }
    }
    for kv in &a.meta {
        let Some((k, v)) = kv.split_once('=') else {
            return Err(Error::InvalidArgument(format!("--meta: expected KEY=VALUE, found '{kv}'")));
        };
        map.insert(k.to_string(), v.to_string());
    }
    Ok(map)
}

pub fn run(a: Args) -> Result<()> {
    if a.out.is_dir() {
        return Err(Error::InvalidArgument(format!("{} is a folder; give the model file's path", a.out.display())));
    }
    let mut io = safeuav::files::Io::default();
    io.read(&a.input).read_all(&a.meta_json).write(&a.out, "the model file (-o)").check()?;
    let ck = read_checkpoint(&a.input)?;
    let opts = ConvertOptions {
        arch: a.arch,
        task: a.task,
        in_channels: a.in_channels,
        inputs: a.inputs.clone(),
        color_order: a.color_order,
        normalize: a.normalize,
        depth_scale: a.depth_scale,
        metadata: metadata(&a)?,
    };
    let model = convert(&ck, &a.input.display().to_string(), &opts)?;
    let dtype = a.dtype;
    if dtype == DType::F16 {
        for (name, n, i, v) in model.f16_underflows() {
            super::note!("warning: tensor '{name}': {n} non-zero value(s) round to 0 in f16 (e.g. {v:e} at flat index {i})");
        }
    }
    model.save(&a.out, dtype)?;
    let m = &model.meta;
    out!(
        "wrote {}: {} {} {}->{} ({}), {} parameters, {} ({})",
        a.out.display(),
        m.arch,
        m.task.name(),
        m.in_channels,
        m.out_channels,
        m.inputs_string(),
        model.param_count(),
        dtype.name(),
        m.extra.get("safeuav.source_format").map_or("", String::as_str)
    )
}
