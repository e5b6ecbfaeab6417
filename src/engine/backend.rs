//! One trait over the three engines a net runs on (the CPU reference, the fast CPU engine, the
//! GPU): what [`crate::Engine`] holds, so that it and its callers never switch on the backend.
//!
//! The two CPU engines share one implementation (`HostRunner`, generic over
//! [`crate::host::HostNet`]): the host-side input normalisation, softmax and class maps that the
//! GPU does in its own kernels.

use super::{softmax_at, Backend, Input};
use crate::error::Result;
use crate::frame::{self, Output};
#[cfg(feature = "gpu")]
use crate::gpu::{GpuEngine, GpuInput};
use crate::guard::Tap;
use crate::host::HostNet;
use crate::model::ModelMeta;
use crate::net::Plan;

/// A net built for one backend, at one size and batch, with every buffer allocated.
pub trait NetBackend: Send + Sync {
    /// One run, any input form to any output form, checked and allocating nothing. The caller
    /// ([`crate::Engine::infer`]) checks the sizes first and poisons the output on failure.
    fn run(&mut self, input: Input<'_>, output: Output<'_>) -> Result<()>;

    /// Runs one layer alone on what its inputs hold (after a full run), waiting for it to finish.
    fn run_layer(&mut self, index: usize) -> Result<()>;

    /// Overwrites a whole tensor before a run (e.g. a skip input of a one-op plan; a set-up call).
    fn write_tensor(&mut self, tensor: usize, data: &[f32]) -> Result<()>;

    /// Per-layer seconds over `iters` separate profiled runs, and how they were taken.
    fn profile(&mut self, iters: usize) -> Result<(String, Vec<Vec<f64>>)>;

    /// `(weights, activations, staging)` bytes: on the device for the GPU, in host memory for the CPU.
    fn memory(&self) -> (u64, u64, u64);

    /// What it runs on, e.g. `cpu fast (avx2 kernels, 2 threads)` or the adapter and precision.
    fn device(&self) -> String;

    /// The kernel or routine of each layer, in plan order.
    fn kernels(&self) -> Vec<String>;

    /// The backend it is (never [`Backend::Auto`]).
    fn backend(&self) -> Backend;

    /// The out-of-domain guard's features of image `image` of the last run into `out`, from the
    /// taps' tensors (CPU) or the pooled sums (GPU); false when the run left none.
    fn pool_features(&self, plan: &Plan, taps: &[Tap], image: usize, out: &mut [f32]) -> bool;

    /// The GPU engine, when it is one (kernel choices, tuning, the device).
    #[cfg(feature = "gpu")]
    fn gpu(&self) -> Option<&GpuEngine> {
        None
    }
}

/// How a CPU engine's output is finished on the host.
pub(crate) struct HostPost {
    /// The model's input form (normalisation, colour order, inputs), for RGB8 frames.
    pub meta: ModelMeta,
    /// Softmax probabilities instead of logits.
    pub softmax: bool,
    /// `1 / T` of the model's calibrated softmax.
    pub inv_temperature: f32,
}

/// A CPU engine (reference or fast) with its host-side buffers.
pub(crate) struct HostRunner<E> {
    engine: E,
    backend: Backend,
    post: HostPost,
    /// Logits when the caller wants classes.
    logits: Vec<f32>,
    /// Normalised RGB8 frames.
    input: Vec<f32>,
}

impl<E: HostNet> HostRunner<E> {
    /// `engine` with buffers for the logits (class maps) and normalised RGB8 frames.
    pub(crate) fn new(engine: E, backend: Backend, post: HostPost) -> Result<Self> {
        let plan = engine.plan();
        let logits = crate::alloc::zeroed(logits_len(plan), "the CPU engine's logits")?;
        let input = crate::alloc::zeroed(plan.input_len(), "the CPU engine's input")?;
        Ok(HostRunner { engine, backend, post, logits, input })
    }

    /// Host bytes [`HostRunner::new`] allocates beside the engine.
    pub(crate) fn extra_bytes(plan: &Plan) -> u64 {
        4 * (logits_len(plan) + plan.input_len()) as u64
    }
}

/// The logits a CPU engine keeps for class maps: only a net of several classes has them.
fn logits_len(plan: &Plan) -> usize {
    if plan.config.out_channels > 1 {
        plan.output_len()
    } else {
        0
    }
}

impl<E: HostNet + Send + Sync> NetBackend for HostRunner<E> {
    fn run(&mut self, input: Input<'_>, output: Output<'_>) -> Result<()> {
        let c = self.engine.plan().config;
        let x = match input {
            Input::F32(x) => x,
            Input::Rgb8 { data, row_stride } => {
                let frame_len = c.height * c.width * c.in_channels;
                for (n, dst) in self.input.chunks_exact_mut(frame_len).enumerate() {
                    let src = &data[n * row_stride * c.height..];
                    frame::normalize_rgb8(&self.post.meta, src, c.height, c.width, row_stride, c.in_channels, dst);
                }
                &self.input[..]
            }
        };
        match output {
            Output::F32(y) => {
                self.engine.run(x, y)?;
                if self.post.softmax {
                    let inv = self.post.inv_temperature;
                    y.chunks_exact_mut(c.out_channels).for_each(|p| softmax_at(p, inv));
                }
                Ok(())
            }
            Output::Classes(y) => {
                self.engine.run(x, &mut self.logits)?;
                y.iter_mut().zip(frame::classes(&self.logits, c.out_channels)).for_each(|(d, k)| *d = k);
                Ok(())
            }
        }
    }

