//! The WGSL sources, entry point and grid of one conv layer for each kernel family (register
//! tiles, workgroup-tiled GEMM, cooperative matrices): text only, no device, so the tests
//! validate every variant with naga from here. `layers.rs` compiles and binds what this builds.

use super::contract::CONV;
use super::kernels::{self, grid_1d};
use super::select::{self, Block, ConvKernel, Matrix};
use super::Tiles;
use crate::net::{Layer, Op, Slice};
use crate::numeric::DType;

pub(super) fn cout_pad(layer: &Layer, kernel: ConvKernel) -> usize {
    let block = kernel.channel_block(layer);
    layer.output.channels.div_ceil(block) * block
}

/// Element types a conv kernel is generated for.
#[derive(Clone, Copy)]
pub(super) struct Types {
    pub(super) src: DType,
    /// The source slice shares its buffer with the output (bound read_write).
    pub(super) src_rw: bool,
    pub(super) dst: DType,
    pub(super) weights: DType,
    pub(super) skip: DType,
    pub(super) sum: DType,
    pub(super) vec4: Vec4Access,
}

/// Which of a conv's slices are accessed four channels at a time: those whose every pixel's
/// channels start on a vec4 and come in whole vec4s.
#[derive(Clone, Copy)]
pub(super) struct Vec4Access {
    pub(super) src: bool,
    pub(super) dst: bool,
    pub(super) skip: bool,
    pub(super) sum: bool,
}

impl Vec4Access {
    /// For `layer`, whose tensors have `stride(slice)` channels per pixel.
    pub(super) fn of(layer: &Layer, stride: impl Fn(Slice) -> usize) -> Vec4Access {
        let aligned = |s: Slice| s.channels.is_multiple_of(4) && s.offset.is_multiple_of(4) && stride(s).is_multiple_of(4);
        let ep = layer.epilogue;
        Vec4Access {
            src: aligned(layer.input),
            dst: aligned(layer.output),
            skip: ep.add.is_some_and(aligned),
            sum: ep.sum_into.is_some_and(|s| aligned(s.dst)),
        }
    }
}

impl Types {
    fn subs(&self) -> Vec<(&'static str, String)> {
        vec![
            ("SRC_T", self.src.name().into()),
            ("SRC_ACCESS", if self.src_rw { "read_write" } else { "read" }.into()),
            ("DST_T", self.dst.name().into()),
            ("W_T", self.weights.name().into()),
            ("SKIP_T", self.skip.name().into()),
            ("SUM_T", self.sum.name().into()),
            ("DST_MAX", format!("{:e}", self.dst.max())),
            ("DST_VEC4", u8::from(self.vec4.dst).to_string()),
            ("SKIP_VEC4", u8::from(self.vec4.skip).to_string()),
            ("SUM_VEC4", u8::from(self.vec4.sum).to_string()),
        ]
    }
}

/// The sources, entry point and grid of `kernel` for `layer` (no device needed: the tests
/// validate every variant with naga from here).
pub(super) fn build(layer: &Layer, kernel: ConvKernel, types: Types, images: usize, max_groups: u32) -> crate::Result<Built> {
    let shape = ConvShape::of(layer, cout_pad(layer, kernel));
    match kernel {
        ConvKernel::Register(tiles) => register(layer, &shape, tiles, types, images, max_groups),
        ConvKernel::Tiled(block) => tiled(&shape, block, types, images, max_groups),
        ConvKernel::Matrix(m) => matrix(&shape, m, types, images, max_groups),
    }
}

/// The shapes of a conv layer, shared by both kernel families.
pub(super) struct ConvShape {
    pub(super) transposed: bool,
    pub(super) grid: (usize, usize),
    pub(super) co_pad: usize,
}

impl ConvShape {
    pub(super) fn of(layer: &Layer, co_pad: usize) -> ConvShape {
        let transposed = matches!(layer.op, Op::ConvTranspose3x3 { .. });
        let (out_h, out_w) = layer.out_size;
        // A transposed conv's grid is one output parity's (q) grid.
        let grid = if transposed { (out_h / 2, out_w / 2) } else { (out_h, out_w) };
        ConvShape { transposed, grid, co_pad }
    }
}

