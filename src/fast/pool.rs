//! 2x2 max pool, stride 2, straight into the output slice, rows spread over the threads.

use super::conv::Io;
use crate::threads::RowPool;

/// Max of each 2x2 window of the input slice into the output slice.
pub fn max_pool_2x2(pool: &RowPool, io: &Io, channels: usize) {
    let (oh, ow) = io.out_size;
    let (ih, iw) = io.in_size;
    pool.for_each_row(io.batch * oh, &|row| {
        let (n, oy) = (row / oh, row % oh);
        for ox in 0..ow {
            let at = |dy: usize, dx: usize| {
                let p = (n * ih + 2 * oy + dy) * iw + 2 * ox + dx;
                // SAFETY: the window lies inside the input (its sides are twice the output's).
                unsafe { std::slice::from_raw_parts(io.src.base.add(p * io.src.stride + io.src.offset), channels) }
            };
            let (a, b, c, d) = (at(0, 0), at(0, 1), at(1, 0), at(1, 1));
            let p = (n * oh + oy) * ow + ox;
            // SAFETY: pixel p of the output slice; this row's item is its only writer.
            let dst = unsafe { std::slice::from_raw_parts_mut(io.dst.base.add(p * io.dst.stride + io.dst.offset), channels) };
            for ch in 0..channels {
                dst[ch] = a[ch].max(b[ch]).max(c[ch].max(d[ch]));
            }
        }
    });
}
