//! Reference 2x2 max pool, stride 2.

use super::conv::View;

/// Max of each 2x2 window into a dense `[batch, height/2, width/2, channels]` buffer.
pub fn max_pool_2x2(input: View<'_>, channels: usize, dst: &mut [f32]) {
    let (oh, ow) = (input.height / 2, input.width / 2);
    for (i, px) in dst.chunks_exact_mut(channels).enumerate() {
        let (n, oy, ox) = (i / (oh * ow), i / ow % oh, i % ow);
        let at = |dy: usize, dx: usize| {
            let p = n * input.height * input.width + (2 * oy + dy) * input.width + 2 * ox + dx;
            &input.data[p * input.stride + input.offset..][..channels]
        };
        let (a, b, c, d) = (at(0, 0), at(0, 1), at(1, 0), at(1, 1));
        for ch in 0..channels {
            px[ch] = a[ch].max(b[ch]).max(c[ch].max(d[ch]));
        }
    }
}
