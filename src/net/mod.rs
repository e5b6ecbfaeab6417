//! The two SafeUAV nets as data (`docs/NETS.md` is the contract).
//!
//! A [`Plan`] is the ordered list of layers for one (arch, Cin, Cout, H, W, batch): what each layer
//! reads and writes, its weights' state_dict names and shapes, and its work. It is the one source of
//! truth for both backends, for model-file validation and for the benchmark table. There is no general
//! graph IR: two fixed nets, written out in `large.rs` and `small.rs`.
//!
//! Activations are NHWC tensors. A layer reads and writes a channel *slice* of a tensor, so a concat
//! is a tensor that several producers write into side by side and costs no pass of its own.

mod large;
mod small;

use crate::error::ConfigError;
use std::fmt;
use std::str::FromStr;

/// Which of the two published nets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Arch {
    /// SafeUAV-Net-Large ("unet_big_concatenate", 64 base filters, 24M parameters).
    Large,
    /// SafeUAV-Net-Small ("unet_tiny_sum", 16 base filters, 1M parameters).
    Small,
}

impl Arch {
    /// The name used in model files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Arch::Large => "large",
            Arch::Small => "small",
        }
    }
}

impl fmt::Display for Arch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Arch {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        match s {
            "large" => Ok(Arch::Large),
            "small" => Ok(Arch::Small),
            _ => Err(ConfigError::UnknownName { what: "arch", expected: "large, small", found: s.into() }),
        }
    }
}

/// Supported input channels: RGB plus up to five extra maps.
pub const IN_CHANNELS: std::ops::RangeInclusive<usize> = 1..=8;
/// Supported output channels (1 = depth, 3 = HVO; others allowed for custom heads).
pub const OUT_CHANNELS: std::ops::RangeInclusive<usize> = 1..=64;
/// Largest accepted height or width.
pub const MAX_SIDE: usize = 4096;
/// Largest accepted batch.
pub const MAX_BATCH: usize = 64;
/// Largest accepted batch x height x width: beyond this, Large's activations alone pass 8 GiB.
pub const MAX_PIXELS: usize = 1 << 24;

/// What a plan is built for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct NetConfig {
    /// Which net.
    pub arch: Arch,
    /// Input channels (3 = RGB).
    pub in_channels: usize,
    /// Output channels (1 = depth, 3 = HVO).
    pub out_channels: usize,
    /// Frame height, a multiple of 8.
    pub height: usize,
    /// Frame width, a multiple of 8.
    pub width: usize,
    /// Frames per run.
    pub batch: usize,
}

impl NetConfig {
    /// The training resolution of the paper: 240x320, batch 1.
    pub fn new(arch: Arch, in_channels: usize, out_channels: usize) -> Self {
        NetConfig { arch, in_channels, out_channels, height: 240, width: 320, batch: 1 }
    }

    /// The same net at another size and batch.
    pub fn with_size(self, height: usize, width: usize, batch: usize) -> Self {
        NetConfig { height, width, batch, ..self }
    }

    /// Checks every field against what the nets support.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let range = |what, r: &std::ops::RangeInclusive<usize>, found: usize| {
            if r.contains(&found) {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange { what, min: *r.start(), max: *r.end(), found })
            }
        };
        range("in_channels", &IN_CHANNELS, self.in_channels)?;
        range("out_channels", &OUT_CHANNELS, self.out_channels)?;
        range("batch", &(1..=MAX_BATCH), self.batch)?;
        for (dim, found) in [("height", self.height), ("width", self.width)] {
            if found == 0 || found % 8 != 0 {
                return Err(ConfigError::SizeNotMultipleOf8 { dim, found });
            }
            if found > MAX_SIDE {
                return Err(ConfigError::TooLarge { what: dim, max: MAX_SIDE, found });
            }
        }
        let pixels = self.batch * self.height * self.width;
        if pixels > MAX_PIXELS {
            return Err(ConfigError::TooLarge { what: "batch x height x width", max: MAX_PIXELS, found: pixels });
        }
        Ok(())
    }
}

