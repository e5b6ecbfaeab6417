//! Albedo and semantic class of every material at a surface point: multi-scale value noise,
//! cellular patterns, stripes and painted lines filtered to the pixel's footprint `fp` (metres),
//! wear and stains.

use super::layout::{At, Ground};
use super::math::{mix, scale, V3};
use super::noise::{band, fbm_lod, h01, h1, hash, stripes, value, vis, worley};
use super::objects::{Mat, Part};
use super::palette::{pick, Palette};
use super::semantic as sem;
use super::shapes::Shape;

/// Extra shading a material asks for.
#[derive(Clone, Copy, Debug, Default)]
pub struct Finish {
    /// Mirror-like reflection strength at normal incidence (glass, paint, water are handled apart).
    pub gloss: f64,
    /// Ambient occlusion factor (1 = open).
    pub ao: f64,
}

#[inline]
fn vary(c: V3, k: f64) -> V3 {
    scale(c, k.max(0.0))
}

/// Ground albedo at (x, y) and its semantic class.
pub fn ground(pal: &Palette, tex: u32, at: &At, x: f64, y: f64, fp: f64) -> (V3, u8, Finish) {
    let s = tex;
    let k = pal.contrast;
    let n = |seed: u32, size: f64, oct: u32| fbm_lod(s ^ seed, x, y, size, oct, fp) - 0.5;
    let fin = Finish { gloss: 0.0, ao: 1.0 };
    let c = match at.g {
        Ground::Grass => {
            let dry = super::math::smooth(0.5, 0.75, n(1, 40.0, 4) + 0.5);
            let base = mix(pal.grass, pal.grass_dry, dry * 0.7);
            let mow = if h1(at.id, 2) < 0.4 { 0.07 * (stripes(at.a, 3.0, 0.5, fp) - 0.5) } else { 0.0 };
            vary(base, 1.0 + k * (0.35 * n(2, 12.0, 5) + mow + 0.2 * n(3, 1.2, 2)))
        }
        Ground::Meadow => {
            let patch = n(4, 25.0, 4);
            let base = mix(pal.meadow, pal.grass_dry, (patch + 0.5).clamp(0.0, 1.0) * 0.5);
            vary(base, 1.0 + k * (0.5 * patch + 0.25 * n(5, 2.0, 3)))
        }
        Ground::Crop => {
            let crop = pal.crops[(at.kind % 7) as usize];
            let spacing = 0.55 + 0.35 * h1(at.id, 3);
            let row = stripes(at.b, spacing, 0.55, fp);
            let gap = mix(pal.soil, crop, 0.35);
            let mut c = mix(gap, crop, row);
            // Tramlines every 18-24 m.
            let tram = 18.0 + 6.0 * h1(at.id, 4);
            let t = (at.b.rem_euclid(tram)) - tram / 2.0;
            let lines = band(t - 1.0, 0.25, fp) + band(t + 1.0, 0.25, fp);
            c = mix(c, pal.soil, (lines * 0.7).min(1.0));
            vary(c, 1.0 + k * (0.3 * n(6, 40.0, 3) + 0.15 * n(7, 4.0, 2)))
        }
        Ground::Soil => {
            let furrow = if at.kind == 1 { stripes(at.a, 0.45, 0.5, fp) - 0.5 } else { 0.0 };
            let wet = n(8, 30.0, 3);
            vary(pal.soil, 1.0 + k * (0.5 * wet + 0.2 * furrow + 0.2 * n(9, 1.5, 2)))
        }
        Ground::Sand => {
            let ripple = (stripes(x * 0.8 + y * 0.6 + 3.0 * value(s ^ 10, x / 8.0, y / 8.0), 0.8, 0.5, fp) - 0.5) * 0.08;
            let wet = if at.id == 7 { super::math::smooth(4.0, 0.0, at.e) } else { 0.0 };
            let c = mix(pal.sand, scale(pal.sand, 0.55), wet);
            vary(c, 1.0 + k * (0.25 * n(11, 15.0, 4) + ripple))
        }
        Ground::Snow => vary(pal.snow, 1.0 + k * (0.12 * n(12, 10.0, 4))),
        Ground::Gravel => {
            let (d1, _, id) = worley(s ^ 13, x / 0.08, y / 0.08);
            let speck = if vis(0.08, fp) > 0.0 { (h01(id, 1, 2) - 0.5) * 0.4 * vis(0.08, fp) + 0.1 * (d1 - 0.5) } else { 0.0 };
            vary(pal.gravel, 1.0 + k * (0.3 * n(14, 20.0, 3) + speck))
        }
        Ground::ForestFloor if at.kind == super::shade::FAR_CANOPY => {
            // A distant canopy: crowns a few metres across, their shade varying over tens of metres.
            let crowns = fbm_lod(s ^ 23, x, y, 5.0, 3, fp);
            let base = mix(pal.foliage[0], pal.conifer, fbm_lod(s ^ 24, x, y, 150.0, 2, fp));
            vary(base, 1.0 + k * (0.7 * (crowns - 0.5) + 0.3 * n(25, 60.0, 3)))
        }
        Ground::ForestFloor => vary(pal.forest_floor, 1.0 + k * (0.6 * n(15, 6.0, 4))),
        Ground::Road => road(pal, s, at, x, y, fp),
        Ground::Sidewalk => {
            let slab = 0.5 + 0.4 * h1(at.id, 5);
            let joints = (1.0 - stripes(at.a, slab, 0.93, fp)) + (1.0 - stripes(at.b, slab, 0.93, fp));
            let kerb = if at.e > 0.0 { band(at.b.abs() - at.e, 0.15, fp) } else { 0.0 };
            let c = mix(pal.sidewalk, scale(pal.sidewalk, 0.65), (joints * 0.5).min(1.0));
            let c = mix(c, scale(pal.sidewalk, 1.3), kerb);
            vary(c, 1.0 + k * (0.25 * n(16, 8.0, 4)))
        }
        Ground::Parking => {
            let base = mix(pal.asphalt, pal.asphalt_old, 0.5 + n(17, 30.0, 3));
            let rb = at.b.rem_euclid(16.5);
            let in_rows = if rb < 10.0 { 1.0 } else { 0.0 };
            let stall = band((at.a + 1.25).rem_euclid(2.5) - 1.25, 0.06, fp) * in_rows;
            let sep = band(rb - 5.0, 0.06, fp);
            let c = mix(base, pal.marking, (stall + sep).min(1.0) * 0.85);
            // Oil stains in the stalls.
            let stain = if in_rows > 0.0 { super::math::smooth(0.6, 0.8, value(s ^ 18, x / 1.2, y / 1.2)) * 0.35 } else { 0.0 };
            vary(c, 1.0 - stain + k * 0.15 * n(19, 3.0, 3))
        }
        Ground::Track => {
            let rut = band(at.b.abs() - 0.85, 0.3, fp);
            let centre = band(at.b, 0.35, fp);
            let c = mix(pal.track, pal.meadow, centre * 0.7);
            vary(c, 1.0 - 0.15 * rut + k * 0.35 * n(20, 5.0, 4))
        }
        Ground::Rail => rail(pal, s, at, x, y, fp),
        Ground::Water => pal.water_deep,
        Ground::Plaza => {
            // Rectangular slabs in courses, each its own shade; joints; stains.
            let (sw, sl) = (0.6 + 1.4 * h1(at.id, 11), 0.6 + 0.9 * h1(at.id, 12));
            let course = (at.b / sw).floor();
            let shift = if h1(at.id, 13) < 0.5 { 0.5 * sl * (course.rem_euclid(2.0)) } else { 0.0 };
            let slab = h01(hash(at.id, ((at.a + shift) / sl).floor() as i32, course as i32), 5, 5);
            let joints = (1.0 - stripes(at.a + shift, sl, 0.94, fp)) + (1.0 - stripes(at.b, sw, 0.94, fp));
            let band_pattern = if h1(at.id, 14) < 0.3 { 0.12 * stripes(at.a, 12.0, 0.1, fp) } else { 0.0 };
            let c = vary(pal.plaza, 1.0 + 0.16 * (slab - 0.5) * vis(sl, fp) - 0.25 * (joints * 0.5).min(1.0) - band_pattern);
            vary(c, 1.0 + k * 0.3 * n(22, 10.0, 4))
        }
    };
    // Micro detail (blades, grains, pebbles) where a pixel is small enough to show it.
    let micro = match at.g {
        Ground::Grass | Ground::Meadow => 0.3,
        Ground::Crop | Ground::Soil | Ground::Track | Ground::ForestFloor => 0.25,
        Ground::Sand | Ground::Snow => 0.08,
        Ground::Road | Ground::Parking | Ground::Sidewalk | Ground::Plaza | Ground::Gravel | Ground::Rail => 0.12,
        Ground::Water => 0.0,
    };
    let v = vis(0.12, fp);
    let c = if v > 0.0 && micro > 0.0 {
        let m = value(s ^ 98, x / 0.12, y / 0.12) + value(s ^ 97, x / 0.05, y / 0.05) * vis(0.05, fp) * 0.6;
        vary(c, 1.0 + micro * v * k * (m - 0.5 - 0.3 * vis(0.05, fp)))
    } else {
        c
    };
    (c, at.g.semantic(), fin)
}

