//! Winograd F(2x2, 3x3) for the stride-1, undilated 3x3 convs: each 2x2 block of outputs from a
//! 4x4 block of inputs with 16 multiplies per input channel and output channel instead of 36.
//!
//! With `U = G g Gᵀ` (the weights, transformed once when packed), `V = Bᵀ d B` (each 4x4 input
//! tile) and `Y = Aᵀ (Σ_ci U ⊙ V) A`, the sum over input channels is 16 independent products of a
//! `[tiles x cin]` by a `[cin x cout]` matrix, one per tile position: the same micro-kernels as
//! the direct convs run them, one "tap" per position. The transforms only add and subtract
//! (G's halves are exact in binary), so the result matches the direct conv to rounding.
//!
//! A work item is one row of 2x2 output tiles, or a segment of it, of one image; it transforms
//! its inputs once into the thread's scratch, then runs every output-channel block over them and
//! stores through the same fused epilogue as the direct convs.

use super::conv::{store, Io, Scratch};
use super::kernels::{Isa, Tap, MAX_MR};
use super::pack::Packed;
use crate::error::Result;
use crate::model::ConvWeights;
use std::sync::atomic::{AtomicUsize, Ordering};

/// `G`, 4x3.
const G: [[f64; 3]; 4] = [[1.0, 0.0, 0.0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0.0, 0.0, 1.0]];

/// The conv's weights as `U = G g Gᵀ` per (ci, co), packed like a 16-tap kernel.
pub fn pack(w: &ConvWeights, isa: Isa) -> Result<Packed> {
    let (cin, cout) = (w.cin, w.cout);
    let mut u = crate::alloc::zeroed(16 * cin * cout, "the fast CPU engine's Winograd weights")?;
    for ci in 0..cin {
        for co in 0..cout {
            let g = |ky: usize, kx: usize| w.taps[((ky * 3 + kx) * cin + ci) * cout + co] as f64;
            let mut t = [[0.0f64; 3]; 4];
            for (i, row) in t.iter_mut().enumerate() {
                for (kx, v) in row.iter_mut().enumerate() {
                    *v = (0..3).map(|ky| G[i][ky] * g(ky, kx)).sum();
                }
            }
            for i in 0..4 {
                for j in 0..4 {
                    let v: f64 = (0..3).map(|kx| t[i][kx] * G[j][kx]).sum();
                    u[((i * 4 + j) * cin + ci) * cout + co] = v as f32;
                }
            }
        }
    }
    let transformed = ConvWeights { kernel: 4, cin, cout, taps: u, bias: w.bias.clone() };
    let mut packed = Packed::new(&transformed, isa)?;
    // One position's chunk of weights at a time: it may be 16 x longer than a direct conv's.
    let kc_max = (8192 / packed.nb).clamp(8, cin.max(8));
    packed.kc = cin.div_ceil(cin.div_ceil(kc_max));
    packed.winograd = true;
    Ok(packed)
}

/// Tiles per work item for `cin` input channels: the transformed inputs (`16 x tiles x cin`)
/// stay within about 512 KiB, a quarter of a 2 MiB L2, in whole kernel groups of 12.
pub fn tiles_per_item(cin: usize) -> usize {
    ((131_072 / (16 * cin.max(1))) / MAX_MR * MAX_MR).clamp(MAX_MR, 4 * MAX_MR)
}

/// Scratch floats one thread needs for a layer of `cin` input channels: `(inputs, products, rows)`.
/// Each position's products are followed by a spare kernel group: a tail tile group runs the
/// kernel of the next width up, whose extra pixels (fed zeros) land there.
pub fn scratch_len(cin: usize) -> (usize, usize, usize) {
    let t = tiles_per_item(cin);
    (16 * t * cin, 16 * (t + MAX_MR) * 32, 2 * 2 * t * 32)
}

