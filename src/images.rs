//! Image files in: PNG or JPEG decoded whole (a truncated file is an error, not a grey half),
//! converted to RGB8 and resized to the net's size.

use crate::error::{Error, Result};
use std::path::Path;

/// Largest image file read (a 4096x4096 PNG is well under it).
pub const MAX_IMAGE_FILE: u64 = 256 << 20;

/// A decoded frame at the net's size.
#[derive(Clone, Debug)]
pub struct Frame {
    /// RGB8, rows of `width * 3` bytes.
    pub rgb: Vec<u8>,
    /// `(height, width)` of the file when it was resized to fit the net, else `None`.
    pub resized_from: Option<(usize, usize)>,
}

/// Whether a JPEG's entropy-coded data ends: an end-of-image marker after its last start-of-scan.
/// Inside entropy-coded data 0xFF is always followed by 0x00 or a restart marker, so neither
/// marker can appear there by chance; the image crate's decoder fills a cut file with grey
/// instead of failing.
pub fn jpeg_complete(bytes: &[u8]) -> bool {
    let marker = |m: u8| bytes.windows(2).rposition(|w| w == [0xFF, m]);
    match (marker(0xDA), marker(0xD9)) {
        (Some(sos), Some(eoi)) => eoi > sos,
        _ => false,
    }
}

/// Decodes a PNG or JPEG held in memory to RGB8; `(rgb, height, width)`.
pub fn decode(bytes: &[u8]) -> std::result::Result<(Vec<u8>, usize, usize), String> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format().map_err(|e| e.to_string())?;
    // Bounded whatever the header claims: no side beyond the nets' own limit (4096) twice over,
    // no decoder allocation beyond 256 MiB (decompression bombs are errors).
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(2 * crate::net::MAX_SIDE as u32);
    limits.max_image_height = Some(2 * crate::net::MAX_SIDE as u32);
    limits.max_alloc = Some(256 << 20);
    reader.limits(limits);
    match reader.format() {
        Some(image::ImageFormat::Png) => {}
        Some(image::ImageFormat::Jpeg) => {
            if !jpeg_complete(bytes) {
                return Err("truncated JPEG: the image data ends before its end-of-image marker".into());
            }
        }
        _ => return Err("not a PNG or JPEG file".into()),
    }
    // The decoders are the image crate's dependencies: one has panicked on a crafted JPEG (found by
    // fuzz/fuzz_targets/image.rs, zune-jpeg 0.5.15, idct/scalar.rs:37), so their panics are contained.
    let img = crate::contain::contained(|| reader.decode())
        .map_err(|p| format!("the decoder failed on this file (corrupted?): {p}"))?
        .map_err(|e| e.to_string())?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((img.into_raw(), h, w))
}

/// Reads, decodes and (if it differs) resizes an image file to `height x width` (bilinear).
pub fn load(path: &Path, height: usize, width: usize) -> Result<Frame> {
    let bad = |message: String| Error::Image { path: path.into(), message };
    let (file, len) = crate::files::open_regular(path)?;
    if len > MAX_IMAGE_FILE {
        return Err(bad(format!("{len} bytes: more than the {MAX_IMAGE_FILE} bytes an image file may take")));
    }
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut std::io::Read::take(file, MAX_IMAGE_FILE), &mut bytes).map_err(|e| Error::io(path, e))?;
    let (rgb, h, w) = decode(&bytes).map_err(bad)?;
    fit(rgb, h, w, height, width)
}

/// An RGB8 image of `h x w` at `height x width`: as is when it has that size, else resized
/// (bilinear).
pub fn fit(rgb: Vec<u8>, h: usize, w: usize, height: usize, width: usize) -> Result<Frame> {
    if rgb.len() != h * w * 3 {
        return Err(Error::InvalidArgument(format!("an RGB8 image of {h}x{w} holds {} bytes, found {}", h * w * 3, rgb.len())));
    }
    if (h, w) == (height, width) {
        return Ok(Frame { rgb, resized_from: None });
    }
    let img = image::RgbImage::from_raw(w as u32, h as u32, rgb)
        .ok_or_else(|| Error::InvalidArgument(format!("an RGB8 image of {h}x{w} is too large to resize")))?;
    let resized = image::imageops::resize(&img, width as u32, height as u32, image::imageops::FilterType::Triangle);
    Ok(Frame { rgb: resized.into_raw(), resized_from: Some((h, w)) })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(name: &str) -> Vec<u8> {
        std::fs::read(format!("{}/examples/frames/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    }

    #[test]
    fn truncated_files_are_errors_whole_files_decode() {
        let jpg = frame("farm.jpg");
        assert!(jpeg_complete(&jpg));
        let (rgb, h, w) = decode(&jpg).unwrap();
        assert_eq!((rgb.len(), h, w), (480 * 640 * 3, 480, 640));
        for cut in [jpg.len() / 2, jpg.len() - 2, 1000] {
            let e = decode(&jpg[..cut]).unwrap_err();
            assert!(e.contains("truncated") || e.contains("end"), "cut at {cut}: {e}");
        }
        let png = frame("village.png");
        assert!(decode(&png).is_ok());
        for cut in [png.len() / 2, png.len() - 20, 40] {
            assert!(decode(&png[..cut]).is_err(), "PNG cut at {cut} decoded");
        }
        assert_eq!(decode(b"GIF89a\x01\x00").unwrap_err(), "not a PNG or JPEG file");
        // A JPEG the fuzzer found that makes the decoder panic (zune-jpeg 0.5.15): an error here.
        let crash = std::fs::read(format!("{}/fuzz/regressions/image/zune-jpeg-idct-panic", env!("CARGO_MANIFEST_DIR"))).unwrap();
        let e = decode(&crash[1..]).unwrap_err();
        assert!(e.contains("decoder failed"), "{e}");
        assert!(decode(b"").is_err());
    }

    #[test]
    fn frames_are_resized_to_the_net() {
        let f = fit(vec![7; 4 * 6 * 3], 4, 6, 8, 8).unwrap();
        assert_eq!((f.rgb.len(), f.resized_from), (8 * 8 * 3, Some((4, 6))));
        assert!(f.rgb.iter().all(|&v| v == 7));
        assert_eq!(fit(vec![1; 8 * 8 * 3], 8, 8, 8, 8).unwrap().resized_from, None);
        assert!(fit(vec![1; 5], 8, 8, 8, 8).is_err());
    }
}
