//! Benchmarks as `safeuav bench` runs them: end-to-end latency measured to completion (waiting for
//! the GPU is inside the time), then, in a separate profiled run, per-layer times.

use crate::engine::{Engine, EngineConfig};
use crate::error::Result;
use crate::model::Model;
use serde::Serialize;
use std::time::Instant;

/// One benchmark run at one batch.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// End-to-end latency and throughput.
    pub end_to_end: EndToEnd,
    /// Per-layer times (empty without `per_layer`).
    pub layers: Vec<LayerTime>,
    /// End-to-end median minus the sum of layer medians, in ms (what the layers do not account for).
    pub unaccounted_ms: Option<f64>,
    /// How the per-layer times were taken.
    pub profile_method: Option<String>,
    /// What ran where.
    pub device: DeviceReport,
    /// Net, size and batch.
    pub net: NetReport,
    /// The GPU conv kernel of every conv layer, where it came from (tuned, cache, default,
    /// forced) and the batch slices it runs in (empty on the CPU).
    pub kernels: Vec<KernelReport>,
    /// Build warnings (an unreadable, corrupt or stale tuning cache, ...).
    pub warnings: Vec<String>,
}

/// The kernel one GPU conv layer runs.
#[derive(Clone, Debug, Serialize)]
pub struct KernelReport {
    /// Plan index.
    pub index: usize,
    /// Layer name.
    pub name: String,
    /// Kernel name, as the tuning cache and `--kernel` spell it.
    pub kernel: String,
    /// Where the choice came from.
    pub source: crate::gpu::Source,
    /// Dispatches per run (slices of the batch past the largest storage binding).
    pub slices: usize,
}

/// Latency statistics over the timed iterations.
#[derive(Clone, Debug, Serialize)]
pub struct EndToEnd {
    /// Median latency of one run (the whole batch).
    pub median_ms: f64,
    /// Fastest run.
    pub min_ms: f64,
    /// 95th percentile (nearest rank).
    pub p95_ms: f64,
    /// Slowest run.
    pub max_ms: f64,
    /// Mean.
    pub mean_ms: f64,
    /// `batch / median`.
    pub images_per_s: f64,
    /// Timed iterations.
    pub iterations: usize,
    /// Untimed iterations before them.
    pub warmup: usize,
    /// Engine build (plan, weights, buffers, pipelines and the warm-up run), ms.
    pub build_ms: f64,
    /// The first run after the build, ms.
    pub first_frame_ms: f64,
}

/// One layer's time.
#[derive(Clone, Debug, Serialize)]
pub struct LayerTime {
    /// Plan index.
    pub index: usize,
    /// state_dict prefix.
    pub name: String,
    /// Op label.
    pub op: String,
    /// Kernel variant.
    pub kernel: String,
    /// Where a GPU conv layer's kernel came from (tuned, cache, default, forced).
    pub kernel_source: Option<crate::gpu::Source>,
    /// Input shape NHWC.
    pub input: String,
    /// Output shape NHWC.
    pub output: String,
    /// Multiply-accumulates for the batch.
    pub macs: u64,
    /// Median over profiled runs.
    pub median_ms: f64,
    /// Fastest profiled run.
    pub min_ms: f64,
    /// Share of the sum of layer medians, percent.
    pub percentage: f64,
    /// `2 * macs / median`.
    pub gflops: f64,
}

/// Device and memory.
#[derive(Clone, Debug, Serialize)]
pub struct DeviceReport {
    /// `gpu` or `cpu`.
    pub backend: String,
    /// What the engine reports about its device.
    pub description: String,
    /// Adapter name (GPU).
    pub adapter: Option<String>,
    /// Driver and its info (GPU).
    pub driver: Option<String>,
    /// Graphics API (GPU).
    pub api: Option<String>,
    /// Adapter type (GPU).
    pub device_type: Option<String>,
    /// `f32` or `f16`.
    pub precision: String,
    /// Weight bytes.
    pub weights_bytes: u64,
    /// Activation bytes.
    pub activations_bytes: u64,
    /// Upload, readback and class-map bytes.
    pub staging_bytes: u64,
}

/// What was benchmarked.
#[derive(Clone, Debug, Serialize)]
pub struct NetReport {
    /// `large` or `small`.
    pub arch: String,
    /// Input channels.
    pub in_channels: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// Batch.
    pub batch: usize,
    /// Parameters.
    pub params: usize,
    /// Multiply-accumulates for the batch.
    pub macs: u64,
}

fn ms(s: f64) -> f64 {
    s * 1e3
}

/// `(min, median, p95, max, mean)` of seconds.
pub fn stats(times: &[f64]) -> (f64, f64, f64, f64, f64) {
    let mut t = times.to_vec();
    t.sort_by(f64::total_cmp);
    let n = t.len();
    let median = if n % 2 == 1 { t[n / 2] } else { (t[n / 2 - 1] + t[n / 2]) / 2.0 };
    let p95 = t[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1];
    (t[0], median, p95, t[n - 1], t.iter().sum::<f64>() / n as f64)
}