/// Parses `HxW` (e.g. `240x320`).
pub fn parse_size(s: &str) -> Result<(usize, usize), ConfigError> {
    let bad = || ConfigError::BadSize(s.to_string());
    let (h, w) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok((h.trim().parse().map_err(|_| bad())?, w.trim().parse().map_err(|_| bad())?))
}

/// Index of a tensor in [`Plan::tensors`].
pub type TensorId = usize;

/// An NHWC activation tensor of the plan (its batch is the plan's).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TensorSpec {
    /// What it holds, e.g. `cat3 = [d3, u3]`.
    pub name: String,
    /// Channels (the pixel stride in elements).
    pub channels: usize,
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
}

impl TensorSpec {
    /// Elements per image.
    pub fn image_len(&self) -> usize {
        self.channels * self.height * self.width
    }
}

/// A channel range `offset..offset+channels` of a tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slice {
    /// The tensor.
    pub tensor: TensorId,
    /// First channel.
    pub offset: usize,
    /// Number of channels.
    pub channels: usize,
}

/// The op of one layer. Every conv is 3x3 with padding = dilation unless it is the 1x1 head.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    /// 3x3 conv, padding = dilation.
    Conv3x3 {
        /// 1 or 2.
        stride: usize,
        /// 1..=32.
        dilation: usize,
    },
    /// 3x3 transposed conv, stride 2. Its PyTorch output is `2h + 1 - 2*padding` rows; the plan's output
    /// is always `2h`: Large (padding 0) crops the last row and column, Small (padding 1) pads one zero
    /// row and column (see [`Layer::valid_out`]).
    ConvTranspose3x3 {
        /// 0 (Large) or 1 (Small).
        padding: usize,
    },
    /// 2x2 max pool, stride 2.
    MaxPool2x2,
    /// 1x1 conv (the head).
    Conv1x1,
}

impl Op {
    /// Short name for tables: `conv3x3`, `conv3x3/s2`, `conv3x3/d4`, `convT3x3/p0`, `maxpool2x2`, `conv1x1`.
    pub fn label(&self) -> String {
        match *self {
            Op::Conv3x3 { stride: 1, dilation: 1 } => "conv3x3".into(),
            Op::Conv3x3 { stride, dilation: 1 } => format!("conv3x3/s{stride}"),
            Op::Conv3x3 { stride: 1, dilation } => format!("conv3x3/d{dilation}"),
            Op::Conv3x3 { stride, dilation } => format!("conv3x3/s{stride}d{dilation}"),
            Op::ConvTranspose3x3 { padding } => format!("convT3x3/s2p{padding}"),
            Op::MaxPool2x2 => "maxpool2x2".into(),
            Op::Conv1x1 => "conv1x1".into(),
        }
    }
}

/// What a layer's store does after the op: ReLU, then the net's skip add, then an optional running sum.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Epilogue {
    /// ReLU on op + bias (inside [`Layer::valid_out`]; outside it the value is 0).
    pub relu: bool,
    /// Added after the ReLU (Small's skips: `relu(convT) + y`).
    pub add: Option<Slice>,
    /// The stored value is also summed into this slice (Small's six-way sum of the dilated convs).
    pub sum_into: Option<SumInto>,
}

/// A running sum that a layer's store feeds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SumInto {
    /// The slice holding the sum.
    pub dst: Slice,
    /// The first term initialises the sum instead of adding to it.
    pub first: bool,
}

/// A parameter tensor: state_dict name and PyTorch shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParamSpec {
    /// e.g. `downBlock1.conv1.weight`.
    pub name: String,
    /// PyTorch layout: Conv2d `[Cout, Cin, kh, kw]`, ConvTranspose2d `[Cin, Cout, kh, kw]`, bias `[Cout]`.
    pub shape: Vec<usize>,
}

impl ParamSpec {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    /// True for an empty tensor (never in these nets).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One layer of a plan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layer {
    /// The state_dict prefix (e.g. `downBlock1.conv1`), or `poolN` for pools.
    pub name: String,
    /// The op.
    pub op: Op,
    /// What it reads.
    pub input: Slice,
    /// What it writes.
    pub output: Slice,
    /// What the store does.
    pub epilogue: Epilogue,
    /// `(weight, bias)` for convs; `None` for pools.
    pub params: Option<(ParamSpec, ParamSpec)>,
    /// Input (height, width).
    pub in_size: (usize, usize),
    /// Output (height, width).
    pub out_size: (usize, usize),
}

