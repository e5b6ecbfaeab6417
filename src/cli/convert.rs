//! `safeuav convert`: a trained checkpoint (PyTorch zip/legacy, the reference framework's .pkl,
//! safetensors) into a validated model file, written atomically.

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
    #[arg(long, value_parser = ["depth", "hvo"])]
    task: Option<String>,
    /// Input channels (default: from the first conv).
    #[arg(long)]
    in_channels: Option<usize>,
    /// Storage type of the model file: f32 or f16.
    #[arg(long, default_value = "f32", value_parser = ["f32", "f16"])]
    dtype: String,
    /// Input maps, e.g. rgb or rgb,depth (default: rgb plus one depth map per extra channel).
    #[arg(long)]
    inputs: Option<String>,
    /// Colour order of the frames the model was trained on.
    #[arg(long, value_parser = ["rgb", "bgr"])]
    color_order: Option<String>,
    /// Normalisation of 8-bit frames.
    #[arg(long, value_parser = ["div255", "minmax-frame"])]
    normalize: Option<String>,
    /// Metres per output unit (required for depth models; e.g. 323.485 for the full dataset).
    #[arg(long)]
    depth_scale: Option<f32>,
}

pub fn run(a: Args) -> Result<()> {
    if a.out.exists() && a.out.is_dir() {
        return Err(Error::InvalidArgument(format!("{} is a folder; give the model file's path", a.out.display())));
    }
    let ck = read_checkpoint(&a.input)?;
    let opts = ConvertOptions {
        arch: a.arch,
        task: a.task.as_deref().map(|t| if t == "depth" { Task::Depth } else { Task::Hvo }),
        in_channels: a.in_channels,
        inputs: a.inputs.clone(),
        color_order: a.color_order.as_deref().map(|c| if c == "bgr" { ColorOrder::Bgr } else { ColorOrder::Rgb }),
        normalize: a.normalize.as_deref().map(|n| if n == "minmax-frame" { Normalize::MinMaxFrame } else { Normalize::Div255 }),
        depth_scale: a.depth_scale,
    };
    let model = convert(&ck, &a.input.display().to_string(), &opts)?;
    let dtype = if a.dtype == "f16" { DType::F16 } else { DType::F32 };
    model.save(&a.out, dtype)?;
    let m = &model.meta;
    println!(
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
    );
    Ok(())
}
