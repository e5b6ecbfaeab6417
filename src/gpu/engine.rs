//! The engine proper (the `gpu` feature): buffers, pipelines, bind groups, one submit a run.

use super::build::{BufferLimits, BuildPlan};
use super::layers::{self, Dispatch, LayerWeights, Tensors};
use super::readback::FAULT_BYTES;
use super::{
    autotune, describe, frame, guard, kernels, memory, tuning, DeviceMemory, Gpu, KernelConfig, LayerChoice, Tuning, TuningReport,
};
use crate::error::{Error, Result};
use crate::frame::Output;
use crate::model::{layer_weights, ConvWeights, Model, ModelMeta};
use crate::net::Plan;
use crate::numeric::{check_len, DType, Precision};
use std::sync::atomic::AtomicU8;
use std::sync::Arc;

/// Input of one GPU run.
pub enum GpuInput<'a> {
    /// `[batch, H, W, Cin]` f32, already normalised.
    F32(&'a [f32]),
    /// `batch` packed RGB8 frames (`H*W*3` bytes each), normalised on the GPU.
    Rgb8(&'a [u8]),
}

/// Runs one model's plan on a wgpu device.
pub struct GpuEngine {
    pub(super) gpu: Arc<Gpu>,
    pub(super) plan: Plan,
    pub(super) buffers: Vec<wgpu::Buffer>,
    pub(super) _weights: Vec<LayerWeights>,
    pub(super) layers: Vec<Dispatch>,
    pub(super) frame: frame::FrameInput,
    pub(super) head: frame::HeadPost,
    pub(super) input: (usize, u64),
    pub(super) output: (usize, u64),
    pub(super) staging: wgpu::Buffer,
    pub(super) class_staging: wgpu::Buffer,
    /// Numerical-fault counters of the run (`kernels/conv.wgsl`), copied behind the output into
    /// the staging buffer so that they come back in the same map.
    pub(super) faults: wgpu::Buffer,
    pub(super) memory: DeviceMemory,
    pub(super) softmax: bool,
    /// The out-of-domain guard's pools, and their sums as the last run read them back.
    pub(super) guard: Option<guard::GuardPool>,
    pub(super) pooled: Vec<f32>,
    pub(super) choices: Vec<LayerChoice>,
    pub(super) warnings: Vec<String>,
    pub(super) tuning: TuningReport,
    pub(super) buffer_of: Vec<usize>,
    pub(super) tensor_types: Vec<DType>,
    pub(super) map_state: Arc<AtomicU8>,
}

/// What the engine does after the net: softmax (at a temperature) for probabilities, and the
/// out-of-domain guard's pooling of its taps.
#[derive(Clone, Debug)]
pub struct Post {
    /// Softmax over the output (HVO probabilities instead of logits).
    pub softmax: bool,
    /// Its temperature: `softmax(logits / temperature)`.
    pub temperature: f32,
    /// Tensors the guard pools (empty: none).
    pub taps: Vec<crate::guard::Tap>,
}

impl Default for Post {
    fn default() -> Self {
        Post { softmax: false, temperature: 1.0, taps: Vec::new() }
    }
}

/// Longest a run may take before it is reported as hung.
pub(super) const RUN_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(600);

/// Builds every layer's dispatch with `build(factory, layer index)`, on up to 4 threads; returns
/// them in plan order. Pipelines are most of a build (each a shader compile: 25-120 ms on lavapipe) and layers
/// are independent, so compiling them side by side cuts build to first frame by about the thread
/// count; each thread has its own factory (its own shader modules and layouts). Only pipelines and
/// bind groups are made here: their errors are validation errors (bugs), which reach the device's
/// uncaptured-error sink and `Gpu::check` from any thread.
pub(super) fn build_layers<F>(device: &wgpu::Device, plan: &Plan, build: F) -> Result<Vec<layers::Dispatch>>
where
    F: Fn(&mut kernels::PipelineFactory<'_>, usize) -> Result<layers::Dispatch> + Sync,
{
    let n = plan.layers.len();
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).clamp(1, 4).min(n.max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    // Longest first, so that no thread is left compiling a long one while the others idle: the
    // transposed convs (two pipelines each in the register family, and its largest sources: 85-95
    // ms a pipeline on lavapipe against 25-50 for the rest) come last in plan order. Small on
    // lavapipe, 5 alternating runs: pipelines 620 -> 565 ms (mean).
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| !matches!(plan.layers[i].op, crate::net::Op::ConvTranspose3x3 { .. }));
    let order = &order;
    let work = || {
        let mut f = kernels::PipelineFactory::new(device);
        let mut done = Vec::new();
        loop {
            let k = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let Some(&i) = order.get(k) else { return done };
            done.push((i, build(&mut f, i)));
        }
    };
    let mut built: Vec<(usize, Result<layers::Dispatch>)> = std::thread::scope(|scope| {
        let helpers: Vec<_> = (1..threads).map(|_| scope.spawn(work)).collect();
        let mut all = work();
        for h in helpers {
            // A panic in a helper is a bug; the build fails with an error rather than taking the
            // caller (flight software) down with it.
            all.extend(h.join().map_err(|_| Error::Gpu("a thread building the layers' pipelines panicked (a bug)".into()))?);
        }
        Ok::<_, Error>(all)
    })?;
    built.sort_by_key(|(i, _)| *i);
    built.into_iter().map(|(_, d)| d).collect()
}

/// The activation buffers of a memory plan, and the small buffers every dispatch may bind.
struct Activations {
    buffers: Vec<wgpu::Buffer>,
    /// Bound where a kernel has no skip input / no running sum.
    dummy_read: wgpu::Buffer,
    dummy_rw: wgpu::Buffer,
    /// Numerical-fault counters of the run.
    faults: wgpu::Buffer,
}

impl Activations {
    fn new(device: &wgpu::Device, mem: &memory::MemoryPlan) -> Activations {
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
        let buffer = |label: &str, size, usage| {
            device.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: false })
        };
        Activations {
            buffers: mem.buffers.iter().enumerate().map(|(i, &size)| buffer(&format!("activations {i}"), size, storage)).collect(),
            dummy_read: buffer("unused read", 16, wgpu::BufferUsages::STORAGE),
            dummy_rw: buffer("unused read_write", 16, wgpu::BufferUsages::STORAGE),
            faults: buffer("numerical faults", FAULT_BYTES, storage),
        }
    }

    /// Each tensor's buffer and type, as the dispatches bind them.
    fn tensors<'a>(&'a self, plan: &'a Plan, build: &BuildPlan, weights: DType) -> Tensors<'a> {
        Tensors {
            plan,
            buffer: build.memory.buffer_of.iter().map(|&b| &self.buffers[b]).collect(),
            ty: build.tensor_types.clone(),
            weights,
            dummy_read: &self.dummy_read,
            dummy_rw: &self.dummy_rw,
            faults: &self.faults,
        }
    }
}

