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
use crate::net::Op;
use crate::threads::RowPool;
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

/// One thread's working memory for [`tiles`], made at engine build (the frame loop allocates
/// nothing, and zeroing it on the stack per row cost more than some layers' arithmetic).
pub struct Scratch {
    acc: Vec<f32>,
    taps: Vec<[Tap; 9]>,
    /// Winograd layers' transformed inputs, products and output rows (empty without such layers).
    winograd: [Vec<f32>; 3],
}

impl Scratch {
    /// The Winograd buffers: `(inputs, products, rows)`.
    pub fn winograd(&mut self) -> (&mut [f32], &mut [f32], &mut [f32]) {
        let [v, m, y] = &mut self.winograd;
        (v, m, y)
    }
}

// SAFETY: the tap pointers in it are written and read within one `tiles` call, never kept across.
unsafe impl Send for Scratch {}

/// Per-thread [`Scratch`], each touched only by the thread of its index.
pub struct Scratches {
    slots: Vec<std::cell::UnsafeCell<Scratch>>,
    /// Bytes held, known when made.
    bytes: usize,
}

// SAFETY: `run` gives thread t only `slots[t]`, and the pool runs one row per thread at a time.
unsafe impl Sync for Scratches {}

impl Scratches {
    /// Scratch for `threads` threads; `winograd` floats per thread for Winograd layers
    /// ([`super::winograd::scratch_len`] of the widest one, or zeros).
    pub fn new(threads: usize, winograd: (usize, usize, usize)) -> crate::error::Result<Scratches> {
        let one = || -> crate::error::Result<Scratch> {
            let taps = Tap { w: std::ptr::null(), src: [std::ptr::null(); MAX_MR] };
            let what = "the fast CPU engine's Winograd scratch";
            Ok(Scratch {
                acc: crate::alloc::zeroed(SEGMENT * MAX_MR * 32, "the fast CPU engine's accumulators")?,
                taps: vec![[taps; 9]; SEGMENT],
                winograd: [
                    crate::alloc::zeroed(winograd.0, what)?,
                    crate::alloc::zeroed(winograd.1, what)?,
                    crate::alloc::zeroed(winograd.2, what)?,
                ],
            })
        };
        let slots = (0..threads).map(|_| one().map(std::cell::UnsafeCell::new)).collect::<crate::error::Result<_>>()?;
        Ok(Scratches { slots, bytes: threads * Self::bytes_per_thread(winograd) })
    }

    /// Thread `thread`'s scratch.
    ///
    /// # Safety
    /// Only thread `thread` of the pool may use it, one row at a time.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get(&self, thread: usize) -> &mut Scratch {
        // SAFETY: the caller's promise: nobody else holds this slot.
        unsafe { &mut *self.slots[thread].get() }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Bytes of one thread's scratch with `winograd` floats of Winograd buffers.
    pub fn bytes_per_thread(winograd: (usize, usize, usize)) -> usize {
        SEGMENT * MAX_MR * 32 * 4 + SEGMENT * std::mem::size_of::<[Tap; 9]>() + 4 * (winograd.0 + winograd.1 + winograd.2)
    }
}

