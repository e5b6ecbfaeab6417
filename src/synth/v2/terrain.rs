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
    /// Distant hills beyond the grid: height scale (0 = a level far plane), feature size, seed.
    hills: (f64, f64, u32),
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
        // Distant hills or mountains on the horizon in 60 % of scenes.
        let far_hills = if rng.chance(0.6) {
            ((rng.range(20f64.ln(), 600f64.ln())).exp(), rng.range(2500.0, 7000.0), rng.bits() as u32)
        } else {
            (0.0, 1.0, 0)
        };
        Terrain { n, h, range: (lo, hi), slope: slope * 1.5 + 0.01, far, level, hills: far_hills }
    }

    /// Level terrain at height 0 everywhere (tests).
    pub fn flat() -> Terrain {
        let n = 2;
        Terrain { n, h: vec![0.0; 4], range: (0.0, 0.0), slope: 0.0, far: 0.0, level: -100.0, hills: (0.0, 1.0, 0) }
    }

    /// Height of the far terrain (beyond the grid) at (x, y).
    pub fn far_height(&self, x: f64, y: f64) -> f64 {
        let (a, size, seed) = self.hills;
        if a == 0.0 {
            return self.far;
        }
        let r = (x * x + y * y).sqrt();
        let ramp = smooth(2500.0, 9000.0, r);
        if ramp == 0.0 {
            return self.far;
        }
        self.far + a * ramp * ((fbm(seed, x, y, size, 4) - 0.38) * 2.5).max(0.0)
    }

    /// A bound on the far terrain's slope.
    fn far_slope(&self) -> f64 {
        let (a, size, _) = self.hills;
        a * 2.5 * 4.0 / size + a / 4000.0 + 1e-3
    }

    /// Height at (x, y).
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        if self.n == 2 {
            return self.far_height(x, y);
        }
        let gx = (x + TERRAIN_HALF) / STEP;
        let gy = (y + TERRAIN_HALF) / STEP;
        let m = (self.n - 1) as f64;
        if !(0.0..m).contains(&gx) || !(0.0..m).contains(&gy) {
            return self.far_height(x, y);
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

    /// The first crossing of the ground along `o + t d`, t < t_max (the far terrain is met at
    /// any distance): its parameter.
    pub fn trace(&self, o: V3, d: V3, t_max: f64) -> Option<f64> {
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
        if let Some(t) = self.trace_grid(o, d, exit.min(t_max)) {
            return Some(t);
        }
        self.trace_far(o, d, exit)
    }

    fn trace_grid(&self, o: V3, d: V3, limit: f64) -> Option<f64> {
        let horiz = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let (lo, hi) = self.range;
        let mut t = 0.0;
        if o[2] > hi {
            if d[2] >= 0.0 {
                return None;
            }
            t = (o[2] - hi) / -d[2];
        }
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
                return None;
            }
            t += (gap / rate).max(0.01 + 2e-4 * t);
            iterations += 1;
            if iterations > 2000 {
                return None;
            }
        }
        None
    }

    /// Beyond the grid: the level far plane, or the distant hills marched with slope-bounded steps.
    fn trace_far(&self, o: V3, d: V3, exit: f64) -> Option<f64> {
        let p = [o[0] + d[0] * exit, o[1] + d[1] * exit, o[2] + d[2] * exit];
        if p[2] < self.far_height(p[0], p[1]) {
            // Below the far ground past the grid's edge (a valley looking up at it).
            return Some(exit);
        }
        let plane = || if d[2] < 0.0 { Some(((self.far - o[2]) / d[2]).max(exit)) } else { None };
        let (a, _, _) = self.hills;
        if a == 0.0 {
            return plane();
        }
        let top = self.far + a * 1.6;
        let horiz = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let rate = self.far_slope() * horiz - d[2];
        let mut t = exit;
        for _ in 0..400 {
            let p = [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t];
            let gap = p[2] - self.far_height(p[0], p[1]);
            if gap <= 0.05 + 1e-4 * t {
                return Some(t);
            }
            if rate <= 1e-9 || (p[2] > top && d[2] >= 0.0) || t > 300_000.0 {
                return plane();
            }
            t += (gap / rate).max(0.5 + 1e-3 * t);
        }
        plane().or(Some(t))
    }
}