impl Layer {
    /// The output region the op really computes; the rest of the output is zero before the skip add.
    /// Only Small's transposed convs (PyTorch output `2h-1`) have a smaller region than their output.
    pub fn valid_out(&self) -> (usize, usize) {
        match self.op {
            Op::ConvTranspose3x3 { padding } => {
                let full = |n: usize| (2 * n + 1 - 2 * padding).min(2 * n);
                (full(self.in_size.0), full(self.in_size.1))
            }
            _ => self.out_size,
        }
    }

    /// Parameter count (weights + bias).
    pub fn param_count(&self) -> usize {
        self.params.as_ref().map_or(0, |(w, b)| w.len() + b.len())
    }

    /// Multiply-accumulates per image. Convs: output pixels x Cin x Cout x taps (taps that fall in
    /// the padding included). Transposed convs: input pixels x Cin x Cout x 9, i.e. every input pixel
    /// scatters all nine taps, the cropped ones included (this is the count behind the paper's 63.84 /
    /// 2.11 GMAC). Pools: 0.
    pub fn macs(&self) -> u64 {
        let (cin, cout) = (self.input.channels as u64, self.output.channels as u64);
        let out_px = (self.out_size.0 * self.out_size.1) as u64;
        let in_px = (self.in_size.0 * self.in_size.1) as u64;
        match self.op {
            Op::Conv3x3 { .. } => out_px * cin * cout * 9,
            Op::ConvTranspose3x3 { .. } => in_px * cin * cout * 9,
            Op::Conv1x1 => out_px * cin * cout,
            Op::MaxPool2x2 => 0,
        }
    }
}

/// The ordered layers of one net for one configuration.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Plan {
    /// What it was built for.
    pub config: NetConfig,
    /// Every activation tensor, the input first.
    pub tensors: Vec<TensorSpec>,
    /// Layers in execution order (also PyTorch's parameter registration order).
    pub layers: Vec<Layer>,
    /// The input tensor (`[batch, H, W, Cin]`).
    pub input: TensorId,
    /// The output tensor (`[batch, H, W, Cout]`).
    pub output: TensorId,
}

impl Plan {
    /// Builds the plan, or says which field is out of range.
    pub fn new(config: NetConfig) -> Result<Plan, ConfigError> {
        config.validate()?;
        let mut b = Builder::new(config);
        match config.arch {
            Arch::Large => large::build(&mut b),
            Arch::Small => small::build(&mut b),
        }
        Ok(b.finish())
    }

    /// All parameters in PyTorch registration order (weight, then bias, layer by layer).
    pub fn params(&self) -> impl Iterator<Item = &ParamSpec> {
        self.layers.iter().filter_map(|l| l.params.as_ref()).flat_map(|(w, b)| [w, b])
    }

    /// Total parameter count.
    pub fn param_count(&self) -> usize {
        self.layers.iter().map(Layer::param_count).sum()
    }

    /// Total multiply-accumulates for the whole batch.
    pub fn macs(&self) -> u64 {
        self.layers.iter().map(Layer::macs).sum::<u64>() * self.config.batch as u64
    }

    /// Elements of the input, `batch * H * W * Cin`.
    pub fn input_len(&self) -> usize {
        self.tensors[self.input].image_len() * self.config.batch
    }

    /// Elements of the output, `batch * H * W * Cout`.
    pub fn output_len(&self) -> usize {
        self.tensors[self.output].image_len() * self.config.batch
    }

    /// `large 3->1 at 240x320, batch 1`, for messages.
    pub fn describe(&self) -> String {
        let c = self.config;
        format!("{} {}->{} at {}x{}, batch {}", c.arch, c.in_channels, c.out_channels, c.height, c.width, c.batch)
    }

    /// Shape string `[c, h, w]` of a slice, for tables.
    pub fn slice_shape(&self, s: &Slice) -> [usize; 3] {
        let t = &self.tensors[s.tensor];
        [s.channels, t.height, t.width]
    }
}

