//! One recorded dispatch per plan layer: pipeline (shapes baked in), bind group, grid. Built once.

use super::kernels::{self, grid_1d, PipelineFactory};
use super::select::{self, Block, ConvKernel, Matrix};
use super::Tiles;
use crate::model::ConvWeights;
use crate::net::{Layer, Op, Plan, Slice};
use crate::numeric::DType;
use wgpu::util::DeviceExt;

/// A dispatch ready to record: its pipelines (shapes baked in), each run over every bind group
/// (one per slice of the batch, see [`images_per_dispatch`]).
pub struct Dispatch {
    /// Layer name, for errors and profiles.
    pub label: String,
    /// Kernel variant, for profiles (e.g. `conv-px8co8`, `convT-tiled-m64n32-t4x8-k16`).
    pub kernel: String,
    /// Pipelines and their workgroup grids (x, y, z), in order (a register transposed conv has
    /// one per output column parity).
    pub pipelines: Vec<(wgpu::ComputePipeline, (u32, u32, u32))>,
    /// Bindings of each slice of the batch.
    pub bind_groups: Vec<wgpu::BindGroup>,
}

impl Dispatch {
    /// Records it into a pass.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>) {
        for (pipeline, (x, y, z)) in &self.pipelines {
            pass.set_pipeline(pipeline);
            for bg in &self.bind_groups {
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(*x, *y, *z);
            }
        }
    }

    /// Records one workgroup of each pipeline: enough for a driver that compiles at first dispatch
    /// (lavapipe JITs each pipeline then) to do it, at a sliver of a frame's work. Used by the
    /// build's warm-up only; what it writes is overwritten by the next real run.
    pub fn record_one_group(&self, pass: &mut wgpu::ComputePass<'_>) {
        for (pipeline, _) in &self.pipelines {
            pass.set_pipeline(pipeline);
            if let Some(bg) = self.bind_groups.first() {
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(1, 1, 1);
            }
        }
    }

    /// One pipeline over one bind group (the input stage, the head, pools).
    pub fn single(
        label: &str,
        kernel: &str,
        pipeline: wgpu::ComputePipeline,
        bind_group: wgpu::BindGroup,
        groups: (u32, u32, u32),
    ) -> Dispatch {
        Dispatch { label: label.into(), kernel: kernel.into(), pipelines: vec![(pipeline, groups)], bind_groups: vec![bind_group] }
    }
}

/// Where each plan tensor lives on the device and in which type.
pub struct Tensors<'a> {
    /// The plan.
    pub plan: &'a Plan,
    /// Device buffer holding each tensor.
    pub buffer: Vec<&'a wgpu::Buffer>,
    /// Element type of each tensor.
    pub ty: Vec<DType>,
    /// Element type of the conv weights (the engine's precision; biases stay f32).
    pub weights: DType,
    /// Bound where a kernel has no skip input.
    pub dummy_read: &'a wgpu::Buffer,
    /// Bound where a kernel has no running sum.
    pub dummy_rw: &'a wgpu::Buffer,
    /// The run's numerical-fault counters (see `kernels/conv.wgsl`).
    pub faults: &'a wgpu::Buffer,
}

impl Tensors<'_> {
    /// Bytes of a tensor for the whole batch.
    pub fn bytes(&self, t: usize) -> u64 {
        (self.plan.tensors[t].image_len() * self.plan.config.batch * self.ty[t].size()) as u64
    }

    /// Images `first .. first + images` of tensor `t`.
    fn binding(&self, t: usize, first: usize, images: usize) -> wgpu::BindingResource<'_> {
        let image = self.bytes(t) / self.plan.config.batch as u64;
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: self.buffer[t],
            offset: first as u64 * image,
            size: wgpu::BufferSize::new(images as u64 * image),
        })
    }

    fn stride(&self, s: Slice) -> f64 {
        self.plan.tensors[s.tensor].channels as f64
    }
}

/// Conv weights as the kernel reads them: `[tap][ci][co padded to 4*cov]` (f32 or f16), bias f32.
fn pack_weights(w: &ConvWeights, cout_pad: usize, dtype: DType) -> (Vec<u8>, Vec<u8>) {
    let mut packed = vec![0.0f32; w.kernel * w.kernel * w.cin * cout_pad];
    for (row, src) in packed.chunks_exact_mut(cout_pad).zip(w.taps.chunks_exact(w.cout)) {
        row[..w.cout].copy_from_slice(src);
    }
    let mut bias = w.bias.clone();
    bias.resize(cout_pad, 0.0);
    let weights = match dtype {
        DType::F16 => packed.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect(),
        DType::F32 => bytemuck::cast_slice(&packed).to_vec(),
    };
    (weights, bytemuck::cast_slice(&bias).to_vec())
}

