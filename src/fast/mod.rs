//! The fast CPU engine: the same plan as every backend, run as direct NHWC convolutions on
//! register-blocked micro-kernels (AVX-512, AVX2+FMA, NEON, or portable Rust, picked at run time),
//! with the store of each layer fused into its kernel's epilogue and no scratch pass.
//!
//! The CPU reference ([`crate::reference::CpuEngine`]) stays the oracle: the tests hold this engine to
//! it and to PyTorch. Like it, everything is allocated at build (packed weights, every tensor,
//! the worker threads); a run ([`HostNet::run`]) allocates nothing.

pub(crate) mod conv;
pub mod kernels;
pub(crate) mod pack;
pub(crate) mod pool;
pub(crate) mod winograd;

use crate::error::{Error, Result};
pub use crate::host::HostNet;
use crate::model::{layer_weights, ConvWeights, Model};
use crate::net::{Op, Plan, Slice};
use crate::threads::RowPool;
use conv::{Io, Strided};
pub use kernels::Isa;
use pack::Packed;

/// Which stride-1, undilated 3x3 convs run as Winograd F(2x2, 3x3) (2.25 x fewer multiplies).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Winograd {
    /// Every one (the tests, to cover the Winograd path on every shape).
    All,
    /// Those with enough channels for the transforms to pay (the default).
    #[default]
    Auto,
    /// None: every conv direct.
    Off,
}

impl Winograd {
    /// `all`, `auto` or `off` (`SAFEUAV_CPU_WINOGRAD`, for comparing the two paths).
    pub fn from_name(s: &str) -> Option<Winograd> {
        match s {
            "all" => Some(Winograd::All),
            "auto" => Some(Winograd::Auto),
            "off" => Some(Winograd::Off),
            _ => None,
        }
    }

    /// Whether `layer` runs as Winograd under this policy.
    pub fn applies(self, layer: &crate::net::Layer) -> bool {
        let eligible = layer.op == (Op::Conv3x3 { stride: 1, dilation: 1 });
        let (cin, cout) = (layer.input.channels, layer.output.channels);
        match self {
            Winograd::All => eligible,
            Winograd::Auto => eligible && cin >= WINOGRAD_MIN_CIN && cout >= WINOGRAD_MIN_COUT,
            Winograd::Off => false,
        }
    }
}

/// Smallest input channels for Winograd under [`Winograd::Auto`].
pub const WINOGRAD_MIN_CIN: usize = 64;
/// Smallest output channels for Winograd under [`Winograd::Auto`].
pub const WINOGRAD_MIN_COUT: usize = 64;

/// Runs one model's plan on the CPU, fast.
pub struct FastEngine {
    plan: Plan,
    isa: Isa,
    /// Packed weights per layer (`None` for pools).
    weights: Vec<Option<Packed>>,
    /// One buffer per plan tensor, `[batch, H, W, C]`.
    tensors: Vec<Vec<f32>>,
    /// The source of padding taps: as long as the widest input.
    zeros: Vec<f32>,
    pool: RowPool,
    /// Per-thread working memory of the convs.
    scratch: conv::Scratches,
}

impl FastEngine {
    /// Packs the model's weights for `plan` and allocates every buffer, on the best instruction
    /// set this CPU has.
    pub fn new(model: &Model, plan: Plan) -> Result<Self> {
        Self::from_model(model, plan, Isa::detect(), Winograd::Auto)
    }

    /// As [`FastEngine::new`] on a given instruction set. Layers are repacked one at a time, so
    /// the peak is the packed weights plus one layer's unpacked copy ([`FastEngine::memory_needed`]).
    pub fn from_model(model: &Model, plan: Plan, isa: Isa, winograd: Winograd) -> Result<Self> {
        check_plan(&plan, isa)?;
        let weights = plan
            .layers
            .iter()
            .map(|l| {
                let w = layer_weights(model, l);
                crate::reference::check_weights_of(l, w.as_ref())?;
                w.as_ref().map(|w| pack_layer(l, w, isa, winograd)).transpose()
            })
            .collect::<Result<Vec<_>>>()?;
        Self::build(plan, weights, isa)
    }

    /// An engine for any plan (e.g. one op alone, for tests), with weights per layer as the
    /// reference takes them, on the best instruction set this CPU has.
    pub fn with_weights(plan: Plan, weights: Vec<Option<ConvWeights>>) -> Result<Self> {
        Self::with_isa(plan, weights, Isa::detect())
    }

    /// As [`FastEngine::with_weights`] on a given instruction set (tests run every one the CPU has).
    pub fn with_isa(plan: Plan, weights: Vec<Option<ConvWeights>>, isa: Isa) -> Result<Self> {
        Self::with_options(plan, weights, isa, Winograd::Auto)
    }

    /// As [`FastEngine::with_isa`] with a Winograd policy (tests run `All` and `Off`).
    pub fn with_options(plan: Plan, weights: Vec<Option<ConvWeights>>, isa: Isa, winograd: Winograd) -> Result<Self> {
        check_plan(&plan, isa)?;
        crate::reference::check_weights(&plan, &weights)?;
        let weights = plan
            .layers
            .iter()
            .zip(&weights)
            .map(|(l, w)| w.as_ref().map(|w| pack_layer(l, w, isa, winograd)).transpose())
            .collect::<Result<Vec<_>>>()?;
        Self::build(plan, weights, isa)
    }

