//! Camera effects, drawn per frame from the effects seed: resampling (the image rendered at
//! another resolution and resized), exposure, white balance, vignetting, defocus and motion blur,
//! chromatic aberration, sensor noise, a tone curve and gamma, JPEG compression (quality 40-95,
//! encoded and decoded in memory). Labels and depth never pass through here.

use super::math::luma;
use crate::synth::world::Rng;

/// The effects of one frame.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Effects {
    /// RGB render scale relative to the frame (1 = same size).
    pub scale: f64,
    /// Exposure bias, stops, relative to the auto-exposure.
    pub ev: f64,
    /// Per-channel white-balance gains.
    pub wb: [f64; 3],
    /// Vignetting strength.
    pub vignette: f64,
    /// Defocus blur, Gaussian sigma in pixels (0 = sharp).
    pub defocus: f64,
    /// Motion blur length in pixels and its angle.
    pub motion: (f64, f64),
    /// Lateral chromatic aberration, pixels at the corner.
    pub aberration: f64,
    /// Shot-noise gain and read-noise sigma (linear units).
    pub noise: (f64, f64),
    /// Display gamma.
    pub gamma: f64,
    /// Filmic tone curve (else a plain clip).
    pub filmic: bool,
    /// Saturation multiplier.
    pub saturation: f64,
    /// S-curve contrast (0 = none).
    pub contrast: f64,
    /// JPEG quality, if compressed.
    pub jpeg: Option<u8>,
    /// Noise seed.
    pub seed: u64,
}

impl Effects {
    /// A draw from `seed`.
    pub fn draw(seed: u64) -> Effects {
        let mut r = Rng::new(seed ^ 0xEFFE_C750);
        let scale = if r.chance(0.35) { r.range(0.55, 1.3) } else { 1.0 };
        let ev = (r.f() + r.f() - 1.0) * 0.8;
        let temp = (r.f() + r.f() - 1.0) * 0.12;
        let tint = (r.f() - 0.5) * 0.06;
        let wb = [1.0 + temp, 1.0 + tint, 1.0 - temp];
        let vignette = if r.chance(0.7) { r.range(0.0, 0.5) } else { 0.0 };
        let defocus = if r.chance(0.3) { r.range(0.3, 1.4) } else { 0.0 };
        let motion = if r.chance(0.15) { (r.range(1.0, 5.0), r.range(0.0, std::f64::consts::PI)) } else { (0.0, 0.0) };
        let aberration = if r.chance(0.2) { r.range(0.3, 1.2) } else { 0.0 };
        let noise = (r.range(0.0002, 0.004), r.range(0.0005, 0.006));
        let gamma = r.range(1.8, 2.4);
        let filmic = r.chance(0.6);
        let saturation = r.range(0.7, 1.15);
        let contrast = r.range(0.0, 0.6);
        let jpeg = r.chance(0.7).then(|| r.range(40.0, 96.0) as u8);
        Effects { scale, ev, wb, vignette, defocus, motion, aberration, noise, gamma, filmic, saturation, contrast, jpeg, seed: r.bits() }
    }

    /// No effects at all (tests).
    pub fn none() -> Effects {
        Effects {
            scale: 1.0,
            ev: 0.0,
            wb: [1.0; 3],
            vignette: 0.0,
            defocus: 0.0,
            motion: (0.0, 0.0),
            aberration: 0.0,
            noise: (0.0, 0.0),
            gamma: 2.2,
            filmic: false,
            saturation: 1.0,
            contrast: 0.0,
            jpeg: None,
            seed: 0,
        }
    }
}