/// Weight buffers of one conv layer (kept alive by the engine).
pub struct LayerWeights {
    /// `[tap][ci][co_pad]`.
    pub weights: wgpu::Buffer,
    /// `[co_pad]` f32.
    pub bias: wgpu::Buffer,
}

/// Uploads a layer's weights as `dtype`, padded for `kernel`; errors if a weight does not fit the
/// type (it would become infinite) or the weights exceed the adapter's binding size.
pub fn upload_weights(
    device: &wgpu::Device,
    limits: &wgpu::Limits,
    layer: &Layer,
    w: &ConvWeights,
    kernel: ConvKernel,
    dtype: DType,
) -> crate::Result<LayerWeights> {
    if let Some((index, &value)) = w.taps.iter().enumerate().find(|(_, v)| v.abs() > dtype.max()) {
        let name = layer.params.as_ref().map_or(layer.name.clone(), |(w, _)| w.name.clone());
        return Err(crate::Error::InvalidArgument(format!(
            "precision {}: {}; run at f32 (every weight must be finite in the precision the engine runs at)",
            dtype.name(),
            crate::ModelError::OutOfRange { name, index, value, dtype: dtype.name(), max: dtype.max() }
        )));
    }
    let (weights, bias) = pack_weights(w, cout_pad(layer, kernel), dtype);
    if weights.len() as u64 > limits.max_storage_buffer_binding_size {
        return Err(crate::Error::TooLarge {
            what: format!("the weights of {}", layer.name),
            needed: weights.len() as u64,
            limit: limits.max_storage_buffer_binding_size,
            limit_what: "the largest storage binding of the adapter".into(),
        });
    }
    let make = |label: &str, contents: &[u8]| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage: wgpu::BufferUsages::STORAGE })
    };
    Ok(LayerWeights { weights: make(&format!("{} weights", layer.name), &weights), bias: make(&format!("{} bias", layer.name), &bias) })
}

/// Device bytes of a layer's packed weights and bias for `kernel` (0 for a pool).
pub fn weight_bytes(layer: &Layer, kernel: ConvKernel, dtype: DType) -> u64 {
    let Some((w, _)) = &layer.params else {
        return 0;
    };
    let taps = w.len() / (layer.input.channels * layer.output.channels);
    let pad = cout_pad(layer, kernel);
    (taps * layer.input.channels * pad * dtype.size() + pad * 4) as u64
}

fn cout_pad(layer: &Layer, kernel: ConvKernel) -> usize {
    let block = kernel.channel_block(layer);
    layer.output.channels.div_ceil(block) * block
}

/// Images per dispatch of a layer binding `tensors`: the whole batch when every binding fits the
/// adapter's largest storage binding, else the largest divisor of the batch whose slices fit and
/// start at offsets the adapter can bind (one dispatch per slice, same results).
pub fn images_per_dispatch(t: &Tensors<'_>, tensors: &[usize], limits: &wgpu::Limits, layer: &str) -> crate::Result<usize> {
    let batch = t.plan.config.batch;
    let max = limits.max_storage_buffer_binding_size;
    let align = limits.min_storage_buffer_offset_alignment.max(1) as u64;
    let image = |tensor: usize| t.bytes(tensor) / batch as u64;
    let fits =
        |k: usize| tensors.iter().all(|&x| k as u64 * image(x) <= max && (k == batch || (k as u64 * image(x)).is_multiple_of(align)));
    match (1..=batch).rev().filter(|k| batch.is_multiple_of(*k)).find(|&k| fits(k)) {
        Some(k) => Ok(k),
        None => {
            let worst = tensors.iter().copied().max_by_key(|&x| image(x)).unwrap_or(0);
            Err(crate::Error::TooLarge {
                what: format!("one image of tensor '{}' (layer {layer})", t.plan.tensors[worst].name),
                needed: image(worst),
                limit: max,
                limit_what: format!(
                    "the largest storage binding of the adapter, at offsets that are multiples of {align} bytes; use a smaller frame size"
                ),
            })
        }
    }
}

