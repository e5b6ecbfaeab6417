//! One engine for both backends: a model file, a size, a batch, a backend and a precision in;
//! `run` into caller-owned buffers out. Everything is allocated when the engine is built, after
//! the memory it needs has been computed from the plan and checked against a limit.
//!
//! A run that fails for any reason but an invalid argument (which touches nothing) leaves its
//! output poisoned (every value NaN, every class [`frame::CLASS_UNKNOWN`]): a caller that drops
//! the error still cannot read it as a result.

use crate::alloc::MemoryLimit;
use crate::error::{Error, Result};
use crate::fast::{FastEngine, Isa, Winograd};
use crate::frame;
pub use crate::frame::Output;
use crate::gpu::DeviceMemory;
#[cfg(feature = "gpu")]
use crate::gpu::{describe, GpuEngine};
use crate::model::{Model, ModelMeta};
use crate::net::Plan;
use crate::numeric::check_len;
pub use crate::numeric::Precision;
use crate::reference::CpuEngine;
use std::str::FromStr;

pub mod backend;
mod domain;
pub mod env;

#[cfg(feature = "gpu")]
use backend::GpuRunner;
pub use backend::NetBackend;
use backend::{HostPost, HostRunner};
pub(crate) use domain::DomainCheck;

/// Where the net runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Backend {
    /// The fastest device found: a hardware GPU adapter, else the fast CPU engine (a software
    /// Vulkan adapter such as lavapipe is never picked over it). [`Engine::device`] says why.
    #[default]
    Auto,
    /// wgpu (Vulkan, Metal, DX12), real GPU first, else a software adapter.
    Gpu,
    /// The fast CPU engine ([`crate::fast`]).
    Cpu,
    /// The plain CPU reference that the tests hold every backend to ([`crate::reference`]).
    Reference,
}

impl Backend {
    /// `auto`, `gpu`, `cpu` or `reference`, as on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Auto => "auto",
            Backend::Gpu => "gpu",
            Backend::Cpu => "cpu",
            Backend::Reference => "reference",
        }
    }
}

impl FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(Backend::Auto),
            "gpu" => Ok(Backend::Gpu),
            "cpu" => Ok(Backend::Cpu),
            "reference" => Ok(Backend::Reference),
            _ => Err(Error::InvalidArgument(format!("backend must be auto, gpu, cpu or reference, found '{s}'"))),
        }
    }
}

/// How to build an [`Engine`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EngineConfig {
    /// Frame height (multiple of 8).
    pub height: usize,
    /// Frame width (multiple of 8).
    pub width: usize,
    /// Frames per run.
    pub batch: usize,
    /// Where to run.
    pub backend: Backend,
    /// Kernel precision.
    pub precision: Precision,
    /// GPU adapter by index, name fragment or `cpu` (default: the best;
    /// [`EngineConfig::from_env`] takes `SAFEUAV_ADAPTER`).
    pub adapter: Option<String>,
    /// Return softmax probabilities instead of logits (HVO models).
    pub softmax: bool,
    /// Host memory the engine may allocate (on a software GPU adapter, its device memory too).
    /// `None`: the memory the system has available ([`EngineConfig::from_env`] takes
    /// `SAFEUAV_MEMORY_LIMIT`).
    pub memory_limit: Option<MemoryLimit>,
    /// The fast CPU engine's instruction set (default: the best this CPU runs;
    /// [`EngineConfig::from_env`] takes `SAFEUAV_CPU_ISA`). One it does not run is an error.
    pub cpu_isa: Option<Isa>,
    /// Which 3x3 convs the fast CPU engine runs as Winograd F(2,3) ([`EngineConfig::from_env`]
    /// takes `SAFEUAV_CPU_WINOGRAD`).
    pub winograd: Winograd,
    /// GPU conv tile shape (default: [`crate::gpu::Tiles::SOFTWARE`] on a software adapter and
    /// [`crate::gpu::Tiles::HARDWARE`] on any other; [`EngineConfig::from_env`] takes `SAFEUAV_TILES`).
    pub tiles: Option<crate::gpu::Tiles>,
    /// Run every GPU conv layer on the workgroup-tiled kernel with this block (exclusive with
    /// `tiles`). Neither: each layer's kernel comes from `tuning`.
    pub block: Option<crate::gpu::Block>,
    /// Run every GPU conv layer on the cooperative-matrix kernel with this shape (f16 precision,
    /// an adapter with f16 matrices of the shape's fragments and subgroup size, see
    /// [`crate::gpu::MatrixUnit`]; exclusive with `tiles` and `block`).
    pub matrix: Option<crate::gpu::Matrix>,
    /// How GPU conv kernels are tuned per layer (default: cached choices, read only).
    pub tuning: crate::gpu::Tuning,
    /// Pool the out-of-domain guard's features every run even when the model has no guard
    /// (`safeuav calibrate` fits one from them); with a guard they are pooled anyway.
    pub features: bool,
}

