//! `safeuav synth`: a dataset of synthetic aerial frames with exact depth and HVO labels.

use super::out;
use safeuav::synth::{write_dataset, Split, GENERATOR};
use safeuav::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The dataset folder (made if missing): rgb/, depth/, hvo/, camera/ and dataset.json.
    #[arg(long)]
    out: PathBuf,
    /// Frames to render.
    #[arg(long)]
    count: usize,
    /// Dataset seed: the same seed, split and size give the same frames.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frame size HxW (multiples of 8).
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// train, val or test: each split draws its scenes from its own seed stream.
    #[arg(long, default_value = "train")]
    split: Split,
}

pub fn run(a: Args) -> Result<()> {
    let bar = indicatif::ProgressBar::new(a.count as u64);
    if a.count < 2 {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let start = std::time::Instant::now();
    write_dataset(&a.out, a.seed, a.split, a.count, a.size, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    out!(
        "wrote {} {} frames of {}x{} ({GENERATOR}, seed {}) to {} in {:.1} s ({:.2} frames/s)",
        a.count,
        a.split.name(),
        a.size.0,
        a.size.1,
        a.seed,
        a.out.display(),
        secs,
        a.count as f64 / secs
    )
}
