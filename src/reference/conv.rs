//! Reference convolutions: 3x3 (stride, dilation), stride-2 transposed 3x3, and the 1x1 head.
//!
//! All three are one gather: for each output pixel, each kernel tap either selects an input pixel or
//! falls outside the input (padding, or a transposed-conv tap off the stride grid). [`TapMap`] says
//! which, per axis. Weights are repacked once to `[tap][ci][co]` so the inner loop is a contiguous
//! axpy over output channels that the compiler vectorises.

use crate::model::ConvWeights;
use crate::threads::{RowPool, RowSlice};
use std::sync::atomic::{AtomicUsize, Ordering};

/// How an output coordinate and a kernel tap select an input coordinate along one axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TapMap {
    /// `i = o*stride + k*dilation - pad`.
    Conv {
        /// Stride.
        stride: usize,
        /// Zero padding on each side.
        pad: usize,
        /// Dilation.
        dilation: usize,
    },
    /// PyTorch ConvTranspose2d: input `i` feeds output `i*stride + k - pad`.
    Transposed {
        /// Stride.
        stride: usize,
        /// PyTorch's `padding`.
        pad: usize,
    },
}

impl TapMap {
    /// The input coordinate that tap `k` of output `o` reads, if any (`n` = input extent).
    #[inline]
    pub fn source(self, o: usize, k: usize, n: usize) -> Option<usize> {
        let i = match self {
            TapMap::Conv { stride, pad, dilation } => (o * stride + k * dilation) as isize - pad as isize,
            TapMap::Transposed { stride, pad } => {
                let t = (o + pad) as isize - k as isize;
                if t < 0 || t % stride as isize != 0 {
                    return None;
                }
                t / stride as isize
            }
        };
        (i >= 0 && (i as usize) < n).then_some(i as usize)
    }
}

/// A read-only NHWC batch, seen through a channel slice: pixel `p` of image `n`, channel `c` is
/// `data[(n*height*width + p)*stride + offset + c]`.
#[derive(Clone, Copy, Debug)]
pub struct View<'a> {
    /// The whole tensor.
    pub data: &'a [f32],
    /// Channels per pixel in `data`.
    pub stride: usize,
    /// First channel of the slice.
    pub offset: usize,
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
}

impl<'a> View<'a> {
    /// A dense tensor with `channels` channels.
    pub fn dense(data: &'a [f32], channels: usize, height: usize, width: usize) -> Self {
        View { data, stride: channels, offset: 0, height, width }
    }
}

/// What the store of a conv does: ReLU inside `valid`, zero outside it.
#[derive(Clone, Copy, Debug)]
pub struct ConvOut {
    /// Output height.
    pub height: usize,
    /// Output width.
    pub width: usize,
    /// Rows and columns really computed; beyond them the output is 0 (Small's transposed-conv pad).
    pub valid: (usize, usize),
    /// Apply ReLU.
    pub relu: bool,
}

/// Output pixels that share one pass over the weights (weight reuse in cache).
const PIXEL_BLOCK: usize = 8;

/// Runs a conv over a batch into a dense `[batch, height, width, cout]` buffer, rows spread over
/// the pool's threads. Values that are not finite before the ReLU are counted into `faults`: the
/// ReLU would turn a NaN into 0 and hide it.
pub fn conv(pool: &RowPool, w: &ConvWeights, map: TapMap, input: View<'_>, out: ConvOut, dst: &mut [f32], faults: &AtomicUsize) {
    let row_len = out.width * w.cout;
    assert_eq!(dst.len() % row_len, 0, "output buffer is not whole rows");
    let rows = dst.len() / row_len;
    let dst = RowSlice::new(dst);
    pool.for_each_row(rows, &|row| {
        // SAFETY: the pool hands out each row index once, so the ranges never overlap.
        let dst_row = unsafe { dst.range(row * row_len, row_len) };
        let bad = conv_row(w, map, &input, &out, row / out.height, row % out.height, dst_row);
        if bad > 0 {
            faults.fetch_add(bad, Ordering::Relaxed);
        }
    });
}

/// One output row; returns how many values were not finite before the ReLU.
fn conv_row(w: &ConvWeights, map: TapMap, input: &View<'_>, out: &ConvOut, n: usize, oy: usize, dst_row: &mut [f32]) -> usize {
    let (k, cin, cout) = (w.kernel, w.cin, w.cout);
    let mut bad = 0;
    let image_base = n * input.height * input.width;
    for ox0 in (0..out.width).step_by(PIXEL_BLOCK) {
        let block = PIXEL_BLOCK.min(out.width - ox0);
        let acc = &mut dst_row[ox0 * cout..(ox0 + block) * cout];
        for px in acc.chunks_exact_mut(cout) {
            px.copy_from_slice(&w.bias);
        }
        for ky in 0..k {
            let Some(iy) = map.source(oy, ky, input.height) else {
                continue;
            };
            for kx in 0..k {
                let mut src = [None; PIXEL_BLOCK];
                for (p, s) in src.iter_mut().enumerate().take(block) {
                    *s = map.source(ox0 + p, kx, input.width).map(|ix| (image_base + iy * input.width + ix) * input.stride + input.offset);
                }
                if src.iter().all(Option::is_none) {
                    continue;
                }
                let tap = &w.taps[(ky * k + kx) * cin * cout..][..cin * cout];
                for (ci, wrow) in tap.chunks_exact(cout).enumerate() {
                    for (p, px) in acc.chunks_exact_mut(cout).enumerate() {
                        if let Some(base) = src[p] {
                            let a = input.data[base + ci];
                            for (o, wv) in px.iter_mut().zip(wrow) {
                                *o += a * wv;
                            }
                        }
                    }
                }
            }
        }
        for (p, px) in acc.chunks_exact_mut(cout).enumerate() {
            if oy >= out.valid.0 || ox0 + p >= out.valid.1 {
                px.fill(0.0);
                continue;
            }
            bad += px.iter().filter(|v| !v.is_finite()).count();
            if out.relu {
                px.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
    }
    bad
}
