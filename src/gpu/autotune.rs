//! Choosing each conv layer's kernel at engine build: forced, cached, timed, or the default; and
//! the timing itself (each candidate built on the engine's own buffers and timed alone).

use super::layers::{self, Tensors};
use super::select::{self, ConvKernel};
use super::tuning::{Cache, LayerChoice, Source};
use super::verify::Probe;
use super::{describe, kernels::PipelineFactory, Gpu};
use crate::error::{Error, Result};
use crate::model::ConvWeights;
use crate::net::{Op, Plan};
use crate::numeric::DType;
use std::time::{Duration, Instant};

/// The cache key of an adapter: name, backend, type and driver (a new driver re-tunes).
pub fn adapter_key(gpu: &Gpu) -> String {
    describe(&gpu.info)
}

/// The first choice of every conv layer (`None` for pools): forced, else cached, else default. A
/// cached kernel this adapter cannot run (a matrix kernel of other fragments or subgroups, or none
/// here, or at f32: a cache copied between machines or edited) is left out with a warning.
pub fn initial(gpu: &Gpu, plan: &Plan, cache: &Cache, dtype: DType, warnings: &mut Vec<String>) -> Vec<Option<LayerChoice>> {
    let adapter = adapter_key(gpu);
    plan.layers
        .iter()
        .enumerate()
        .map(|(i, layer)| {
            if layer.op == Op::MaxPool2x2 {
                return None;
            }
            let shape = select::shape_key(layer, plan.config.batch);
            let cached = cache.get(&adapter, dtype.name(), &shape).filter(|&k| match runs_here(gpu, k, dtype) {
                Ok(()) => true,
                Err(why) => {
                    warnings.push(format!("tuning cache: {} ({shape}): {k} ignored: {why}", layer.name));
                    false
                }
            });
            let (kernel, source) = match (gpu.forced, cached) {
                (Some(k), _) => (k, Source::Forced),
                (None, Some(k)) => (k, Source::Cache),
                (None, None) => (select::default_kernel(layer, gpu.tiles, gpu.software()), Source::Default),
            };
            Some(LayerChoice { layer: i, name: layer.name.clone(), shape, kernel, source, timings: Vec::new() })
        })
        .collect()
}

/// Whether `kernel` can run on this adapter at `dtype`: every register and tiled shape can; a
/// matrix kernel only at f16 on the adapter's own matrix units.
fn runs_here(gpu: &Gpu, kernel: ConvKernel, dtype: DType) -> std::result::Result<(), String> {
    let ConvKernel::Matrix(m) = kernel else { return Ok(()) };
    if dtype != DType::F16 {
        return Err("cooperative matrices compute in f16".into());
    }
    match gpu.matrix {
        Some(u) if u == m.unit() => Ok(()),
        Some(u) => Err(format!("this adapter's matrix units have k{} fragments and subgroups of {}", u.frag, u.subgroup)),
        None => Err("this adapter has no cooperative matrices".into()),
    }
}

/// Repeats per candidate after one untimed run (which also compiles lazily-compiling drivers).
const REPEATS: usize = 3;

/// Times the candidates of every layer still on its default, one layer shape at a time, until
/// `budget` is spent; the fastest becomes the layer's kernel (and that of every layer of the same
/// shape) and goes into `cache`. A candidate that cannot be built or run on this adapter, or whose
/// output on the same inputs differs from the first candidate's, is left out with a warning.
/// Returns how many layers were left untimed for want of budget.
#[allow(clippy::too_many_arguments)]
pub fn tune(
    gpu: &Gpu,
    factory: &mut PipelineFactory<'_>,
    tensors: &Tensors<'_>,
    conv_weights: &[Option<ConvWeights>],
    choices: &mut [Option<LayerChoice>],
    cache: &mut Cache,
    dtype: DType,
    budget: Duration,
    warnings: &mut Vec<String>,
) -> Result<usize> {
    let start = Instant::now();
    let adapter = adapter_key(gpu);
    let plan = tensors.plan;
    let mut untimed = 0;
    for i in 0..choices.len() {
        let Some(choice) = &choices[i] else { continue };
        if choice.source != Source::Default {
            continue;
        }
        if start.elapsed() >= budget {
            untimed += 1;
            continue;
        }
        let layer = &plan.layers[i];
        let Some(w) = conv_weights[i].as_ref() else { continue };
        let mut timings = Vec::new();
        // Each candidate's output on the same inputs, held to the first one's (verify.rs says why).
        let probe = Probe::new(tensors, layer, dtype);
        let mut reference: Option<(ConvKernel, Vec<f32>)> = None;
        // The cooperative-matrix kernel computes in f16: a candidate at f16 only.
        let matrix = gpu.matrix.filter(|_| dtype == DType::F16);
        let mut out_of_budget = false;
        for kernel in select::candidates(layer, gpu.tiles, matrix) {
            // Compiles count against the budget too (a cold one takes seconds): a layer the
            // budget ends in the middle of keeps its default, rather than the best of a few.
            if start.elapsed() >= budget {
                out_of_budget = true;
                break;
            }
            let timed = layers::upload_weights(&gpu.device, &gpu.limits, layer, w, kernel, dtype)
                .and_then(|lw| layers::conv(factory, tensors, (i, layer), &lw, kernel, &gpu.limits))
                .and_then(|dispatch| {
                    let out = probe.run(gpu, tensors, &dispatch)?;
                    match &reference {
                        Some((first, expected)) => probe
                            .agrees(&out, expected)
                            .map_err(|why| Error::Gpu(format!("its output differs from {first}'s on the same inputs: {why}")))?,
                        None => reference = Some((kernel, out)),
                    }
                    super::profile::time_dispatch(gpu, &dispatch, REPEATS)
                });
            match timed {
                Ok(seconds) => timings.push((kernel, seconds)),
                // A lost device ends the build; anything else leaves this candidate out.
                Err(e) => {
                    gpu.alive()?;
                    warnings.push(format!("tuning {}: {kernel} left out: {e}", layer.name));
                }
            }
        }
        if out_of_budget {
            untimed += 1;
            continue;
        }
        let Some(&(best, seconds)) = timings.iter().min_by(|a, b| a.1.total_cmp(&b.1)) else { continue };
        let shape = choice.shape.clone();
        cache.put(&adapter, dtype.name(), &shape, best, seconds);
        // Later layers of the same shape take the same choice without timing again.
        for c in choices[i..].iter_mut().flatten().filter(|c| c.shape == shape && c.source == Source::Default) {
            c.kernel = best;
            c.source = Source::Tuned;
            c.timings = timings.clone();
        }
    }
    Ok(untimed)
}