impl EngineConfig {
    /// The GPU kernel choice it asks for.
    pub fn kernels(&self) -> crate::gpu::KernelConfig {
        crate::gpu::KernelConfig { tiles: self.tiles, block: self.block, matrix: self.matrix, tuning: self.tuning.clone() }
    }
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig {
            height: 240,
            width: 320,
            batch: 1,
            backend: Backend::Auto,
            precision: Precision::F32,
            adapter: None,
            softmax: false,
            features: false,
            memory_limit: None,
            cpu_isa: None,
            winograd: Winograd::Auto,
            tiles: None,
            block: None,
            matrix: None,
            tuning: crate::gpu::Tuning::default(),
        }
    }
}

/// Which CPU engine, and why it was chosen when `auto` chose it.
pub(crate) struct CpuChoice {
    /// The plain reference instead of the fast engine.
    pub reference: bool,
    /// Why `auto` runs on the CPU.
    pub why: Option<String>,
}

/// Builds with `gpu` or `cpu` as `config.backend` says. `Auto` takes a hardware GPU adapter; it
/// takes the fast CPU engine (passing it why) when there is none, or when the best adapter is a
/// software rasteriser (lavapipe, llvmpipe, SwiftShader: the same CPU cores through a Vulkan
/// driver, slower than native code on them). An adapter named by the config or by
/// `EngineConfig::from_env` (`SAFEUAV_ADAPTER`) is always used, and one that cannot be had is an error, not a silent change
/// of device.
pub(crate) fn on_backend<T>(config: &EngineConfig, gpu: impl FnOnce() -> Result<T>, cpu: impl FnOnce(CpuChoice) -> Result<T>) -> Result<T> {
    let on_cpu = |why: String| CpuChoice { reference: false, why: Some(why) };
    match config.backend {
        Backend::Cpu => cpu(CpuChoice { reference: false, why: None }),
        Backend::Reference => cpu(CpuChoice { reference: true, why: None }),
        Backend::Gpu => gpu(),
        // An adapter named is always used: in a build without the GPU engine that is an error.
        #[cfg(not(feature = "gpu"))]
        Backend::Auto if crate::gpu::requested_adapter(config.adapter.as_deref()).is_some() => gpu(),
        #[cfg(not(feature = "gpu"))]
        Backend::Auto => cpu(on_cpu(crate::gpu::NOT_BUILT.into())),
        #[cfg(feature = "gpu")]
        Backend::Auto if crate::gpu::requested_adapter(config.adapter.as_deref()).is_some() => gpu(),
        #[cfg(feature = "gpu")]
        Backend::Auto => match crate::gpu::best_adapter() {
            None => cpu(on_cpu("wgpu found no GPU adapter".into())),
            // The CPU engines run f32 only: f16 asked for stays on the software adapter.
            Some(info) if info.device_type == wgpu::DeviceType::Cpu && config.precision == Precision::F32 => cpu(on_cpu(format!(
                "the best GPU adapter, {}, is a software rasteriser on these same CPU cores; the native CPU engine is faster",
                describe(&info)
            ))),
            Some(_) => match gpu() {
                Err(Error::NoDevice(why)) => cpu(on_cpu(why)),
                built => built,
            },
        },
    }
}

