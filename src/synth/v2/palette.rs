//! Per-scene colours (linear RGB) of every material, drawn from realistic ranges, or, in a share
//! of scenes ([`DR_SHARE`]), drawn at random (domain randomisation: purple grass, green roads), so
//! a model cannot lean on colour alone.

use super::math::{hsv, mix, V3};
use super::noise::hash;
use crate::synth::world::Rng;

/// Share of scenes with deliberately unrealistic colours.
pub const DR_SHARE: f64 = 0.12;

/// The colours of one scene.
#[derive(Clone, Debug)]
pub struct Palette {
    /// Domain-randomised.
    pub random: bool,
    pub grass: V3,
    pub grass_dry: V3,
    pub meadow: V3,
    pub crops: [V3; 7],
    pub soil: V3,
    pub sand: V3,
    pub snow: V3,
    pub gravel: V3,
    pub forest_floor: V3,
    pub asphalt: V3,
    pub asphalt_old: V3,
    pub marking: V3,
    pub sidewalk: V3,
    pub plaza: V3,
    pub track: V3,
    pub ballast: V3,
    pub water_deep: V3,
    pub water_shallow: V3,
    pub foliage: [V3; 5],
    pub conifer: V3,
    pub trunk: V3,
    pub walls: [V3; 6],
    pub flat_roofs: [V3; 4],
    pub tile_roofs: [V3; 4],
    pub glass: V3,
    pub cars: [V3; 8],
    pub clothes: [V3; 6],
    pub metal: V3,
    pub container: [V3; 4],
    /// Overall multiplier of texture contrast.
    pub contrast: f64,
}

fn jitter(rng: &mut Rng, c: V3, amount: f64) -> V3 {
    let k = 1.0 + rng.range(-amount, amount);
    [0, 1, 2].map(|i| (c[i] * k * (1.0 + rng.range(-amount, amount) * 0.3)).clamp(0.005, 0.95))
}

