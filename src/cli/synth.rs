//! `safeuav synth`: a dataset of synthetic aerial frames with exact depth, HVO and (world v2)
//! semantic labels.

use super::out;
use safeuav::synth::{write_set, Generator, SetSpec, Split};
use safeuav::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
#[command(after_long_help = "\
Several processes (or machines sharing a folder) can write one set: give each the same --out,
--count, --seed, --size, --split and --generator and its own --range, e.g. for 10000 frames

  safeuav synth --out D --count 10000 --range 0..5000
  safeuav synth --out D --count 10000 --range 5000..10000

Each writes its frames (frame i is the same whichever process renders it); the one that finds
every frame of the set on disk when it is done writes D/dataset.json, so a folder with a
dataset.json is complete. After a crash, rerun the range that did not finish. A folder that holds
another set (D/synth-set.json differs) refuses a --range; without --range the whole set is
(re)written.")]
pub struct Args {
    /// The dataset folder (made if missing): rgb/, depth/, hvo/, semantic/ (v2), camera/ and dataset.json.
    #[arg(long)]
    out: PathBuf,
    /// Frames in the set.
    #[arg(long)]
    count: usize,
    /// Dataset seed: the same seed, split, size and generator give the same frames.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Frame size HxW (multiples of 8).
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// train, val or test: each split draws its scenes from its own seed stream.
    #[arg(long, default_value = "train")]
    split: Split,
    /// v2 (default: horizon and sky, forests, water, cities, people, camera effects, semantic
    /// labels) or v1 (the first world, bit-exact as it was).
    #[arg(long, default_value = "v2")]
    generator: Generator,
    /// Only frames START..END of the set (see below); all when absent.
    #[arg(long, value_parser = parse_range)]
    range: Option<std::ops::Range<usize>>,
}

fn parse_range(s: &str) -> std::result::Result<std::ops::Range<usize>, String> {
    let (a, b) = s.split_once("..").ok_or_else(|| format!("range must be START..END, found '{s}'"))?;
    let n = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("range must be START..END, found '{s}'"));
    Ok(n(a)?..n(b)?)
}

pub fn run(a: Args) -> Result<()> {
    let range = a.range.clone().unwrap_or(0..a.count);
    let frames = range.end.saturating_sub(range.start);
    let bar = indicatif::ProgressBar::new(frames as u64);
    if frames < 2 {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let start = std::time::Instant::now();
    let spec = SetSpec { generator: a.generator, seed: a.seed, split: a.split, count: a.count, height: a.size.0, width: a.size.1 };
    let status = write_set(&a.out, &spec, a.range.clone(), &|| bar.inc(1))?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let what = if a.range.is_some() { format!("frames {}..{} of {}", range.start, range.end, a.count) } else { format!("{}", a.count) };
    out!(
        "wrote {what} {} frames of {}x{} ({}, seed {}) to {} in {:.1} s ({:.2} frames/s){}",
        a.split.name(),
        a.size.0,
        a.size.1,
        a.generator.name(),
        a.seed,
        a.out.display(),
        secs,
        frames as f64 / secs,
        if status.complete {
            String::new()
        } else {
            format!("; {} of {} frames present, dataset.json not written yet", status.present, a.count)
        }
    )
}
