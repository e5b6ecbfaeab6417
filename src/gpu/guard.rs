//! The out-of-domain guard on the GPU: per image, each tap tensor's per-group sums and sums of
//! squares (`kernels/guard.wgsl`) into one small buffer that comes back with the output, in the
//! same map. Recorded just before the layer that reads the tap, while the tensor is whole and its
//! buffer not yet reused.

use super::kernels::PipelineFactory;
use super::layers::{bind, Dispatch, Tensors};
use crate::guard::Tap;

/// Floats per image in the pooled buffer, padded so that each image's slice starts on a 256-byte
/// boundary (a storage binding's offset alignment on every adapter).
pub fn image_stride(taps: &[Tap]) -> usize {
    crate::guard::dim(taps).div_ceil(64) * 64
}

/// The pooling dispatches and their output buffer.
pub struct GuardPool {
    /// One dispatch per tap (its bind groups one per image), and the layer it runs before.
    pub dispatches: Vec<(usize, Dispatch)>,
    /// `[batch, image_stride]` f32: per tap, the group sums then the group sums of squares.
    pub pooled: wgpu::Buffer,
    /// Floats per image.
    pub stride: usize,
}

impl GuardPool {
    /// Builds the pools of `taps` (none: `None`).
    pub fn new(f: &mut PipelineFactory<'_>, t: &Tensors<'_>, taps: &[Tap]) -> crate::Result<Option<GuardPool>> {
        if taps.is_empty() {
            return Ok(None);
        }
        let plan = t.plan;
        let batch = plan.config.batch;
        let stride = image_stride(taps);
        let pooled = f.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("guard pooled sums"),
            size: (batch * stride * 4) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let mut offset = 0;
        let mut dispatches = Vec::new();
        for tap in taps {
            let tensor = &plan.tensors[tap.tensor];
            let before = plan.layers.iter().position(|l| l.input.tensor == tap.tensor).unwrap_or(plan.layers.len());
            let contract = &super::contract::GUARD;
            let source = contract.instantiate(contract.source, &[("SRC_T", t.ty[tap.tensor].name().into())])?;
            let constants = [
                ("PIXELS", (tensor.height * tensor.width) as f64),
                ("CHANNELS", tap.channels as f64),
                ("PER_GROUP", tap.per_group() as f64),
                ("GROUPS", tap.groups as f64),
                ("OUT_OFFSET", offset as f64),
            ];
            let bindings = &contract.read_only(false);
            let label = format!("guard pool of {}", tensor.name);
            let pipeline = f.pipeline(&label, &source, "main", bindings, contract.constants(&constants)?);
            let bind_groups = (0..batch)
                .map(|image| {
                    let out = wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &pooled,
                        offset: (image * stride * 4) as u64,
                        size: wgpu::BufferSize::new((stride * 4) as u64),
                    });
                    bind(f, &bindings, &label, [t.binding(tap.tensor, image, 1), out])
                })
                .collect();
            let pipelines = vec![(pipeline, (tap.groups as u32, 1, 1))];
            dispatches.push((before, Dispatch { label, kernel: "guard-pool".into(), pipelines, bind_groups }));
            offset += 2 * tap.groups;
        }
        Ok(Some(GuardPool { dispatches, pooled, stride }))
    }

    /// Bytes of the pooled buffer.
    pub fn bytes(&self) -> u64 {
        self.pooled.size()
    }
}
