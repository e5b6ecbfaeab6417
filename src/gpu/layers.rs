//! One recorded dispatch per plan layer: pipeline (shapes baked in), bind group, grid. Built once.

use super::conv_build::{build, cout_pad, ConvShape, Types, Vec4Access};
use super::kernels::{grid_1d, PipelineFactory};
use super::select::ConvKernel;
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
    pub(crate) fn binding(&self, t: usize, first: usize, images: usize) -> wgpu::BindingResource<'_> {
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
    let built = build(layer, kernel, types, images, limits.max_compute_workgroups_per_dimension)?;
    let mut constants = ConvShape::of(layer, cout_pad(layer, kernel)).constants(t, layer, index, images);
    constants.push(("ROW_INVOCATIONS", built.row_invocations as f64));
    let bindings = super::contract::CONV.read_only(src_rw);
    let constants = super::contract::CONV.constants(&constants)?;
    let pipelines: Vec<wgpu::ComputePipeline> =
        built.sources.iter().map(|s| f.pipeline(&layer.name, s, built.entry, &bindings, constants)).collect();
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

impl ConvShape {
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

/// The 2x2 max pool, over slices of the batch as [`images_per_dispatch`] says.
pub fn max_pool(f: &mut PipelineFactory<'_>, t: &Tensors<'_>, layer: &Layer, limits: &wgpu::Limits) -> crate::Result<Dispatch> {
    let (input, output) = (layer.input, layer.output);
    let contract = &super::contract::MAXPOOL;
    let source = contract.instantiate(
        contract.source,
        &[("SRC_T", t.ty[input.tensor].name().into()), ("DST_T", t.ty[output.tensor].name().into())],
    )?;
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
    let bindings = &contract.read_only(false);
    let pipeline = f.pipeline(&layer.name, &source, "main", bindings, contract.constants(&constants)?);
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
