//! The CPU reference engine: every op in plain Rust, and a runner that walks the plan.
//!
//! Clear before fast: each layer computes into a dense scratch buffer, then a store step applies the
//! epilogue (skip add, running sum) and writes the channel slice the plan names. Everything is
//! allocated when the engine is built; a run ([`HostNet::run`]) allocates nothing.

pub mod conv;
pub mod pool;

use crate::error::{Error, Result};
pub use crate::host::HostNet;
use crate::model::Model;
use crate::model::{layer_weights, ConvWeights};
use crate::net::{Op, Plan, Slice};
use conv::{ConvOut, TapMap, View};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs one model's plan on the CPU.
pub struct CpuEngine {
    plan: Plan,
    /// Repacked weights, one entry per layer (`None` for pools).
    weights: Vec<Option<ConvWeights>>,
    /// One buffer per plan tensor, `[batch, H, W, C]`.
    tensors: Vec<Vec<f32>>,
    /// Dense output of the layer being run, sized for the largest layer.
    scratch: Vec<f32>,
    /// Worker threads for the row loops.
    pool: crate::threads::RowPool,
    /// Values that were not finite before a ReLU, since the start of the run.
    faults: AtomicUsize,
}

impl CpuEngine {
    /// Repacks the model's weights for `plan` and allocates every buffer.
    pub fn new(model: &Model, plan: Plan) -> Result<Self> {
        let weights = plan.layers.iter().map(|l| layer_weights(model, l)).collect();
        Self::with_weights(plan, weights)
    }

    /// An engine for any plan (e.g. one op alone, for tests) with repacked weights per layer.
    /// Every buffer is reserved fallibly: one the allocator refuses is [`Error::TooLarge`].
    pub fn with_weights(plan: Plan, weights: Vec<Option<ConvWeights>>) -> Result<Self> {
        check_weights(&plan, &weights)?;
        let tensors = crate::host::tensors(&plan)?;
        let scratch = crate::alloc::zeroed(scratch_len(&plan), "the CPU engine's scratch")?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let pool = crate::threads::RowPool::new(threads);
        Ok(CpuEngine { plan, weights, tensors, scratch, pool, faults: AtomicUsize::new(0) })
    }

    /// Host bytes an engine for `plan` allocates: every activation tensor, the scratch, and the
    /// repacked weights of `params` parameters. Known before anything is allocated.
    pub fn memory_needed(plan: &Plan, params: usize) -> u64 {
        crate::host::activation_bytes(plan) + 4 * (scratch_len(plan) as u64 + params as u64)
    }

    /// Threads its row loops use.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    fn view(&self, s: Slice) -> View<'_> {
        let t = &self.plan.tensors[s.tensor];
        View { data: &self.tensors[s.tensor], stride: t.channels, offset: s.offset, height: t.height, width: t.width }
    }

    /// Writes the dense layer result into its slice, adding the skip and feeding the running sum.
    fn store(&mut self, index: usize, result: &[f32]) {
        let layer = &self.plan.layers[index];
        let (out, ep) = (layer.output, layer.epilogue);
        let c = out.channels;
        let stride_of = |s: Slice| self.plan.tensors[s.tensor].channels;
        let (out_stride, add_stride) = (stride_of(out), ep.add.map(stride_of).unwrap_or(0));
        let sum_stride = ep.sum_into.map(|s| stride_of(s.dst)).unwrap_or(0);
        let mut dst = std::mem::take(&mut self.tensors[out.tensor]);
        let mut sum = ep.sum_into.map(|s| (s, std::mem::take(&mut self.tensors[s.dst.tensor])));
        let add = ep.add.map(|a| (a, &self.tensors[a.tensor]));
        for (px, values) in result.chunks_exact(c).enumerate() {
            let d = &mut dst[px * out_stride + out.offset..][..c];
            d.copy_from_slice(values);
            if let Some((a, data)) = add {
                d.iter_mut().zip(&data[px * add_stride + a.offset..][..c]).for_each(|(v, s)| *v += s);
            }
            if let Some((s, buf)) = &mut sum {
                let sd = &mut buf[px * sum_stride + s.dst.offset..][..c];
                if s.first {
                    sd.copy_from_slice(d);
                } else {
                    sd.iter_mut().zip(d.iter()).for_each(|(v, x)| *v += x);
                }
            }
        }
        self.tensors[out.tensor] = dst;
        if let Some((s, buf)) = sum {
            self.tensors[s.dst.tensor] = buf;
        }
    }
}