/// What a kernel family builds for a layer: its sources (one per pipeline), entry point, grid.
pub(super) struct Built {
    pub(super) name: String,
    pub(super) entry: &'static str,
    pub(super) sources: Vec<String>,
    pub(super) groups: (u32, u32, u32),
    pub(super) row_invocations: u32,
}

/// The register-tiled family: `main`, `main_window` (stride-1 sliding window) or `main_phase`
/// (transposed convs, one pipeline per output column parity).
fn register(layer: &Layer, shape: &ConvShape, tiles: Tiles, types: Types, images: usize, max_groups: u32) -> crate::Result<Built> {
    let (input, output) = (layer.input, layer.output);
    // Stride-1 convs with dilation up to 4 use the sliding window: its PX+2D loads beat the
    // generic kernel's 3*PX until D reaches PX.
    // The wide window pays only with enough channels to amortise its longer prologue (lavapipe:
    // Small's 3->16 and 16->16 convs at 240x320 got slower with it, 16->32 and up faster); with it,
    // dilation 8 still loads fewer inputs per pixel (PX+16 for 16 pixels) than the generic kernel.
    let rich = input.channels * output.channels >= 512;
    let window = match layer.op {
        Op::Conv3x3 { stride: 1, dilation } if dilation <= 4 && (dilation as u32) < tiles.px.min(tiles.window_px) => Some(dilation),
        Op::Conv3x3 { stride: 1, dilation: 8 } if rich && 16 <= tiles.window_px => Some(8),
        _ => None,
    };
    let wide = window.is_some() && rich;
    // The transposed convs' column windows gain from wide tiles too, except Large's 3072-channel
    // one (lavapipe: up1/up2 192 -> 165 ms, the bottleneck's 1.10 -> 1.22 s).
    let wide_phase = shape.transposed && rich && input.channels <= 256;
    let px = if wide || wide_phase { tiles.window_px } else { tiles.px };
    let d = window.unwrap_or(1);
    let cov = select::register_cov(layer, tiles);
    // Four channels a load where the source allows (kernels/conv.wgsl says why).
    // Not in the sliding window, nor in tiles of more than 128 accumulators: their inputs would
    // have to stay live four channels deep (lavapipe, Small: the window layers 4-27 % slower that
    // way, up1_tr's 16x16 tile 5 %; the other layers 13-37 % faster).
    let ci_step = if types.vec4.src && window.is_none() && px * cov <= 32 { 4 } else { 1 };
    let mut types = types.subs();
    let read_src = if ci_step == 4 {
        vec4_src(&mut types);
        "fn read_src(i: u32) -> vec4<f32> { return vec4<f32>(src[i / 4u]); }"
    } else {
        "fn read_src(i: u32) -> vec4<f32> { return vec4<f32>(f32(src[i]), 0.0, 0.0, 0.0); }"
    };
    types.push(("SRC_FN", read_src.to_string()));
    let pad_t = match layer.op {
        Op::ConvTranspose3x3 { padding } => padding,
        _ => 0,
    };
    let entry = match (shape.transposed, window) {
        (true, _) => "main_phase",
        (false, Some(_)) => "main_window",
        (false, None) => "main",
    };
    let source = |parity: usize| {
        let mut subs = phase_subs(parity, pad_t, px);
        // Only the entry point this layer runs: naga parses and validates the whole module, twice
        // (module, then pipeline with its constants), so the other two would be a third of a
        // register pipeline's build on lavapipe.
        let flag = |e: &str| u8::from(entry == e).to_string();
        subs.extend([("MAIN_ENTRY", flag("main")), ("WINDOW_ENTRY", flag("main_window")), ("PHASE_ENTRY", flag("main_phase"))]);
        subs.extend([
            ("PX", px.to_string()),
            ("PX2", (px as usize + 2 * d).to_string()),
            ("WIN_D", d.to_string()),
            ("WIN_2D", (2 * d).to_string()),
            ("COV", cov.to_string()),
            ("CI_STEP", ci_step.to_string()),
        ]);
        subs.extend(types.iter().cloned());
        CONV.instantiate(&format!("{}\n{}", kernels::CONV_COMMON, kernels::CONV), &subs)
    };
    let (grid_h, grid_w) = shape.grid;
    let co_blocks = (shape.co_pad / (4 * cov as usize)) as u32;
    let tiles_x = grid_w.div_ceil(px as usize);
    let (gx, gy, row_inv) = grid_1d((tiles_x * grid_h * images) as u64, max_groups);
    let variant = format!("px{px}co{}", 4 * cov);
    let (name, sources, z) = if shape.transposed {
        // z = co blocks x row parity; a second pipeline for the other column parity.
        (format!("convT-phase-{variant}"), vec![source(0)?, source(1)?], co_blocks * 2)
    } else if let Some(d) = window {
        (format!("conv-window-d{d}-{variant}"), vec![source(0)?], co_blocks)
    } else {
        (format!("conv-{variant}"), vec![source(0)?], co_blocks)
    };
    Ok(Built { name, entry, sources, groups: (gx, gy, z), row_invocations: row_inv })
}