/// Runs a conv-like layer over the whole batch; returns how many values were not finite before the ReLU.
pub fn run(pool: &RowPool, scratch: &Scratches, op: Op, w: &Packed, io: &Io) -> usize {
    assert!(scratch.slots.len() >= pool.threads(), "scratch for {} threads, the pool has {}", scratch.slots.len(), pool.threads());
    if w.winograd {
        return super::winograd::run(pool, scratch, w, io);
    }
    let rows = io.batch * io.out_size.0;
    let faults = AtomicUsize::new(0);
    pool.for_each_row_on(w.blocks * rows, &|thread, item| {
        // SAFETY: thread `thread` runs one row at a time, and no other thread uses this scratch.
        let sc = unsafe { scratch.get(thread) };
        let (block, row) = (item / rows, item % rows);
        let (n, oy) = (row / io.out_size.0, row % io.out_size.0);
        let bad = match op {
            Op::Conv3x3 { stride, dilation } => conv_row(sc, w, io, n, oy, block, stride, dilation, dilation),
            Op::Conv1x1 => conv_row(sc, w, io, n, oy, block, 1, 1, 0),
            Op::ConvTranspose3x3 { padding } => transposed_row(sc, w, io, n, oy, block, padding),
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
fn conv_row(sc: &mut Scratch, w: &Packed, io: &Io, n: usize, oy: usize, block: usize, stride: usize, dilation: usize, pad: usize) -> usize {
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
    tiles(sc, w, io, block, &rows.0[..rows.1], &cols[..w.kernel], line)
}

/// One output row of a stride-2 transposed conv, as its two column parity classes.
fn transposed_row(sc: &mut Scratch, w: &Packed, io: &Io, n: usize, oy: usize, block: usize, pad: usize) -> usize {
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
            bad += tiles(sc, w, io, block, &rows.0[..rows.1], &cols[..c], line);
        }
        store(w, io, block, n, oy, (valid_w, 1, io.out_size.1 - valid_w), None);
    } else {
        store(w, io, block, n, oy, (0, 1, io.out_size.1), None);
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

/// Tiles of a line handled together: their accumulators and tap lists live on the stack.
const SEGMENT: usize = 16;

/// Cuts a line into tiles, gathers each tile's taps, runs the kernels and stores the results.
///
/// The input channels are taken in chunks of `w.kc` for all tiles of a segment before the next
/// chunk, so the chunk's weights (every tap) stay in L1 while the segment's pixels stream past
/// them: each weight is fetched from L2 once per segment instead of once per tile.
fn tiles(sc: &mut Scratch, w: &Packed, io: &Io, block: usize, rows: &[(usize, usize)], cols: &[(usize, isize)], line: Line) -> usize {
    // The kernels carry their own instruction set; the tap setup and the store around them are
    // compiled once per set too, so the store's loops run on the same vector width.
    match w.isa {
        // SAFETY: the engine packs for an instruction set only when the CPU has it.
        #[cfg(target_arch = "x86_64")]
        super::kernels::Isa::Avx512 => unsafe { tiles_avx512(sc, w, io, block, rows, cols, line) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        super::kernels::Isa::Avx2 => unsafe { tiles_avx2(sc, w, io, block, rows, cols, line) },
        _ => tiles_any(sc, w, io, block, rows, cols, line),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tiles_avx512(
    sc: &mut Scratch,
    w: &Packed,
    io: &Io,
    block: usize,
    rows: &[(usize, usize)],
    cols: &[(usize, isize)],
    line: Line,
) -> usize {
    tiles_any(sc, w, io, block, rows, cols, line)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tiles_avx2(
    sc: &mut Scratch,
    w: &Packed,
    io: &Io,
    block: usize,
    rows: &[(usize, usize)],
    cols: &[(usize, isize)],
    line: Line,
) -> usize {
    tiles_any(sc, w, io, block, rows, cols, line)
}

#[inline(always)]
fn tiles_any(sc: &mut Scratch, w: &Packed, io: &Io, block: usize, rows: &[(usize, usize)], cols: &[(usize, isize)], line: Line) -> usize {
    let (in_h, in_w) = io.in_size;
    let Scratch { acc, taps, .. } = sc;
    let mut plan = [(0usize, 0usize, 0usize, w.kernels.f[0]); SEGMENT];
    let mut bad = 0;
    let mut j0 = 0;
    while j0 < line.count {
        // The segment's tiles: (first j, pixels, taps that reach the input, kernel).
        let mut tiles = 0;
        let mut j = j0;
        while tiles < SEGMENT && j < line.count {
            let (mr, kernel) = w.kernels.for_run(line.count - j);
            let m = mr.min(line.count - j);
            let mut t = 0;
            for &(ky, iy) in rows {
                let row_base = (line.n * in_h + iy) * in_w;
                for &(kx, off) in cols {
                    // Tile pixels p in lo..hi read input columns (j + p) * in_step + off inside the row.
                    let first = (j * line.in_step) as isize + off;
                    let step = line.in_step as isize;
                    let lo = if first >= 0 { 0 } else { ((-first + step - 1) / step) as usize };
                    let hi = if first >= in_w as isize { 0 } else { (((in_w as isize - first + step - 1) / step) as usize).min(m) };
                    if lo >= hi {
                        continue;
                    }
                    let tap = &mut taps[tiles][t];
                    tap.w = w.panel(block, ky * w.kernel + kx);
                    let pixel = (io.src.stride * line.in_step) as isize;
                    // Column `first` may lie left of the row (padding): wrapping arithmetic, and only
                    // the pixels lo..hi, which lie inside the row, are ever read.
                    let start = io.src.base.wrapping_offset((row_base as isize + first) * io.src.stride as isize + io.src.offset as isize);
                    for (p, src) in tap.src[..mr].iter_mut().enumerate() {
                        *src = if p >= lo && p < hi { start.wrapping_offset(p as isize * pixel) } else { io.zeros };
                    }
                    t += 1;
                }
            }
            plan[tiles] = (j, m, t, kernel);
            tiles += 1;
            j += m;
        }
        let acc = &mut acc[..tiles * MAX_MR * w.nb];
        let mut ci0 = 0;
        while ci0 < w.cin {
            let kc = w.kc.min(w.cin - ci0);
            for (i, &(_, _, t, kernel)) in plan[..tiles].iter().enumerate() {
                // SAFETY: every tap pointer is readable for cin values (input pixels or the zero row,
                // which is as long as the widest input), each panel for cin * nb, and each tile's
                // accumulators hold MAX_MR * nb values.
                unsafe { kernel(&taps[i][..t], ci0, kc, acc[i * MAX_MR * w.nb..].as_mut_ptr()) };
            }
            ci0 += kc;
        }
        for (i, &(j, m, _, _)) in plan[..tiles].iter().enumerate() {
            let run = (line.first + j * line.step, line.step, m);
            bad += store(w, io, block, line.n, line.oy, run, Some(&acc[i * MAX_MR * w.nb..]));
        }
        j0 = j;
    }
    bad
}

/// Stores `count` pixels `first, first + step, ...` of row `oy`, channels of `block`: `acc`
/// (`[pixel][nb]`) + bias, checked, ReLU'd (or 0 outside the computed region: `acc` is `None`),
/// plus the skip, into the output slice and the running sum. Returns the non-finite count.
#[inline(always)]
pub(super) fn store(
    w: &Packed,
    io: &Io,
    block: usize,
    n: usize,
    oy: usize,
    (first, step, count): (usize, usize, usize),
    acc: Option<&[f32]>,
) -> usize {
    let c0 = block * w.nb;
    let c = w.nb.min(w.cout - c0);
    let bias = &w.bias[c0..c0 + c];
    let row = (n * io.out_size.0 + oy) * io.out_size.1;
    let mut bad = 0;
    for p in 0..count {
        let px = row + first + p * step;
        // SAFETY: pixel px of each slice lies inside its tensor, channels c0..c0+c inside the slice;
        // the item that owns (block, row) is the only writer of these elements.
        let d = unsafe { std::slice::from_raw_parts_mut(io.dst.base.add(px * io.dst.stride + io.dst.offset + c0), c) };
        match acc {
            Some(acc) => {
                let a = &acc[p * w.nb..][..c];
                // `v * 0 != 0` only for NaN and infinities; an OR over the pixel keeps the loop a
                // plain vector loop, and the exact count is taken only when something is wrong.
                let mut poisoned = false;
                if io.relu {
                    for ((d, &a), &b) in d.iter_mut().zip(a).zip(bias) {
                        let v = a + b;
                        poisoned |= v * 0.0 != 0.0;
                        *d = v.max(0.0);
                    }
                } else {
                    for ((d, &a), &b) in d.iter_mut().zip(a).zip(bias) {
                        let v = a + b;
                        poisoned |= v * 0.0 != 0.0;
                        *d = v;
                    }
                }
                if poisoned {
                    bad += a.iter().zip(bias).filter(|&(&a, &b)| !(a + b).is_finite()).count();
                }
            }
            None => d.fill(0.0),
        }
        if let Some(add) = io.add {
            // SAFETY: as for `d`; the skip is another tensor, read only.
            let a = unsafe { std::slice::from_raw_parts(add.base.add(px * add.stride + add.offset + c0), c) };
            d.iter_mut().zip(a).for_each(|(d, a)| *d += a);
        }
        if let Some((sum, first)) = io.sum {
            // SAFETY: as for `d`; the sum is another tensor, and this item its only writer here.
            let s = unsafe { std::slice::from_raw_parts_mut(sum.base.add(px * sum.stride + sum.offset + c0), c) };
            if first {
                s.copy_from_slice(d);
            } else {
                s.iter_mut().zip(d.iter()).for_each(|(s, d)| *s += d);
            }
        }
    }
    bad
}
