//! `safeuav convert`: a trained checkpoint (PyTorch zip/legacy, the reference framework's .pkl,
//! safetensors) into a validated model file, written atomically.

use super::out;
use safeuav::model::{convert, read_checkpoint, ColorOrder, ConvertOptions, DType, Normalize, Task};
use safeuav::{Arch, Error, Result};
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
}

pub fn run(a: Args) -> Result<()> {
    if a.out.is_dir() {
        return Err(Error::InvalidArgument(format!("{} is a folder; give the model file's path", a.out.display())));
    }
    if safeuav::files::file_id(&a.out).is_some() && safeuav::files::file_id(&a.out) == safeuav::files::file_id(&a.input) {
        return Err(Error::InvalidArgument(format!("{} is the input itself; write the model file elsewhere", a.out.display())));
    }
    let ck = read_checkpoint(&a.input)?;
    let opts = ConvertOptions {
        arch: a.arch,
        task: a.task,
        in_channels: a.in_channels,
        inputs: a.inputs.clone(),
        color_order: a.color_order,
        normalize: a.normalize,
        depth_scale: a.depth_scale,
    };
    let model = convert(&ck, &a.input.display().to_string(), &opts)?;
    let dtype = a.dtype;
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
