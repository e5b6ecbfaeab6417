//! `safeuav bench`: end-to-end latency, throughput and (with --per-layer) a per-layer profile.

use super::{note, out};
use safeuav::bench::BenchReport;
use safeuav::{Error, Result};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    net: super::ModelArgs,
    #[command(flatten)]
    device: super::DeviceArgs,
    /// Frame size HxW.
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// Batches to run, comma-separated (e.g. 1,8,16).
    #[arg(long, default_value = "1", value_delimiter = ',')]
    batch: Vec<usize>,
    /// Untimed runs before timing.
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Timed runs (and profiled runs with --per-layer).
    #[arg(long, default_value_t = 10)]
    iters: usize,
    /// Also profile every layer in a separate run.
    #[arg(long)]
    per_layer: bool,
    /// Write the report(s) as JSON: one object for one batch, an array for several.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    a.device.check()?;
    if let Some(json) = &a.json {
        // Checked before minutes of timing: never the model file, a link or a device.
        let mut io = safeuav::files::Io::default();
        io.read_all(&a.net.model).write(json, "the --json file").check()?;
    }
    let model = a.net.load()?;
    if a.iters == 0 {
        return Err(Error::InvalidArgument("--iters must be at least 1".into()));
    }
    let mut reports = Vec::new();
    for &batch in &a.batch {
        let config = a.device.config(a.size, batch)?;
        let r = safeuav::bench::run(&model, &config, a.warmup, a.iters, a.per_layer)?;
        for w in &r.warnings {
            note!("warning: {w}");
        }
        print_report(&r)?;
        reports.push(r);
    }
    if let Some(path) = &a.json {
        let value = if reports.len() == 1 { serde_json::to_value(&reports[0]) } else { serde_json::to_value(&reports) };
        let value = value.map_err(|e| Error::InvalidArgument(format!("the report does not serialise: {e}")))?;
        safeuav::files::write_atomic(path, format!("{value:#}").as_bytes())?;
        note!("wrote {}", path.display());
    }
    Ok(())
}

fn print_report(r: &BenchReport) -> Result<()> {
    let (n, d, e) = (&r.net, &r.device, &r.end_to_end);
    out!(
        "=== SafeUAV-Net-{} {}->{} {}x{} batch {} ({:.2} GMAC) on {} ===",
        n.arch,
        n.in_channels,
        n.out_channels,
        n.height,
        n.width,
        n.batch,
        n.macs as f64 / 1e9,
        d.description
    )?;
    out!(
        "latency ms: min {:.2}  median {:.2}  p95 {:.2}  max {:.2}  mean {:.2}  ({} runs after {} warm-up)",
        e.min_ms,
        e.median_ms,
        e.p95_ms,
        e.max_ms,
        e.mean_ms,
        e.iterations,
        e.warmup
    )?;
    out!(
        "throughput {:.2} images/s, {:.1} GFLOP/s; build {:.0} ms, first frame {:.1} ms",
        e.images_per_s,
        2.0 * n.macs as f64 / (e.median_ms * 1e-3) / 1e9,
        e.build_ms,
        e.first_frame_ms
    )?;
    let mb = |b: u64| b as f64 / (1 << 20) as f64;
    out!(
        "memory: weights {:.1} MiB, activations {:.1} MiB, staging {:.1} MiB, total {:.1} MiB",
        mb(d.weights_bytes),
        mb(d.activations_bytes),
        mb(d.staging_bytes),
        mb(d.weights_bytes + d.activations_bytes + d.staging_bytes)
    )?;
    if !r.kernels.is_empty() {
        let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
        for k in &r.kernels {
            *counts.entry(format!("{:?}", k.source).to_lowercase()).or_default() += 1;
        }
        let split = r.kernels.iter().filter(|k| k.slices > 1).count();
        let from: Vec<String> = counts.iter().map(|(s, n)| format!("{n} {s}")).collect();
        out!("conv kernels: {} (per layer with --per-layer); {split} layers split into batch slices", from.join(", "))?;
    }
    if r.layers.is_empty() {
        return Ok(());
    }
    out!("per layer ({}):", r.profile_method.as_deref().unwrap_or(""))?;
    out!(
        "{:>3}  {:<52} {:<14} {:<38} {:>20} -> {:<18} {:>9} {:>11} {:>11} {:>6} {:>8}",
        "#",
        "name",
        "op",
        "kernel",
        "in",
        "out",
        "MMAC",
        "min us",
        "median us",
        "%",
        "GFLOP/s"
    )?;
    for l in &r.layers {
        out!(
            "{:>3}  {:<52} {:<14} {:<38} {:>20} -> {:<18} {:>9.1} {:>11.1} {:>11.1} {:>6.2} {:>8.2}",
            l.index,
            l.name,
            l.op,
            match l.kernel_source {
                Some(s) => format!("{} ({})", l.kernel, format!("{s:?}").to_lowercase()),
                None => l.kernel.clone(),
            },
            l.input,
            l.output,
            l.macs as f64 / 1e6,
            l.min_ms * 1e3,
            l.median_ms * 1e3,
            l.percentage,
            l.gflops
        )?;
    }
    let sum: f64 = r.layers.iter().map(|l| l.median_ms).sum();
    out!("     sum of layer medians {:.2} ms; unaccounted (end-to-end median - sum) {:.2} ms", sum, r.unaccounted_ms.unwrap_or(0.0))
}
