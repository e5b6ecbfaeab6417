//! Direct NHWC convolutions on the micro-kernels: 3x3 (stride, dilation), the 1x1 head, and the
//! stride-2 transposed 3x3 by output parity.
//!
//! Work is split into (output-channel block, image row) items, block-major, so the threads sweep
//! the rows of one weight block together while it sits in cache. Each row is cut into tiles of
//! the widest kernel and one narrower tail kernel; a tile lists only the taps that reach the
//! input, so a dilated conv whose taps fall wholly in the padding (Large's and Small's bottleneck
//! at H/8) skips them instead of multiplying zeros.
//!
//! A transposed conv with stride 2 is four small convs, one per output (row, column) parity: an
//! output at `o` takes tap `k` from input `(o + pad - k) / 2` when that is whole, so each parity
//! class reads a fixed 1..2 x 1..2 subset of the taps at unit stride. No zeros are inserted and no
//! multiply lands on an off-grid tap.
//!
//! The store is fused: bias, the count of non-finite values before the ReLU (which would turn a
//! NaN into 0 and hide it), ReLU, zero outside the computed region, the skip add, the write into
//! the channel slice the plan names, and the running sum.

use super::kernels::{Tap, MAX_MR};
use super::pack::Packed;
use crate::cpu::threads::RowPool;
use crate::net::Op;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A channel slice of an NHWC tensor through a raw pointer: `base[pixel * stride + offset + c]`.
#[derive(Clone, Copy)]
pub struct Strided<P> {
    /// The tensor's first element.
    pub base: P,
    /// Channels per pixel of the tensor.
    pub stride: usize,
    /// First channel of the slice.
    pub offset: usize,
}

/// Everything one layer reads and writes, as raw pointers into the engine's tensors (a layer may
/// read one slice of a tensor and write another slice of the same tensor: Large's bottleneck).
#[derive(Clone, Copy)]
pub struct Io {
    /// The input slice.
    pub src: Strided<*const f32>,
    /// Input height and width.
    pub in_size: (usize, usize),
    /// The output slice.
    pub dst: Strided<*mut f32>,
    /// Output height and width.
    pub out_size: (usize, usize),
    /// Rows and columns the op computes; beyond them the value is 0 before the skip add.
    pub valid: (usize, usize),
    /// ReLU before the skip add.
    pub relu: bool,
    /// Added after the ReLU.
    pub add: Option<Strided<*const f32>>,
    /// Also summed into (`true`: the first term, which sets the sum).
    pub sum: Option<(Strided<*mut f32>, bool)>,
    /// Images.
    pub batch: usize,
    /// A row of zeros at least as long as any input's channels: the source of padding taps.
    pub zeros: *const f32,
}

// SAFETY: the engine hands each output element to exactly one item, and keeps every buffer alive
// and unmoved for the duration of the parallel loop that uses it.
unsafe impl Send for Io {}
unsafe impl Sync for Io {}

/// Runs a conv-like layer over the whole batch; returns how many values were not finite before the ReLU.
pub fn run(pool: &RowPool, op: Op, w: &Packed, io: &Io) -> usize {
    let rows = io.batch * io.out_size.0;
    let faults = AtomicUsize::new(0);
    pool.for_each_row(w.blocks * rows, &|item| {
        let (block, row) = (item / rows, item % rows);
        let (n, oy) = (row / io.out_size.0, row % io.out_size.0);
        let bad = match op {
            Op::Conv3x3 { stride, dilation } => conv_row(w, io, n, oy, block, stride, dilation, dilation),
            Op::Conv1x1 => conv_row(w, io, n, oy, block, 1, 1, 0),
            Op::ConvTranspose3x3 { padding } => transposed_row(w, io, n, oy, block, padding),
            Op::MaxPool2x2 => unreachable!("a pool is not a conv"),
        };
        if bad > 0 {
            faults.fetch_add(bad, Ordering::Relaxed);
        }
    });
    faults.into_inner()
}

/// Taps along one axis: `(kernel index, input coordinate)`; columns give an offset per tile pixel.
type RowTaps = ([(usize, usize); 3], usize);

/// One output row of a conv: taps in rows that fall in the padding are left out.
#[allow(clippy::too_many_arguments)]
fn conv_row(w: &Packed, io: &Io, n: usize, oy: usize, block: usize, stride: usize, dilation: usize, pad: usize) -> usize {
    let mut rows: RowTaps = ([(0, 0); 3], 0);
    for ky in 0..w.kernel {
        let iy = (oy * stride + ky * dilation) as isize - pad as isize;
        if iy >= 0 && (iy as usize) < io.in_size.0 {
            rows.0[rows.1] = (ky, iy as usize);
            rows.1 += 1;
        }
    }
    let mut cols = [(0usize, 0isize); 3];
    for (kx, c) in cols.iter_mut().enumerate().take(w.kernel) {
        *c = (kx, (kx * dilation) as isize - pad as isize);
    }
    let line = Line { n, oy, first: 0, step: 1, count: io.out_size.1, in_step: stride };
    tiles(w, io, block, &rows.0[..rows.1], &cols[..w.kernel], line)
}

