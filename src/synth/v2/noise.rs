//! Hash-based procedural noise: lattice hashes, value noise, fBm with a level of detail (octaves
//! finer than the pixel's footprint are replaced by their mean, so distant textures average out
//! as a camera would see them instead of aliasing), and cellular (Worley) noise.

/// A 32-bit hash of a lattice point.
#[inline]
pub fn hash(seed: u32, x: i32, y: i32) -> u32 {
    let mut h = seed ^ (x as u32).wrapping_mul(0x27d4_eb2d) ^ (y as u32).wrapping_mul(0x1656_67b1);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

/// [`hash`] as a number in [0, 1).
#[inline]
pub fn h01(seed: u32, x: i32, y: i32) -> f64 {
    hash(seed, x, y) as f64 * (1.0 / 4_294_967_296.0)
}

/// A hash of one integer, in [0, 1).
#[inline]
pub fn h1(seed: u32, k: u32) -> f64 {
    h01(seed, k as i32, 0x51ed_270b)
}

/// Smooth value noise in [0, 1) with features of size 1.
#[inline]
pub fn value(seed: u32, x: f64, y: f64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (xi, yi) = (xf as i64 as i32, yf as i64 as i32);
    let a = h01(seed, xi, yi);
    let b = h01(seed, xi.wrapping_add(1), yi);
    let c = h01(seed, xi, yi.wrapping_add(1));
    let d = h01(seed, xi.wrapping_add(1), yi.wrapping_add(1));
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Fractal value noise in about [0, 1): `octaves` octaves, the first of feature size `size`.
pub fn fbm(seed: u32, x: f64, y: f64, size: f64, octaves: u32) -> f64 {
    fbm_lod(seed, x, y, size, octaves, 0.0)
}

/// [`fbm`] with octaves finer than `footprint` (metres per pixel) faded to their mean.
pub fn fbm_lod(seed: u32, x: f64, y: f64, size: f64, octaves: u32, footprint: f64) -> f64 {
    let (mut sum, mut amp, mut total, mut s) = (0.0, 1.0, 0.0, size);
    for o in 0..octaves {
        // A feature shows fully when it spans 3 pixels or more, not at all under 1.
        let vis = ((s / footprint.max(1e-9) - 1.0) / 2.0).clamp(0.0, 1.0);
        if vis <= 0.0 {
            sum += 0.5 * amp;
        } else {
            let n = value(seed.wrapping_add(o * 0x9E37), x / s + o as f64 * 17.31, y / s - o as f64 * 9.71);
            sum += (0.5 + (n - 0.5) * vis) * amp;
        }
        total += amp;
        amp *= 0.5;
        s *= 0.5;
    }
    sum / total
}

/// How much of a feature of size `size` shows at `footprint` metres per pixel (0..1).
#[inline]
pub fn vis(size: f64, footprint: f64) -> f64 {
    ((size / footprint.max(1e-9) - 1.0) / 2.0).clamp(0.0, 1.0)
}

/// Cellular noise with cells of size 1: distances to the nearest and second-nearest feature
/// point and the nearest cell's hash.
pub fn worley(seed: u32, x: f64, y: f64) -> (f64, f64, u32) {
    let (xi, yi) = (x.floor() as i64 as i32, y.floor() as i64 as i32);
    let (mut d1, mut d2, mut id) = (f64::MAX, f64::MAX, 0u32);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let (cx, cy) = (xi.wrapping_add(dx), yi.wrapping_add(dy));
            let h = hash(seed, cx, cy);
            let px = cx as f64 + (h & 0xffff) as f64 / 65536.0;
            let py = cy as f64 + (h >> 16) as f64 / 65536.0;
            let d = (px - x) * (px - x) + (py - y) * (py - y);
            if d < d1 {
                d2 = d1;
                d1 = d;
                id = h;
            } else if d < d2 {
                d2 = d;
            }
        }
    }
    (d1.sqrt(), d2.sqrt(), id)
}

/// Coverage of a periodic stripe pattern along `x` (period `p`, lit for the fraction `duty` of
/// each period), box-filtered over `footprint`: 0..1, tending to `duty` when a period is smaller
/// than a pixel.
pub fn stripes(x: f64, p: f64, duty: f64, footprint: f64) -> f64 {
    let w = footprint.max(1e-6) / p;
    if w >= 1.0 {
        return duty;
    }
    // The integral of the square wave over [a, b] (in periods) divided by its length.
    let integral = |u: f64| u.floor() * duty + (u - u.floor()).min(duty);
    let u = x / p;
    (integral(u + 0.5 * w) - integral(u - 0.5 * w)) / w
}

/// Coverage of a band |x| < half (e.g. a painted line), box-filtered over `footprint`.
pub fn band(x: f64, half: f64, footprint: f64) -> f64 {
    let w = footprint.max(1e-6);
    let (a, b) = (x - 0.5 * w, x + 0.5 * w);
    ((b.min(half) - a.max(-half)).max(0.0)) / w
}