/// A CPU engine (the fast one, or the reference) for `plan`, after checking the memory it and its
/// host buffers need against the limit.
fn host_runner(model: &Model, plan: &Plan, reference: bool, config: &EngineConfig, post: HostPost) -> Result<Box<dyn NetBackend>> {
    let isa = match config.cpu_isa {
        None => Isa::detect(),
        Some(isa) if isa.supported() => isa,
        Some(isa) => return Err(Error::InvalidArgument(format!("CPU instruction set {}: this CPU does not run it", isa.name()))),
    };
    let winograd = config.winograd;
    let needed = HostRunner::<CpuEngine>::extra_bytes(plan)
        + if reference { CpuEngine::memory_needed(plan, model.param_count()) } else { FastEngine::memory_needed(plan, isa, winograd) };
    let limit = crate::alloc::limit(config.memory_limit, true)?;
    let what = if reference { "the CPU reference engine" } else { "the CPU engine" };
    crate::alloc::check(|| format!("{what} for {}", plan.describe()), needed, &limit)?;
    Ok(if reference {
        Box::new(HostRunner::new(CpuEngine::new(model, plan.clone())?, Backend::Reference, post)?)
    } else {
        Box::new(HostRunner::new(FastEngine::from_model(model, plan.clone(), isa, winograd)?, Backend::Cpu, post)?)
    })
}

/// What one run reads.
#[derive(Clone, Copy)]
pub enum Input<'a> {
    /// `[batch, H, W, Cin]` f32, already normalised.
    F32(&'a [f32]),
    /// `batch` RGB8 frames one after another, each `H` rows of `row_stride` bytes; normalised as
    /// the model file declares (RGB-only models).
    Rgb8 {
        /// The frames.
        data: &'a [u8],
        /// Bytes from one row to the next (at least `W * 3`).
        row_stride: usize,
    },
}

/// A model ready to run at one size and batch.
pub struct Engine {
    meta: ModelMeta,
    plan: Plan,
    /// The net on its backend.
    runner: Box<dyn NetBackend>,
    device: String,
    softmax: bool,
    guard: Option<DomainCheck>,
}

impl Engine {
    /// Builds the engine: plan, weights, every buffer (and, on the GPU, every pipeline, warmed).
    pub fn new(model: &Model, config: &EngineConfig) -> Result<Engine> {
        let plan = model.plan(config.height, config.width, config.batch)?;
        if config.softmax && plan.config.out_channels < 2 {
            return Err(Error::InvalidArgument("softmax needs a model with several output channels; this one has 1".into()));
        }
        let temperature = crate::model::temperature(&model.meta);
        let guard = DomainCheck::new(model, &plan, config.features)?;
        #[cfg(feature = "gpu")]
        let post =
            crate::gpu::Post { softmax: config.softmax, temperature, taps: guard.as_ref().map_or_else(Vec::new, |g| g.taps().to_vec()) };
        #[cfg(not(feature = "gpu"))]
        let gpu = || -> Result<(Box<dyn NetBackend>, String)> { Err(Error::NoDevice(crate::gpu::NOT_BUILT.into())) };
        #[cfg(feature = "gpu")]
        let gpu = || -> Result<(Box<dyn NetBackend>, String)> {
            let engine = GpuEngine::new(
                model,
                plan.clone(),
                config.precision,
                (config.adapter.as_deref(), &config.kernels()),
                &post,
                config.memory_limit,
            )?;
            let runner = GpuRunner::new(engine, config.precision)?;
            let device = runner.device();
            Ok((Box::new(runner), device))
        };
        let cpu = |choice: CpuChoice| -> Result<(Box<dyn NetBackend>, String)> {
            if config.precision != Precision::F32 {
                return Err(Error::InvalidArgument("the CPU backends run f32 only; found precision f16".into()));
            }
            // The host's softmax and RGB8 normalisation need the model's input form, not its
            // guard's statistics or provenance.
            let meta = ModelMeta { guard: None, extra: Default::default(), ..model.meta.clone() };
            let post = HostPost { meta, softmax: config.softmax, inv_temperature: 1.0 / temperature };
            let runner = host_runner(model, &plan, choice.reference, config, post)?;
            let mut device = runner.device();
            if let Some(why) = choice.why {
                device.push_str(&format!("; not a GPU: {why}"));
            }
            Ok((runner, device))
        };
        let (runner, device) = on_backend(config, gpu, cpu)?;
        Ok(Engine { meta: model.meta.clone(), plan, runner, device, softmax: config.softmax, guard })
    }

