//! One recorded dispatch per plan layer: pipeline (shapes baked in), bind group, grid. Built once.

use super::kernels::{self, grid_1d, PipelineFactory};
use super::Tiles;
use crate::model::ConvWeights;
use crate::net::{Layer, Op, Plan, Slice};
use crate::numeric::DType;
use wgpu::util::DeviceExt;

/// A dispatch ready to record.
pub struct Dispatch {
    /// Layer name, for errors and profiles.
    pub label: String,
    /// Kernel variant, for profiles (e.g. `conv-px8co8`, `convT-phase-px8co8`).
    pub kernel: String,
    /// The pipeline.
    pub pipeline: wgpu::ComputePipeline,
    /// Its bindings.
    pub bind_group: wgpu::BindGroup,
    /// Workgroups (x, y, z).
    pub groups: (u32, u32, u32),
    /// A second pipeline over the same bindings (the other column parity of a transposed conv).
    pub second: Option<(wgpu::ComputePipeline, (u32, u32, u32))>,
}

impl Dispatch {
    /// Records it into a pass.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups(self.groups.0, self.groups.1, self.groups.2);
        if let Some((pipeline, (x, y, z))) = &self.second {
            pass.set_pipeline(pipeline);
            pass.dispatch_workgroups(*x, *y, *z);
        }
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

    fn binding(&self, t: usize) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: self.buffer[t], offset: 0, size: wgpu::BufferSize::new(self.bytes(t)) })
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

/// Uploads a layer's weights as `dtype`; errors if a weight does not fit the type (it would become
/// infinite) or the weights exceed the adapter's binding size.
pub fn upload_weights(
    device: &wgpu::Device,
    limits: &wgpu::Limits,
    layer: &Layer,
    w: &ConvWeights,
    tiles: Tiles,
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
    let (weights, bias) = pack_weights(w, cout_pad(layer, tiles), dtype);
    if weights.len() as u64 > limits.max_storage_buffer_binding_size as u64 {
        return Err(crate::Error::TooLarge {
            what: format!("the weights of {}", layer.name),
            needed: weights.len() as u64,
            limit: limits.max_storage_buffer_binding_size as u64,
            limit_what: "the largest storage binding of the adapter".into(),
        });
    }
    let make = |label: &str, contents: &[u8]| {
        device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage: wgpu::BufferUsages::STORAGE })
    };
    Ok(LayerWeights { weights: make(&format!("{} weights", layer.name), &weights), bias: make(&format!("{} bias", layer.name), &bias) })
}

/// vec4 groups of output channels per invocation for this layer: `narrow_cov` when one such block
/// covers a 9..=16-channel output (one co block, so the per-tile prologue is paid once), else `cov`.
fn layer_cov(layer: &Layer, tiles: Tiles) -> u32 {
    let c = layer.output.channels as u32;
    if c > 4 * tiles.cov && c <= 4 * tiles.narrow_cov {
        tiles.narrow_cov
    } else {
        tiles.cov
    }
}

/// Device bytes of a layer's packed weights and bias (0 for a pool).
pub fn weight_bytes(layer: &Layer, tiles: Tiles, dtype: DType) -> u64 {
    let Some((w, _)) = &layer.params else {
        return 0;
    };
    let taps = w.len() / (layer.input.channels * layer.output.channels);
    let pad = cout_pad(layer, tiles);
    (taps * layer.input.channels * pad * dtype.size() + pad * 4) as u64
}

fn cout_pad(layer: &Layer, tiles: Tiles) -> usize {
    let block = 4 * layer_cov(layer, tiles) as usize;
    layer.output.channels.div_ceil(block) * block
}