    fn run_layer(&mut self, index: usize) -> Result<()> {
        self.engine.run_layer(index);
        Ok(())
    }

    fn write_tensor(&mut self, tensor: usize, data: &[f32]) -> Result<()> {
        self.engine.write_tensor(tensor, data)
    }

    fn profile(&mut self, iters: usize) -> Result<(String, Vec<Vec<f64>>)> {
        let how = format!("wall clock per layer ({})", self.engine.describe());
        Ok((how, (0..iters).map(|_| self.engine.layer_times()).collect()))
    }

    fn memory(&self) -> (u64, u64, u64) {
        let (w, a) = self.engine.memory();
        (w, a, (self.logits.len() * 4 + self.input.len() * 4) as u64)
    }

    fn device(&self) -> String {
        self.engine.describe()
    }

    fn kernels(&self) -> Vec<String> {
        self.engine.kernels()
    }

    fn backend(&self) -> Backend {
        self.backend
    }

    fn pool_features(&self, plan: &Plan, taps: &[Tap], image: usize, out: &mut [f32]) -> bool {
        let mut at = 0;
        for tap in taps {
            let len = plan.tensors[tap.tensor].image_len();
            let n = crate::guard::PER_GROUP * tap.groups;
            crate::guard::pool(&self.engine.tensor(tap.tensor)[image * len..(image + 1) * len], tap, &mut out[at..at + n]);
            at += n;
        }
        true
    }
}

/// The GPU engine with its RGB8 upload rows.
#[cfg(feature = "gpu")]
pub(crate) struct GpuRunner {
    pub(crate) engine: GpuEngine,
    /// RGB8 rows compacted to the upload layout.
    rgb: Vec<u8>,
    /// What it was built at (for [`NetBackend::device`]).
    precision: crate::numeric::Precision,
}

#[cfg(feature = "gpu")]
impl GpuRunner {
    pub(crate) fn new(engine: GpuEngine, precision: crate::numeric::Precision) -> Result<Self> {
        let c = engine.plan().config;
        let rgb = crate::alloc::zeroed(c.batch * c.height * c.width * 3, "the RGB8 upload rows")?;
        Ok(GpuRunner { engine, rgb, precision })
    }
}

#[cfg(feature = "gpu")]
impl NetBackend for GpuRunner {
    fn run(&mut self, input: Input<'_>, output: Output<'_>) -> Result<()> {
        let c = self.engine.plan().config;
        let gpu_input = match input {
            Input::F32(x) => GpuInput::F32(x),
            Input::Rgb8 { data, row_stride } => {
                frame::compact_rows(data, row_stride, c.width * 3, &mut self.rgb);
                GpuInput::Rgb8(&self.rgb)
            }
        };
        self.engine.run(gpu_input, output)
    }

    fn run_layer(&mut self, index: usize) -> Result<()> {
        self.engine.run_layer(index)
    }

    fn write_tensor(&mut self, tensor: usize, data: &[f32]) -> Result<()> {
        self.engine.write_tensor(tensor, data)
    }

    fn profile(&mut self, iters: usize) -> Result<(String, Vec<Vec<f64>>)> {
        self.engine.profile_layers(iters).map(|(m, t)| (m.describe().to_string(), t))
    }

    fn memory(&self) -> (u64, u64, u64) {
        let m = self.engine.memory();
        (m.weights, m.activations, m.staging)
    }

    fn device(&self) -> String {
        format!("gpu {} [{}]", crate::gpu::describe(self.engine.adapter()), self.precision.name())
    }

    fn kernels(&self) -> Vec<String> {
        self.engine.kernels().map(String::from).collect()
    }

    fn backend(&self) -> Backend {
        Backend::Gpu
    }

    fn pool_features(&self, plan: &Plan, taps: &[Tap], image: usize, out: &mut [f32]) -> bool {
        gpu_features(&self.engine, plan, taps, image, out)
    }

    fn gpu(&self) -> Option<&GpuEngine> {
        Some(&self.engine)
    }
}

/// The guard's features of image `image` from a GPU engine's pooled sums of its last run (false
/// when it pools none): per tap the (sums, squares) per group become the three values per group.
#[cfg(feature = "gpu")]
pub(crate) fn gpu_features(engine: &GpuEngine, plan: &Plan, taps: &[Tap], image: usize, out: &mut [f32]) -> bool {
    let Some((pooled, stride)) = engine.pooled() else { return false };
    let sums = &pooled[image * stride..];
    let (mut at, mut pooled_at) = (0, 0);
    for tap in taps {
        let t = &plan.tensors[tap.tensor];
        let (s, q) = (&sums[pooled_at..pooled_at + tap.groups], &sums[pooled_at + tap.groups..pooled_at + 2 * tap.groups]);
        let n = crate::guard::PER_GROUP * tap.groups;
        crate::guard::from_sums(s, q, t.height * t.width * tap.per_group(), &mut out[at..at + n]);
        at += n;
        pooled_at += 2 * tap.groups;
    }
    true
}