/// Resizes a linear RGB image (bilinear, with an area pre-filter when shrinking).
pub fn resize(src: &[f32], (sh, sw): (usize, usize), (h, w): (usize, usize)) -> Vec<f32> {
    let mut src = src.to_vec();
    let (mut sh, mut sw) = (sh, sw);
    // Halve while more than twice as large.
    while sh >= 2 * h && sw >= 2 * w {
        let (nh, nw) = (sh / 2, sw / 2);
        let mut d = vec![0f32; nh * nw * 3];
        for y in 0..nh {
            for x in 0..nw {
                for c in 0..3 {
                    let s = |yy: usize, xx: usize| src[((2 * y + yy) * sw + 2 * x + xx) * 3 + c];
                    d[(y * nw + x) * 3 + c] = 0.25 * (s(0, 0) + s(0, 1) + s(1, 0) + s(1, 1));
                }
            }
        }
        src = d;
        sh = nh;
        sw = nw;
    }
    let mut out = vec![0f32; h * w * 3];
    let (fy, fx) = (sh as f64 / h as f64, sw as f64 / w as f64);
    let blur = fx > 1.0;
    for y in 0..h {
        for x in 0..w {
            let (sy, sx) = (((y as f64 + 0.5) * fy - 0.5).max(0.0), ((x as f64 + 0.5) * fx - 0.5).max(0.0));
            for c in 0..3 {
                out[(y * w + x) * 3 + c] = if blur { tent(&src, sh, sw, sy, sx, c, fy.max(fx)) } else { bilinear(&src, sh, sw, sy, sx, c) };
            }
        }
    }
    out
}

fn bilinear(img: &[f32], h: usize, w: usize, y: f64, x: f64, c: usize) -> f32 {
    let (x0, y0) = ((x.floor() as usize).min(w - 1), (y.floor() as usize).min(h - 1));
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let g = |yy: usize, xx: usize| img[(yy * w + xx) * 3 + c];
    let top = g(y0, x0) + (g(y0, x1) - g(y0, x0)) * fx;
    let bottom = g(y1, x0) + (g(y1, x1) - g(y1, x0)) * fx;
    top + (bottom - top) * fy
}

fn tent(img: &[f32], h: usize, w: usize, y: f64, x: f64, c: usize, r: f64) -> f32 {
    let (mut s, mut n) = (0.0f32, 0.0f32);
    let k = r.ceil() as i64;
    for dy in -k..=k {
        for dx in -k..=k {
            let (yy, xx) = (y.round() as i64 + dy, x.round() as i64 + dx);
            if yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64 {
                continue;
            }
            let wgt = ((1.0 - (yy as f64 - y).abs() / (r + 0.5)).max(0.0) * (1.0 - (xx as f64 - x).abs() / (r + 0.5)).max(0.0)) as f32;
            s += img[(yy as usize * w + xx as usize) * 3 + c] * wgt;
            n += wgt;
        }
    }
    if n > 0.0 {
        s / n
    } else {
        bilinear(img, h, w, y, x, c)
    }
}

fn gaussian(img: &mut [f32], h: usize, w: usize, sigma: f64) {
    let r = (sigma * 2.5).ceil() as i64;
    let k: Vec<f32> = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32).collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let mut tmp = vec![0f32; img.len()];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0.0;
                for (i, kv) in k.iter().enumerate() {
                    let xx = (x as i64 + i as i64 - r).clamp(0, w as i64 - 1) as usize;
                    s += img[(y * w + xx) * 3 + c] * kv;
                }
                tmp[(y * w + x) * 3 + c] = s;
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0.0;
                for (i, kv) in k.iter().enumerate() {
                    let yy = (y as i64 + i as i64 - r).clamp(0, h as i64 - 1) as usize;
                    s += tmp[(yy * w + x) * 3 + c] * kv;
                }
                img[(y * w + x) * 3 + c] = s;
            }
        }
    }
}

fn motion(img: &mut [f32], h: usize, w: usize, len: f64, angle: f64) {
    let taps = (len.ceil() as usize * 2 + 1).max(3);
    let (dx, dy) = (angle.cos() * len, angle.sin() * len);
    let src = img.to_vec();
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0.0;
                for t in 0..taps {
                    let f = t as f64 / (taps - 1) as f64 - 0.5;
                    let (sx, sy) = ((x as f64 + f * dx).clamp(0.0, (w - 1) as f64), (y as f64 + f * dy).clamp(0.0, (h - 1) as f64));
                    s += bilinear(&src, h, w, sy, sx, c);
                }
                img[(y * w + x) * 3 + c] = s / taps as f32;
            }
        }
    }
}

