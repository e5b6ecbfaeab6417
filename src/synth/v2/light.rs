//! Sun, sky and air of a v2 scene: sun elevation and azimuth (or an overcast day), a sky gradient
//! with a sun halo and clouds on a cloud deck seen in perspective, the clouds' shadows on the
//! ground, and aerial perspective (haze that grows with distance, brighter towards the sun).

use super::math::{add, dot, luma, mix, scale, smooth, V3};
use super::noise::fbm;
use crate::synth::world::Rng;

/// Lighting of one scene (linear RGB radiance; a white diffuse surface in full sun is about 1).
#[derive(Clone, Debug)]
pub struct Light {
    /// Unit vector towards the sun.
    pub sun: V3,
    /// Sun irradiance colour.
    pub sun_rgb: V3,
    /// Sky (ambient) irradiance colour.
    pub sky_rgb: V3,
    /// An overcast day: no direct sun.
    pub overcast: bool,
    /// Sky colour at the zenith.
    pub zenith: V3,
    /// Sky colour at the horizon.
    pub horizon: V3,
    /// Distance at which haze has taken 63 % of the view, metres.
    pub visibility: f64,
    /// Cloud cover, 0..1.
    pub clouds: f64,
    /// Height of the cloud deck above the ground.
    pub cloud_z: f64,
    /// Cloud feature size.
    pub cloud_size: f64,
    /// Noise seed.
    pub seed: u32,
    /// Sun disc jitter (radians) for soft shadows.
    pub penumbra: f64,
}

impl Light {
    /// A draw: sun elevation 12-75° (more mass at 25-60°), 18 % overcast days; `random` tints
    /// the sky unrealistically.
    pub fn new(rng: &mut Rng, random: bool) -> Light {
        let overcast = rng.chance(0.18);
        let elevation = if rng.chance(0.7) { rng.range(25.0, 60.0) } else { rng.range(12.0, 75.0) }.to_radians();
        let azimuth = rng.range(0.0, std::f64::consts::TAU);
        let sun = [elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin()];
        // Low sun: warmer and weaker.
        let warm = 1.0 - smooth(8f64.to_radians(), 40f64.to_radians(), elevation);
        let mut sun_rgb = scale([1.0, 0.93 - 0.15 * warm, 0.85 - 0.35 * warm], rng.range(0.85, 1.1));
        let haze = rng.f();
        let mut zenith = mix([0.09, 0.2, 0.5], [0.25, 0.33, 0.48], haze * 0.7);
        let mut horizon = mix([0.5, 0.6, 0.72], [0.65, 0.66, 0.66], haze);
        let mut sky_rgb = scale(mix(zenith, horizon, 0.5), 0.42);
        let mut clouds = if rng.chance(0.35) { 0.0 } else { rng.range(0.05, 0.7) };
        let mut visibility = (rng.range(7.0f64.ln(), 60.0f64.ln())).exp() * 1000.0;
        sky_rgb = scale(sky_rgb, 1.0 + 0.8 * clouds);
        if overcast {
            let g = rng.range(0.45, 0.8);
            sun_rgb = scale(sun_rgb, 0.08);
            zenith = [g * 0.85, g * 0.88, g * 0.92];
            horizon = [g, g, g * 1.02];
            sky_rgb = scale([g, g, g * 1.03], 1.1);
            clouds = 1.0;
            visibility = visibility.min(rng.range(3000.0, 15000.0));
        }
        if random {
            let c = |rng: &mut Rng| [rng.range(0.05, 1.0), rng.range(0.05, 1.0), rng.range(0.05, 1.0)];
            zenith = c(rng);
            horizon = c(rng);
            sun_rgb = scale(c(rng), 1.2);
            sky_rgb = scale(c(rng), 0.5);
        }
        Light {
            sun,
            sun_rgb,
            sky_rgb,
            overcast,
            zenith,
            horizon,
            visibility,
            clouds,
            cloud_z: rng.range(800.0, 2500.0),
            cloud_size: rng.range(500.0, 2500.0),
            seed: rng.bits() as u32,
            penumbra: rng.range(0.004, 0.02),
        }
    }

    /// Cloud density (0..1) at a point of the cloud deck.
    fn cloud(&self, x: f64, y: f64) -> f64 {
        if self.clouds <= 0.0 {
            return 0.0;
        }
        let n = fbm(self.seed, x, y, self.cloud_size, 6);
        if self.overcast {
            return 0.8 + 0.2 * n;
        }
        smooth(1.0 - self.clouds * 0.9, 1.15 - self.clouds * 0.9, n + 0.15)
    }

    /// How much sun reaches a ground point through the clouds (1 = clear).
    pub fn cloud_shadow(&self, p: V3) -> f64 {
        if self.clouds <= 0.0 || self.overcast {
            return 1.0;
        }
        let t = (self.cloud_z - p[2]) / self.sun[2].max(0.05);
        1.0 - 0.8 * self.cloud(p[0] + self.sun[0] * t, p[1] + self.sun[1] * t)
    }

    /// The sky's colour seen from `eye` along unit direction `d`.
    pub fn sky(&self, eye: V3, d: V3) -> V3 {
        let mu = d[2].max(0.0);
        let mut c = mix(self.horizon, self.zenith, mu.sqrt());
        let cs = dot(d, self.sun);
        if !self.overcast {
            // Halo and forward scattering round the sun, and the disc itself.
            let halo = 0.5 * (-(1.0 - cs) * 300.0).exp() + 0.12 * cs.max(0.0).powi(8) * (1.0 - mu).powi(2);
            c = add(c, scale(self.sun_rgb, halo));
            if cs > 0.99996 {
                c = add(c, scale(self.sun_rgb, 30.0));
            }
        }
        if self.clouds > 0.0 && d[2] > 0.002 {
            let t = (self.cloud_z - eye[2]).max(50.0) / d[2];
            let (x, y) = (eye[0] + d[0] * t, eye[1] + d[1] * t);
            let fade = (-t / 40_000.0).exp();
            let dens = self.cloud(x, y) * fade;
            if dens > 0.0 {
                // Thicker cloud is darker underneath; sunward edges glow.
                let thick = fbm(self.seed ^ 9, x, y, self.cloud_size * 0.4, 3);
                let lit = if self.overcast { 1.0 } else { 0.75 + 0.4 * cs.max(0.0) - 0.3 * thick * dens };
                let base = if self.overcast {
                    scale(self.horizon, 0.95 + 0.1 * thick)
                } else {
                    scale(add(scale(self.sun_rgb, 0.6), scale(self.sky_rgb, 0.6)), lit)
                };
                c = mix(c, base, dens.min(1.0));
            }
        }
        c
    }

    /// The colour of the air between the eye and something `dist` metres away along `d`, and the
    /// share of the thing's own light left.
    pub fn haze(&self, d: V3, dist: f64) -> (V3, f64) {
        let keep = (-dist / self.visibility).exp();
        let cs = dot(d, self.sun).max(0.0);
        let mut air = self.horizon;
        if !self.overcast {
            air = add(air, scale(self.sun_rgb, 0.15 * cs.powi(6)));
        }
        (air, keep)
    }

    /// Overall scene brightness (for the auto-exposure's guess).
    pub fn brightness(&self) -> f64 {
        luma(self.sun_rgb) * self.sun[2].max(0.0) + luma(self.sky_rgb)
    }
}