impl HostNet for CpuEngine {
    fn plan(&self) -> &Plan {
        &self.plan
    }

    fn tensor(&self, t: usize) -> &[f32] {
        &self.tensors[t]
    }

    fn tensor_mut(&mut self, t: usize) -> &mut [f32] {
        &mut self.tensors[t]
    }

    fn run_layer(&mut self, index: usize) -> usize {
        self.faults.store(0, Ordering::Relaxed);
        let layer = &self.plan.layers[index];
        let batch = self.plan.config.batch;
        let (oh, ow) = layer.out_size;
        let cout = layer.output.channels;
        let mut scratch = std::mem::take(&mut self.scratch);
        let len = batch * oh * ow * cout;
        let dst = &mut scratch[..len];
        let input = self.view(layer.input);
        match (layer.op, &self.weights[index]) {
            (Op::MaxPool2x2, _) => pool::max_pool_2x2(input, cout, dst),
            (op, Some(w)) => {
                let out = ConvOut { height: oh, width: ow, valid: layer.valid_out(), relu: layer.epilogue.relu };
                conv::conv(&self.pool, w, tap_map(op), input, out, dst, &self.faults);
            }
            (_, None) => unreachable!("with_weights checked that every conv layer has weights"),
        }
        self.store(index, &scratch[..len]);
        self.scratch = scratch;
        self.faults.load(Ordering::Relaxed)
    }

    fn memory(&self) -> (u64, u64) {
        let weights = self.weights.iter().flatten().map(|w| (w.taps.len() + w.bias.len()) * 4).sum::<usize>();
        let activations = self.tensors.iter().map(Vec::len).sum::<usize>() + self.scratch.len();
        (weights as u64, activations as u64 * 4)
    }

    fn kernels(&self) -> Vec<String> {
        self.plan.layers.iter().map(|l| if l.op == Op::MaxPool2x2 { "cpu-maxpool" } else { "cpu-gather" }.to_string()).collect()
    }

    fn describe(&self) -> String {
        format!("cpu reference ({} threads)", self.threads())
    }
}

/// Checks that every conv layer of `plan` has weights of its shape (and pools none needed).
pub(crate) fn check_weights(plan: &Plan, weights: &[Option<ConvWeights>]) -> Result<()> {
    if weights.len() != plan.layers.len() {
        return Err(Error::InvalidArgument(format!("{} layers, weights for {}", plan.layers.len(), weights.len())));
    }
    plan.layers.iter().zip(weights).try_for_each(|(layer, w)| check_weights_of(layer, w.as_ref()))
}

/// Checks one layer's weights against its shape.
pub(crate) fn check_weights_of(layer: &crate::net::Layer, w: Option<&ConvWeights>) -> Result<()> {
    let kernel = if layer.op == Op::Conv1x1 { 1 } else { 3 };
    match w {
        None if layer.op != Op::MaxPool2x2 => Err(Error::InvalidArgument(format!("layer {} has no weights", layer.name))),
        Some(w) if (w.cin, w.cout, w.kernel) != (layer.input.channels, layer.output.channels, kernel) => {
            Err(Error::InvalidArgument(format!(
                "layer {}: weights for {}->{} channels, kernel {}; the layer has {}->{}, kernel {kernel}",
                layer.name, w.cin, w.cout, w.kernel, layer.input.channels, layer.output.channels
            )))
        }
        Some(w) if w.taps.len() != kernel * kernel * w.cin * w.cout || w.bias.len() != w.cout => {
            Err(Error::InvalidArgument(format!("layer {}: {} weights and {} biases for its shape", layer.name, w.taps.len(), w.bias.len())))
        }
        _ => Ok(()),
    }
}

/// Elements of the dense scratch: the largest layer output of the batch.
fn scratch_len(plan: &Plan) -> usize {
    plan.layers.iter().map(|l| l.out_size.0 * l.out_size.1 * l.output.channels * plan.config.batch).max().unwrap_or(0)
}

/// The gather rule of a conv-like op.
pub fn tap_map(op: Op) -> TapMap {
    match op {
        Op::Conv3x3 { stride, dilation } => TapMap::Conv { stride, pad: dilation, dilation },
        Op::ConvTranspose3x3 { padding } => TapMap::Transposed { stride: 2, pad: padding },
        Op::Conv1x1 => TapMap::Conv { stride: 1, pad: 0, dilation: 1 },
        Op::MaxPool2x2 => unreachable!("a pool has no taps"),
    }
}
