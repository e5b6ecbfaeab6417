//! Which conv kernel each layer runs: the register-tiled family (`kernels/conv.wgsl`, what
//! software adapters favour) or the workgroup-tiled implicit GEMM (`kernels/conv_tiled.wgsl`, what
//! real GPUs favour), with its shape. Chosen per layer: explicitly, from the tuning cache, by timing
//! (`tune.rs`), or by the adapter kind's default.

use crate::error::{Error, Result};
use crate::net::{Layer, Op};
use std::fmt;
use std::str::FromStr;

/// Shape of the workgroup-tiled kernel: 64 invocations, `wm` along pixels and `64 / wm` along
/// output-channel groups, each owning `tm` pixels x `tn` vec4 channel groups; `bk` input channels
/// staged in workgroup memory per step, in one buffer or (`double`) two.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Block {
    /// Invocations along pixels (a power of two, 1..=64).
    pub wm: u32,
    /// Pixels per invocation (1..=8).
    pub tm: u32,
    /// vec4 output-channel groups per invocation (1..=4).
    pub tn: u32,
    /// Input channels per staged step (4, 8, 16, 32 or 64).
    pub bk: u32,
    /// Two halves of workgroup memory: the next step's loads overlap this step's FMAs.
    pub double: bool,
}

/// Workgroup memory the tiled kernel may use: WebGPU's default limit, which every adapter offers.
const WORKGROUP_BYTES: u32 = 16 * 1024;

impl Block {
    /// 64 pixels x 32 channels, 16 channels per step: the default for layers of 32+ channels.
    pub const WIDE: Block = Block { wm: 16, tm: 4, tn: 2, bk: 16, double: false };
    /// 64 pixels x 16 channels: the default for 16-channel layers (Small's full-resolution ones).
    pub const NARROW: Block = Block { wm: 16, tm: 4, tn: 1, bk: 16, double: false };

    /// Invocations along channel groups.
    pub fn wn(&self) -> u32 {
        64 / self.wm
    }
    /// Output pixels per workgroup.
    pub fn pixels(&self) -> u32 {
        self.wm * self.tm
    }
    /// Output channels per workgroup.
    pub fn channels(&self) -> u32 {
        4 * self.wn() * self.tn
    }
    /// Elements of the A tile (padded rows) and vec4s of the B tile, both halves if double.
    pub fn tile_lens(&self) -> (u32, u32) {
        let halves = if self.double { 2 } else { 1 };
        (halves * self.bk * (self.pixels() + 1), halves * self.bk * self.wn() * self.tn)
    }
    /// The same block with two buffers.
    pub const fn doubled(self) -> Block {
        Block { double: true, ..self }
    }
    /// Bytes of workgroup memory.
    pub fn workgroup_bytes(&self) -> u32 {
        let (a, b) = self.tile_lens();
        4 * a + 16 * b
    }

    /// Refuses shapes the kernel is not generated for; says which rule a shape breaks.
    pub fn check(&self) -> Result<()> {
        let bad = |why: &str| Err(Error::InvalidArgument(format!("conv block {self}: {why}")));
        if !self.wm.is_power_of_two() || self.wm > 64 {
            return bad("expected wm (invocations along pixels) a power of two in 1..=64");
        }
        if !(1..=8).contains(&self.tm) || !(1..=4).contains(&self.tn) {
            return bad("expected tm in 1..=8 pixels and tn in 1..=4 vec4 groups per invocation");
        }
        if ![4, 8, 16, 32, 64].contains(&self.bk) {
            return bad("expected bk (input channels per step) in 4, 8, 16, 32, 64");
        }
        // Every invocation stages whole rows: 64 must divide both tiles.
        if !(self.bk * self.pixels()).is_multiple_of(64) || !(self.bk * self.wn() * self.tn).is_multiple_of(64) {
            return bad("expected bk x pixels and bk x channel groups to be multiples of 64 (one value per invocation per pass)");
        }
        if self.workgroup_bytes() > WORKGROUP_BYTES {
            return bad(&format!(
                "needs {} bytes of workgroup memory, more than the {WORKGROUP_BYTES} every adapter offers",
                self.workgroup_bytes()
            ));
        }
        Ok(())
    }
}