impl Palette {
    /// A palette; `random` draws every colour uniformly.
    pub fn new(rng: &mut Rng, random: bool) -> Palette {
        if random {
            let mut c = || hsv(rng.f(), rng.range(0.0, 1.0), rng.range(0.03, 0.8));
            return Palette {
                random,
                grass: c(),
                grass_dry: c(),
                meadow: c(),
                crops: [c(), c(), c(), c(), c(), c(), c()],
                soil: c(),
                sand: c(),
                snow: c(),
                gravel: c(),
                forest_floor: c(),
                asphalt: c(),
                asphalt_old: c(),
                marking: c(),
                sidewalk: c(),
                plaza: c(),
                track: c(),
                ballast: c(),
                water_deep: c(),
                water_shallow: c(),
                foliage: [c(), c(), c(), c(), c()],
                conifer: c(),
                trunk: c(),
                walls: [c(), c(), c(), c(), c(), c()],
                flat_roofs: [c(), c(), c(), c()],
                tile_roofs: [c(), c(), c(), c()],
                glass: c(),
                cars: [c(), c(), c(), c(), c(), c(), c(), c()],
                clothes: [c(), c(), c(), c(), c(), c()],
                metal: c(),
                container: [c(), c(), c(), c()],
                contrast: rng.range(0.5, 2.0),
            };
        }
        // Season: 0 = spring/summer green .. 1 = dry late summer / autumn.
        let season = rng.f().powf(1.5);
        let green = mix([0.075, 0.13, 0.045], [0.18, 0.17, 0.08], season);
        let j = |rng: &mut Rng, c: V3| jitter(rng, c, 0.18);
        let foliage_base = mix([0.05, 0.12, 0.03], [0.12, 0.11, 0.035], season * 0.8);
        Palette {
            random,
            grass: j(rng, green),
            grass_dry: j(rng, [0.24, 0.21, 0.1]),
            meadow: j(rng, mix(green, [0.22, 0.2, 0.09], 0.4)),
            crops: [
                j(rng, [0.42, 0.33, 0.13]), // ripe wheat
                j(rng, [0.1, 0.2, 0.05]),   // young green crop
                j(rng, [0.45, 0.42, 0.05]), // rapeseed
                j(rng, [0.12, 0.17, 0.06]), // maize
                j(rng, [0.3, 0.24, 0.14]),  // stubble
                j(rng, [0.16, 0.22, 0.08]), // grass ley
                j(rng, [0.2, 0.15, 0.09]),  // ploughed
            ],
            soil: j(rng, [0.2, 0.14, 0.09]),
            sand: j(rng, [0.5, 0.43, 0.3]),
            snow: j(rng, [0.82, 0.84, 0.88]),
            gravel: j(rng, [0.3, 0.28, 0.25]),
            forest_floor: j(rng, [0.045, 0.05, 0.025]),
            asphalt: j(rng, [0.09, 0.09, 0.095]),
            asphalt_old: j(rng, [0.19, 0.18, 0.17]),
            marking: j(rng, [0.7, 0.7, 0.66]),
            sidewalk: j(rng, [0.3, 0.28, 0.26]),
            plaza: j(rng, [0.35, 0.32, 0.28]),
            track: j(rng, [0.27, 0.22, 0.15]),
            ballast: j(rng, [0.2, 0.18, 0.16]),
            water_deep: j(rng, [0.015, 0.04, 0.05]),
            water_shallow: j(rng, [0.06, 0.11, 0.09]),
            foliage: [
                j(rng, foliage_base),
                j(rng, [0.045, 0.09, 0.025]),
                j(rng, [0.09, 0.14, 0.04]),
                j(rng, mix(foliage_base, [0.2, 0.12, 0.03], season * season * 0.8)),
                j(rng, [0.07, 0.1, 0.05]),
            ],
            conifer: j(rng, [0.03, 0.06, 0.03]),
            trunk: j(rng, [0.12, 0.09, 0.06]),
            walls: [
                j(rng, [0.55, 0.5, 0.42]),
                j(rng, [0.45, 0.42, 0.4]),
                j(rng, [0.5, 0.32, 0.22]),
                j(rng, [0.62, 0.6, 0.56]),
                j(rng, [0.3, 0.3, 0.32]),
                j(rng, [0.55, 0.45, 0.3]),
            ],
            flat_roofs: [j(rng, [0.3, 0.3, 0.3]), j(rng, [0.18, 0.18, 0.19]), j(rng, [0.45, 0.44, 0.42]), j(rng, [0.28, 0.25, 0.22])],
            tile_roofs: [j(rng, [0.32, 0.13, 0.08]), j(rng, [0.14, 0.14, 0.14]), j(rng, [0.25, 0.17, 0.12]), j(rng, [0.09, 0.09, 0.1])],
            glass: j(rng, [0.04, 0.06, 0.08]),
            cars: [
                [0.7, 0.7, 0.7],
                [0.03, 0.03, 0.03],
                [0.3, 0.31, 0.33],
                [0.5, 0.04, 0.03],
                [0.05, 0.1, 0.35],
                [0.45, 0.45, 0.47],
                [0.6, 0.6, 0.55],
                [0.1, 0.2, 0.12],
            ],
            clothes: [[0.05, 0.05, 0.06], [0.5, 0.1, 0.08], [0.1, 0.15, 0.4], [0.6, 0.6, 0.6], [0.3, 0.25, 0.15], [0.55, 0.45, 0.1]],
            metal: j(rng, [0.35, 0.36, 0.37]),
            container: [[0.45, 0.1, 0.05], [0.05, 0.2, 0.4], [0.1, 0.3, 0.1], [0.5, 0.4, 0.1]],
            contrast: rng.range(0.8, 1.25),
        }
    }
}

/// One of `list`, by a hash.
pub fn pick<const N: usize>(list: &[V3; N], h: u32) -> V3 {
    list[(hash(h, 77, 3) as usize) % N]
}