/// Times the kernel candidates of every conv layer and keeps the fastest in `choices` and the
/// cache, when the device's tuning asks for it; the report says what was done.
fn tune(
    gpu: &Gpu,
    factory: &mut kernels::PipelineFactory<'_>,
    tensors: &Tensors<'_>,
    (conv_weights, choices): (&[Option<ConvWeights>], &mut Vec<Option<LayerChoice>>),
    cache: &mut tuning::Cache,
    weight_type: DType,
    warnings: &mut Vec<String>,
) -> Result<TuningReport> {
    let mut report = TuningReport { cache: cache.path().map(|p| p.to_path_buf()), ..Default::default() };
    if let Tuning::Tune { budget, .. } = gpu.tuning {
        let started = std::time::Instant::now();
        report.untimed = autotune::tune(gpu, factory, tensors, conv_weights, choices, cache, weight_type, budget, warnings)?;
        report.seconds = started.elapsed().as_secs_f64();
        if report.untimed > 0 {
            warnings.push(format!("tuning: the budget of {budget:?} ran out; {} layers keep their default kernel", report.untimed));
        }
        let saved = cache.save().map_err(|e| e.to_string());
        if let Err(e) = &saved {
            warnings.push(format!("tuning cache not written: {e}"));
        }
        report.saved = Some(saved);
    }
    Ok(report)
}

