//! Corruptions of the robustness evaluation (`eval --corrupt NAME:STRENGTH`): what real cameras do
//! to frames, at two strengths, applied to RGB8 frames before the net sees them. Deterministic:
//! the noise is seeded by the frame's index.

use crate::error::{Error, Result};

/// A corruption and its strength (1 mild, 2 strong).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Corruption {
    /// What it does.
    pub kind: Kind,
    /// 1 or 2.
    pub strength: u8,
}

/// The corruptions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Gaussian blur, sigma 1 / 2.5 pixels (defocus).
    Blur,
    /// Gaussian sensor noise, sigma 8 / 20 levels.
    Noise,
    /// JPEG at quality 30 / 10.
    Jpeg,
    /// Brightness x 1.5 / x 0.4 (over- and under-exposure).
    Brightness,
    /// Contrast x 0.6 / x 0.3 about the frame's mean.
    Contrast,
    /// Haze: 30 % / 60 % of a light grey.
    Fog,
}

/// Every kind, in the order of the tables.
pub const KINDS: [Kind; 6] = [Kind::Blur, Kind::Noise, Kind::Jpeg, Kind::Brightness, Kind::Contrast, Kind::Fog];

impl Kind {
    /// Its name in `--corrupt`.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Blur => "blur",
            Kind::Noise => "noise",
            Kind::Jpeg => "jpeg",
            Kind::Brightness => "brightness",
            Kind::Contrast => "contrast",
            Kind::Fog => "fog",
        }
    }
}

impl std::str::FromStr for Corruption {
    type Err = Error;
    fn from_str(s: &str) -> Result<Corruption> {
        let bad = || {
            Error::InvalidArgument(format!(
                "--corrupt: expected NAME:1 or NAME:2 with NAME one of blur, noise, jpeg, brightness, contrast, fog, found '{s}'"
            ))
        };
        let (name, strength) = s.split_once(':').ok_or_else(bad)?;
        let kind = KINDS.iter().copied().find(|k| k.name() == name).ok_or_else(bad)?;
        let strength = match strength {
            "1" => 1,
            "2" => 2,
            _ => return Err(bad()),
        };
        Ok(Corruption { kind, strength })
    }
}

impl std::fmt::Display for Corruption {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.kind.name(), self.strength)
    }
}

impl Corruption {
    /// Applies it in place to one `h x w` RGB8 frame; `seed` seeds the noise.
    pub fn apply(&self, rgb: &mut [u8], (h, w): (usize, usize), seed: u64) -> Result<()> {
        let strong = self.strength == 2;
        match self.kind {
            Kind::Blur => {
                let img = image::RgbImage::from_raw(w as u32, h as u32, rgb.to_vec())
                    .ok_or_else(|| Error::InvalidArgument("corrupt: frame size mismatch".into()))?;
                let out = image::imageops::blur(&img, if strong { 2.5 } else { 1.0 });
                rgb.copy_from_slice(&out.into_raw());
            }
            Kind::Noise => {
                let sigma = if strong { 20.0 } else { 8.0 };
                let mut s = crate::model::seeded::SplitMix64(seed ^ 0x4E01_5E00);
                for v in rgb.iter_mut() {
                    // Box-Muller from two uniforms.
                    let (u1, u2) = (s.uniform().max(1e-12), s.uniform());
                    let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                    *v = (*v as f64 + sigma * n).round().clamp(0.0, 255.0) as u8;
                }
            }
            Kind::Jpeg => {
                use image::ImageEncoder;
                let mut bytes = Vec::new();
                image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, if strong { 10 } else { 30 })
                    .write_image(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
                    .map_err(|e| Error::InvalidArgument(format!("corrupt: JPEG encode: {e}")))?;
                let (back, bh, bw) =
                    crate::images::decode(&bytes).map_err(|e| Error::InvalidArgument(format!("corrupt: JPEG decode: {e}")))?;
                if (bh, bw) != (h, w) {
                    return Err(Error::InvalidArgument("corrupt: JPEG changed the size".into()));
                }
                rgb.copy_from_slice(&back);
            }
            Kind::Brightness => {
                let f = if strong { 0.4 } else { 1.5 };
                rgb.iter_mut().for_each(|v| *v = (*v as f32 * f).round().clamp(0.0, 255.0) as u8);
            }
            Kind::Contrast => {
                let f = if strong { 0.3 } else { 0.6 };
                let mean = rgb.iter().map(|&v| v as f64).sum::<f64>() / rgb.len().max(1) as f64;
                rgb.iter_mut().for_each(|v| *v = (mean + (*v as f64 - mean) * f).round().clamp(0.0, 255.0) as u8);
            }
            Kind::Fog => {
                let a = if strong { 0.6 } else { 0.3 };
                rgb.iter_mut().for_each(|v| *v = (*v as f32 * (1.0 - a) + 210.0 * a).round().clamp(0.0, 255.0) as u8);
            }
        }
        Ok(())
    }
}