/// Turns a linear radiance image into the camera's 8-bit RGB.
pub fn develop(mut img: Vec<f32>, (h, w): (usize, usize), fx: &Effects) -> Vec<u8> {
    let mut rng = Rng::new(fx.seed);
    // Auto-exposure on the mean log luminance (the brightest 1 % ignored), then the bias.
    let mut lums: Vec<f32> = img.chunks(3).map(|p| luma([p[0] as f64, p[1] as f64, p[2] as f64]) as f32).collect();
    let k = lums.len() * 99 / 100;
    let last = lums.len() - 1;
    lums.select_nth_unstable_by(k.min(last), |a, b| a.total_cmp(b));
    let kept = &lums[..k.max(1)];
    let mean_log = kept.iter().map(|&l| (l.max(1e-4) as f64).ln()).sum::<f64>() / kept.len() as f64;
    let gain = (0.16 / mean_log.exp()).clamp(0.05, 40.0) * 2f64.powf(fx.ev);
    let (cy, cx) = (h as f64 / 2.0, w as f64 / 2.0);
    let rmax2 = cx * cx + cy * cy;
    for y in 0..h {
        for x in 0..w {
            let r2 = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)) / rmax2;
            let v = 1.0 - fx.vignette * r2 * (0.5 + 0.5 * r2);
            let i = (y * w + x) * 3;
            for c in 0..3 {
                img[i + c] = (img[i + c] as f64 * gain * fx.wb[c] * v) as f32;
            }
        }
    }
    if fx.aberration > 0.0 {
        let src = img.clone();
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = ((x as f64 + 0.5 - cx) / cx, (y as f64 + 0.5 - cy) / cy);
                for (c, sgn) in [(0usize, 1.0), (2usize, -1.0)] {
                    let sx = (x as f64 + sgn * fx.aberration * dx).clamp(0.0, (w - 1) as f64);
                    let sy = (y as f64 + sgn * fx.aberration * dy).clamp(0.0, (h - 1) as f64);
                    img[(y * w + x) * 3 + c] = bilinear(&src, h, w, sy, sx, c);
                }
            }
        }
    }
    if fx.defocus > 0.0 {
        gaussian(&mut img, h, w, fx.defocus);
    }
    if fx.motion.0 > 0.0 {
        motion(&mut img, h, w, fx.motion.0, fx.motion.1);
    }
    // Sensor noise: shot noise (variance proportional to the signal) and read noise; a little of
    // it shared by the three channels.
    let (shot, read) = fx.noise;
    let gauss = |rng: &mut Rng| (rng.f() + rng.f() + rng.f() + rng.f() - 2.0) * 1.732;
    let mut out = vec![0u8; h * w * 3];
    for (i, px) in img.chunks(3).enumerate() {
        let common = gauss(&mut rng);
        let l = luma([px[0] as f64, px[1] as f64, px[2] as f64]);
        let mut v = [0f64; 3];
        for c in 0..3 {
            let s = (px[c] as f64).max(0.0);
            let sigma = (shot * s + read * read).sqrt();
            v[c] = s + sigma * (0.6 * gauss(&mut rng) + 0.4 * common);
        }
        // Saturation around the luma, then the tone curve and gamma.
        for c in 0..3 {
            let x = (l + (v[c] - l) * fx.saturation).max(0.0);
            let t = if fx.filmic { (x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14) * 1.15 } else { x };
            let g = t.clamp(0.0, 1.0).powf(1.0 / fx.gamma);
            let g = g + fx.contrast * (g * g * (3.0 - 2.0 * g) - g);
            out[i * 3 + c] = (g * 255.0).round() as u8;
        }
    }
    if let Some(q) = fx.jpeg {
        out = jpeg(&out, h, w, q).unwrap_or(out);
    }
    out
}

/// JPEG-compresses and decodes an RGB8 image in memory.
fn jpeg(rgb: &[u8], h: usize, w: usize, quality: u8) -> Option<Vec<u8>> {
    let mut bytes = Vec::new();
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality);
    enc.encode(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8).ok()?;
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg).ok()?;
    let img = img.into_rgb8();
    (img.width() as usize == w && img.height() as usize == h).then(|| img.into_raw())
}
