//! `safeuav tune`: times every conv kernel candidate of every layer shape on the adapter, keeps the
//! fastest in the tuning cache, and prints what each layer will run.

use safeuav::gpu::Tuning;
use safeuav::{Backend, Engine, Error, Result};
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    net: super::ModelArgs,
    /// Kernel precision: f32 or f16.
    #[arg(long, default_value = "f32")]
    precision: safeuav::Precision,
    /// GPU adapter: index, part of its name, or `cpu` for a software one.
    #[arg(long)]
    adapter: Option<String>,
    /// Frame size HxW.
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// Batches to tune for, comma-separated (each is its own set of layer shapes).
    #[arg(long, default_value = "1", value_delimiter = ',')]
    batch: Vec<usize>,
    /// The cache to update (default: $SAFEUAV_TUNING_CACHE, else ~/.cache/safeuav/tuning.json).
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Longest the timing may take per batch, in seconds; layers left keep their defaults.
    /// Shapes the cache already has are not timed again (delete the file to re-time them).
    #[arg(long, default_value_t = 300.0)]
    budget: f64,
}

/// The longest budget `--budget` takes: a day.
const MAX_BUDGET_S: f64 = 86_400.0;

pub fn run(a: Args) -> Result<()> {
    let model = a.net.load()?;
    if !(a.budget.is_finite() && a.budget > 0.0 && a.budget <= MAX_BUDGET_S) {
        return Err(Error::InvalidArgument(format!("--budget: expected seconds in (0, {MAX_BUDGET_S}], found {}", a.budget)));
    }
    let env = safeuav::EngineConfig::from_env()?;
    let cache = a.cache.clone().or_else(|| env.tuning_cache()).ok_or_else(|| {
        Error::InvalidArgument("no tuning cache location: give --cache FILE (or set SAFEUAV_TUNING_CACHE or HOME)".into())
    })?;
    let mut io = safeuav::files::Io::default();
    io.read_all(&a.net.model).write(&cache, "the tuning cache");
    if let Some(dir) = cache.parent().filter(|d| !d.as_os_str().is_empty()) {
        io.folder(dir);
    }
    io.check()?;
    for &batch in &a.batch {
        let config = safeuav::EngineConfig {
            height: a.size.0,
            width: a.size.1,
            batch,
            backend: Backend::Gpu,
            precision: a.precision,
            adapter: a.adapter.clone().or(env.adapter.clone()),
            tuning: Tuning::Tune { cache: Some(cache.clone()), budget: Duration::from_secs_f64(a.budget) },
            ..env.clone()
        };
        let engine = Engine::new(&model, &config)?;
        super::show_warnings(&engine);
        #[cfg(feature = "gpu")]
        report(&engine, &cache)?;
    }
    Ok(())
}

/// What each layer will run and why, and whether the cache was written.
#[cfg(feature = "gpu")]
fn report(engine: &Engine, cache: &std::path::Path) -> Result<()> {
    use super::{note, out};
    use safeuav::gpu::Source;
    let gpu = engine.gpu_engine().ok_or_else(|| Error::NoDevice("tuning needs a GPU adapter".into()))?;
    let report = gpu.tuning();
    out!("=== tuned {} on {}: {:.1} s timing ===", engine.plan().describe(), engine.device(), report.seconds)?;
    out!("{:>3}  {:<40} {:<48} {:<30} {:<7} {:>10}  candidates (us)", "#", "layer", "shape", "kernel", "from", "best us")?;
    for c in gpu.choices() {
        let best = c.timings.iter().map(|t| t.1).fold(f64::INFINITY, f64::min);
        let from = match c.source {
            Source::Tuned => "tuned",
            Source::Cache => "cache",
            Source::Default => "default",
            Source::Forced => "forced",
        };
        let others: Vec<String> = c.timings.iter().map(|(k, s)| format!("{k} {:.0}", s * 1e6)).collect();
        let best = if best.is_finite() { format!("{:.1}", best * 1e6) } else { "-".into() };
        out!(
            "{:>3}  {:<40} {:<48} {:<30} {:<7} {:>10}  {}",
            c.layer,
            c.name,
            c.shape,
            c.kernel.to_string(),
            from,
            best,
            others.join(", ")
        )?;
    }
    match &report.saved {
        Some(Ok(())) => note!("tuning cache: {}", cache.display()),
        Some(Err(e)) => return Err(Error::InvalidArgument(format!("the tuning cache {} was not written: {e}", cache.display()))),
        None => {}
    }
    Ok(())
}
