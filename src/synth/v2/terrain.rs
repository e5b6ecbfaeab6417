//! The terrain of a v2 scene: a height grid over [`TERRAIN_HALF`] metres around the origin
//! (hills, undulation, flattened in towns, carved flat to the water level in water), blending at
//! its edge into a level far plane that runs to the horizon. Rays march the grid with steps bounded
//! by its steepest slope (so they never step through it), then meet the far plane.

use super::layout::{flatten, Layout};
use super::math::{lerp, norm, smooth, V3};
use super::noise::{fbm, value};
use crate::synth::world::Rng;

/// Half the side of the height grid, metres.
pub const TERRAIN_HALF: f64 = 1600.0;
/// Height grid spacing.
const STEP: f64 = 8.0;

/// Heights.
pub struct Terrain {
    n: usize,
    h: Vec<f32>,
    /// Lowest and highest height.
    pub range: (f64, f64),
    /// Steepest slope of the grid (rise over run).
    pub slope: f64,
    /// Height of the far plane.
    pub far: f64,
    /// Water surface height.
    pub level: f64,
}

impl Terrain {
    /// The terrain of `layout`.
    pub fn new(rng: &mut Rng, layout: &Layout, level: f64) -> Terrain {
        let seed = rng.bits() as u32;
        let hills = if rng.chance(0.3) { rng.range(0.0, 4.0) } else { rng.range(3.0, 40.0) };
        let hill_size = rng.range(250.0, 900.0);
        let undulation = rng.range(0.3, 2.5);
        let (gx, gy) = (rng.range(-0.015, 0.015), rng.range(-0.015, 0.015));
        let n = (2.0 * TERRAIN_HALF / STEP) as usize + 1;
        let mean = 1.0 + 0.5 * hills + 0.5 * undulation;
        let far = level + mean;
        let mut h = vec![0.0f32; n * n];
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (i as f64 * STEP - TERRAIN_HALF, j as f64 * STEP - TERRAIN_HALF);
                let edge = smooth(TERRAIN_HALF - 400.0, TERRAIN_HALF - 16.0, x.abs().max(y.abs()));
                let u = layout.urban(x, y);
                let relief = hills * fbm(seed, x, y, hill_size, 3) + undulation * value(seed ^ 1, x / 45.0, y / 45.0);
                let tilt = (gx * x + gy * y + 0.015 * 2.0 * TERRAIN_HALF).max(0.0) * 0.3;
                let land = 1.0 + (relief + tilt) * flatten(u);
                let (sd, _) = layout.water(x, y);
                // Near water the land rises at most about 1 in 12 from the shore (soft minimum).
                let cone = 0.3 + 0.085 * sd.max(0.0);
                let k = 4.0;
                let soft = -((-k * land).exp() + (-k * cone).exp()).ln() / k;
                let carved = if sd <= 0.0 { level } else { level + soft.clamp(0.0, land) * smooth(0.0, 6.0, sd) };
                let z = lerp(carved, far, edge);
                h[j * n + i] = z as f32;
                lo = lo.min(z);
                hi = hi.max(z);
            }
        }
        let mut slope: f64 = 0.0;
        for j in 0..n - 1 {
            for i in 0..n - 1 {
                let z = h[j * n + i];
                slope = slope.max(((h[j * n + i + 1] - z).abs().max((h[(j + 1) * n + i] - z).abs())) as f64 / STEP);
            }
        }
        Terrain { n, h, range: (lo, hi), slope: slope * 1.5 + 0.01, far, level }
    }

    /// Level terrain at height 0 everywhere (tests).
    pub fn flat() -> Terrain {
        let n = 2;
        Terrain { n, h: vec![0.0; 4], range: (0.0, 0.0), slope: 0.0, far: 0.0, level: -100.0 }
    }

    /// Height at (x, y).
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        if self.n == 2 {
            return self.far;
        }
        let gx = (x + TERRAIN_HALF) / STEP;
        let gy = (y + TERRAIN_HALF) / STEP;
        let m = (self.n - 1) as f64;
        if !(0.0..m).contains(&gx) || !(0.0..m).contains(&gy) {
            return self.far;
        }
        let (i, j) = (gx as usize, gy as usize);
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let k = j * self.n + i;
        let (a, b, c, d) = (self.h[k] as f64, self.h[k + 1] as f64, self.h[k + self.n] as f64, self.h[k + self.n + 1] as f64);
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        top + (bottom - top) * fy
    }

    /// Unit normal at (x, y).
    pub fn normal(&self, x: f64, y: f64) -> V3 {
        let e = STEP * 0.5;
        let dx = (self.height(x + e, y) - self.height(x - e, y)) / (2.0 * e);
        let dy = (self.height(x, y + e) - self.height(x, y - e)) / (2.0 * e);
        if dx == 0.0 && dy == 0.0 {
            return [0.0, 0.0, 1.0];
        }
        norm([-dx, -dy, 1.0])
    }

    /// The first crossing of the ground along `o + t d`, t < t_max: its parameter.
    pub fn trace(&self, o: V3, d: V3, t_max: f64) -> Option<f64> {
        let horiz = (d[0] * d[0] + d[1] * d[1]).sqrt();
        // Leaving the grid's square.
        let exit = {
            let mut e = f64::INFINITY;
            for k in 0..2 {
                if d[k].abs() > 1e-15 {
                    let bound = if d[k] > 0.0 { TERRAIN_HALF } else { -TERRAIN_HALF };
                    e = e.min((bound - o[k]) / d[k]);
                }
            }
            e.max(0.0)
        };
        let (lo, hi) = self.range;
        let mut t = 0.0;
        if o[2] > hi {
            if d[2] >= 0.0 {
                return self.far_plane(o, d, t_max, exit);
            }
            t = (o[2] - hi) / -d[2];
        }
        let limit = exit.min(t_max);
        let rate = self.slope * horiz - d[2];
        let mut iterations = 0;
        while t < limit {
            let p = [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t];
            let gap = p[2] - self.height(p[0], p[1]);
            let eps = 0.002 + 2e-5 * t;
            if gap <= eps {
                return Some(t);
            }
            if rate <= 1e-9 || (p[2] > hi && d[2] >= 0.0) || (p[2] < lo - 1.0) {
                break;
            }
            t += (gap / rate).max(0.01 + 2e-4 * t);
            iterations += 1;
            if iterations > 2000 {
                break;
            }
        }
        self.far_plane(o, d, t_max, exit)
    }

    fn far_plane(&self, o: V3, d: V3, t_max: f64, exit: f64) -> Option<f64> {
        if d[2] >= 0.0 {
            // Below the far plane past the grid's edge (a valley looking up at the far ground).
            return (o[2] + d[2] * exit < self.far && exit < t_max).then_some(exit);
        }
        // The far plane runs to the horizon: every ray below it meets the ground, however far.
        let _ = t_max;
        let t = (self.far - o[2]) / d[2];
        Some(t.max(exit))
    }
}
