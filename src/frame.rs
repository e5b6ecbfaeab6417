//! Frames in and pictures out: 8-bit RGB to the net's input as the model file declares, depth maps
//! through the "hot" colormap, HVO class maps in the paper's colours, and overlays.

use crate::error::{Error, Result};
use crate::model::{ColorOrder, InputMap, ModelMeta, Normalize};

/// Paper colours: H(orizontal) red, V(ertical) yellow, O(ther) blue.
pub const HVO_COLORS: [[u8; 3]; 3] = [[255, 0, 0], [255, 255, 0], [0, 0, 255]];

/// Colour of an unknown pixel (a numerical fault): black, so it never reads as any class.
pub const UNKNOWN_COLOR: [u8; 3] = [0, 0, 0];

/// The class of a pixel whose logits were not all finite: not H, not V, not O, but "the engine
/// does not know". Class maps never say H (safe to land) where a NaN or infinity was computed.
pub const CLASS_UNKNOWN: u8 = 255;

/// What one run writes.
pub enum Output<'a> {
    /// `[batch, H, W, Cout]` f32: logits (probabilities with softmax), or depth.
    F32(&'a mut [f32]),
    /// `[batch, H, W]` class indices, the argmax over the channels (first on ties), or
    /// [`CLASS_UNKNOWN`] where a logit was not finite.
    Classes(&'a mut [u8]),
}

impl Output<'_> {
    /// Makes the output unusable after a numerical fault: every value NaN, every class unknown, so
    /// that a caller who ignores the error still cannot read it as a result.
    pub fn poison(&mut self) {
        match self {
            Output::F32(y) => y.fill(f32::NAN),
            Output::Classes(y) => y.fill(CLASS_UNKNOWN),
        }
    }

    /// The same buffer, borrowed again for a shorter time (to hand on without giving it up).
    pub fn reborrow(&mut self) -> Output<'_> {
        match self {
            Output::F32(y) => Output::F32(y),
            Output::Classes(y) => Output::Classes(y),
        }
    }

    /// Whether it receives classes.
    pub fn is_classes(&self) -> bool {
        matches!(self, Output::Classes(_))
    }
}

/// Luma weights (ITU-R BT.601) that make the grey channel of a `gray` model from RGB.
pub const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// Whether RGB8 frames alone feed the model: its inputs are `rgb` or `gray` (grey = luma).
pub fn takes_rgb8(meta: &ModelMeta) -> bool {
    matches!(meta.inputs[..], [InputMap::Rgb] | [InputMap::Gray])
}

/// Largest span of RGB8 frames accepted (1 TiB): a larger one cannot be a real buffer (it
/// exceeds the user address space of current 64-bit systems), so its stride is a mistake.
pub const MAX_RGB8_SPAN: usize = 1 << 40;

/// Bytes a buffer of `frames` RGB8 frames of `height` rows must hold at `row_stride` bytes per
/// row: every row but the last at full stride, the last `width * 3` bytes. Overflow-checked, and
/// at most [`MAX_RGB8_SPAN`].
pub fn rgb8_span(height: usize, width: usize, frames: usize, row_stride: usize) -> Result<usize> {
    let row = width * 3;
    if row_stride < row {
        return Err(Error::InvalidArgument(format!("row stride must be at least {row} bytes (width {width} x 3), found {row_stride}")));
    }
    let rows = height * frames;
    row_stride.checked_mul(rows.saturating_sub(1)).and_then(|b| b.checked_add(row)).filter(|&b| b <= MAX_RGB8_SPAN).ok_or_else(|| {
        Error::InvalidArgument(format!(
            "row stride {row_stride} x {rows} rows overflows the address space (a frame buffer spans at most {MAX_RGB8_SPAN} bytes)"
        ))
    })
}