/// Each conv layer's weights packed for its kernel on the device (`None` for pools).
fn upload_weights(
    device: &wgpu::Device,
    limits: &wgpu::Limits,
    plan: &Plan,
    conv_weights: &[Option<ConvWeights>],
    choices: &[Option<LayerChoice>],
    weight_type: DType,
) -> Result<Vec<Option<LayerWeights>>> {
    let mut weights = Vec::new();
    for ((layer, cw), choice) in plan.layers.iter().zip(conv_weights).zip(choices) {
        weights.push(match choice {
            None => None,
            Some(choice) => {
                let cw = cw.as_ref().ok_or_else(|| Error::InvalidArgument(format!("layer {} has no weights", layer.name)))?;
                Some(layers::upload_weights(device, limits, layer, cw, choice.kernel, weight_type)?)
            }
        });
    }
    Ok(weights)
}

impl GpuEngine {
    /// Opens the adapter (`adapter` as in [`Gpu::open`]) and builds everything for `plan`;
    /// `memory_limit` as in [`crate::EngineConfig::memory_limit`].
    pub fn new(
        model: &Model,
        plan: Plan,
        precision: Precision,
        (adapter, kernels): (Option<&str>, &KernelConfig),
        post: &Post,
        memory_limit: Option<crate::alloc::MemoryLimit>,
    ) -> Result<Self> {
        let weights = plan.layers.iter().map(|l| layer_weights(model, l)).collect();
        Self::on_device(Arc::new(Gpu::open(adapter, kernels)?), plan, weights, &model.meta, (precision, post), memory_limit)
    }

    /// An engine for any plan (e.g. one op alone, for tests) with repacked weights per layer;
    /// `meta` says how RGB8 frames are normalised.
    pub fn with_weights(
        plan: Plan,
        conv_weights: Vec<Option<ConvWeights>>,
        meta: &ModelMeta,
        precision: Precision,
        (adapter, kernels): (Option<&str>, &KernelConfig),
        softmax: bool,
    ) -> Result<Self> {
        let post = Post { softmax, ..Default::default() };
        Self::on_device(Arc::new(Gpu::open(adapter, kernels)?), plan, conv_weights, meta, (precision, &post), None)
    }