impl fmt::Display for Block {
    /// `tiled-m64n32-t4x8-k16`: pixels x channels per workgroup, per invocation, channels per step;
    /// `-db` when double-buffered.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "tiled-m{}n{}-t{}x{}-k{}", self.pixels(), self.channels(), self.tm, 4 * self.tn, self.bk)?;
        f.write_str(if self.double { "-db" } else { "" })
    }
}

/// Shape of the cooperative-matrix kernel (`kernels/conv_matrix.wgsl`, f16 inputs with f32
/// accumulation on the matrix units): a workgroup of one subgroup of `subgroup` invocations owns
/// `tm` x `tn` accumulators of `frag` x `frag`, and steps the GEMM's K by `frag` channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Matrix {
    /// Fragment blocks of pixels per workgroup.
    pub tm: u32,
    /// Fragment blocks of output channels per workgroup.
    pub tn: u32,
    /// Invocations: the adapter's (fixed) subgroup size, a power of two in 4..=128.
    pub subgroup: u32,
    /// The side of the square fragments, M = N = K: 16 (NVIDIA and AMD Vulkan drivers) or 8
    /// (Metal's simdgroup matrices, lavapipe), the two wgpu 30 maps.
    pub frag: u32,
}

/// What an adapter's matrix units offer the kernel: one fixed subgroup size and the fragment side
/// of its f16 x f16 + f32 square matrices (16 where it has both).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct MatrixUnit {
    /// Invocations of its (only) subgroup size.
    pub subgroup: u32,
    /// Fragment side, 8 or 16.
    pub frag: u32,
}

impl Matrix {
    /// Output pixels per workgroup.
    pub fn pixels(&self) -> u32 {
        self.frag * self.tm
    }
    /// Output channels per workgroup.
    pub fn channels(&self) -> u32 {
        self.frag * self.tn
    }
    /// Elements of the A (f16), B (f16) and C (f32) tiles.
    pub fn tile_lens(&self) -> (u32, u32, u32) {
        (self.frag * self.pixels(), self.frag * self.channels(), self.pixels() * self.channels())
    }
    /// Bytes of workgroup memory.
    pub fn workgroup_bytes(&self) -> u32 {
        let (a, b, c) = self.tile_lens();
        2 * a + 2 * b + 4 * c
    }
    /// The units it runs on: its subgroup size and fragment side.
    pub fn unit(&self) -> MatrixUnit {
        MatrixUnit { subgroup: self.subgroup, frag: self.frag }
    }
    /// The shape of `pixels` x `channels` per workgroup on `unit`, if whole fragments make it.
    pub fn on(unit: MatrixUnit, (pixels, channels): (u32, u32)) -> Option<Matrix> {
        let f = unit.frag;
        (f > 0 && pixels.is_multiple_of(f) && channels.is_multiple_of(f)).then(|| Matrix {
            tm: pixels / f,
            tn: channels / f,
            subgroup: unit.subgroup,
            frag: f,
        })
    }
    /// Refuses shapes the kernel is not generated for; says which rule a shape breaks.
    pub fn check(&self) -> Result<()> {
        let bad = |why: &str| Err(Error::InvalidArgument(format!("conv matrix {self}: {why}")));
        if self.frag != 8 && self.frag != 16 {
            return bad("expected fragments of 8 or 16 (k8 or k16)");
        }
        if !(1..=8).contains(&self.tm) || !(1..=8).contains(&self.tn) || self.tm * self.tn > 16 {
            return bad("expected 1..=8 fragment blocks of pixels and of channels, at most 16 accumulators");
        }
        if !self.subgroup.is_power_of_two() || !(4..=128).contains(&self.subgroup) {
            return bad("expected a subgroup of a power of two in 4..=128 invocations");
        }
        if self.workgroup_bytes() > WORKGROUP_BYTES {
            return bad(&format!("needs {} bytes of workgroup memory, more than {WORKGROUP_BYTES}", self.workgroup_bytes()));
        }
        Ok(())
    }
}