fn road(pal: &Palette, s: u32, at: &At, x: f64, y: f64, fp: f64) -> V3 {
    let wear = fbm_lod(s ^ 30, x, y, 25.0, 4, fp);
    let mut c = mix(pal.asphalt, pal.asphalt_old, (wear - 0.3).clamp(0.0, 1.0));
    // Patches and cracks.
    let (d1, d2, _) = worley(s ^ 31, x / 6.0, y / 6.0);
    let crack = (1.0 - super::math::smooth(0.0, 0.04, d2 - d1)) * vis(0.3, fp) * 0.3;
    c = scale(c, 1.0 - crack + 0.1 * (fbm_lod(s ^ 32, x, y, 1.0, 3, fp) - 0.5));
    let e = at.e;
    let crossing = (10..20).contains(&at.kind);
    let kind = at.kind % 10;
    if crossing {
        return c;
    }
    if at.kind >= 20 {
        // Zebra bars, parallel to the traffic, half a metre wide.
        let bars = stripes(at.b, 1.0, 0.5, fp);
        let worn = 0.7 + 0.3 * fbm_lod(s ^ 34, x, y, 2.0, 2, fp);
        return mix(c, pal.marking, bars * worn);
    }
    // Tyre tracks: slightly darker bands in each lane.
    let lane = e / 2.0;
    let tyres = band((at.b.abs() - lane).abs() - 0.8, 0.35, fp);
    c = scale(c, 1.0 - 0.12 * tyres);
    let mut paint = 0.0;
    paint += band(at.b.abs() - (e - 0.35), 0.08, fp);
    match kind {
        1 => {
            paint += band(at.b.abs() - 0.15, 0.07, fp);
            let dash = stripes(at.a, 9.0, 0.33, fp);
            paint += band(at.b.abs() - e / 2.0, 0.07, fp) * dash;
        }
        _ => {
            let dash = stripes(at.a, 6.0, 0.5, fp);
            paint += band(at.b, 0.07, fp) * dash;
        }
    }
    let worn = 0.6 + 0.4 * fbm_lod(s ^ 33, x, y, 3.0, 2, fp);
    mix(c, pal.marking, (paint * worn).min(1.0))
}