/// One output row of a stride-2 transposed conv, as its two column parity classes.
fn transposed_row(w: &Packed, io: &Io, n: usize, oy: usize, block: usize, pad: usize) -> usize {
    let mut bad = 0;
    let (valid_h, valid_w) = io.valid;
    if oy < valid_h {
        let mut rows: RowTaps = ([(0, 0); 3], 0);
        for ky in 0..3 {
            let t = (oy + pad) as isize - ky as isize;
            if t >= 0 && t % 2 == 0 && ((t / 2) as usize) < io.in_size.0 {
                rows.0[rows.1] = (ky, (t / 2) as usize);
                rows.1 += 1;
            }
        }
        for px in 0..2 {
            // Output columns px, px + 2, ... below valid_w; tap kx reads input j + (px + pad - kx) / 2.
            let count = valid_w.saturating_sub(px).div_ceil(2);
            let mut cols = [(0usize, 0isize); 3];
            let mut c = 0;
            for kx in 0..3 {
                let t = (px + pad) as isize - kx as isize;
                if t.rem_euclid(2) == 0 {
                    cols[c] = (kx, t.div_euclid(2));
                    c += 1;
                }
            }
            let line = Line { n, oy, first: px, step: 2, count, in_step: 1 };
            bad += tiles(w, io, block, &rows.0[..rows.1], &cols[..c], line);
        }
        for ox in valid_w..io.out_size.1 {
            store(w, io, block, n, oy, ox, None);
        }
    } else {
        for ox in 0..io.out_size.1 {
            store(w, io, block, n, oy, ox, None);
        }
    }
    bad
}

/// Output pixels `first + j * step` of row `oy` for `j < count`; tap column offset `off` reads
/// input column `j * in_step + off`.
#[derive(Clone, Copy)]
struct Line {
    n: usize,
    oy: usize,
    first: usize,
    step: usize,
    count: usize,
    in_step: usize,
}

/// Cuts a line into tiles, gathers each tile's taps, runs the kernel and stores the results.
fn tiles(w: &Packed, io: &Io, block: usize, rows: &[(usize, usize)], cols: &[(usize, isize)], line: Line) -> usize {
    let (in_h, in_w) = io.in_size;
    let mut acc = [0.0f32; MAX_MR * 32];
    let mut taps = [Tap { w: std::ptr::null(), src: [io.zeros; MAX_MR] }; 9];
    let mut bad = 0;
    let mut j0 = 0;
    while j0 < line.count {
        let (mr, kernel) = w.kernels.for_run(line.count - j0);
        let m = mr.min(line.count - j0);
        let mut t = 0;
        for &(ky, iy) in rows {
            let row_base = (line.n * in_h + iy) * in_w;
            for &(kx, off) in cols {
                let tap = &mut taps[t];
                let mut any = false;
                for p in 0..mr {
                    let ix = ((j0 + p) * line.in_step) as isize + off;
                    tap.src[p] = if p < m && ix >= 0 && (ix as usize) < in_w {
                        any = true;
                        // SAFETY: pixel (n, iy, ix) lies inside the input tensor.
                        unsafe { io.src.base.add((row_base + ix as usize) * io.src.stride + io.src.offset) }
                    } else {
                        io.zeros
                    };
                }
                if any {
                    tap.w = w.panel(block, ky * w.kernel + kx);
                    t += 1;
                }
            }
        }
        // SAFETY: every tap pointer is readable for cin values (input pixels or the zero row, which
        // is as long as the widest input), each panel for cin * nb, and acc holds mr * nb.
        unsafe { kernel(&taps[..t], w.cin, acc.as_mut_ptr()) };
        for p in 0..m {
            let ox = line.first + (j0 + p) * line.step;
            bad += store(w, io, block, line.n, line.oy, ox, Some(&acc[p * w.nb..][..w.nb]));
        }
        j0 += m;
    }
    bad
}

/// Stores one pixel's channels of `block`: `acc` + bias, checked, ReLU'd (or 0 outside the computed
/// region: `acc` is `None`), plus the skip, into the output slice and the running sum.
fn store(w: &Packed, io: &Io, block: usize, n: usize, oy: usize, ox: usize, acc: Option<&[f32]>) -> usize {
    let c0 = block * w.nb;
    let c = w.nb.min(w.cout - c0);
    let px = (n * io.out_size.0 + oy) * io.out_size.1 + ox;
    let mut bad = 0;
    let mut vals = [0.0f32; 32];
    let vals = &mut vals[..c];
    if let Some(acc) = acc {
        for ((v, a), b) in vals.iter_mut().zip(acc).zip(&w.bias[c0..]) {
            *v = a + b;
        }
        bad = vals.iter().filter(|v| !v.is_finite()).count();
        if io.relu {
            vals.iter_mut().for_each(|v| *v = v.max(0.0));
        }
    }
    // SAFETY: pixel px of each slice lies inside its tensor, channels c0..c0+c inside the slice; the
    // item that owns (block, row) is the only writer of these elements.
    unsafe {
        if let Some(add) = io.add {
            let a = add.base.add(px * add.stride + add.offset + c0);
            vals.iter_mut().enumerate().for_each(|(i, v)| *v += *a.add(i));
        }
        let d = io.dst.base.add(px * io.dst.stride + io.dst.offset + c0);
        std::ptr::copy_nonoverlapping(vals.as_ptr(), d, c);
        if let Some((sum, first)) = io.sum {
            let s = sum.base.add(px * sum.stride + sum.offset + c0);
            if first {
                std::ptr::copy_nonoverlapping(vals.as_ptr(), s, c);
            } else {
                vals.iter().enumerate().for_each(|(i, v)| *s.add(i) += v);
            }
        }
    }
    bad
}