    fn build(plan: Plan, weights: Vec<Option<Packed>>, isa: Isa) -> Result<Self> {
        let tensors = crate::host::tensors(&plan)?;
        let zeros = crate::alloc::zeroed(zeros_len(&plan), "the fast CPU engine's zero row")?;
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let pool = RowPool::new(threads);
        let wino_cin =
            plan.layers.iter().zip(&weights).filter(|(_, w)| w.as_ref().is_some_and(|w| w.winograd)).map(|(l, _)| l.input.channels);
        let scratch = conv::Scratches::new(pool.threads(), winograd_scratch(wino_cin))?;
        Ok(FastEngine { plan, isa, weights, tensors, zeros, pool, scratch })
    }

    /// Host bytes an engine for `plan` allocates on `isa` at its peak: every tensor, the packed
    /// weights (output channels padded to whole blocks), and the largest layer's unpacked weights
    /// while it is being packed. Known before anything is allocated.
    pub fn memory_needed(plan: &Plan, isa: Isa, policy: Winograd) -> u64 {
        let lanes = isa.lanes();
        let weights: u64 = plan
            .layers
            .iter()
            .filter(|l| l.op != Op::MaxPool2x2)
            .map(|l| {
                let (cin, cout) = (l.input.channels, l.output.channels);
                let nb = if cout <= lanes { lanes } else { 2 * lanes };
                let padded = cout.div_ceil(nb) * nb;
                let taps = match l.op {
                    Op::Conv1x1 => 1,
                    _ if policy.applies(l) => 16,
                    _ => 9,
                };
                (padded * (taps * cin + 1)) as u64
            })
            .sum();
        let wino = winograd_scratch(plan.layers.iter().filter(|l| policy.applies(l)).map(|l| l.input.channels));
        let unpacked = plan.layers.iter().map(|l| l.param_count() as u64).max().unwrap_or(0);
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        // A Winograd layer's transform holds a 16-position copy of its weights while packing.
        let unpacked = unpacked * 16 / 9 + unpacked;
        crate::host::activation_bytes(plan)
            + 4 * (weights + unpacked + zeros_len(plan) as u64)
            + (threads * conv::Scratches::bytes_per_thread(wino)) as u64
    }

    /// The instruction set its kernels use.
    pub fn isa(&self) -> Isa {
        self.isa
    }

    /// Threads its loops use.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }
}

impl HostNet for FastEngine {
    fn plan(&self) -> &Plan {
        &self.plan
    }

    fn tensor(&self, t: usize) -> &[f32] {
        &self.tensors[t]
    }

    fn tensor_mut(&mut self, t: usize) -> &mut [f32] {
        &mut self.tensors[t]
    }

    fn memory(&self) -> (u64, u64) {
        let weights = self.weights.iter().flatten().map(Packed::bytes).sum::<usize>();
        let activations = self.tensors.iter().map(Vec::len).sum::<usize>() + self.zeros.len();
        (weights as u64, activations as u64 * 4 + self.scratch.bytes() as u64)
    }

    fn describe(&self) -> String {
        format!("cpu fast ({} kernels, {} threads)", self.isa.name(), self.threads())
    }

    /// Runs one layer alone on what its inputs hold; returns how many values it computed that
    /// were not finite before its ReLU.
    fn run_layer(&mut self, index: usize) -> usize {
        let layer = &self.plan.layers[index];
        let ep = layer.epilogue;
        // Raw pointers from `as_mut_ptr`, which does not assert uniqueness: a layer may read one
        // slice of a tensor and write another slice of the same one.
        let ptr = |tensors: &mut Vec<Vec<f32>>, s: Slice| Strided {
            base: tensors[s.tensor].as_mut_ptr(),
            stride: self.plan.tensors[s.tensor].channels,
            offset: s.offset,
        };
        let src = ptr(&mut self.tensors, layer.input);
        let io = Io {
            src: Strided { base: src.base as *const f32, stride: src.stride, offset: src.offset },
            in_size: layer.in_size,
            dst: ptr(&mut self.tensors, layer.output),
            out_size: layer.out_size,
            valid: layer.valid_out(),
            relu: ep.relu,
            add: ep.add.map(|a| {
                let s = ptr(&mut self.tensors, a);
                Strided { base: s.base as *const f32, stride: s.stride, offset: s.offset }
            }),
            sum: ep.sum_into.map(|s| (ptr(&mut self.tensors, s.dst), s.first)),
            batch: self.plan.config.batch,
            zeros: self.zeros.as_ptr(),
        };
        match (layer.op, &self.weights[index]) {
            (Op::MaxPool2x2, _) => {
                pool::max_pool_2x2(&self.pool, &io, layer.output.channels);
                0
            }
            (op, Some(w)) => conv::run(&self.pool, &self.scratch, op, w, &io),
            (_, None) => unreachable!("check_weights made sure every conv layer has weights"),
        }
    }