impl fmt::Display for Matrix {
    /// `matrix-m32n32-k16-s32`: pixels x channels per workgroup, fragment side (the GEMM's K
    /// step), subgroup size.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // In u64: check() names a shape by this before it has refused fields whose product overflows.
        let (frag, tm, tn) = (u64::from(self.frag), u64::from(self.tm), u64::from(self.tn));
        write!(f, "matrix-m{}n{}-k{}-s{}", frag * tm, frag * tn, self.frag, self.subgroup)
    }
}

/// The cooperative-matrix shapes the tuner times, pixels x channels per workgroup (in fragments of
/// the adapter's side).
pub const MATRICES: [(u32, u32); 3] = [(32, 32), (64, 32), (32, 16)];

/// The matrix kernels the tuner times on `unit`: each shape of [`MATRICES`] that whole fragments
/// make and [`Matrix::check`] accepts (64x32 is 32 accumulators of 8x8: refused).
pub fn matrix_shapes(unit: MatrixUnit) -> impl Iterator<Item = Matrix> {
    MATRICES.iter().filter_map(move |&shape| Matrix::on(unit, shape)).filter(|m| m.check().is_ok())
}

/// The conv kernel of one layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ConvKernel {
    /// Register tiles per invocation, NHWC read straight from storage (`kernels/conv.wgsl`).
    Register(Tiles),
    /// Workgroup tiles staged in workgroup memory (`kernels/conv_tiled.wgsl`).
    Tiled(Block),
    /// Cooperative matrices, f16 only (`kernels/conv_matrix.wgsl`): a tuning candidate where the
    /// adapter offers square f16 x f16 + f32 matrices and a fixed subgroup size ([`MatrixUnit`]).
    Matrix(Matrix),
}

impl ConvKernel {
    /// Output channels the layer's packed weights are padded to a multiple of.
    pub fn channel_block(&self, layer: &Layer) -> usize {
        match self {
            ConvKernel::Register(t) => 4 * register_cov(layer, *t) as usize,
            ConvKernel::Tiled(b) => b.channels() as usize,
            ConvKernel::Matrix(m) => m.channels() as usize,
        }
    }

    /// Refuses shapes the kernels are not generated for.
    pub fn check(&self) -> Result<()> {
        match self {
            ConvKernel::Register(t) => t.check(),
            ConvKernel::Tiled(b) => b.check(),
            ConvKernel::Matrix(m) => m.check(),
        }
    }
}

/// vec4 groups of output channels per invocation of the register kernel for this layer:
/// `narrow_cov` when one such block covers a 9..=16-channel output (one co block, so the per-tile
/// prologue is paid once), else `cov`.
pub fn register_cov(layer: &Layer, tiles: Tiles) -> u32 {
    let c = layer.output.channels as u32;
    if c > 4 * tiles.cov && c <= 4 * tiles.narrow_cov {
        tiles.narrow_cov
    } else {
        tiles.cov
    }
}

impl fmt::Display for ConvKernel {
    /// `register-px8co8-w16n16` (pixels, channels, window pixels, channels of 9..=16-channel
    /// layers) or the block's name: what the tuning cache stores.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConvKernel::Register(t) => write!(f, "register-px{}co{}-w{}n{}", t.px, 4 * t.cov, t.window_px, 4 * t.narrow_cov),
            ConvKernel::Tiled(b) => b.fmt(f),
            ConvKernel::Matrix(m) => m.fmt(f),
        }
    }
}

