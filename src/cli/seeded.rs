//! `safeuav seeded-model`: a model file with seeded weights (same stream as the golden tests).

use super::out;
use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Error, Model, Result};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which net: large or small.
    #[arg(long)]
    arch: Arch,
    /// depth or hvo.
    #[arg(long)]
    task: Task,
    /// Input channels (3 = RGB; 4 = RGB + depth).
    #[arg(long, default_value_t = 3)]
    in_channels: usize,
    /// Seed of the weights.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Storage type: f32 or f16.
    #[arg(long, default_value = "f32")]
    dtype: DType,
    /// Where to write the model file.
    #[arg(short, long)]
    out: std::path::PathBuf,
}

pub fn run(a: Args) -> Result<()> {
    let (task, dtype) = (a.task, a.dtype);
    if !safeuav::net::IN_CHANNELS.contains(&a.in_channels) {
        return Err(Error::InvalidArgument(format!("--in-channels must be in 1..=8, found {}", a.in_channels)));
    }
    safeuav::files::Io::default().write(&a.out, "the model file (-o)").check()?;
    let model = Model::seeded(ModelMeta::new(a.arch, task, a.in_channels), a.seed, dtype)?;
    model.save(&a.out, dtype)?;
    out!(
        "wrote {} ({} {} {}->{}, {} parameters, {}, seed {}): seeded weights, its output is meaningless",
        a.out.display(),
        a.arch,
        task.name(),
        a.in_channels,
        task.out_channels(),
        model.param_count(),
        dtype.name(),
        a.seed
    )
}