fn rail(pal: &Palette, s: u32, at: &At, x: f64, y: f64, fp: f64) -> V3 {
    let tracks: &[f64] = if at.e > 4.0 { &[-2.25, 2.25] } else { &[0.0] };
    let mut c = vary(pal.ballast, 1.0 + 0.3 * (fbm_lod(s ^ 40, x, y, 0.3, 4, fp) - 0.5));
    for &tc in tracks {
        let b = at.b - tc;
        if b.abs() < 1.4 {
            let sleeper = stripes(at.a, 0.65, 0.38, fp);
            c = mix(c, [0.16, 0.13, 0.1], sleeper * 0.8);
            let rails = band(b.abs() - 0.72, 0.04, fp);
            c = mix(c, [0.45, 0.44, 0.42], rails);
        }
    }
    c
}

/// Whether a point of a flat roof is a roof garden.
pub fn roof_garden(part: &Part, x: f64, y: f64) -> bool {
    if h1(part.seed, 31) >= 0.12 {
        return false;
    }
    if let Shape::Box { x: bx, y: by, ha, hb, c, s, .. } = part.shape {
        let (dx, dy) = (x - bx, y - by);
        let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
        return u.abs() < ha * 0.6 && v.abs() < hb * 0.55 && ha > 6.0 && hb > 5.0;
    }
    false
}

