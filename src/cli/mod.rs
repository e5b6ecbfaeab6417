//! Subcommands of the `safeuav` binary, one file each.

mod bench;
mod calibrate;
mod convert;
mod eval;
mod infer;
mod inspect;
mod land;
mod mavlink;
mod plan;
mod seeded;
mod synth;
mod tune;
mod video;

use clap::{Parser, Subcommand};
use safeuav::{Error, Result};
use std::io::Write;
use std::path::PathBuf;

/// Prints a line to stdout, as `println!` does, but a failed write (a full disk: ENOSPC) is an
/// error value instead of a panic. A closed pipe ends the process quietly by SIGPIPE (main.rs).
macro_rules! out {
    ($($t:tt)*) => { $crate::cli::write_stdout(format_args!($($t)*)) };
}

/// Prints a line to stderr; a failure to write a diagnostic is ignored (there is nowhere left to
/// report it, and the command's own result does not depend on it).
macro_rules! note {
    ($($t:tt)*) => { $crate::cli::write_stderr(format_args!($($t)*)) };
}

pub(crate) use {note, out};

pub fn write_stdout(args: std::fmt::Arguments<'_>) -> Result<()> {
    let mut o = std::io::stdout().lock();
    o.write_fmt(args).and_then(|()| o.write_all(b"\n")).and_then(|()| o.flush()).map_err(|e| Error::io("<stdout>", e))
}

pub fn write_stderr(args: std::fmt::Arguments<'_>) {
    let mut e = std::io::stderr().lock();
    let _ = e.write_fmt(args).and_then(|()| e.write_all(b"\n"));
}

/// SafeUAV inference engine: depth and Horizontal/Vertical/Other maps from aerial RGB frames.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print the per-layer plan of a net: shapes, parameters, MACs.
    Plan(plan::Args),
    /// Run a model on PNG/JPEG frames and write depth or HVO pictures.
    Infer(infer::Args),
    /// Convert a trained checkpoint (.pth, reference .pkl, safetensors) into a model file.
    Convert(convert::Args),
    /// Show what a model file or checkpoint holds and whether it is ready to run.
    Inspect(inspect::Args),
    /// Benchmark a net: latency, throughput, memory, and per-layer GPU times.
    Bench(bench::Args),
    /// Write a model file with seeded (meaningless) weights, for trying the engine without trained ones.
    SeededModel(seeded::Args),
    /// Render a dataset of synthetic aerial frames with exact depth and HVO labels.
    Synth(synth::Args),
    /// The paper's metrics (HVO accuracy, mIoU, ...; depth RMSE, meters, ...) of a model on a dataset.
    Eval(eval::Args),
    /// Time every GPU conv kernel candidate per layer on this adapter and keep the fastest in the tuning cache.
    Tune(tune::Args),
    /// Landing sites from an HVO model (and optionally a depth model) over a sequence of frames.
    Land(land::Args),
    /// Fit a model's softmax temperature and out-of-domain guard on synth splits, into a copy of it.
    Calibrate(calibrate::Args),
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Plan(a) => plan::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Convert(a) => convert::run(a),
        Command::Inspect(a) => inspect::run(a),
        Command::Infer(a) => infer::run(a),
        Command::SeededModel(a) => seeded::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Eval(a) => eval::run(a),
        Command::Tune(a) => tune::run(a),
        Command::Land(a) => land::run(a),
        Command::Calibrate(a) => calibrate::run(a),
    }
}

/// Where a command runs its nets (shared by `infer` and `bench`).
#[derive(clap::Args, Debug, Clone)]
pub struct DeviceArgs {
    /// auto (a hardware GPU if one exists, else the fast CPU engine; never a software Vulkan
    /// adapter such as lavapipe), gpu (any adapter, software too), cpu (the fast CPU engine) or
    /// reference (the plain CPU reference).
    #[arg(long, default_value = "auto")]
    pub backend: safeuav::Backend,
    /// Kernel precision on the GPU: f32 or f16.
    #[arg(long, default_value = "f32")]
    pub precision: safeuav::Precision,
    /// GPU adapter: index, part of its name, or `cpu` for a software one (default: $SAFEUAV_ADAPTER, else the best).
    #[arg(long)]
    pub adapter: Option<String>,
    /// GPU conv kernel for every layer, e.g. tiled-m64n32-t4x8-k16 or register-px8co8-w16n16
    /// (default: per layer from the tuning cache, else the adapter kind's default).
    #[arg(long)]
    pub kernel: Option<safeuav::gpu::ConvKernel>,
    /// The tuning cache to read (default: $SAFEUAV_TUNING_CACHE, else ~/.cache/safeuav/tuning.json).
    #[arg(long)]
    pub tuning_cache: Option<PathBuf>,
    /// Ignore the tuning cache: every layer runs the adapter kind's default kernel.
    #[arg(long, conflicts_with_all = ["tuning_cache", "kernel"])]
    pub no_tuning: bool,
}