/// The workgroup-tiled implicit GEMM: one pipeline, z = channel blocks (x 4 output parities for a
/// transposed conv).
fn tiled(shape: &ConvShape, block: Block, types: Types, images: usize, max_groups: u32) -> crate::Result<Built> {
    // The A tile staged four channels a load where the source allows and every invocation's
    // passes cover whole vec4s (bk x pixels a multiple of 4 x 64).
    let a_vec4 = types.vec4.src && (block.bk * block.pixels()).is_multiple_of(256);
    let mut subs = tiled_subs(block, a_vec4);
    subs.extend(types.subs());
    if a_vec4 {
        vec4_src(&mut subs);
    }
    let source = CONV.instantiate(&format!("{}\n{}", kernels::CONV_COMMON, kernels::CONV_TILED), &subs)?;
    Ok(gemm_built(shape, &block, (block.pixels(), block.channels()), "main_tiled", source, images, max_groups))
}

/// The cooperative-matrix implicit GEMM: one pipeline, one subgroup per workgroup, z = channel
/// blocks (x 4 output parities for a transposed conv), as the tiled family.
fn matrix(shape: &ConvShape, m: Matrix, types: Types, images: usize, max_groups: u32) -> crate::Result<Built> {
    let (a_len, b_len, c_len) = m.tile_lens();
    let mut subs = vec![
        ("SG", m.subgroup.to_string()),
        ("F", m.frag.to_string()),
        ("TM", m.tm.to_string()),
        ("TN", m.tn.to_string()),
        ("A_LEN", a_len.to_string()),
        ("B_LEN", b_len.to_string()),
        ("C_LEN", c_len.to_string()),
    ];
    subs.extend(types.subs());
    // Enables precede every declaration; the kernel's tiles are f16 whatever the tensors.
    let source =
        CONV.instantiate(&format!("enable wgpu_cooperative_matrix;\n{}\n{}", kernels::CONV_COMMON, kernels::CONV_MATRIX), &subs)?;
    let source = if source.contains("enable f16;") { source } else { format!("enable f16;\n{source}") };
    Ok(gemm_built(shape, &m, (m.pixels(), m.channels()), "main_matrix", source, images, max_groups))
}