/// Albedo, semantic class and finish of a part at point p with normal n.
pub fn part(pal: &Palette, part: &Part, p: V3, n: V3, fp: f64) -> (V3, u8, Finish) {
    let tint = part.tint.map(f64::from);
    let seed = part.seed;
    let up = n[2];
    let mut fin = Finish { gloss: 0.0, ao: 1.0 };
    let nz = |sd: u32, size: f64, oct: u32| fbm_lod(seed ^ sd, p[0] + p[2] * 0.7, p[1] - p[2] * 0.3, size, oct, fp) - 0.5;
    match part.mat {
        Mat::Building => {
            if up > 0.5 {
                if roof_garden(part, p[0], p[1]) {
                    let c = vary(mix(pal.grass, pal.foliage[1], h1(seed, 35)), 1.0 + 0.6 * nz(1, 1.5, 3));
                    return (c, sem::VEGETATION, fin);
                }
                let (c, gloss) = super::facades::flat_roof(pal, part, p, fp);
                fin.gloss = gloss;
                return (c, sem::ROOF, fin);
            }
            let (c, glass) = super::facades::facade(pal, part, p, n, fp, tint);
            fin.gloss = glass;
            (c, sem::FACADE, fin)
        }
        Mat::PitchedRoof => {
            if up.abs() < 0.3 {
                let (c, _) = super::facades::facade(pal, part, p, n, fp, pick(&pal.walls, seed));
                return (c, sem::FACADE, fin);
            }
            let rows = stripes(p[2], 0.33, 0.8, fp);
            let moss = super::math::smooth(0.55, 0.8, nz(5, 6.0, 3) + 0.5) * 0.4;
            let c = mix(tint, mix(tint, [0.1, 0.12, 0.05], 0.5), moss);
            (vary(c, 0.9 + 0.12 * rows + 0.25 * nz(6, 3.0, 3)), sem::ROOF, fin)
        }
        Mat::RoofBox => (vary(tint, 1.0 + 0.3 * nz(7, 0.6, 2) + if up > 0.5 { 0.15 } else { 0.0 }), sem::OTHER, fin),
        Mat::Balcony => {
            let glassy = h1(seed, 34) < 0.4;
            let c = if glassy { mix(pal.glass, tint, 0.3) } else { vary(tint, 1.05 - 0.1 * stripes(p[0] + p[1], 0.12, 0.5, fp)) };
            fin.gloss = if glassy { 0.5 } else { 0.0 };
            (c, sem::FACADE, fin)
        }
        Mat::Foliage => {
            // Leaf clusters (cells about half a metre across, bright in the middle, dark gaps
            // between), clumps of a few metres, fine leaves up close.
            let (q0, q1) = (p[0] + 0.55 * p[2], p[1] - 0.55 * p[2]);
            let size = if matches!(part.shape, Shape::Cone { .. }) { 0.35 } else { 0.55 };
            let v = vis(size, fp);
            let warp = fbm_lod(seed ^ 7, q0, q1, size * 1.5, 2, fp) - 0.5;
            let (d1, _, id) = worley(seed ^ 8, q0 / size + warp, q1 / size - warp);
            let cluster = v * (0.3 + 0.9 * super::math::smooth(0.95, 0.15, d1) * (0.8 + 0.4 * h01(id, 1, 1))) + (1.0 - v) * 0.72;
            let clump = fbm_lod(seed ^ 9, q0, q1, 3.0, 5, fp) - 0.5;
            let rel = crown_height(part, p);
            fin.ao = 0.4 + 0.6 * rel;
            // Conifers: branch whorls, darker towards the trunk side of each.
            let whorls = if matches!(part.shape, Shape::Cone { .. }) {
                0.75 + 0.25 * stripes(p[2] + 0.3 * value(seed, q0, q1), 0.7, 0.6, fp)
            } else {
                1.0
            };
            (vary(tint, whorls * cluster * (1.0 + pal.contrast * 0.8 * clump)), sem::VEGETATION, fin)
        }
        Mat::Trunk => (vary(tint, 1.0 + 0.3 * nz(9, 0.3, 2)), sem::VEGETATION, fin),
        Mat::Vehicle => {
            fin.gloss = 0.25;
            (vary(tint, 1.0 + 0.05 * nz(10, 0.5, 1)), sem::VEHICLE, fin)
        }
        Mat::VehicleGlass => {
            if up > 0.9 {
                fin.gloss = 0.25;
                return (tint, sem::VEHICLE, fin);
            }
            fin.gloss = 0.6;
            (pal.glass, sem::VEHICLE, fin)
        }
        Mat::Person => (vary(tint, 1.0 + 0.2 * nz(11, 0.2, 1)), sem::PERSON, fin),
        Mat::Other => {
            let c = match part.aux as u32 {
                1 => vary(tint, 1.0 + 0.25 * (stripes(p[0] + p[1], 0.1, 0.5, fp) - 0.5)),
                2 => vary(tint, 1.0 + 0.2 * (stripes(p[0] + p[1] + p[2], 0.3, 0.5, fp) - 0.5)),
                _ => vary(tint, 1.0 + 0.15 * nz(12, 1.0, 2)),
            };
            (c, sem::OTHER, fin)
        }
    }
}

/// How high in its crown a point is (0 bottom .. 1 top).
fn crown_height(part: &Part, p: V3) -> f64 {
    match part.shape {
        Shape::Ellipsoid { c, rz, .. } => ((p[2] - (c[2] - rz)) / (2.0 * rz)).clamp(0.0, 1.0),
        Shape::Cone { z0, h, .. } => ((p[2] - z0) / h).clamp(0.0, 1.0),
        _ => 1.0,
    }
}