impl FromStr for ConvKernel {
    type Err = Error;
    /// Parses what [`fmt::Display`] writes (and checks it).
    fn from_str(s: &str) -> Result<Self> {
        let bad = || {
            Error::InvalidArgument(format!(
                "conv kernel: expected register-pxPcoC-wWnN, tiled-mMnN-tAxB-kK or matrix-mMnN-kK-sS, found '{s}'"
            ))
        };
        let nums = |rest: &str, keys: &[&str]| -> Option<Vec<u32>> {
            let mut out = Vec::new();
            let mut rest = rest;
            for k in keys {
                rest = rest.strip_prefix(k)?;
                let end = rest.find(|c: char| !c.is_ascii_digit()).unwrap_or(rest.len());
                out.push(rest[..end].parse().ok()?);
                rest = &rest[end..];
            }
            rest.is_empty().then_some(out)
        };
        let kernel = if let Some(rest) = s.strip_prefix("register-") {
            let v = nums(rest, &["px", "co", "-w", "n"]).ok_or_else(bad)?;
            if v[1] % 4 != 0 || v[3] % 4 != 0 {
                return Err(bad());
            }
            ConvKernel::Register(Tiles { px: v[0], cov: v[1] / 4, window_px: v[2], narrow_cov: v[3] / 4 })
        } else if let Some(rest) = s.strip_prefix("tiled-") {
            let (rest, double) = rest.strip_suffix("-db").map_or((rest, false), |r| (r, true));
            let v = nums(rest, &["m", "n", "-t", "x", "-k"]).ok_or_else(bad)?;
            let (tm, tn4) = (v[2], v[3]);
            if tm == 0 || tn4 % 4 != 0 || tn4 == 0 || v[0] % tm != 0 {
                return Err(bad());
            }
            let b = Block { wm: v[0] / tm, tm, tn: tn4 / 4, bk: v[4], double };
            // The name must say what the block is (m and n follow from the rest).
            if b.wm == 0 || 64 % b.wm != 0 || b.channels() != v[1] {
                return Err(bad());
            }
            ConvKernel::Tiled(b)
        } else if let Some(rest) = s.strip_prefix("matrix-") {
            let v = nums(rest, &["m", "n", "-k", "-s"]).ok_or_else(bad)?;
            let unit = MatrixUnit { subgroup: v[3], frag: v[2] };
            ConvKernel::Matrix(Matrix::on(unit, (v[0], v[1])).ok_or_else(bad)?)
        } else {
            return Err(bad());
        };
        kernel.check()?;
        Ok(kernel)
    }
}

/// How an engine picks its conv kernels.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct KernelConfig {
    /// Register tiles for every conv layer.
    pub tiles: Option<Tiles>,
    /// The workgroup-tiled kernel with this block for every conv layer.
    pub block: Option<Block>,
    /// The cooperative-matrix kernel with this shape for every conv layer (f16 only).
    pub matrix: Option<Matrix>,
    /// Tuning-cache use for layers neither of the above fixes.
    pub tuning: super::Tuning,
}

/// The tiled shapes the tuner times, each in one buffer and double-buffered (each checked by the
/// tests, and validated with naga): whether the overlap pays depends on the GPU's latency hiding
/// and occupancy, so the tuner measures it.
pub const BLOCKS: [Block; 10] = [
    Block::WIDE,
    Block::NARROW,
    Block { wm: 8, tm: 4, tn: 2, bk: 16, double: false },
    Block { wm: 8, tm: 8, tn: 2, bk: 8, double: false },
    Block { wm: 32, tm: 2, tn: 2, bk: 16, double: false },
    Block::WIDE.doubled(),
    Block::NARROW.doubled(),
    Block { wm: 8, tm: 4, tn: 2, bk: 16, double: true },
    Block { wm: 8, tm: 8, tn: 2, bk: 8, double: true },
    Block { wm: 32, tm: 2, tn: 2, bk: 16, double: true },
];