impl DeviceArgs {
    /// Refuses GPU options with a CPU backend: silently ignored, they would say the run used them.
    pub fn check(&self) -> Result<()> {
        if matches!(self.backend, safeuav::Backend::Cpu | safeuav::Backend::Reference) {
            let given = [
                ("--adapter", self.adapter.is_some()),
                ("--kernel", self.kernel.is_some()),
                ("--tuning-cache", self.tuning_cache.is_some()),
                ("--no-tuning", self.no_tuning),
                ("--precision f16", self.precision == safeuav::Precision::F16),
            ];
            if let Some((flag, _)) = given.iter().find(|(_, g)| *g) {
                return Err(Error::InvalidArgument(format!(
                    "{flag} is for the GPU backend; --backend {} runs on the CPU in f32 (drop {flag}, or use --backend gpu|auto)",
                    self.backend.name()
                )));
            }
        }
        Ok(())
    }

    /// An engine configuration at a size and batch.
    /// The environment's settings (`EngineConfig::from_env`) under the flags: a flag given wins
    /// over the variable for the same setting (`--kernel` over `SAFEUAV_TILES`, `--adapter` over
    /// `SAFEUAV_ADAPTER`, `--tuning-cache` over `SAFEUAV_TUNING_CACHE`).
    pub fn config(&self, (height, width): (usize, usize), batch: usize) -> Result<safeuav::EngineConfig> {
        use safeuav::gpu::{ConvKernel, Tuning};
        let env = safeuav::EngineConfig::from_env()?;
        let (tiles, block, matrix) = match self.kernel {
            Some(ConvKernel::Register(t)) => (Some(t), None, None),
            Some(ConvKernel::Tiled(b)) => (None, Some(b), None),
            Some(ConvKernel::Matrix(m)) => (None, None, Some(m)),
            None => (env.tiles, None, None),
        };
        let cache = self.tuning_cache.clone().or_else(|| match &env.tuning {
            Tuning::Cached { cache } | Tuning::Tune { cache, .. } => cache.clone(),
            Tuning::Off => None,
        });
        Ok(safeuav::EngineConfig {
            height,
            width,
            batch,
            backend: self.backend,
            precision: self.precision,
            adapter: self.adapter.clone().or(env.adapter.clone()),
            tiles,
            block,
            matrix,
            tuning: if self.no_tuning { Tuning::Off } else { Tuning::Cached { cache } },
            ..env
        })
    }
}

/// `--arch` (seeded weights) or `--model FILE`, for commands that time a net rather than use its
/// results (`bench`, `tune`).
#[derive(clap::Args, Debug)]
pub struct ModelArgs {
    /// Which net (with seeded weights unless --model is given: timings do not depend on the values).
    #[arg(long)]
    pub arch: Option<safeuav::Arch>,
    /// A model file instead of seeded weights.
    #[arg(long)]
    pub model: Option<PathBuf>,
}

impl ModelArgs {
    /// The model file, or a seeded net of `--arch`; an `--arch` contradicting the file is an error.
    pub fn load(&self) -> Result<safeuav::Model> {
        use safeuav::model::{DType, ModelMeta, Task};
        match (&self.model, self.arch) {
            (Some(path), arch) => {
                let m = safeuav::Model::load(path)?;
                if let Some(arch) = arch.filter(|&arch| arch != m.meta.arch) {
                    return Err(Error::InvalidArgument(format!(
                        "--arch {arch} contradicts the model file {}, which holds a {} net; give one or the other",
                        path.display(),
                        m.meta.arch
                    )));
                }
                Ok(m)
            }
            (None, Some(arch)) => safeuav::Model::seeded(ModelMeta::new(arch, Task::Depth, 3), 1, DType::F32),
            (None, None) => Err(Error::InvalidArgument("give --arch large|small (seeded weights) or --model FILE".into())),
        }
    }
}

/// Shows an engine's build warnings (a corrupt or stale tuning cache, ...) on stderr.
pub fn show_warnings(engine: &safeuav::Engine) {
    for w in engine.warnings() {
        note!("warning: {w}");
    }
}

/// `HxW` for clap.
pub fn parse_size(s: &str) -> std::result::Result<(usize, usize), String> {
    safeuav::net::parse_size(s).map_err(|e| e.to_string())
}