/// Writes a plan layer by layer; `large.rs` and `small.rs` use it to spell out the nets.
pub(crate) struct Builder {
    config: NetConfig,
    tensors: Vec<TensorSpec>,
    layers: Vec<Layer>,
    output: Option<TensorId>,
}

impl Builder {
    fn new(config: NetConfig) -> Self {
        let mut b = Builder { config, tensors: Vec::new(), layers: Vec::new(), output: None };
        b.tensor("input", config.in_channels, 1);
        b
    }

    fn finish(self) -> Plan {
        Plan {
            config: self.config,
            tensors: self.tensors,
            layers: self.layers,
            input: 0,
            output: self.output.expect("net builder did not mark its output"),
        }
    }

    /// The whole input tensor.
    pub(crate) fn input(&self) -> Slice {
        self.whole(0)
    }

    /// A new tensor at `1/scale` of the frame size, returned whole.
    pub(crate) fn tensor(&mut self, name: &str, channels: usize, scale: usize) -> Slice {
        self.tensors.push(TensorSpec { name: name.into(), channels, height: self.config.height / scale, width: self.config.width / scale });
        self.whole(self.tensors.len() - 1)
    }

    pub(crate) fn whole(&self, id: TensorId) -> Slice {
        Slice { tensor: id, offset: 0, channels: self.tensors[id].channels }
    }

    fn size(&self, s: Slice) -> (usize, usize) {
        let t = &self.tensors[s.tensor];
        (t.height, t.width)
    }

    fn push(&mut self, name: &str, op: Op, input: Slice, output: Slice, epilogue: Epilogue) {
        let (cin, cout) = (input.channels, output.channels);
        let params = match op {
            Op::MaxPool2x2 => None,
            Op::Conv3x3 { .. } => Some(vec![cout, cin, 3, 3]),
            Op::ConvTranspose3x3 { .. } => Some(vec![cin, cout, 3, 3]),
            Op::Conv1x1 => Some(vec![cout, cin, 1, 1]),
        }
        .map(|shape| (ParamSpec { name: format!("{name}.weight"), shape }, ParamSpec { name: format!("{name}.bias"), shape: vec![cout] }));
        let (in_size, out_size) = (self.size(input), self.size(output));
        self.layers.push(Layer { name: name.into(), op, input, output, epilogue, params, in_size, out_size });
    }

    /// 3x3 conv + ReLU, padding = dilation.
    pub(crate) fn conv(&mut self, name: &str, input: Slice, output: Slice, stride: usize, dilation: usize) {
        let ep = Epilogue { relu: true, ..Default::default() };
        self.push(name, Op::Conv3x3 { stride, dilation }, input, output, ep);
    }

    /// 3x3 conv + ReLU whose result is also summed into `sum`.
    pub(crate) fn conv_summed(&mut self, name: &str, input: Slice, output: Slice, dilation: usize, sum: SumInto) {
        let ep = Epilogue { relu: true, add: None, sum_into: Some(sum) };
        self.push(name, Op::Conv3x3 { stride: 1, dilation }, input, output, ep);
    }

    /// 3x3 stride-2 transposed conv + ReLU, then `add` (if any).
    pub(crate) fn conv_t(&mut self, name: &str, input: Slice, output: Slice, padding: usize, add: Option<Slice>) {
        let ep = Epilogue { relu: true, add, sum_into: None };
        self.push(name, Op::ConvTranspose3x3 { padding }, input, output, ep);
    }

    pub(crate) fn pool(&mut self, name: &str, input: Slice, output: Slice) {
        self.push(name, Op::MaxPool2x2, input, output, Epilogue::default());
    }

    /// The 1x1 head (no ReLU) into a new output tensor.
    pub(crate) fn head(&mut self, name: &str, input: Slice) {
        let out = self.tensor("output", self.config.out_channels, 1);
        self.push(name, Op::Conv1x1, input, out, Epilogue::default());
        self.output = Some(out.tensor);
    }
}

impl Slice {
    /// Channels `offset..offset+channels` of this slice.
    pub fn sub(self, offset: usize, channels: usize) -> Slice {
        debug_assert!(offset + channels <= self.channels);
        Slice { tensor: self.tensor, offset: self.offset + offset, channels }
    }
}

#[cfg(test)]
mod tests;