/// Every kernel the tuner considers for `layer` on an adapter whose register default is `tiles`;
/// `matrix`: the adapter's matrix units where the cooperative-matrix kernel can run (f16 on an
/// adapter with square f16 x f16 + f32 matrices and a fixed subgroup size), else `None`.
pub fn candidates(layer: &Layer, tiles: Tiles, matrix: Option<MatrixUnit>) -> Vec<ConvKernel> {
    let mut list = vec![ConvKernel::Register(tiles)];
    for t in [Tiles::SOFTWARE, Tiles::HARDWARE] {
        if t != tiles {
            list.push(ConvKernel::Register(t));
        }
    }
    // Blocks far wider than the layer's channels waste most of their work.
    let channels = layer.output.channels as u32;
    list.extend(BLOCKS.iter().filter(|b| b.channels() <= channels.next_power_of_two().max(16)).map(|b| ConvKernel::Tiled(*b)));
    if let Some(unit) = matrix {
        list.extend(matrix_shapes(unit).filter(|m| m.channels() <= channels.next_power_of_two().max(16)).map(ConvKernel::Matrix));
    }
    list
}

/// The kernel a layer runs when nothing chose one: on a software adapter the register tiles
/// (lavapipe runs a workgroup on one CPU thread, and workgroup memory only adds copies there,
/// docs/DESIGN.md §8); on others the workgroup-tiled GEMM for layers of 16+ channels (the head and
/// other narrow outputs keep register tiles: a 64-channel-wide tile would be mostly padding).
/// Unmeasured on a real GPU yet: `safeuav tune` measures instead of trusting this.
pub fn default_kernel(layer: &Layer, tiles: Tiles, software: bool) -> ConvKernel {
    let channels = layer.output.channels;
    match () {
        _ if software || channels < 16 => ConvKernel::Register(tiles),
        _ if channels < 32 => ConvKernel::Tiled(Block::NARROW),
        _ => ConvKernel::Tiled(Block::WIDE),
    }
}

/// A layer's shape as the tuning cache keys it: everything that changes the work of its kernel.
pub fn shape_key(layer: &Layer, batch: usize) -> String {
    let op = match layer.op {
        Op::Conv3x3 { stride, dilation } => format!("conv3x3-s{stride}-d{dilation}"),
        Op::ConvTranspose3x3 { padding } => format!("convT3x3-p{padding}"),
        Op::Conv1x1 => "conv1x1".into(),
        Op::MaxPool2x2 => "maxpool".into(),
    };
    let (ih, iw) = layer.in_size;
    let (oh, ow) = layer.out_size;
    let e = layer.epilogue;
    format!(
        "{op} {ih}x{iw}x{} -> {oh}x{ow}x{} b{batch}{}{}{}",
        layer.input.channels,
        layer.output.channels,
        if e.relu { " relu" } else { "" },
        if e.add.is_some() { " add" } else { "" },
        if e.sum_into.is_some() { " sum" } else { "" },
    )
}

/// Register-tile shape of the conv kernel, chosen per adapter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Tiles {
    /// Output pixels per invocation along a row (generic and transposed-conv kernels).
    pub px: u32,
    /// Output pixels per invocation of the sliding-window kernel, whose input reuse grows with it.
    pub window_px: u32,
    /// vec4 groups of output channels for layers of 9..=16 output channels (see `layer_cov`).
    pub narrow_cov: u32,
    /// vec4 groups of output channels per invocation.
    pub cov: u32,
}

impl Tiles {
    /// The default on software adapters (lavapipe runs a workgroup on one CPU thread: wide register
    /// tiles pay there, docs/DESIGN.md §8).
    pub const SOFTWARE: Tiles = Tiles { px: 8, cov: 2, window_px: 16, narrow_cov: 4 };
    /// The default on every other adapter: smaller tiles keep more invocations in flight. No real
    /// GPU has tuned it yet; the tests run it on lavapipe against the CPU reference.
    pub const HARDWARE: Tiles = Tiles { px: 4, cov: 2, window_px: 4, narrow_cov: 2 };

    /// Refuses shapes the kernels are not generated for: pixels in 1..=16, channel groups in 1..=4.
    pub fn check(&self) -> Result<()> {
        let ok = [self.px, self.window_px].iter().all(|p| (1..=16).contains(p))
            && [self.cov, self.narrow_cov].iter().all(|c| (1..=4).contains(c));
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "conv tiles: expected px and window_px in 1..=16, cov and narrow_cov in 1..=4 (vec4 groups), found {self:?}"
            )))
        }
    }
}