/// The conv kernel for a conv, transposed-conv or head layer (plan index `index`), as `kernel`
/// says; weights `w` must have been packed for the same kernel.
pub fn conv(
    f: &mut PipelineFactory<'_>,
    t: &Tensors<'_>,
    (index, layer): (usize, &Layer),
    w: &LayerWeights,
    kernel: ConvKernel,
    limits: &wgpu::Limits,
) -> crate::Result<Dispatch> {
    let (input, output, ep) = (layer.input, layer.output, layer.epilogue);
    if matches!(kernel, ConvKernel::Matrix(_)) && t.weights != DType::F16 {
        return Err(crate::Error::InvalidArgument(format!(
            "conv kernel {kernel}: cooperative matrices compute in f16; run at f16 precision"
        )));
    }
    // A slice read and written in one dispatch (Large's bottleneck) must be bound read_write twice:
    // wgpu forbids one buffer as both read-only and writable storage in a dispatch.
    let src_rw = t.buffer[input.tensor] == t.buffer[output.tensor];
    let types = Types {
        src: t.ty[input.tensor],
        src_rw,
        dst: t.ty[output.tensor],
        weights: t.weights,
        skip: ep.add.map_or(DType::F32, |s| t.ty[s.tensor]),
        sum: ep.sum_into.map_or(DType::F32, |s| t.ty[s.dst.tensor]),
        vec4: Vec4Access::of(layer, |s| t.plan.tensors[s.tensor].channels),
    };
    let bound: Vec<usize> = [Some(input.tensor), Some(output.tensor), ep.add.map(|s| s.tensor), ep.sum_into.map(|s| s.dst.tensor)]
        .into_iter()
        .flatten()
        .collect();
    let images = images_per_dispatch(t, &bound, limits, &layer.name)?;
    let built = build(layer, kernel, types, images, limits.max_compute_workgroups_per_dimension);
    let mut constants = ConvShape::of(layer, cout_pad(layer, kernel)).constants(t, layer, index, images);
    constants.push(("ROW_INVOCATIONS", built.row_invocations as f64));
    let bindings = [!src_rw, true, true, false, true, false, false];
    let pipelines: Vec<wgpu::ComputePipeline> =
        built.sources.iter().map(|s| f.pipeline(&layer.name, s, built.entry, &bindings, &constants)).collect();
    let chunks = t.plan.config.batch / images;
    let bind_groups = (0..chunks)
        .map(|c| {
            let at = |tensor: usize| t.binding(tensor, c * images, images);
            let skip = ep.add.map_or(t.dummy_read.as_entire_binding(), |s| at(s.tensor));
            let sum = ep.sum_into.map_or(t.dummy_rw.as_entire_binding(), |s| at(s.dst.tensor));
            let resources = [
                at(input.tensor),
                w.weights.as_entire_binding(),
                w.bias.as_entire_binding(),
                at(output.tensor),
                skip,
                sum,
                t.faults.as_entire_binding(),
            ];
            bind(f, &bindings, &layer.name, resources)
        })
        .collect();
    Ok(Dispatch {
        label: layer.name.clone(),
        kernel: built.name,
        pipelines: pipelines.into_iter().map(|p| (p, built.groups)).collect(),
        bind_groups,
    })
}

/// Element types a conv kernel is generated for.
#[derive(Clone, Copy)]
struct Types {
    src: DType,
    /// The source slice shares its buffer with the output (bound read_write).
    src_rw: bool,
    dst: DType,
    weights: DType,
    skip: DType,
    sum: DType,
    vec4: Vec4Access,
}

/// Which of a conv's slices are accessed four channels at a time: those whose every pixel's
/// channels start on a vec4 and come in whole vec4s.
#[derive(Clone, Copy)]
struct Vec4Access {
    src: bool,
    dst: bool,
    skip: bool,
    sum: bool,
}

impl Vec4Access {
    /// For `layer`, whose tensors have `stride(slice)` channels per pixel.
    fn of(layer: &Layer, stride: impl Fn(Slice) -> usize) -> Vec4Access {
        let aligned = |s: Slice| s.channels.is_multiple_of(4) && s.offset.is_multiple_of(4) && stride(s).is_multiple_of(4);
        let ep = layer.epilogue;
        Vec4Access {
            src: aligned(layer.input),
            dst: aligned(layer.output),
            skip: ep.add.is_some_and(aligned),
            sum: ep.sum_into.is_some_and(|s| aligned(s.dst)),
        }
    }
}

impl Types {
    fn subs(&self) -> Vec<(&'static str, String)> {
        vec![
            ("SRC_T", self.src.name().into()),
            ("SRC_ACCESS", if self.src_rw { "read_write" } else { "read" }.into()),
            ("DST_T", self.dst.name().into()),
            ("W_T", self.weights.name().into()),
            ("SKIP_T", self.skip.name().into()),
            ("SUM_T", self.sum.name().into()),
            ("DST_MAX", format!("{:e}", self.dst.max())),
            ("DST_VEC4", u8::from(self.vec4.dst).to_string()),
            ("SKIP_VEC4", u8::from(self.vec4.skip).to_string()),
            ("SUM_VEC4", u8::from(self.vec4.sum).to_string()),
        ]
    }
}