    /// The out-of-domain verdict on each image of the last run (None when the model has no guard,
    /// or the last run failed).
    pub fn domain(&self) -> Option<&[crate::guard::Domain]> {
        self.guard.as_ref().and_then(DomainCheck::domain)
    }

    /// The guard's features of each image of the last run, `[batch, dim]` (None without a guard
    /// or `EngineConfig::features`, or after a failed run).
    pub fn features(&self) -> Option<&[f32]> {
        self.guard.as_ref().and_then(DomainCheck::features)
    }

    /// Whether the model carries a fitted out-of-domain guard.
    pub fn has_guard(&self) -> bool {
        self.guard.as_ref().is_some_and(DomainCheck::has_guard)
    }

    /// The guard's features and verdicts after a successful run, from the backend's tensors (CPU)
    /// or pooled sums (GPU).
    /// Device memory the GPU engine allocated (`None` on the CPU).
    pub fn device_memory(&self) -> Option<DeviceMemory> {
        #[cfg(feature = "gpu")]
        return self.runner.gpu().map(GpuEngine::memory);
        #[cfg(not(feature = "gpu"))]
        None
    }

    /// Kernel variant of each layer (GPU), or the CPU engine's routine.
    pub fn kernels(&self) -> Vec<String> {
        self.runner.kernels()
    }

    /// Runs one layer alone on what its inputs hold (after a full run), waiting for it to finish.
    pub fn run_layer(&mut self, index: usize) -> Result<()> {
        self.runner.run_layer(index)
    }

    /// Overwrites a whole tensor before a run (e.g. a skip input of a one-op plan; a set-up call
    /// that may allocate).
    pub fn write_tensor(&mut self, tensor: usize, data: &[f32]) -> Result<()> {
        self.runner.write_tensor(tensor, data)
    }

    /// Per-layer seconds over `iters` separate profiled runs, and how they were taken.
    pub fn profile_layers(&mut self, iters: usize) -> Result<(String, Vec<Vec<f64>>)> {
        self.runner.profile(iters)
    }

    /// `(weights, activations, staging)` bytes: on the device for the GPU, in host memory for the CPU.
    pub fn memory(&self) -> (u64, u64, u64) {
        self.runner.memory()
    }

    /// The GPU adapter's details, when on the GPU.
    #[cfg(feature = "gpu")]
    pub fn adapter(&self) -> Option<&wgpu::AdapterInfo> {
        self.runner.gpu().map(GpuEngine::adapter)
    }

    /// The GPU engine, when on the GPU: its kernel choices per layer, tuning report, warnings.
    #[cfg(feature = "gpu")]
    pub fn gpu_engine(&self) -> Option<&GpuEngine> {
        self.runner.gpu()
    }

    /// What went wrong at build without failing it (e.g. a corrupt tuning cache), for the caller
    /// to show; empty on the CPU.
    pub fn warnings(&self) -> &[String] {
        #[cfg(feature = "gpu")]
        return self.gpu_engine().map_or(&[], |g| g.warnings());
        #[cfg(not(feature = "gpu"))]
        &[]
    }

    /// The GPU device it runs on, when on the GPU (e.g. to share it, or to test device loss).
    #[cfg(feature = "gpu")]
    pub fn gpu(&self) -> Option<&std::sync::Arc<crate::gpu::Gpu>> {
        self.runner.gpu().map(GpuEngine::gpu)
    }