/// What both GEMM families build: one pipeline of `entry`, one workgroup per (pixels x channels)
/// output tile (a 64-lane row slot of the grid), z = channel blocks (x 4 output parities for a
/// transposed conv).
fn gemm_built(
    shape: &ConvShape,
    kernel: &dyn std::fmt::Display,
    (pixels, channels): (u32, u32),
    entry: &'static str,
    source: String,
    images: usize,
    max_groups: u32,
) -> Built {
    let (grid_h, grid_w) = shape.grid;
    let m_tiles = (grid_h * grid_w * images).div_ceil(pixels as usize) as u64;
    let (gx, gy, row_inv) = grid_1d(m_tiles * 64, max_groups);
    let co_blocks = (shape.co_pad / channels as usize) as u32;
    let z = if shape.transposed { co_blocks * 4 } else { co_blocks };
    let name = if shape.transposed { format!("convT-{kernel}") } else { format!("conv-{kernel}") };
    Built { name, entry, sources: vec![source], groups: (gx, gy, z), row_invocations: row_inv }
}

/// Binds the source as vec4s of its element type.
fn vec4_src(subs: &mut [(&'static str, String)]) {
    if let Some(src) = subs.iter_mut().find(|(k, _)| *k == "SRC_T") {
        src.1 = format!("vec4<{}>", src.1);
    }
}

/// Placeholders of `kernels/conv_tiled.wgsl` for `block` (`a_vec4`: the A tile staged four
/// channels a load).
pub fn tiled_subs(block: Block, a_vec4: bool) -> Vec<(&'static str, String)> {
    let (a_len, b_len) = block.tile_lens();
    let lanes = if a_vec4 { 4 } else { 1 };
    vec![
        ("WM", block.wm.to_string()),
        ("TM", block.tm.to_string()),
        ("TN", block.tn.to_string()),
        ("BK", block.bk.to_string()),
        ("A_VEC4", u8::from(a_vec4).to_string()),
        ("DB", u8::from(block.double).to_string()),
        ("FOUR", "4".to_string()),
        ("RA", (block.bk * block.pixels() / (64 * lanes)).to_string()),
        ("RB", (block.bk * block.wn() * block.tn / 64).to_string()),
        ("A_LEN", a_len.to_string()),
        ("B_LEN", b_len.to_string()),
    ]
}

/// Placeholders of `main_phase` for output column parity `parity` of a stride-2 transposed conv
/// with PyTorch padding `pad`: kernel column k meets input column q + (parity + pad - k) / 2 when
/// (parity + pad - k) is even, so a window starting at the smallest such offset serves every tap.
fn phase_subs(parity: usize, pad: usize, px: u32) -> Vec<(&'static str, String)> {
    let taps: Vec<(i64, i64)> =
        (0..3i64).filter(|k| (parity as i64 + pad as i64 - k) % 2 == 0).map(|k| (k, (parity as i64 + pad as i64 - k) / 2)).collect();
    let min = taps.iter().map(|t| t.1).min().unwrap_or(0);
    let span = taps.iter().map(|t| t.1).max().unwrap_or(0) - min;
    let mut subs = vec![
        ("PXP", parity.to_string()),
        ("XOFF", min.to_string()),
        ("PXW", (px as i64 + span).to_string()),
        ("KX0", taps[0].0.to_string()),
        ("T0", (taps[0].1 - min).to_string()),
    ];
    match taps.get(1) {
        Some(&(k, o)) => {
            subs.push(("SECOND_W", format!("let wb_{{j}} = vec4<f32>(weights[w_at + {k}u * tap_step + {{j}}u]);")));
            subs.push(("SECOND_FMA", format!("acc_{{p}}_{{j}} = fma(a_{{p+{}}}, wb_{{j}}, acc_{{p}}_{{j}});", o - min)));
        }
        None => {
            subs.push(("SECOND_W", String::new()));
            subs.push(("SECOND_FMA", String::new()));
        }
    }
    subs
}

#[cfg(test)]
mod tests {
    use super::super::contract;
    use super::*;
    use crate::net::{Arch, NetConfig, Plan};
    use std::collections::HashSet;

    /// Parses and validates one source (types, bindings, f16 where used; naga 30 does not check
    /// that barriers sit in uniform control flow, so conv_tiled.wgsl's comments argue it).
    fn validate(label: &str, source: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(source)));
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(source)));
        if source.contains("coopMultiplyAdd") {
            // No adapter here runs cooperative matrices: also write the SPIR-V wgpu would hand a
            // Vulkan driver (overrides at 1: the code, not the shapes, is what is checked).
            let mut constants = naga::back::PipelineConstants::default();
            for (_, o) in module.overrides.iter() {
                constants.insert(o.name.clone().expect("named override"), 1.0);
            }
            let entry = (naga::ShaderStage::Compute, "main_matrix");
            let (module, info) = naga::back::pipeline_constants::process_overrides(&module, &info, Some(entry), &constants)
                .unwrap_or_else(|e| panic!("{label}: overrides: {e}"));
            let options = naga::back::spv::Options { lang_version: (1, 6), ..Default::default() };
            let pipeline = naga::back::spv::PipelineOptions { shader_stage: entry.0, entry_point: entry.1.into() };
            let words =
                naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline)).unwrap_or_else(|e| panic!("{label}: SPIR-V: {e}"));
            assert!(words.len() > 1000, "{label}: {} SPIR-V words", words.len());
        }
        module
    }

    /// Kernels drawn at random from the whole space that kernel names (`--kernel`, the tuning
    /// cache) and `SAFEUAV_TILES` accept: each field from a superset of what its `check` allows,
    /// kept when `check` passes and the name parses back to it. `n` of each family.
    fn sampled_kernels(n: usize, seed: u64) -> Vec<ConvKernel> {
        let mut r = crate::model::seeded::SplitMix64(seed);
        let mut pick = |lo: u32, hi: u32| lo + (r.next_u64() % u64::from(hi - lo + 1)) as u32;
        let (mut out, mut families, mut tries) = (Vec::new(), [0usize; 3], 0);
        while families.iter().any(|&f| f < n) {
            tries += 1;
            assert!(tries < 100_000, "the space is nearly empty: {families:?} after {tries} draws");
            let (family, k) = match pick(0, 2) {
                0 => (0, ConvKernel::Register(Tiles { px: pick(0, 17), cov: pick(0, 5), window_px: pick(0, 17), narrow_cov: pick(0, 5) })),
                1 => {
                    let b = Block { wm: 1 << pick(0, 7), tm: pick(0, 9), tn: pick(0, 5), bk: 1 << pick(1, 7), double: pick(0, 1) == 1 };
                    (1, ConvKernel::Tiled(b))
                }
                _ => {
                    let m = Matrix { tm: pick(0, 9), tn: pick(0, 9), subgroup: 1 << pick(1, 8), frag: 8 * pick(0, 3) };
                    (2, ConvKernel::Matrix(m))
                }
            };
            if families[family] >= n || k.check().is_err() || out.contains(&k) {
                continue;
            }
            // The tiles of SAFEUAV_TILES are the register names' with equal cov and narrow_cov.
            assert_eq!(k.to_string().parse::<ConvKernel>().unwrap(), k, "{k}: its name does not parse back");
            if let ConvKernel::Register(t) = k {
                if t.cov == t.narrow_cov {
                    assert_eq!(select::tiles_from_text(&format!("{}x{}x{}", t.px, 4 * t.cov, t.window_px)).unwrap(), t);
                }
            }
            families[family] += 1;
            out.push(k);
        }
        out
    }

    /// Every conv kernel variant the selector can choose (every candidate, both adapter defaults,
    /// the register shapes the tests run) for every layer of both nets, at both precisions with
    /// the tensor types the engine gives them, validates with naga and matches its contract; so
    /// does a sample of the whole space of shapes `--kernel`, the tuning cache and `SAFEUAV_TILES`
    /// accept (each sampled kernel on a few layers drawn at random); so do the other kernels.
    #[test]
    fn every_kernel_variant_validates_with_naga() {
        let mut kernels: Vec<ConvKernel> = select::BLOCKS.iter().map(|b| ConvKernel::Tiled(*b)).collect();
        for tiles in [
            Tiles::SOFTWARE,
            Tiles::HARDWARE,
            Tiles { px: 1, cov: 1, window_px: 1, narrow_cov: 1 },
            Tiles { px: 16, cov: 4, window_px: 16, narrow_cov: 4 },
            Tiles { px: 3, cov: 3, window_px: 5, narrow_cov: 1 },
        ] {
            kernels.push(ConvKernel::Register(tiles));
        }
        let sampled = sampled_kernels(12, 0x5eed);
        let mut draw = crate::model::seeded::SplitMix64(7);
        let mut seen = HashSet::new();
        for arch in [Arch::Large, Arch::Small] {
            for (cin, cout) in [(3, 3), (4, 1)] {
                let plan = Plan::new(NetConfig { height: 48, width: 64, batch: 2, ..NetConfig::new(arch, cin, cout) }).unwrap();
                let convs: Vec<_> = plan.layers.iter().filter(|l| l.op != Op::MaxPool2x2).collect();
                let mut jobs: Vec<(&crate::net::Layer, ConvKernel)> = Vec::new();
                for &layer in &convs {
                    let mut all = kernels.clone();
                    for unit in [select::MatrixUnit { subgroup: 32, frag: 16 }, select::MatrixUnit { subgroup: 8, frag: 8 }] {
                        all.extend(select::candidates(layer, Tiles::HARDWARE, Some(unit)));
                    }
                    all.push(select::default_kernel(layer, Tiles::HARDWARE, false));
                    jobs.extend(all.into_iter().map(|k| (layer, k)));
                }
                for &k in &sampled {
                    for _ in 0..2 {
                        jobs.push((convs[(draw.next_u64() % convs.len() as u64) as usize], k));
                    }
                }
                for (layer, kernel) in jobs {
                    for f16 in [false, true] {
                        if matches!(kernel, ConvKernel::Matrix(_)) && !f16 {
                            continue; // f16 only (conv() refuses it at f32)
                        }
                        let (act, w) = if f16 { (DType::F16, DType::F16) } else { (DType::F32, DType::F32) };
                        let ty = |t: usize| if t == plan.input || t == plan.output { DType::F32 } else { act };
                        let ep = layer.epilogue;
                        let types = Types {
                            src: ty(layer.input.tensor),
                            src_rw: layer.input.tensor == layer.output.tensor,
                            dst: ty(layer.output.tensor),
                            weights: w,
                            skip: ep.add.map_or(DType::F32, |s| ty(s.tensor)),
                            // Running sums stay f32 at f16 (gpu/mod.rs).
                            sum: DType::F32,
                            vec4: Vec4Access::of(layer, |s| plan.tensors[s.tensor].channels),
                        };
                        let built = build(layer, kernel, types, 1, 65535).unwrap_or_else(|e| panic!("{arch} {} {kernel}: {e}", layer.name));
                        for (i, source) in built.sources.iter().enumerate() {
                            if seen.insert(source.clone()) {
                                let label = format!("{arch} {} {kernel} {} #{i}", layer.name, built.name);
                                let module = validate(&label, source);
                                contract::check_module(&CONV, &CONV.read_only(types.src_rw), &module, &label);
                            }
                        }
                    }
                }
            }
        }
        // 308 distinct sources from the fixed list, 563 with the sample.
        assert!(seen.len() > 500, "only {} distinct sources", seen.len());
        assert!(seen.iter().any(|s| s.contains("coopMultiplyAdd")), "no cooperative-matrix source was validated");
        assert!(seen.iter().any(|s| s.contains("buf ^= 1u")), "no double-buffered tiled source was validated");
        for ty in ["f32", "f16"] {
            let subs = [("SRC_T", ty.to_string()), ("DST_T", ty.to_string())];
            validate("maxpool", &contract::MAXPOOL.instantiate(kernels::MAXPOOL, &subs).unwrap());
        }
        for c in [&contract::CHANNELS, &contract::FRAME, &contract::HEAD] {
            validate(c.name, &c.instantiate(c.source, &[]).unwrap());
        }
    }
}
