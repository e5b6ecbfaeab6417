//! Per-layer GPU time from timestamp queries, in a run of its own (the timed benchmark runs without
//! them): inside one pass when the adapter can write timestamps between dispatches, else one pass
//! per layer with pass timestamps, else wall clock around one submit per layer.

use super::GpuEngine;
use crate::error::{Error, Result};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

/// How per-layer times were taken.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileMethod {
    /// Timestamps written between dispatches of one pass (TIMESTAMP_QUERY_INSIDE_PASSES).
    InsidePasses,
    /// One compute pass per layer with begin/end timestamps (TIMESTAMP_QUERY).
    PassPerLayer,
    /// No timestamp queries: wall clock around one submit and wait per layer (includes overhead).
    WallClock,
}

impl ProfileMethod {
    /// A short description for reports.
    pub fn describe(self) -> &'static str {
        match self {
            ProfileMethod::InsidePasses => "timestamp queries inside one pass",
            ProfileMethod::PassPerLayer => "timestamp queries, one pass per layer",
            ProfileMethod::WallClock => "wall clock, one submit per layer (no timestamp queries)",
        }
    }
}

impl GpuEngine {
    /// The method [`GpuEngine::profile_layers`] will use on this adapter.
    pub fn profile_method(&self) -> ProfileMethod {
        let f = self.gpu.features;
        if f.contains(wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES) {
            ProfileMethod::InsidePasses
        } else if f.contains(wgpu::Features::TIMESTAMP_QUERY) {
            ProfileMethod::PassPerLayer
        } else {
            ProfileMethod::WallClock
        }
    }

    /// Seconds each layer took in each of `iters` runs: `times[iteration][layer]`.
    pub fn profile_layers(&mut self, iters: usize) -> Result<(ProfileMethod, Vec<Vec<f64>>)> {
        let method = self.profile_method();
        let mut all = Vec::new();
        if method == ProfileMethod::WallClock {
            for _ in 0..iters {
                all.push(self.layer_wall_times(1)?);
            }
            return Ok((method, all));
        }
        let n = self.layers.len();
        let count = if method == ProfileMethod::InsidePasses { n as u32 + 1 } else { 2 * n as u32 };
        let device = &self.gpu.device;
        let queries =
            device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("layer timestamps"), ty: wgpu::QueryType::Timestamp, count });
        let bytes = 8 * count as u64;
        let resolve = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamp resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamp readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let period_ns = self.gpu.queue.get_timestamp_period() as f64;
        for _ in 0..iters {
            let mut encoder = device.create_command_encoder(&Default::default());
            if method == ProfileMethod::InsidePasses {
                let mut pass = encoder.begin_compute_pass(&Default::default());
                pass.write_timestamp(&queries, 0);
                for (i, d) in self.layers.iter().enumerate() {
                    d.record(&mut pass);
                    pass.write_timestamp(&queries, i as u32 + 1);
                }
            } else {
                for (i, d) in self.layers.iter().enumerate() {
                    let writes = wgpu::ComputePassTimestampWrites {
                        query_set: &queries,
                        beginning_of_pass_write_index: Some(2 * i as u32),
                        end_of_pass_write_index: Some(2 * i as u32 + 1),
                    };
                    let mut pass =
                        encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&d.label), timestamp_writes: Some(writes) });
                    d.record(&mut pass);
                }
            }
            encoder.resolve_query_set(&queries, 0..count, &resolve, 0);
            encoder.copy_buffer_to_buffer(&resolve, 0, &readback, 0, bytes);
            let index = self.gpu.queue.submit([encoder.finish()]);
            let state = Arc::new(AtomicU8::new(0));
            let done = state.clone();
            readback.slice(..).map_async(wgpu::MapMode::Read, move |r| done.store(if r.is_ok() { 1 } else { 2 }, Ordering::Release));
            self.wait(index)?;
            if state.load(Ordering::Acquire) != 1 {
                return Err(Error::Gpu("reading timestamps back failed".into()));
            }
            let ticks: Vec<u64> = {
                let view = readback.slice(..).get_mapped_range().map_err(|e| Error::Gpu(format!("cannot map timestamps: {e}")))?;
                bytemuck::cast_slice(&view[..]).to_vec()
            };
            readback.unmap();
            let span = |a: u64, b: u64| b.saturating_sub(a) as f64 * period_ns * 1e-9;
            all.push(match method {
                ProfileMethod::InsidePasses => ticks.windows(2).map(|w| span(w[0], w[1])).collect(),
                _ => ticks.chunks_exact(2).map(|w| span(w[0], w[1])).collect(),
            });
        }
        Ok((method, all))
    }
}