    /// The backend it runs on (never `Auto`: what `Auto` chose).
    pub fn backend(&self) -> Backend {
        self.runner.backend()
    }

    /// True when the net runs on a GPU adapter.
    pub fn is_gpu(&self) -> bool {
        self.runner.backend() == Backend::Gpu
    }

    /// Whether its HVO outputs are softmax probabilities (`EngineConfig::softmax`) rather than logits.
    pub fn softmax(&self) -> bool {
        self.softmax
    }

    /// The plan it runs.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// What it runs on, e.g. `cpu reference (2 threads)` or the adapter's name and backend.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// `(height, width, channels)` of one output frame.
    pub fn output_shape(&self) -> (usize, usize, usize) {
        let c = self.plan.config;
        (c.height, c.width, c.out_channels)
    }

    /// Runs on `[batch, H, W, Cin]` f32 input, writing `[batch, H, W, Cout]` f32 output.
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        self.infer(Input::F32(input), Output::F32(output))
    }

    /// Runs on `batch` RGB8 frames stacked one after another (each `H` rows of `row_stride` bytes).
    pub fn run_rgb8(&mut self, rgb: &[u8], row_stride: usize, output: &mut [f32]) -> Result<()> {
        self.infer(Input::Rgb8 { data: rgb, row_stride }, Output::F32(output))
    }

    /// One run, any input form to any output form. A run that fails for any reason but an
    /// invalid argument poisons the output (NaN values, [`frame::CLASS_UNKNOWN`] classes).
    pub fn infer(&mut self, input: Input<'_>, mut output: Output<'_>) -> Result<()> {
        if let Some(g) = &mut self.guard {
            g.start();
        }
        let result = self.infer_unpoisoned(input, &mut output);
        if matches!(&result, Err(e) if e.poisons()) {
            output.poison();
        }
        if let (Ok(()), Some(g)) = (&result, &mut self.guard) {
            g.measure(&self.plan, input);
            let (plan, runner) = (&self.plan, &self.runner);
            g.judge(plan.config.batch, |taps, image, out| runner.pool_features(plan, taps, image, out));
        }
        result
    }

    fn infer_unpoisoned(&mut self, input: Input<'_>, output: &mut Output<'_>) -> Result<()> {
        let c = self.plan.config;
        if let Input::Rgb8 { data, row_stride } = input {
            self.check_rgb8(data, row_stride)?;
        }
        match output {
            Output::F32(y) => check_len("output", "f32 elements", y.len(), self.plan.output_len())?,
            Output::Classes(y) => check_len("class map", "bytes", y.len(), c.batch * c.height * c.width)?,
        }
        self.runner.run(input, output.reborrow())
    }

    fn check_rgb8(&self, rgb: &[u8], row_stride: usize) -> Result<()> {
        let c = self.plan.config;
        if !frame::takes_rgb8(&self.meta) {
            return Err(Error::InvalidArgument(format!(
                "the model takes inputs '{}'; RGB frames alone can feed only an 'rgb' or 'gray' model",
                self.meta.inputs_string()
            )));
        }
        frame::check_rgb8(rgb.len(), c.height, c.width, c.batch, row_stride).map(|_| ())
    }
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = self.plan.config;
        write!(f, "Engine({} {}x{} batch {} on {})", c.arch, c.height, c.width, c.batch, self.device)
    }
}

/// Softmax in place over one pixel's channels.
pub fn softmax(v: &mut [f32]) {
    softmax_at(v, 1.0)
}

/// Softmax of `logits * inv_temperature` in place over one pixel's channels (a calibrated
/// model's probabilities: `softmax(logits / T)`), in the order of operations the GPU's head uses.
pub fn softmax_at(v: &mut [f32], inv_temperature: f32) {
    let m = v.iter().map(|x| x * inv_temperature).fold(f32::NEG_INFINITY, f32::max);
    let mut total = 0.0;
    for x in v.iter_mut() {
        *x = (*x * inv_temperature - m).exp();
        total += *x;
    }
    v.iter_mut().for_each(|x| *x /= total);
}