/// Builds an engine for `config`, times `iters` runs after `warmup`, then (with `per_layer`)
/// profiles each layer over `iters` separate runs.
pub fn run(model: &Model, config: &EngineConfig, warmup: usize, iters: usize, per_layer: bool) -> Result<BenchReport> {
    let iters = iters.max(1);
    let start = Instant::now();
    let mut engine = Engine::new(model, config)?;
    let build = start.elapsed().as_secs_f64();
    let plan = engine.plan().clone();
    let input = crate::model::seeded::seeded_input(7, plan.input_len());
    let mut output = vec![0.0; plan.output_len()];
    let start = Instant::now();
    engine.run(&input, &mut output)?;
    let first = start.elapsed().as_secs_f64();
    for _ in 0..warmup {
        engine.run(&input, &mut output)?;
    }
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let start = Instant::now();
        engine.run(&input, &mut output)?;
        times.push(start.elapsed().as_secs_f64());
    }
    let (min, median, p95, max, mean) = stats(&times);
    let batch = plan.config.batch;
    let end_to_end = EndToEnd {
        median_ms: ms(median),
        min_ms: ms(min),
        p95_ms: ms(p95),
        max_ms: ms(max),
        mean_ms: ms(mean),
        images_per_s: batch as f64 / median,
        iterations: iters,
        warmup,
        build_ms: ms(build),
        first_frame_ms: ms(first),
    };

    let (choices, slices) = gpu_choices(&engine);
    let (mut layers, mut unaccounted_ms, mut profile_method) = (Vec::new(), None, None);
    if per_layer {
        let (method, runs) = engine.profile_layers(iters)?;
        let kernels = engine.kernels();
        let sources: Vec<Option<crate::gpu::Source>> =
            (0..plan.layers.len()).map(|i| choices.iter().find(|c| c.layer == i).map(|c| c.source)).collect();
        let medians: Vec<(f64, f64)> = (0..plan.layers.len())
            .map(|i| {
                let (min, median, ..) = stats(&runs.iter().map(|r| r[i]).collect::<Vec<_>>());
                (min, median)
            })
            .collect();
        let total: f64 = medians.iter().map(|m| m.1).sum();
        let shape = |s: [usize; 3]| format!("{batch}x{}x{}x{}", s[1], s[2], s[0]);
        layers = plan
            .layers
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let macs = l.macs() * batch as u64;
                LayerTime {
                    index: i,
                    name: l.name.clone(),
                    op: l.op.label(),
                    kernel: kernels[i].clone(),
                    kernel_source: sources[i],
                    input: shape(plan.slice_shape(&l.input)),
                    output: shape(plan.slice_shape(&l.output)),
                    macs,
                    median_ms: ms(medians[i].1),
                    min_ms: ms(medians[i].0),
                    percentage: 100.0 * medians[i].1 / total,
                    gflops: 2.0 * macs as f64 / medians[i].1 / 1e9,
                }
            })
            .collect();
        unaccounted_ms = Some(ms(median - total));
        profile_method = Some(method);
    }

    let (weights_bytes, activations_bytes, staging_bytes) = engine.memory();
    let [adapter, driver, api, device_type] = adapter_fields(&engine);
    let device = DeviceReport {
        backend: engine.backend().name().into(),
        description: engine.device().to_string(),
        adapter,
        driver,
        api,
        device_type,
        precision: config.precision.name().into(),
        weights_bytes,
        activations_bytes,
        staging_bytes,
    };
    let c = plan.config;
    let net = NetReport {
        arch: c.arch.name().into(),
        in_channels: c.in_channels,
        out_channels: c.out_channels,
        height: c.height,
        width: c.width,
        batch,
        params: plan.param_count(),
        macs: plan.macs(),
    };
    let kernels: Vec<KernelReport> = choices
        .iter()
        .map(|c| KernelReport {
            index: c.layer,
            name: c.name.clone(),
            kernel: c.kernel.to_string(),
            source: c.source,
            slices: slices[c.layer],
        })
        .collect();
    let warnings = engine.warnings().to_vec();
    Ok(BenchReport { end_to_end, layers, unaccounted_ms, profile_method, device, net, kernels, warnings })
}

#[cfg(test)]
mod tests {
    #[test]
    fn stats_use_nearest_rank() {
        let (min, median, p95, max, mean) = super::stats(&[4.0, 1.0, 3.0, 2.0]);
        assert_eq!((min, median, p95, max, mean), (1.0, 2.5, 4.0, 4.0, 2.5));
        let t: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(super::stats(&t).2, 19.0);
    }
}

/// The GPU engine's kernel choice per layer and batch slices per layer (none on the CPU, or in a
/// build without the `gpu` feature).
fn gpu_choices(engine: &Engine) -> (Vec<crate::gpu::LayerChoice>, Vec<usize>) {
    #[cfg(feature = "gpu")]
    if let Some(g) = engine.gpu_engine() {
        return (g.choices().to_vec(), g.batch_slices());
    }
    let _ = engine;
    (Vec::new(), Vec::new())
}

/// The adapter's name, driver, API and type, when on a GPU.
fn adapter_fields(engine: &Engine) -> [Option<String>; 4] {
    #[cfg(feature = "gpu")]
    if let Some(i) = engine.adapter() {
        return [
            Some(i.name.clone()),
            Some(format!("{} {}", i.driver, i.driver_info).trim().to_string()),
            Some(format!("{:?}", i.backend)),
            Some(format!("{:?}", i.device_type)),
        ];
    }
    let _ = engine;
    [None, None, None, None]
}