    /// The routine each layer runs, e.g. `fast-avx512 conv 12x32`.
    fn kernels(&self) -> Vec<String> {
        self.weights
            .iter()
            .map(|w| match w {
                None => "fast maxpool".to_string(),
                Some(p) if p.winograd => format!("fast-{} winograd {}x{}", self.isa.name(), p.kernels.mr[0], p.nb),
                Some(p) => format!("fast-{} {}x{}", self.isa.name(), p.kernels.mr[0], p.nb),
            })
            .collect()
    }
}

/// Checks what the kernels rely on, for any plan (hand-made ones too): the instruction set runs
/// here; every slice lies inside its tensor; each layer's sizes are its tensors' and follow from
/// its op; and no layer writes a slice that it, or another thread of it, reads (its input, skip or
/// running sum). [`Plan::new`]'s plans pass; a plan that does not is an error, not a wild write.
fn check_plan(plan: &Plan, isa: Isa) -> Result<()> {
    if !isa.supported() {
        return Err(Error::InvalidArgument(format!("this CPU cannot run the {} kernels", isa.name())));
    }
    let bad = |layer: &str, what: String| Err(Error::InvalidArgument(format!("plan layer '{layer}': {what}")));
    let tensor = |s: Slice| plan.tensors.get(s.tensor).filter(|t| s.channels > 0 && s.offset + s.channels <= t.channels);
    let overlap = |a: Slice, b: Slice| a.tensor == b.tensor && a.offset < b.offset + b.channels && b.offset < a.offset + a.channels;
    if plan.config.batch == 0 || plan.tensors.get(plan.input).is_none() || plan.tensors.get(plan.output).is_none() {
        return Err(Error::InvalidArgument("plan: batch 0, or no input or output tensor".into()));
    }
    for l in &plan.layers {
        let (Some(input), Some(output)) = (tensor(l.input), tensor(l.output)) else {
            return bad(&l.name, "a slice lies outside its tensor".into());
        };
        if (input.height, input.width) != l.in_size || (output.height, output.width) != l.out_size {
            return bad(&l.name, format!("sizes {:?} -> {:?} are not its tensors'", l.in_size, l.out_size));
        }
        let (h, w) = l.in_size;
        let expected = match l.op {
            Op::Conv3x3 { stride, dilation } if (1..=2).contains(&stride) && (1..=64).contains(&dilation) => {
                ((h - 1) / stride + 1, (w - 1) / stride + 1)
            }
            Op::Conv3x3 { .. } => return bad(&l.name, "stride must be 1 or 2 and dilation 1..=64".into()),
            Op::ConvTranspose3x3 { padding: 0 | 1 } => (2 * h, 2 * w),
            Op::ConvTranspose3x3 { .. } => return bad(&l.name, "transposed-conv padding must be 0 or 1".into()),
            Op::MaxPool2x2 if l.input.channels == l.output.channels => (h / 2, w / 2),
            Op::MaxPool2x2 => return bad(&l.name, "a pool keeps its channels".into()),
            Op::Conv1x1 => (h, w),
        };
        if l.out_size != expected || h == 0 || w == 0 {
            return bad(&l.name, format!("output {:?} for input {:?}; the op gives {expected:?}", l.out_size, l.in_size));
        }
        let extra = l.epilogue.add.into_iter().chain(l.epilogue.sum_into.map(|s| s.dst));
        for s in extra {
            let fits = tensor(s).is_some_and(|t| (t.height, t.width) == l.out_size) && s.channels == l.output.channels;
            if !fits {
                return bad(&l.name, "a skip or sum slice does not match its output".into());
            }
        }
        let mut read = vec![l.input];
        read.extend(l.epilogue.add);
        let written = [Some(l.output), l.epilogue.sum_into.map(|s| s.dst)];
        for wr in written.into_iter().flatten() {
            if read.iter().any(|&r| overlap(r, wr)) {
                return bad(&l.name, "it writes a slice that it reads".into());
            }
        }
        if matches!(l.epilogue.sum_into, Some(s) if overlap(s.dst, l.output)) {
            return bad(&l.name, "its running sum overlaps its output".into());
        }
    }
    Ok(())
}

/// Packs one layer's weights: direct, or Winograd where the policy says so.
fn pack_layer(layer: &crate::net::Layer, w: &ConvWeights, isa: Isa, policy: Winograd) -> Result<Packed> {
    if policy.applies(layer) {
        winograd::pack(w, isa)
    } else {
        Packed::new(w, isa)
    }
}

/// Per-thread Winograd scratch for layers of these input channels: the largest of each buffer.
fn winograd_scratch(cins: impl Iterator<Item = usize>) -> (usize, usize, usize) {
    cins.map(winograd::scratch_len).fold((0, 0, 0), |a, b| (a.0.max(b.0), a.1.max(b.1), a.2.max(b.2)))
}

/// The zero row's length: the most channels any layer reads.
fn zeros_len(plan: &Plan) -> usize {
    plan.layers.iter().map(|l| l.input.channels).max().unwrap_or(0)
}