/// The sources, entry point and grid of `kernel` for `layer` (no device needed: the tests
/// validate every variant with naga from here).
fn build(layer: &Layer, kernel: ConvKernel, types: Types, images: usize, max_groups: u32) -> Built {
    let shape = ConvShape::of(layer, cout_pad(layer, kernel));
    match kernel {
        ConvKernel::Register(tiles) => register(layer, &shape, tiles, types, images, max_groups),
        ConvKernel::Tiled(block) => tiled(&shape, block, types, images, max_groups),
        ConvKernel::Matrix(m) => matrix(&shape, m, types, images, max_groups),
    }
}

/// The shapes of a conv layer, shared by both kernel families.
struct ConvShape {
    transposed: bool,
    grid: (usize, usize),
    co_pad: usize,
}

impl ConvShape {
    fn of(layer: &Layer, co_pad: usize) -> ConvShape {
        let transposed = matches!(layer.op, Op::ConvTranspose3x3 { .. });
        let (out_h, out_w) = layer.out_size;
        // A transposed conv's grid is one output parity's (q) grid.
        let grid = if transposed { (out_h / 2, out_w / 2) } else { (out_h, out_w) };
        ConvShape { transposed, grid, co_pad }
    }

    /// Override constants of `kernels/conv_common.wgsl` (all but ROW_INVOCATIONS).
    fn constants(&self, t: &Tensors<'_>, layer: &Layer, index: usize, images: usize) -> Vec<(&'static str, f64)> {
        let (input, output, ep) = (layer.input, layer.output, layer.epilogue);
        let (in_h, in_w) = layer.in_size;
        let (out_h, out_w) = layer.out_size;
        let (mode, ksize, stride, dilation, pad) = match layer.op {
            Op::Conv3x3 { stride, dilation } => (0, 3, stride, dilation, dilation as i64),
            Op::ConvTranspose3x3 { padding } => (1, 3, 2, 1, padding as i64),
            Op::Conv1x1 => (0, 1, 1, 1, 0),
            Op::MaxPool2x2 => unreachable!("pools use their own kernel"),
        };
        let (valid_h, valid_w) = layer.valid_out();
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        vec![
            ("MODE", mode as f64),
            ("KSIZE", ksize as f64),
            ("STRIDE", stride as f64),
            ("DILATION", dilation as f64),
            ("PAD", pad as f64),
            ("IN_H", in_h as f64),
            ("IN_W", in_w as f64),
            ("IN_STRIDE", t.stride(input)),
            ("IN_OFFSET", input.offset as f64),
            ("CIN", input.channels as f64),
            ("GRID_H", self.grid.0 as f64),
            ("GRID_W", self.grid.1 as f64),
            ("OUT_H", out_h as f64),
            ("OUT_W", out_w as f64),
            ("OUT_STRIDE", t.stride(output)),
            ("OUT_OFFSET", output.offset as f64),
            ("COUT", output.channels as f64),
            ("COUT_PAD", self.co_pad as f64),
            ("IMAGES", images as f64),
            ("RELU", b(ep.relu)),
            ("VALID_H", valid_h as f64),
            ("VALID_W", valid_w as f64),
            ("HAS_SKIP", b(ep.add.is_some())),
            ("SKIP_STRIDE", ep.add.map_or(0.0, |s| t.stride(s))),
            ("SKIP_OFFSET", ep.add.map_or(0.0, |s| s.offset as f64)),
            ("SUM_MODE", ep.sum_into.map_or(0.0, |s| if s.first { 1.0 } else { 2.0 })),
            ("SUM_STRIDE", ep.sum_into.map_or(0.0, |s| t.stride(s.dst))),
            ("SUM_OFFSET", ep.sum_into.map_or(0.0, |s| s.dst.offset as f64)),
            ("LAYER", index as f64),
        ]
    }
}

/// What a kernel family builds for a layer: its sources (one per pipeline), entry point, grid.
struct Built {
    name: String,
    entry: &'static str,
    sources: Vec<String>,
    groups: (u32, u32, u32),
    row_invocations: u32,
}