/// `SAFEUAV_TILES=PXxCO[xWPX]` (e.g. `8x8x16`: 8 pixels by 8 output channels per invocation, 16
/// pixels in the sliding-window kernel) overrides the tile shape, for tuning on a new adapter
/// ([`crate::EngineConfig::from_env`]).
pub fn tiles_from_text(v: &str) -> Result<Tiles> {
    let bad = || {
        Error::InvalidArgument(format!("SAFEUAV_TILES must be PXxCO or PXxCOxWPX, PX and WPX in 1..=16, CO in 4, 8, 12, 16; found '{v}'"))
    };
    let parts = v.split('x').map(|p| p.parse::<u32>().map_err(|_| bad())).collect::<Result<Vec<_>>>()?;
    let (px, co, window) = match parts[..] {
        [px, co] => (px, co, px),
        [px, co, w] => (px, co, w),
        _ => return Err(bad()),
    };
    if co % 4 != 0 {
        return Err(bad());
    }
    let t = Tiles { px, cov: co / 4, window_px: window, narrow_cov: co / 4 };
    t.check().map_err(|_| bad())?;
    Ok(t)
}

/// The adapter asked for: `choice`; empty counts as not set.
pub fn requested_adapter(choice: Option<&str>) -> Option<String> {
    choice.map(str::to_string).filter(|c| !c.trim().is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_names_are_refused() {
        let mut all: Vec<ConvKernel> = BLOCKS.iter().map(|b| ConvKernel::Tiled(*b)).collect();
        all.extend([Tiles::SOFTWARE, Tiles::HARDWARE, Tiles { px: 3, cov: 3, window_px: 5, narrow_cov: 1 }].map(ConvKernel::Register));
        for unit in [MatrixUnit { subgroup: 32, frag: 16 }, MatrixUnit { subgroup: 8, frag: 8 }] {
            all.extend(matrix_shapes(unit).map(ConvKernel::Matrix));
        }
        for k in all {
            assert_eq!(k.to_string().parse::<ConvKernel>().unwrap(), k, "{k}");
        }
        for bad in [
            "",
            "tiled",
            "tiled-m64n32-t4x8-k15",
            "tiled-m64n33-t4x8-k16",
            "register-px0co8-w16n16",
            "register-px8co7-w16n16",
            "tiled-m64n32-t4x8-k16x",
            "tiled-m64n32-t4x8-k16-dbx",
            "tiled-m64n32-t4x8-k16db",
            "matrix-m32n32-s32",
            "matrix-m24n32-k16-s32",
            "matrix-m32n32-k16-s24",
            "matrix-m144n16-k16-s32",
            "matrix-m64n64-k16-s32",
            "matrix-m32n32-k12-s32",
            "matrix-m32n32-k0-s32",
            "matrix-m128n16-k8-s8",
        ] {
            assert!(bad.parse::<ConvKernel>().is_err(), "{bad}");
        }
        for b in BLOCKS {
            b.check().unwrap();
        }
        // From the API (no name to parse): refused with its name, no overflow on the way.
        let huge = Matrix { tm: 1 << 29, tn: 1, subgroup: 32, frag: 16 };
        assert!(huge.check().unwrap_err().to_string().contains("matrix-m8589934592n16-k16-s32"));
        assert!(Block { wm: 16, tm: 8, tn: 4, bk: 64, double: false }.check().unwrap_err().to_string().contains("workgroup memory"));
        // One buffer fits, two do not.
        let big = Block { wm: 16, tm: 4, tn: 2, bk: 32, double: false };
        big.check().unwrap();
        assert!(big.doubled().check().unwrap_err().to_string().contains("workgroup memory"));
        assert_eq!("tiled-m64n32-t4x8-k16-db".parse::<ConvKernel>().unwrap(), ConvKernel::Tiled(Block::WIDE.doubled()));
    }
}