    /// As [`GpuEngine::with_weights`], on a device already open (several engines can share one,
    /// as the two stages of the two-stage pipeline do). The device memory it needs is computed
    /// first and checked against `memory_limit` (on a software adapter, whose device memory is
    /// host memory, also against the memory available); an allocation the device refuses is
    /// [`Error::TooLarge`] with that figure.
    pub fn on_device(
        gpu: Arc<Gpu>,
        plan: Plan,
        conv_weights: Vec<Option<ConvWeights>>,
        meta: &ModelMeta,
        (precision, post): (Precision, &Post),
        memory_limit: Option<crate::alloc::MemoryLimit>,
    ) -> Result<Self> {
        let softmax = post.softmax;
        let weight_type = precision.storage();
        if weight_type == DType::F16 && !gpu.features.contains(wgpu::Features::SHADER_F16) {
            return Err(Error::InvalidArgument(format!("precision f16 needs SHADER_F16, which {} lacks; use f32", describe(&gpu.info))));
        }
        let limits = gpu.limits.clone();
        let mut warnings = Vec::new();
        let mut cache = tuning::Cache::load(gpu.tuning.cache_path(), &mut warnings);
        let mut choices = autotune::initial(&gpu, &plan, &cache, weight_type, &mut warnings);

        // 1. What it will allocate, checked before anything is.
        let kernels: Vec<_> = choices.iter().map(|c| c.as_ref().map(|c| c.kernel)).collect();
        let pooled_per_image = if post.taps.is_empty() { 0 } else { guard::image_stride(&post.taps) };
        let buffer_limits = BufferLimits { max_binding: limits.max_storage_buffer_binding_size, max_buffer: limits.max_buffer_size };
        let build = BuildPlan::new(&plan, weight_type, &kernels, pooled_per_image, buffer_limits)?;
        let needed = build.needed();
        let software = gpu.info.device_type == wgpu::DeviceType::Cpu;
        let limit = crate::alloc::limit(memory_limit, software)?;
        crate::alloc::check(|| format!("the GPU engine for {} on {}", plan.describe(), gpu.info.name), needed, &limit)?;

        // 2. Activations; a buffer the device refuses lands in this out-of-memory scope (wgpu's
        // error scopes are per thread: weights are uploaded on this one too).
        let device = &gpu.device;
        let out_of_memory = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let activations = Activations::new(device, &build.memory);
        let tensors = activations.tensors(&plan, &build, weight_type);

        // 3. Tuning (when asked), which may change the kernels; 4. the weights for them.
        let mut factory = kernels::PipelineFactory::new(device);
        let report = tune(&gpu, &mut factory, &tensors, (&conv_weights, &mut choices), &mut cache, weight_type, &mut warnings)?;
        let weights = upload_weights(device, &limits, &plan, &conv_weights, &choices, weight_type)?;

        // 5. Every layer's pipeline and bind groups.
        let layers = build_layers(device, &plan, |f, index| {
            let layer = &plan.layers[index];
            match (&choices[index], &weights[index]) {
                (Some(choice), Some(lw)) => layers::conv(f, &tensors, (index, layer), lw, choice.kernel, &limits),
                _ => layers::max_pool(f, &tensors, layer, &limits),
            }
        })?;
        let weights: Vec<_> = weights.into_iter().flatten().collect();

        // 6. The I/O stages: RGB8 input, softmax and argmax, the guard's pools, readbacks.
        let buffers = &activations.buffers;
        let input = (build.memory.buffer_of[plan.input], build.tensor_bytes[plan.input]);
        let output = (build.memory.buffer_of[plan.output], build.tensor_bytes[plan.output]);
        let max_groups = limits.max_compute_workgroups_per_dimension;
        let frame = frame::FrameInput::new(&mut factory, &plan, meta, &buffers[input.0], input.1, max_groups)?;
        let head = frame::HeadPost::new(
            &mut factory,
            &plan,
            (&buffers[output.0], output.1),
            &activations.faults,
            (softmax, post.temperature),
            max_groups,
        )?;
        let guard = guard::GuardPool::new(&mut factory, &tensors, &post.taps)?;
        let pooled_bytes = guard.as_ref().map_or(0, |g| g.bytes());
        let readback = |label, size| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let staging = readback("output readback", output.1 + FAULT_BYTES + pooled_bytes);
        let class_staging = readback("class readback", head.classes.size() + FAULT_BYTES + pooled_bytes);
        let memory = DeviceMemory {
            weights: weights.iter().map(|w| w.weights.size() + w.bias.size()).sum(),
            activations: build.memory.total(),
            staging: staging.size()
                + class_staging.size()
                + frame.upload.size()
                + frame.ranges.size()
                + head.classes.size()
                + FAULT_BYTES
                + pooled_bytes,
        };
        let pooled = crate::alloc::zeroed((pooled_bytes / 4) as usize, "the guard's pooled sums")?;
        drop(tensors);
        if let Some(e) = pollster::block_on(out_of_memory.pop()) {
            return Err(Error::TooLarge {
                what: format!("the GPU engine for {} on {}", plan.describe(), gpu.info.name),
                needed,
                limit: 0,
                limit_what: format!("what the device could allocate ({e})"),
            });
        }
        let Activations { buffers, faults, .. } = activations;
        let BuildPlan { tensor_types, memory: mem, .. } = build;
        let mut engine = GpuEngine {
            gpu,
            plan,
            buffers,
            _weights: weights,
            layers,
            frame,
            head,
            input,
            output,
            staging,
            class_staging,
            faults,
            memory,
            softmax,
            guard,
            pooled,
            choices: choices.into_iter().flatten().collect(),
            warnings,
            tuning: report,
            buffer_of: mem.buffer_of,
            tensor_types,
            map_state: Arc::new(AtomicU8::new(0)),
        };
        // 7. Validation errors of the build, then one workgroup of every pipeline.
        engine.gpu.check()?;
        engine.warm_up()?;
        Ok(engine)
    }

