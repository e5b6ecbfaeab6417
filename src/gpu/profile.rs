//! Per-layer GPU time from timestamp queries, in a run of its own (the timed benchmark runs without
//! them): inside one pass when the adapter can write timestamps between dispatches, else one pass
//! per layer with pass timestamps, else wall clock around one submit per layer.

use super::GpuEngine;
use crate::error::Result;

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
            self.wait(index)?;
            let bytes = self.gpu.read_mapped(&readback, "timestamps", std::time::Duration::from_secs(60))?;
            let ticks: Vec<u64> = bytes.chunks_exact(8).map(|c| u64::from_le_bytes(c.try_into().unwrap_or_default())).collect();
            let span = |a: u64, b: u64| b.saturating_sub(a) as f64 * period_ns * 1e-9;
            all.push(match method {
                ProfileMethod::InsidePasses => ticks.windows(2).map(|w| span(w[0], w[1])).collect(),
                _ => ticks.chunks_exact(2).map(|w| span(w[0], w[1])).collect(),
            });
        }
        Ok((method, all))
    }
}

/// Seconds one dispatch takes alone on `gpu`: best of `repeats` after one untimed run, from pass
/// timestamps where the adapter has them, else wall clock around a submit and wait.
pub(crate) fn time_dispatch(gpu: &super::Gpu, dispatch: &super::layers::Dispatch, repeats: usize) -> Result<f64> {
    const TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);
    let device = &gpu.device;
    let timestamps = gpu.features.contains(wgpu::Features::TIMESTAMP_QUERY);
    let queries = timestamps
        .then(|| device.create_query_set(&wgpu::QuerySetDescriptor { label: Some("tuning"), ty: wgpu::QueryType::Timestamp, count: 2 }));
    let buffer = |usage| {
        device.create_buffer(&wgpu::BufferDescriptor { label: Some("tuning timestamps"), size: 16, usage, mapped_at_creation: false })
    };
    let resolve = buffer(wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC);
    let readback = buffer(wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST);
    let period_ns = gpu.queue.get_timestamp_period() as f64;
    let mut best = f64::INFINITY;
    for rep in 0..=repeats {
        let mut encoder = device.create_command_encoder(&Default::default());
        let writes = queries.as_ref().map(|q| wgpu::ComputePassTimestampWrites {
            query_set: q,
            beginning_of_pass_write_index: Some(0),
            end_of_pass_write_index: Some(1),
        });
        dispatch.record(
            &mut encoder.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(&dispatch.label), timestamp_writes: writes }),
        );
        if let Some(q) = &queries {
            encoder.resolve_query_set(q, 0..2, &resolve, 0);
            encoder.copy_buffer_to_buffer(&resolve, 0, &readback, 0, 16);
        }
        let started = std::time::Instant::now();
        let index = gpu.queue.submit([encoder.finish()]);
        gpu.wait(index, TIMEOUT)?;
        let wall = started.elapsed().as_secs_f64();
        let seconds = if timestamps {
            let ticks: [u64; 2] = bytemuck::pod_read_unaligned(&gpu.read_mapped(&readback, "timestamps", TIMEOUT)?[..16]);
            ticks[1].saturating_sub(ticks[0]) as f64 * period_ns * 1e-9
        } else {
            wall
        };
        if rep > 0 {
            best = best.min(seconds);
        }
    }
    Ok(best)
}