/// [`rgb8_span`], and an error unless a caller's buffer of `len` bytes holds it.
pub fn check_rgb8(len: usize, height: usize, width: usize, frames: usize, row_stride: usize) -> Result<usize> {
    let needed = rgb8_span(height, width, frames, row_stride)?;
    if len < needed {
        return Err(Error::InvalidArgument(format!(
            "rgb buffer: expected at least {needed} bytes ({} rows at a stride of {row_stride}), found {len}",
            height * frames
        )));
    }
    Ok(needed)
}

/// Copies rows of `row_bytes` at `row_stride` into `dst` back to back.
pub fn compact_rows(src: &[u8], row_stride: usize, row_bytes: usize, dst: &mut [u8]) {
    for (i, row) in dst.chunks_exact_mut(row_bytes).enumerate() {
        row.copy_from_slice(&src[i * row_stride..][..row_bytes]);
    }
}

/// Writes one RGB8 frame (`height` rows of `row_stride` bytes, 3 bytes a pixel) into the first
/// channels of an NHWC image with `channels` channels, normalised as `meta` declares: three for
/// an `rgb` model, one (the luma of the normalised colours) for a `gray` one.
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
    let gray = meta.gray_input();
    for y in 0..height {
        let row = &rgb[y * row_stride..][..width * 3];
        for (x, px) in row.chunks_exact(3).enumerate() {
            let at = (y * width + x) * channels;
            if gray {
                // Luma of the frame's own R, G, B (the colour order does not matter), as the GPU kernel.
                let v = [0, 1, 2].map(|c| (px[c] as f32 - lo) / range);
                dst[at] = LUMA[0] * v[0] + LUMA[1] * v[1] + LUMA[2] * v[2];
            } else {
                let v = order.map(|c| (px[c] as f32 - lo) / range);
                dst[at..at + 3].copy_from_slice(&v);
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

/// Colour of depth pixels that are not a depth (negative, zero or not finite: a net out of its domain).
pub const NO_DEPTH_COLOR: [u8; 3] = [0, 230, 230];

/// Depth in metres `[h, w]` as RGB8 for people: "hot" from the frame's nearest to its farthest
/// valid depth (near dark), a scale bar down the right edge labelled with both ends in metres, and
/// pixels that are not a depth (negative, zero, not finite) in [`NO_DEPTH_COLOR`]. Returns the
/// picture and how many pixels were not a depth.
pub fn depth_picture_m(depth: &[f32], h: usize, w: usize) -> (Vec<u8>, usize) {
    let valid = |v: f32| v.is_finite() && v > 0.0;
    let (lo, hi) = depth.iter().filter(|v| valid(**v)).fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    let range = if hi > lo { hi - lo } else { 1.0 };
    let mut bad = 0;
    let mut img: Vec<u8> = depth
        .iter()
        .flat_map(|&v| {
            if valid(v) {
                hot((v - lo) / range)
            } else {
                bad += 1;
                NO_DEPTH_COLOR
            }
        })
        .collect();
    if lo.is_finite() && h >= 40 && w >= 48 {
        use crate::picture::{fill, text, text_width, TEXT_HEIGHT};
        // The bar: far at the top, near at the bottom, 6 pixels wide, inset from the edge.
        let (x0, top, bottom) = (w as i64 - 10, TEXT_HEIGHT + 6, h as i64 - TEXT_HEIGHT - 6);
        fill(&mut img, h, w, (x0 - 1, top - 1, x0 + 7, bottom + 1), [0, 0, 0]);
        for y in top..bottom {
            let t = (bottom - 1 - y) as f32 / (bottom - top - 1).max(1) as f32;
            fill(&mut img, h, w, (x0, y, x0 + 6, y + 1), hot(t));
        }
        let metres = |v: f32| if v < 100.0 { format!("{v:.1}m") } else { format!("{v:.0}m") };
        let (far, near) = (metres(hi), metres(lo));
        text(&mut img, h, w, w as i64 - 2 - text_width(&far), 2, &far, [255, 255, 255]);
        text(&mut img, h, w, w as i64 - 2 - text_width(&near), h as i64 - TEXT_HEIGHT - 2, &near, [255, 255, 255]);
    }
    (img, bad)
}

/// Class of each pixel of `[H*W, channels]` logits (first on ties), [`CLASS_UNKNOWN`] where a
/// logit is NaN or infinite (an argmax over NaN would say class 0, H).
pub fn classes(logits: &[f32], channels: usize) -> impl Iterator<Item = u8> + '_ {
    logits.chunks_exact(channels).map(|px| if px.iter().all(|v| v.is_finite()) { crate::compare::argmax(px) as u8 } else { CLASS_UNKNOWN })
}

/// Colours of a hazard model's classes: other (dark grey), water (blue), avoid (magenta).
pub const HAZARD_COLORS: [[u8; 3]; 3] = [[60, 60, 60], [30, 110, 255], [255, 0, 200]];

/// Class logits `[H*W, 3]` as RGB8 in `colors` (unknown pixels black).
pub fn class_picture(logits: &[f32], colors: &[[u8; 3]; 3]) -> Vec<u8> {
    classes(logits, 3).flat_map(|c| colors.get(c as usize).copied().unwrap_or(UNKNOWN_COLOR)).collect()
}

/// HVO logits `[H*W, 3]` as RGB8 in the paper's colours (unknown pixels black).
pub fn hvo_picture(logits: &[f32]) -> Vec<u8> {
    classes(logits, 3).flat_map(|c| HVO_COLORS.get(c as usize).copied().unwrap_or(UNKNOWN_COLOR)).collect()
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
        // A grey model takes the luma of the frame's colours.
        let gray = ModelMeta::new(Arch::Small, Task::Hvo, 1);
        assert!(takes_rgb8(&gray) && !takes_rgb8(&ModelMeta::new(Arch::Small, Task::Hvo, 4)));
        let mut g = [0.0; 2];
        normalize_rgb8(&gray, &rgb, 1, 2, 6, 1, &mut g);
        assert!((g[0] - (0.587 * 0.2 + 0.114)).abs() < 1e-6 && (g[1] - (0.299 * 10.0 + 0.587 * 20.0 + 0.114 * 30.0) / 255.0).abs() < 1e-6);
    }

    #[test]
    fn rgb8_spans_are_checked_for_overflow() {
        assert_eq!(rgb8_span(2, 4, 1, 12).unwrap(), 24);
        assert_eq!(rgb8_span(2, 4, 2, 20).unwrap(), 20 * 3 + 12);
        assert!(rgb8_span(2, 4, 1, 11).unwrap_err().to_string().contains("at least 12"));
        assert!(rgb8_span(240, 320, 1, usize::MAX / 100).unwrap_err().to_string().contains("overflows"));
        assert!(rgb8_span(240, 320, 1, 1 << 58).is_err());
    }

    #[test]
    fn colormaps() {
        assert_eq!(hot(0.0), [0, 0, 0]);
        assert_eq!(hot(1.0), [255, 255, 255]);
        assert_eq!(depth_picture(&[0.0, 1.0])[..3], [0, 0, 0]);
        assert_eq!(hvo_picture(&[0.0, 1.0, 0.5, 9.0, 0.0, 0.0]), vec![255, 255, 0, 255, 0, 0]);
        // NaN or infinite logits are unknown (black), never H (red): an argmax would pick index 0.
        assert_eq!(hvo_picture(&[f32::NAN, 1.0, 0.5, f32::INFINITY, 0.0, 0.0]), vec![0, 0, 0, 0, 0, 0]);
        assert_eq!(classes(&[f32::NAN, 0.0, 0.0, 1.0, 0.0, 0.0], 3).collect::<Vec<_>>(), [CLASS_UNKNOWN, 0]);
        assert_eq!(blend(&[0, 100], &[200, 100], 0.5), vec![100, 100]);
    }
}