    /// One workgroup of every pipeline (input stage, layers, head), so drivers that compile lazily
    /// (lavapipe JITs at first dispatch) do it now rather than on the first frame, without paying
    /// for a whole frame (a third of a second for Small on lavapipe).
    fn warm_up(&mut self) -> Result<()> {
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            let f = &self.frame;
            f.range_pass
                .iter()
                .chain([&f.normalize])
                .chain(&self.layers)
                .chain(self.guard.iter().flat_map(|g| g.dispatches.iter().map(|(_, d)| d)))
                .chain(&self.head.softmax)
                .chain([&self.head.argmax])
                .for_each(|d| d.record_one_group(&mut pass));
        }
        let index = self.gpu.queue.submit([encoder.finish()]);
        self.wait(index)
    }

    /// The adapter it runs on.
    pub fn adapter(&self) -> &wgpu::AdapterInfo {
        &self.gpu.info
    }

    /// Device memory allocated.
    pub fn memory(&self) -> DeviceMemory {
        self.memory
    }

    /// The plan it runs.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The conv kernel of every conv layer, and where each choice came from.
    pub fn choices(&self) -> &[LayerChoice] {
        &self.choices
    }

    /// What went wrong without failing the build (an unreadable, corrupt or stale tuning cache, a
    /// tuning budget that ran out), for the caller to show.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// What tuning did at this build.
    pub fn tuning(&self) -> &TuningReport {
        &self.tuning
    }

    /// Dispatches per run of each layer, in plan order: 1, or the slices of the batch a layer is
    /// split into where its tensors exceed the adapter's largest storage binding.
    pub fn batch_slices(&self) -> Vec<usize> {
        self.layers.iter().map(|d| d.bind_groups.len()).collect()
    }

    /// Kernel variant of each layer, in plan order.
    pub fn kernels(&self) -> impl Iterator<Item = &str> {
        self.layers.iter().map(|d| d.kernel.as_str())
    }

    /// One run: upload, every dispatch in one pass, readback, one submit. A NaN or infinity in an
    /// f32 input is refused; one computed by any layer (or an f16 store out of range) makes the
    /// run an [`Error::NonFinite`] with the output poisoned (see [`Output::poison`]).
    pub fn run(&mut self, input: GpuInput<'_>, output: Output<'_>) -> Result<()> {
        let rgb = matches!(input, GpuInput::Rgb8(_));
        let classes = output.is_classes();
        self.gpu.alive()?;
        self.upload(input)?;
        self.check_output(&output)?;
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        self.record(&mut encoder, rgb, classes);
        let read = self.copy_out(&mut encoder, classes);
        let index = self.gpu.queue.submit([encoder.finish()]);
        self.read_back(index, read, output)
    }

    /// Writes the run's input: f32 into the input tensor, or RGB8 bytes into the upload buffer.
    pub(crate) fn upload(&self, input: GpuInput<'_>) -> Result<()> {
        let c = self.plan.config;
        match input {
            GpuInput::F32(x) => {
                check_len("input", "f32 elements", x.len(), self.plan.input_len())?;
                crate::numeric::check_finite_input("input", x)?;
                self.gpu.queue.write_buffer(&self.buffers[self.input.0], 0, bytemuck::cast_slice(x));
            }
            GpuInput::Rgb8(rgb) => {
                check_len("rgb8 input", "bytes", rgb.len(), c.batch * c.height * c.width * 3)?;
                // Frame sizes are multiples of 64 pixels, so the byte count is a multiple of 4.
                self.gpu.queue.write_buffer(&self.frame.upload, 0, rgb);
            }
        }
        Ok(())
    }

    pub(crate) fn check_output(&self, output: &Output<'_>) -> Result<()> {
        let c = self.plan.config;
        match output {
            Output::F32(y) => check_len("output", "f32 elements", y.len(), self.plan.output_len()),
            Output::Classes(y) => check_len("class map", "bytes", y.len(), c.batch * c.height * c.width),
        }
    }

    /// Records the run into `encoder`: the input stage (for RGB8 input), every layer, softmax, argmax.
    pub(crate) fn record(&self, encoder: &mut wgpu::CommandEncoder, rgb: bool, classes: bool) {
        encoder.clear_buffer(&self.faults, 0, None);
        if rgb && self.frame.range_pass.is_some() {
            encoder.clear_buffer(&self.frame.ranges, 0, None);
        }
        let mut pass = encoder.begin_compute_pass(&Default::default());
        if rgb {
            self.frame.range_pass.iter().chain([&self.frame.normalize]).for_each(|d| d.record(&mut pass));
        }
        for (i, d) in self.layers.iter().enumerate() {
            // A tap is pooled just before the layer that reads it: whole, and not yet reused.
            for (_, pool) in self.guard.iter().flat_map(|g| &g.dispatches).filter(|(before, _)| *before == i) {
                pool.record(&mut pass);
            }
            d.record(&mut pass);
        }
        if let Some(s) = &self.head.softmax {
            s.record(&mut pass);
        }
        if classes {
            self.head.argmax.record(&mut pass);
        }
    }

    /// The guard's pooled sums of the last run: per image `image_stride` floats (per tap, the
    /// group sums then the group sums of squares); None without taps.
    pub fn pooled(&self) -> Option<(&[f32], usize)> {
        self.guard.as_ref().map(|g| (&self.pooled[..], g.stride))
    }

    /// The device it runs on.
    pub fn gpu(&self) -> &Arc<Gpu> {
        &self.gpu
    }

    /// The buffer and byte size of the output tensor (f32).
    pub(crate) fn output_buffer(&self) -> (&wgpu::Buffer, u64) {
        (&self.buffers[self.output.0], self.output.1)
    }

    /// The buffer and byte size of the input tensor (f32).
    pub(crate) fn input_buffer(&self) -> (&wgpu::Buffer, u64) {
        (&self.buffers[self.input.0], self.input.1)
    }

    pub(crate) fn wait(&self, index: wgpu::SubmissionIndex) -> Result<()> {
        self.gpu.wait(index, RUN_TIMEOUT)
    }

    /// Overwrites a whole tensor (e.g. a skip input of a one-op plan) before [`GpuEngine::run`],
    /// narrowed to f16 when the engine stores it so (a set-up call: it allocates). The tensor must
    /// not share its buffer with one written earlier in the run.
    pub fn write_tensor(&mut self, tensor: usize, data: &[f32]) -> Result<()> {
        let len = self.plan.tensors[tensor].image_len() * self.plan.config.batch;
        check_len("tensor", "f32 elements", data.len(), len)?;
        let buffer = &self.buffers[self.buffer_of[tensor]];
        match self.tensor_types[tensor] {
            DType::F32 => self.gpu.queue.write_buffer(buffer, 0, bytemuck::cast_slice(data)),
            DType::F16 => {
                let narrow: Vec<half::f16> = data.iter().map(|&v| half::f16::from_f32(v)).collect();
                self.gpu.queue.write_buffer(buffer, 0, bytemuck::cast_slice(&narrow));
            }
        }
        Ok(())
    }

    /// Runs one layer alone (one submit, waited for), on whatever its input buffers hold.
    pub fn run_layer(&mut self, index: usize) -> Result<()> {
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        self.layers[index].record(&mut encoder.begin_compute_pass(&Default::default()));
        let submitted = self.gpu.queue.submit([encoder.finish()]);
        self.wait(submitted)
    }

    /// Wall-clock time of each layer alone (one submit and wait per layer, best of `iters`), in
    /// seconds: a coarse per-layer view that needs no timestamp queries.
    pub fn layer_wall_times(&mut self, iters: usize) -> Result<Vec<f64>> {
        let mut best = vec![f64::INFINITY; self.layers.len()];
        for _ in 0..iters.max(1) {
            for (i, b) in best.iter_mut().enumerate() {
                let start = std::time::Instant::now();
                self.run_layer(i)?;
                *b = b.min(start.elapsed().as_secs_f64());
            }
        }
        Ok(best)
    }

    /// Whether this engine returns softmax probabilities instead of logits.
    pub fn softmax(&self) -> bool {
        self.softmax
    }
}