/// The register-tiled family: `main`, `main_window` (stride-1 sliding window) or `main_phase`
/// (transposed convs, one pipeline per output column parity).
fn register(layer: &Layer, shape: &ConvShape, tiles: Tiles, types: Types, images: usize, max_groups: u32) -> Built {
    let (input, output) = (layer.input, layer.output);
    // Stride-1 convs with dilation up to 4 use the sliding window: its PX+2D loads beat the
    // generic kernel's 3*PX until D reaches PX.
    // The wide window pays only with enough channels to amortise its longer prologue (lavapipe:
    // Small's 3->16 and 16->16 convs at 240x320 got slower with it, 16->32 and up faster); with it,
    // dilation 8 still loads fewer inputs per pixel (PX+16 for 16 pixels) than the generic kernel.
    let rich = input.channels * output.channels >= 512;
    let window = match layer.op {
        Op::Conv3x3 { stride: 1, dilation } if dilation <= 4 && (dilation as u32) < tiles.px.min(tiles.window_px) => Some(dilation),
        Op::Conv3x3 { stride: 1, dilation: 8 } if rich && 16 <= tiles.window_px => Some(8),
        _ => None,
    };
    let wide = window.is_some() && rich;
    // The transposed convs' column windows gain from wide tiles too, except Large's 3072-channel
    // one (lavapipe: up1/up2 192 -> 165 ms, the bottleneck's 1.10 -> 1.22 s).
    let wide_phase = shape.transposed && rich && input.channels <= 256;
    let px = if wide || wide_phase { tiles.window_px } else { tiles.px };
    let d = window.unwrap_or(1);
    let cov = select::register_cov(layer, tiles);
    // Four channels a load where the source allows (kernels/conv.wgsl says why).
    // Not in the sliding window, nor in tiles of more than 128 accumulators: their inputs would
    // have to stay live four channels deep (lavapipe, Small: the window layers 4-27 % slower that
    // way, up1_tr's 16x16 tile 5 %; the other layers 13-37 % faster).
    let ci_step = if types.vec4.src && window.is_none() && px * cov <= 32 { 4 } else { 1 };
    let mut types = types.subs();
    let read_src = if ci_step == 4 {
        vec4_src(&mut types);
        "fn read_src(i: u32) -> vec4<f32> { return vec4<f32>(src[i / 4u]); }"
    } else {
        "fn read_src(i: u32) -> vec4<f32> { return vec4<f32>(f32(src[i]), 0.0, 0.0, 0.0); }"
    };
    types.push(("SRC_FN", read_src.to_string()));
    let pad_t = match layer.op {
        Op::ConvTranspose3x3 { padding } => padding,
        _ => 0,
    };
    let entry = match (shape.transposed, window) {
        (true, _) => "main_phase",
        (false, Some(_)) => "main_window",
        (false, None) => "main",
    };
    let source = |parity: usize| {
        let mut subs = phase_subs(parity, pad_t, px);
        // Only the entry point this layer runs: naga parses and validates the whole module, twice
        // (module, then pipeline with its constants), so the other two would be a third of a
        // register pipeline's build on lavapipe.
        let flag = |e: &str| u8::from(entry == e).to_string();
        subs.extend([("MAIN_ENTRY", flag("main")), ("WINDOW_ENTRY", flag("main_window")), ("PHASE_ENTRY", flag("main_phase"))]);
        subs.extend([
            ("PX", px.to_string()),
            ("PX2", (px as usize + 2 * d).to_string()),
            ("WIN_D", d.to_string()),
            ("WIN_2D", (2 * d).to_string()),
            ("COV", cov.to_string()),
            ("CI_STEP", ci_step.to_string()),
        ]);
        subs.extend(types.iter().cloned());
        kernels::instantiate(&format!("{}\n{}", kernels::CONV_COMMON, kernels::CONV), &subs)
    };
    let (grid_h, grid_w) = shape.grid;
    let co_blocks = (shape.co_pad / (4 * cov as usize)) as u32;
    let tiles_x = grid_w.div_ceil(px as usize);
    let (gx, gy, row_inv) = grid_1d((tiles_x * grid_h * images) as u64, max_groups);
    let variant = format!("px{px}co{}", 4 * cov);
    let (name, sources, z) = if shape.transposed {
        // z = co blocks x row parity; a second pipeline for the other column parity.
        (format!("convT-phase-{variant}"), vec![source(0), source(1)], co_blocks * 2)
    } else if let Some(d) = window {
        (format!("conv-window-d{d}-{variant}"), vec![source(0)], co_blocks)
    } else {
        (format!("conv-{variant}"), vec![source(0)], co_blocks)
    };
    Built { name, entry, sources, groups: (gx, gy, z), row_invocations: row_inv }
}

