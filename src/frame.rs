//! Frames in and pictures out: 8-bit RGB to the net's input as the model file declares, depth maps
//! through the "hot" colormap, HVO class maps in the paper's colours, and overlays.

use crate::model::{ColorOrder, ModelMeta, Normalize};

/// Paper colours: H(orizontal) red, V(ertical) yellow, O(ther) blue.
pub const HVO_COLORS: [[u8; 3]; 3] = [[255, 0, 0], [255, 255, 0], [0, 0, 255]];

/// Writes one RGB8 frame (`height` rows of `row_stride` bytes, 3 bytes a pixel) into the first three
/// channels of an NHWC image with `channels` channels, normalised as `meta` declares.
pub fn normalize_rgb8(meta: &ModelMeta, rgb: &[u8], height: usize, width: usize, row_stride: usize, channels: usize, dst: &mut [f32]) {
    let (lo, hi) = match meta.normalize {
        Normalize::Div255 => (0.0, 255.0),
        Normalize::MinMaxFrame => {
            let rows = (0..height).map(|y| &rgb[y * row_stride..][..width * 3]);
            let (lo, hi) = rows.flatten().fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            // A flat frame has no range: map it to 0 rather than divide by zero.
            (lo as f32, if hi > lo { hi as f32 } else { lo as f32 + 1.0 })
        }
    };
    // Divide rather than multiply by a reciprocal: bit-identical to the reference's `x / 255`.
    let range = hi - lo;
    let order = match meta.color_order {
        ColorOrder::Rgb => [0, 1, 2],
        ColorOrder::Bgr => [2, 1, 0],
    };
    for y in 0..height {
        let row = &rgb[y * row_stride..][..width * 3];
        for (x, px) in row.chunks_exact(3).enumerate() {
            let d = &mut dst[(y * width + x) * channels..][..3];
            for c in 0..3 {
                d[c] = (px[order[c]] as f32 - lo) / range;
            }
        }
    }
}

/// Matplotlib's "hot": black -> red -> yellow -> white as `t` goes 0 -> 1.
pub fn hot(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let ramp = |a: f32, b: f32| (((t - a) / (b - a)).clamp(0.0, 1.0) * 255.0).round() as u8;
    [ramp(0.0, 0.365), ramp(0.365, 0.746), ramp(0.746, 1.0)]
}

/// One depth map `[H*W]` as RGB8, per-frame min-max through "hot": near (small) is dark.
pub fn depth_picture(depth: &[f32]) -> Vec<u8> {
    let (lo, hi) = depth.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let range = if hi > lo { hi - lo } else { 1.0 };
    depth.iter().flat_map(|&v| hot((v - lo) / range)).collect()
}

/// Class of each pixel of `[H*W, channels]` logits (first on ties).
pub fn classes(logits: &[f32], channels: usize) -> impl Iterator<Item = usize> + '_ {
    logits.chunks_exact(channels).map(crate::compare::argmax)
}

/// HVO logits `[H*W, 3]` as RGB8 in the paper's colours.
pub fn hvo_picture(logits: &[f32]) -> Vec<u8> {
    classes(logits, 3).flat_map(|c| HVO_COLORS[c]).collect()
}

/// `over` blended onto `frame` (both RGB8), `alpha` of `over`.
pub fn blend(frame: &[u8], over: &[u8], alpha: f32) -> Vec<u8> {
    frame.iter().zip(over).map(|(&f, &o)| (f as f32 * (1.0 - alpha) + o as f32 * alpha).round() as u8).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ModelMeta, Task};
    use crate::net::Arch;

    #[test]
    fn normalisation_follows_the_model_file() {
        let mut meta = ModelMeta::new(Arch::Small, Task::Hvo, 3);
        let rgb = [0u8, 51, 255, 10, 20, 30];
        let mut out = [0.0; 6];
        normalize_rgb8(&meta, &rgb, 1, 2, 6, 3, &mut out);
        assert_eq!(out, [0.0, 0.2, 1.0, 10.0 / 255.0, 20.0 / 255.0, 30.0 / 255.0]);
        meta.color_order = ColorOrder::Bgr;
        meta.normalize = Normalize::MinMaxFrame;
        normalize_rgb8(&meta, &rgb, 1, 2, 6, 3, &mut out);
        assert_eq!(out, [1.0, 0.2, 0.0, 30.0 / 255.0, 20.0 / 255.0, 10.0 / 255.0]);
        // Row stride with padding bytes, into a 4-channel input: channel 3 untouched.
        let padded = [1u8, 2, 3, 99, 4, 5, 6, 99];
        let mut four = [7.0; 8];
        meta.normalize = Normalize::Div255;
        meta.color_order = ColorOrder::Rgb;
        normalize_rgb8(&meta, &padded, 2, 1, 4, 4, &mut four);
        assert_eq!(four[3], 7.0);
        assert_eq!(four[4], 4.0 / 255.0);
    }

    #[test]
    fn colormaps() {
        assert_eq!(hot(0.0), [0, 0, 0]);
        assert_eq!(hot(1.0), [255, 255, 255]);
        assert_eq!(depth_picture(&[0.0, 1.0])[..3], [0, 0, 0]);
        assert_eq!(hvo_picture(&[0.0, 1.0, 0.5, 9.0, 0.0, 0.0]), vec![255, 255, 0, 255, 0, 0]);
        assert_eq!(blend(&[0, 100], &[200, 100], 0.5), vec![100, 100]);
    }
}