/// Runs the conv over the whole batch; returns how many values were not finite before the ReLU.
pub fn run(pool: &crate::threads::RowPool, scratch: &super::conv::Scratches, w: &Packed, io: &Io) -> usize {
    let (oh, ow) = io.out_size;
    let (tile_rows, tile_cols) = (oh.div_ceil(2), ow.div_ceil(2));
    let per_item = tiles_per_item(w.cin);
    let segments = tile_cols.div_ceil(per_item);
    let faults = AtomicUsize::new(0);
    pool.for_each_row_on(io.batch * tile_rows * segments, &|thread, item| {
        // SAFETY: thread `thread` runs one item at a time, and no other thread uses this scratch.
        let sc = unsafe { scratch.get(thread) };
        let (segment, row) = (item % segments, item / segments);
        let (n, ty) = (row / tile_rows, row % tile_rows);
        let tx0 = segment * per_item;
        let tiles = per_item.min(tile_cols - tx0);
        let bad = match w.isa {
            // SAFETY: the engine packs for an instruction set only when the CPU has it.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { item_avx512(sc, w, io, n, ty, tx0, tiles) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { item_avx2(sc, w, io, n, ty, tx0, tiles) },
            _ => item_any(sc, w, io, n, ty, tx0, tiles),
        };
        if bad > 0 {
            faults.fetch_add(bad, Ordering::Relaxed);
        }
    });
    faults.into_inner()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn item_avx512(sc: &mut Scratch, w: &Packed, io: &Io, n: usize, ty: usize, tx0: usize, tiles: usize) -> usize {
    item_any(sc, w, io, n, ty, tx0, tiles)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn item_avx2(sc: &mut Scratch, w: &Packed, io: &Io, n: usize, ty: usize, tx0: usize, tiles: usize) -> usize {
    item_any(sc, w, io, n, ty, tx0, tiles)
}

/// Tiles `tx0..tx0 + tiles` of tile row `ty` of image `n`: transform, multiply, transform, store.
#[inline(always)]
fn item_any(sc: &mut Scratch, w: &Packed, io: &Io, n: usize, ty: usize, tx0: usize, tiles: usize) -> usize {
    let cin = w.cin;
    let (ih, iw) = io.in_size;
    let (oh, ow) = io.out_size;
    let (v, m, y) = sc.winograd();
    let plane = tiles * cin;
    // 1. V = Bᵀ d B for every tile and input channel, `[position][tile][ci]`.
    for t in 0..tiles {
        let mut d: [&[f32]; 16] = [&[]; 16];
        for r in 0..4 {
            for c in 0..4 {
                let (iy, ix) = ((2 * ty + r) as isize - 1, (2 * (tx0 + t) + c) as isize - 1);
                d[r * 4 + c] = if iy >= 0 && (iy as usize) < ih && ix >= 0 && (ix as usize) < iw {
                    let p = (n * ih + iy as usize) * iw + ix as usize;
                    // SAFETY: pixel p lies inside the input tensor, its slice inside the pixel.
                    unsafe { std::slice::from_raw_parts(io.src.base.add(p * io.src.stride + io.src.offset), cin) }
                } else {
                    // SAFETY: the zero row is at least as long as any input's channels.
                    unsafe { std::slice::from_raw_parts(io.zeros, cin) }
                };
            }
        }
        // The tile's 16 output runs, one per position: disjoint, so the loop below vectorises.
        let mut out: [&mut [f32]; 16] = Default::default();
        let mut rest = &mut v[..16 * plane];
        for o in out.iter_mut() {
            let (head, tail) = rest.split_at_mut(plane);
            *o = &mut head[t * cin..(t + 1) * cin];
            rest = tail;
        }
        transform_input(&d, &mut out, cin);
    }
    let nb = w.nb;
    // Products of one position: `tiles` tiles, then a spare group (see `scratch_len`).
    let stride = tiles + MAX_MR;
    let mut bad = 0;
    for block in 0..w.blocks {
        // 2. M[position][tile][..nb] = Σ_ci V[position][tile][ci] * U[position][ci][..nb].
        let m = &mut m[..16 * stride * nb];
        for pos in 0..16 {
            let panel = w.panel(block, pos);
            let mut ci0 = 0;
            while ci0 < cin {
                let kc = w.kc.min(cin - ci0);
                let mut t0 = 0;
                while t0 < tiles {
                    let (mr, kernel) = w.kernels.for_run(tiles - t0);
                    let count = mr.min(tiles - t0);
                    let mut tap = Tap { w: panel, src: [io.zeros; MAX_MR] };
                    for (p, src) in tap.src[..count].iter_mut().enumerate() {
                        *src = v[pos * plane + (t0 + p) * cin..].as_ptr();
                    }
                    // SAFETY: each source holds cin values (a tile's channels, or the zero row), the
                    // panel cin * nb, and the products of position pos from tile t0 on mr * nb:
                    // t0 + mr <= tiles + MAX_MR = stride.
                    unsafe { kernel(&[tap], ci0, kc, m[(pos * stride + t0) * nb..].as_mut_ptr()) };
                    t0 += count;
                }
                ci0 += kc;
            }
        }
        // 3. Y = Aᵀ M A per tile and channel: output rows 2ty and 2ty + 1, `[row][pixel][nb]`.
        let row_len = 2 * tiles * nb;
        let (y0, y1) = y[..2 * row_len].split_at_mut(row_len);
        for t in 0..tiles {
            let mut rows: [&[f32]; 16] = [&[]; 16];
            for (k, row) in rows.iter_mut().enumerate() {
                *row = &m[(k * stride + t) * nb..][..nb];
            }
            let (a, b) = y0[2 * t * nb..(2 * t + 2) * nb].split_at_mut(nb);
            let (c, e) = y1[2 * t * nb..(2 * t + 2) * nb].split_at_mut(nb);
            transform_output(&rows, [a, b, c, e], nb);
        }
        let (ox0, count) = (2 * tx0, (2 * tiles).min(ow - 2 * tx0));
        bad += store(w, io, block, n, 2 * ty, (ox0, 1, count), Some(&y[..row_len]));
        if 2 * ty + 1 < oh {
            bad += store(w, io, block, n, 2 * ty + 1, (ox0, 1, count), Some(&y[row_len..2 * row_len]));
        }
    }
    bad
}

/// Lanes of the transforms' fixed-size chunks (the compiler keeps each in one or two registers).
const LANES: usize = 16;

/// `Bᵀ d B` for channels `0..cin` of one tile: `d` the 16 input pixels row-major, `out` the 16
/// positions. Rows r0 - r2, r1 + r2, r2 - r1, r1 - r3 on the columns, then the same on the rows.
#[inline(always)]
fn transform_input(d: &[&[f32]; 16], out: &mut [&mut [f32]; 16], cin: usize) {
    #[inline(always)]
    fn one<const L: usize>(x: &[[f32; L]; 16], o: &mut [[f32; L]; 16]) {
        let mut col = [[[0.0f32; L]; 4]; 4];
        for c in 0..4 {
            for l in 0..L {
                let (a, b, e, f) = (x[c][l], x[4 + c][l], x[8 + c][l], x[12 + c][l]);
                col[0][c][l] = a - e;
                col[1][c][l] = b + e;
                col[2][c][l] = e - b;
                col[3][c][l] = b - f;
            }
        }
        for r in 0..4 {
            for l in 0..L {
                let (a, b, e, f) = (col[r][0][l], col[r][1][l], col[r][2][l], col[r][3][l]);
                o[r * 4][l] = a - e;
                o[r * 4 + 1][l] = b + e;
                o[r * 4 + 2][l] = e - b;
                o[r * 4 + 3][l] = b - f;
            }
        }
    }
    let mut ci = 0;
    while ci + LANES <= cin {
        let mut x = [[0.0f32; LANES]; 16];
        for k in 0..16 {
            x[k].copy_from_slice(&d[k][ci..ci + LANES]);
        }
        let mut o = [[0.0f32; LANES]; 16];
        one(&x, &mut o);
        for k in 0..16 {
            out[k][ci..ci + LANES].copy_from_slice(&o[k]);
        }
        ci += LANES;
    }
    for ci in ci..cin {
        let mut x = [[0.0f32; 1]; 16];
        for k in 0..16 {
            x[k][0] = d[k][ci];
        }
        let mut o = [[0.0f32; 1]; 16];
        one(&x, &mut o);
        for k in 0..16 {
            out[k][ci] = o[k][0];
        }
    }
}

/// `Aᵀ M A` for `nb` channels of one tile: `m` the 16 positions, `y` the outputs (0,0), (0,1),
/// (1,0), (1,1). Rows m0 + m1 + m2 and m1 - m2 - m3 on the columns, then the same on the rows.
#[inline(always)]
fn transform_output(m: &[&[f32]; 16], y: [&mut [f32]; 4], nb: usize) {
    #[inline(always)]
    fn one<const L: usize>(x: &[[f32; L]; 16], o: &mut [[f32; L]; 4]) {
        let mut s = [[[0.0f32; L]; 4]; 2];
        for j in 0..4 {
            for l in 0..L {
                let (a, b, c, d) = (x[j][l], x[4 + j][l], x[8 + j][l], x[12 + j][l]);
                s[0][j][l] = a + b + c;
                s[1][j][l] = b - c - d;
            }
        }
        for r in 0..2 {
            for l in 0..L {
                let (a, b, c, d) = (s[r][0][l], s[r][1][l], s[r][2][l], s[r][3][l]);
                o[2 * r][l] = a + b + c;
                o[2 * r + 1][l] = b - c - d;
            }
        }
    }
    let [y0, y1, y2, y3] = y;
    let mut c = 0;
    while c + LANES <= nb {
        let mut x = [[0.0f32; LANES]; 16];
        for k in 0..16 {
            x[k].copy_from_slice(&m[k][c..c + LANES]);
        }
        let mut o = [[0.0f32; LANES]; 4];
        one(&x, &mut o);
        y0[c..c + LANES].copy_from_slice(&o[0]);
        y1[c..c + LANES].copy_from_slice(&o[1]);
        y2[c..c + LANES].copy_from_slice(&o[2]);
        y3[c..c + LANES].copy_from_slice(&o[3]);
        c += LANES;
    }
    for c in c..nb {
        let mut x = [[0.0f32; 1]; 16];
        for k in 0..16 {
            x[k][0] = m[k][c];
        }
        let mut o = [[0.0f32; 1]; 4];
        one(&x, &mut o);
        (y0[c], y1[c], y2[c], y3[c]) = (o[0][0], o[1][0], o[2][0], o[3][0]);
    }
}