/// The workgroup-tiled implicit GEMM: one pipeline, z = channel blocks (x 4 output parities for a
/// transposed conv).
fn tiled(shape: &ConvShape, block: Block, types: Types, images: usize, max_groups: u32) -> Built {
    // The A tile staged four channels a load where the source allows and every invocation's
    // passes cover whole vec4s (bk x pixels a multiple of 4 x 64).
    let a_vec4 = types.vec4.src && (block.bk * block.pixels()).is_multiple_of(256);
    let mut subs = tiled_subs(block, a_vec4);
    subs.extend(types.subs());
    if a_vec4 {
        vec4_src(&mut subs);
    }
    let source = kernels::instantiate(&format!("{}\n{}", kernels::CONV_COMMON, kernels::CONV_TILED), &subs);
    gemm_built(shape, &block, (block.pixels(), block.channels()), "main_tiled", source, images, max_groups)
}

/// The cooperative-matrix implicit GEMM: one pipeline, one subgroup per workgroup, z = channel
/// blocks (x 4 output parities for a transposed conv), as the tiled family.
fn matrix(shape: &ConvShape, m: Matrix, types: Types, images: usize, max_groups: u32) -> Built {
    let (a_len, b_len, c_len) = m.tile_lens();
    let mut subs = vec![
        ("SG", m.subgroup.to_string()),
        ("F", m.frag.to_string()),
        ("TM", m.tm.to_string()),
        ("TN", m.tn.to_string()),
        ("A_LEN", a_len.to_string()),
        ("B_LEN", b_len.to_string()),
        ("C_LEN", c_len.to_string()),
    ];
    subs.extend(types.subs());
    // Enables precede every declaration; the kernel's tiles are f16 whatever the tensors.
    let source =
        kernels::instantiate(&format!("enable wgpu_cooperative_matrix;\n{}\n{}", kernels::CONV_COMMON, kernels::CONV_MATRIX), &subs);
    let source = if source.contains("enable f16;") { source } else { format!("enable f16;\n{source}") };
    gemm_built(shape, &m, (m.pixels(), m.channels()), "main_matrix", source, images, max_groups)
}

/// What both GEMM families build: one pipeline of `entry`, one workgroup per (pixels x channels)
/// output tile (a 64-lane row slot of the grid), z = channel blocks (x 4 output parities for a
/// transposed conv).
fn gemm_built(
    shape: &ConvShape,
    kernel: &dyn std::fmt::Display,
    (pixels, channels): (u32, u32),
    entry: &'static str,
    source: String,
    images: usize,
    max_groups: u32,
) -> Built {
    let (grid_h, grid_w) = shape.grid;
    let m_tiles = (grid_h * grid_w * images).div_ceil(pixels as usize) as u64;
    let (gx, gy, row_inv) = grid_1d(m_tiles * 64, max_groups);
    let co_blocks = (shape.co_pad / channels as usize) as u32;
    let z = if shape.transposed { co_blocks * 4 } else { co_blocks };
    let name = if shape.transposed { format!("convT-{kernel}") } else { format!("conv-{kernel}") };
    Built { name, entry, sources: vec![source], groups: (gx, gy, z), row_invocations: row_inv }
}

