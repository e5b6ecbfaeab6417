//! Two nets on one device, the first's output placed into the second's input channels by a copy
//! kernel in the same command encoder: one upload of the frame, one submit, no host round trip.

use super::kernels::{grid_1d, PipelineFactory};
use super::layers::{bind, Dispatch};
use super::{Gpu, GpuEngine, GpuInput};
use crate::error::Result;
use crate::frame::Output;
use crate::model::{layer_weights, Model};
use crate::net::Plan;
use crate::numeric::Precision;
use std::sync::Arc;

/// Two GPU engines sharing a device, and the dispatch that joins them.
pub struct GpuTwoStage {
    first: GpuEngine,
    second: GpuEngine,
    place: Dispatch,
}

impl GpuTwoStage {
    /// Builds both engines on one device; the first's `Cout` channels land at channel 3 of the
    /// second's input. `first_taps`: the tensors of the first net its guard pools (it sees the
    /// frame alone, so it judges the frame).
    pub fn new(
        first: (&Model, Plan),
        second: (&Model, Plan),
        first_taps: &[crate::guard::Tap],
        precision: Precision,
        (adapter, kernels): (Option<&str>, &super::KernelConfig),
        memory_limit: Option<crate::alloc::MemoryLimit>,
    ) -> Result<Self> {
        let gpu = Arc::new(Gpu::open(adapter, kernels)?);
        let weights = |m: &Model, p: &Plan| p.layers.iter().map(|l| layer_weights(m, l)).collect();
        let (m1, p1) = first;
        let (m2, p2) = second;
        let w1 = weights(m1, &p1);
        let w2 = weights(m2, &p2);
        let post = super::Post { taps: first_taps.to_vec(), ..Default::default() };
        let first = GpuEngine::on_device(gpu.clone(), p1, w1, &m1.meta, (precision, &post), memory_limit)?;
        let second = GpuEngine::on_device(gpu.clone(), p2, w2, &m2.meta, (precision, &super::Post::default()), memory_limit)?;
        let c1 = first.plan().config;
        let c2 = second.plan().config;
        let items = (c1.batch * c1.height * c1.width * c1.out_channels) as u64;
        let (gx, gy, row_inv) = grid_1d(items, gpu.limits.max_compute_workgroups_per_dimension);
        let constants = [
            ("ITEMS", items as f64),
            ("SRC_CHANNELS", c1.out_channels as f64),
            ("DST_CHANNELS", c2.in_channels as f64),
            ("DST_OFFSET", 3.0),
            ("ROW_INVOCATIONS", row_inv as f64),
        ];
        let mut f = PipelineFactory::new(&gpu.device);
        let contract = &super::contract::CHANNELS;
        let bindings = &contract.read_only(false);
        let source = contract.instantiate(contract.source, &[])?;
        let pipeline = f.pipeline("place first output", &source, "main", bindings, contract.constants(&constants)?);
        fn binding((buffer, size): (&wgpu::Buffer, u64)) -> wgpu::BindingResource<'_> {
            wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer, offset: 0, size: wgpu::BufferSize::new(size) })
        }
        let bind_group = bind(&mut f, bindings, "place first output", [binding(first.output_buffer()), binding(second.input_buffer())]);
        let place = Dispatch::single("place first output", "channels", pipeline, bind_group, (gx, gy, 1));
        gpu.check()?;
        Ok(GpuTwoStage { first, second, place })
    }

    /// The first stage's engine.
    pub fn first(&self) -> &GpuEngine {
        &self.first
    }

    /// The second stage's engine.
    pub fn second(&self) -> &GpuEngine {
        &self.second
    }

    /// Runs both nets on packed RGB8 frames; `first_out` receives the first net's output too. A
    /// numerical fault in either poisons both outputs.
    pub fn run(&mut self, rgb: &[u8], first_out: &mut [f32], mut second_out: Output<'_>) -> Result<()> {
        let classes = second_out.is_classes();
        self.first.gpu().alive()?;
        self.first.upload(GpuInput::Rgb8(rgb))?;
        self.second.upload(GpuInput::Rgb8(rgb))?;
        self.first.check_output(&Output::F32(first_out))?;
        self.second.check_output(&second_out)?;
        let gpu = self.first.gpu().clone();
        let mut encoder = gpu.device.create_command_encoder(&Default::default());
        self.first.record(&mut encoder, true, false);
        self.place.record(&mut encoder.begin_compute_pass(&Default::default()));
        self.second.record(&mut encoder, true, classes);
        let read1 = self.first.copy_out(&mut encoder, false);
        let read2 = self.second.copy_out(&mut encoder, classes);
        let index = gpu.queue.submit([encoder.finish()]);
        // A fault in the first stage makes the second's input meaningless: its output is poisoned
        // too (its staging buffer was never mapped, so nothing is left to unmap).
        if let Err(e) = self.first.read_back(index.clone(), read1, Output::F32(first_out)) {
            second_out.poison();
            return Err(e);
        }
        self.second.read_back(index, read2, second_out)
    }
}