/// The conv kernel for a conv, transposed-conv or head layer (plan index `index`).
pub fn conv(
    f: &mut PipelineFactory<'_>,
    t: &Tensors<'_>,
    (index, layer): (usize, &Layer),
    w: &LayerWeights,
    tiles: Tiles,
    max_groups: u32,
) -> Dispatch {
    let (input, output, ep) = (layer.input, layer.output, layer.epilogue);
    // A slice read and written in one dispatch (Large's bottleneck) must be bound read_write twice:
    // wgpu forbids one buffer as both read-only and writable storage in a dispatch.
    let src_rw = t.buffer[input.tensor] == t.buffer[output.tensor];
    let skip_ty = ep.add.map_or(DType::F32, |s| t.ty[s.tensor]);
    let sum_ty = ep.sum_into.map_or(DType::F32, |s| t.ty[s.dst.tensor]);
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
    let wide_phase = matches!(layer.op, Op::ConvTranspose3x3 { .. }) && rich && input.channels <= 256;
    let px = if wide || wide_phase { tiles.window_px } else { tiles.px };
    let d = window.unwrap_or(1);
    let cov = layer_cov(layer, tiles);
    let pad_t = match layer.op {
        Op::ConvTranspose3x3 { padding } => padding,
        _ => 0,
    };
    let source = |parity: usize| {
        let mut subs = phase_subs(parity, pad_t, px);
        subs.extend([
            ("PX", px.to_string()),
            ("PX2", (px as usize + 2 * d).to_string()),
            ("WIN_D", d.to_string()),
            ("WIN_2D", (2 * d).to_string()),
            ("COV", cov.to_string()),
            ("SRC_T", t.ty[input.tensor].name().into()),
            ("SRC_ACCESS", if src_rw { "read_write" } else { "read" }.into()),
            ("DST_T", t.ty[output.tensor].name().into()),
            ("W_T", t.weights.name().into()),
            ("SKIP_T", skip_ty.name().into()),
            ("SUM_T", sum_ty.name().into()),
            ("DST_MAX", format!("{:e}", t.ty[output.tensor].max())),
        ]);
        kernels::instantiate(kernels::CONV, &subs)
    };
    let (in_h, in_w) = layer.in_size;
    let (out_h, out_w) = layer.out_size;
    let transposed = matches!(layer.op, Op::ConvTranspose3x3 { .. });
    let (mode, ksize, stride, dilation, pad) = match layer.op {
        Op::Conv3x3 { stride, dilation } => (0, 3, stride, dilation, dilation as i64),
        Op::ConvTranspose3x3 { padding } => (1, 3, 2, 1, padding as i64),
        Op::Conv1x1 => (0, 1, 1, 1, 0),
        Op::MaxPool2x2 => unreachable!("pools use their own kernel"),
    };
    let (grid_h, grid_w) = if transposed { (out_h / 2, out_w / 2) } else { (out_h, out_w) };
    let images = t.plan.config.batch;
    let co_pad = cout_pad(layer, tiles);
    let co_blocks = (co_pad / (4 * cov as usize)) as u32;
    let tiles_x = grid_w.div_ceil(px as usize);
    let (gx, gy, row_inv) = grid_1d((tiles_x * grid_h * images) as u64, max_groups);
    let (valid_h, valid_w) = layer.valid_out();
    let b = |v: bool| if v { 1.0 } else { 0.0 };
    let constants: Vec<(&str, f64)> = vec![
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
        ("GRID_H", grid_h as f64),
        ("GRID_W", grid_w as f64),
        ("OUT_H", out_h as f64),
        ("OUT_W", out_w as f64),
        ("OUT_STRIDE", t.stride(output)),
        ("OUT_OFFSET", output.offset as f64),
        ("COUT", output.channels as f64),
        ("COUT_PAD", co_pad as f64),
        ("IMAGES", images as f64),
        ("ROW_INVOCATIONS", row_inv as f64),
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
    ];
    let bindings = [!src_rw, true, true, false, true, false, false];
    let entry = if transposed {
        "main_phase"
    } else if window.is_some() {
        "main_window"
    } else {
        "main"
    };
    let pipeline = f.pipeline(&layer.name, &source(0), entry, &bindings, &constants);
    // A transposed conv runs one pipeline per output column parity, z = co blocks x row parity.
    let second = transposed.then(|| (f.pipeline(&layer.name, &source(1), entry, &bindings, &constants), (gx, gy, co_blocks * 2)));
    let skip = ep.add.map_or(t.dummy_read.as_entire_binding(), |s| t.binding(s.tensor));
    let sum = ep.sum_into.map_or(t.dummy_rw.as_entire_binding(), |s| t.binding(s.dst.tensor));
    let resources = [
        t.binding(input.tensor),
        w.weights.as_entire_binding(),
        w.bias.as_entire_binding(),
        t.binding(output.tensor),
        skip,
        sum,
        t.faults.as_entire_binding(),
    ];
    let bind_group = bind(f, &bindings, &layer.name, resources);
    let variant = format!("px{px}co{}", 4 * cov);
    Dispatch {
        label: layer.name.clone(),
        kernel: match (transposed, window) {
            (true, _) => format!("convT-phase-{variant}"),
            (false, Some(d)) => format!("conv-window-d{d}-{variant}"),
            (false, None) => format!("conv-{variant}"),
        },
        pipeline,
        bind_group,
        groups: (gx, gy, if transposed { co_blocks * 2 } else { co_blocks }),
        second,
    }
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

/// The 2x2 max pool.
pub fn max_pool(f: &mut PipelineFactory<'_>, t: &Tensors<'_>, layer: &Layer, max_groups: u32) -> Dispatch {
    let (input, output) = (layer.input, layer.output);
    let source = kernels::instantiate(
        kernels::MAXPOOL,
        &[("SRC_T", t.ty[input.tensor].name().into()), ("DST_T", t.ty[output.tensor].name().into())],
    );
    let (in_h, in_w) = layer.in_size;
    let total = (t.plan.config.batch * layer.out_size.0 * layer.out_size.1 * output.channels) as u64;
    let (gx, gy, row_inv) = grid_1d(total, max_groups);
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
    let bind_group = bind(f, &bindings, &layer.name, [t.binding(input.tensor), t.binding(output.tensor)]);
    Dispatch { label: layer.name.clone(), kernel: "maxpool2x2".into(), pipeline, bind_group, groups: (gx, gy, 1), second: None }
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