/// Binds the source as vec4s of its element type.
fn vec4_src(subs: &mut [(&'static str, String)]) {
    if let Some(src) = subs.iter_mut().find(|(k, _)| *k == "SRC_T") {
        src.1 = format!("vec4<{}>", src.1);
    }
}

/// Placeholders of `kernels/conv_tiled.wgsl` for `block` (`a_vec4`: the A tile staged four
/// channels a load).
pub fn tiled_subs(block: Block, a_vec4: bool) -> Vec<(&'static str, String)> {
    let (a_len, b_len) = block.tile_lens();
    let lanes = if a_vec4 { 4 } else { 1 };
    vec![
        ("WM", block.wm.to_string()),
        ("TM", block.tm.to_string()),
        ("TN", block.tn.to_string()),
        ("BK", block.bk.to_string()),
        ("A_VEC4", u8::from(a_vec4).to_string()),
        ("DB", u8::from(block.double).to_string()),
        ("FOUR", "4".to_string()),
        ("RA", (block.bk * block.pixels() / (64 * lanes)).to_string()),
        ("RB", (block.bk * block.wn() * block.tn / 64).to_string()),
        ("A_LEN", a_len.to_string()),
        ("B_LEN", b_len.to_string()),
    ]
}

/// Placeholders of `main_phase` for output column parity `parity` of a stride-2 transposed conv
/// with PyTorch padding `pad`: kernel column k meets input column q + (parity + pad - k) / 2 when
/// (parity + pad - k) is even, so a window starting at the smallest such offset serves every tap.
fn phase_subs(parity: usize, pad: usize, px: u32) -> Vec<(&'static str, String)> {
    let taps: Vec<(i64, i64)> =
        (0..3i64).filter(|k| (parity as i64 + pad as i64 - k) % 2 == 0).map(|k| (k, (parity as i64 + pad as i64 - k) / 2)).collect();
    let min = taps.iter().map(|t| t.1).min().unwrap_or(0);
    let span = taps.iter().map(|t| t.1).max().unwrap_or(0) - min;
    let mut subs = vec![
        ("PXP", parity.to_string()),
        ("XOFF", min.to_string()),
        ("PXW", (px as i64 + span).to_string()),
        ("KX0", taps[0].0.to_string()),
        ("T0", (taps[0].1 - min).to_string()),
    ];
    match taps.get(1) {
        Some(&(k, o)) => {
            subs.push(("SECOND_W", format!("let wb_{{j}} = vec4<f32>(weights[w_at + {k}u * tap_step + {{j}}u]);")));
            subs.push(("SECOND_FMA", format!("acc_{{p}}_{{j}} = fma(a_{{p+{}}}, wb_{{j}}, acc_{{p}}_{{j}});", o - min)));
        }
        None => {
            subs.push(("SECOND_W", String::new()));
            subs.push(("SECOND_FMA", String::new()));
        }
    }
    subs
}

/// The 2x2 max pool, over slices of the batch as [`images_per_dispatch`] says.
pub fn max_pool(f: &mut PipelineFactory<'_>, t: &Tensors<'_>, layer: &Layer, limits: &wgpu::Limits) -> crate::Result<Dispatch> {
    let (input, output) = (layer.input, layer.output);
    let source = kernels::instantiate(
        kernels::MAXPOOL,
        &[("SRC_T", t.ty[input.tensor].name().into()), ("DST_T", t.ty[output.tensor].name().into())],
    );
    let images = images_per_dispatch(t, &[input.tensor, output.tensor], limits, &layer.name)?;
    let (in_h, in_w) = layer.in_size;
    let total = (images * layer.out_size.0 * layer.out_size.1 * output.channels) as u64;
    let (gx, gy, row_inv) = grid_1d(total, limits.max_compute_workgroups_per_dimension);
    let constants = [
        ("IN_H", in_h as f64),
        ("IN_W", in_w as f64),
        ("IN_STRIDE", t.stride(input)),
        ("IN_OFFSET", input.offset as f64),
        ("CHANNELS", output.channels as f64),
        ("OUT_STRIDE", t.stride(output)),
        ("OUT_OFFSET", output.offset as f64),
        ("TOTAL", total as f64),
        ("ROW_INVOCATIONS", row_inv as f64),
    ];
    let bindings = [true, false];
    let pipeline = f.pipeline(&layer.name, &source, "main", &bindings, &constants);
    let bind_groups = (0..t.plan.config.batch / images)
        .map(|c| {
            bind(f, &bindings, &layer.name, [t.binding(input.tensor, c * images, images), t.binding(output.tensor, c * images, images)])
        })
        .collect();
    Ok(Dispatch { label: layer.name.clone(), kernel: "maxpool2x2".into(), pipelines: vec![(pipeline, (gx, gy, 1))], bind_groups })
}

/// A bind group of storage buffers in binding order.
pub fn bind<'a>(
    f: &mut PipelineFactory<'_>,
    bindings: &[bool],
    label: &str,
    resources: impl IntoIterator<Item = wgpu::BindingResource<'a>>,
) -> wgpu::BindGroup {
    let entries: Vec<_> =
        resources.into_iter().enumerate().map(|(i, resource)| wgpu::BindGroupEntry { binding: i as u32, resource }).collect();
    let layout = f.layout(bindings).clone();
    f.device().create_bind_group(&wgpu::BindGroupDescriptor { label: Some(label), layout: &layout, entries: &entries })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::{Arch, NetConfig};
    use std::collections::HashSet;

    /// Parses and validates one source (types, bindings, f16 where used; naga 30 does not check
    /// that barriers sit in uniform control flow, so conv_tiled.wgsl's comments argue it).
    fn validate(label: &str, source: &str) {
        let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(source)));
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(source)));
        if source.contains("coopMultiplyAdd") {
            // No adapter here runs cooperative matrices: also write the SPIR-V wgpu would hand a
            // Vulkan driver (overrides at 1: the code, not the shapes, is what is checked).
            let mut constants = naga::back::PipelineConstants::default();
            for (_, o) in module.overrides.iter() {
                constants.insert(o.name.clone().expect("named override"), 1.0);
            }
            let entry = (naga::ShaderStage::Compute, "main_matrix");
            let (module, info) = naga::back::pipeline_constants::process_overrides(&module, &info, Some(entry), &constants)
                .unwrap_or_else(|e| panic!("{label}: overrides: {e}"));
            let options = naga::back::spv::Options { lang_version: (1, 6), ..Default::default() };
            let pipeline = naga::back::spv::PipelineOptions { shader_stage: entry.0, entry_point: entry.1.into() };
            let words =
                naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline)).unwrap_or_else(|e| panic!("{label}: SPIR-V: {e}"));
            assert!(words.len() > 1000, "{label}: {} SPIR-V words", words.len());
        }
    }

    /// Every conv kernel variant the selector can choose (every candidate, both adapter defaults,
    /// the register shapes the tests run) for every layer of both nets, at both precisions with
    /// the tensor types the engine gives them, validates with naga; so do the other kernels.
    #[test]
    fn every_kernel_variant_validates_with_naga() {
        let mut kernels: Vec<ConvKernel> = select::BLOCKS.iter().map(|b| ConvKernel::Tiled(*b)).collect();
        for tiles in [
            Tiles::SOFTWARE,
            Tiles::HARDWARE,
            Tiles { px: 1, cov: 1, window_px: 1, narrow_cov: 1 },
            Tiles { px: 16, cov: 4, window_px: 16, narrow_cov: 4 },
            Tiles { px: 3, cov: 3, window_px: 5, narrow_cov: 1 },
        ] {
            kernels.push(ConvKernel::Register(tiles));
        }
        let mut seen = HashSet::new();
        for arch in [Arch::Large, Arch::Small] {
            for (cin, cout) in [(3, 3), (4, 1)] {
                let plan = Plan::new(NetConfig { height: 48, width: 64, batch: 2, ..NetConfig::new(arch, cin, cout) }).unwrap();
                for layer in plan.layers.iter().filter(|l| l.op != Op::MaxPool2x2) {
                    let mut all = kernels.clone();
                    for unit in [select::MatrixUnit { subgroup: 32, frag: 16 }, select::MatrixUnit { subgroup: 8, frag: 8 }] {
                        all.extend(select::candidates(layer, Tiles::HARDWARE, Some(unit)));
                    }
                    all.push(select::default_kernel(layer, Tiles::HARDWARE, false));
                    for kernel in all {
                        for f16 in [false, true] {
                            if matches!(kernel, ConvKernel::Matrix(_)) && !f16 {
                                continue; // f16 only (conv() refuses it at f32)
                            }
                            let (act, w) = if f16 { (DType::F16, DType::F16) } else { (DType::F32, DType::F32) };
                            let ty = |t: usize| if t == plan.input || t == plan.output { DType::F32 } else { act };
                            let ep = layer.epilogue;
                            let types = Types {
                                src: ty(layer.input.tensor),
                                src_rw: layer.input.tensor == layer.output.tensor,
                                dst: ty(layer.output.tensor),
                                weights: w,
                                skip: ep.add.map_or(DType::F32, |s| ty(s.tensor)),
                                // Running sums stay f32 at f16 (gpu/mod.rs).
                                sum: DType::F32,
                                vec4: Vec4Access::of(layer, |s| plan.tensors[s.tensor].channels),
                            };
                            let built = build(layer, kernel, types, 1, 65535);
                            for (i, source) in built.sources.iter().enumerate() {
                                if seen.insert(source.clone()) {
                                    validate(&format!("{arch} {} {kernel} {} #{i}", layer.name, built.name), source);
                                }
                            }
                        }
                    }
                }
            }
        }
        assert!(seen.len() > 100, "only {} distinct sources", seen.len());
        assert!(seen.iter().any(|s| s.contains("coopMultiplyAdd")), "no cooperative-matrix source was validated");
        assert!(seen.iter().any(|s| s.contains("buf ^= 1u")), "no double-buffered tiled source was validated");
        for ty in ["f32", "f16"] {
            let subs = [("SRC_T", ty.to_string()), ("DST_T", ty.to_string())];
            validate("maxpool", &kernels::instantiate(kernels::MAXPOOL, &subs));
        }
        validate("channels", &kernels::instantiate(kernels::CHANNELS, &[]));
        validate("frame", &kernels::instantiate(kernels::FRAME, &[]));
        validate("head", &kernels::instantiate(kernels::HEAD, &[]));
    }
}
