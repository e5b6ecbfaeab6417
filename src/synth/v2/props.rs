//! Object makers shared by the builders: buildings (walls, flat roofs with parapets and roof
//! boxes, pitched roofs, balconies), trees, people, vehicles, lamp posts, poles, fences, tripods.

use super::math::{mix, V3};
use super::noise::{h1, hash};
use super::objects::Mat;
use super::palette::pick;
use super::scene::Ctx;
use super::shapes::Shape;

/// A roof.
#[derive(Clone, Copy, Debug)]
pub enum Roof {
    /// Flat with a parapet (metres, 0 = none) and `boxes` HVAC boxes.
    Flat { parapet: f64, boxes: u32 },
    /// Two slopes, ridge along the long axis.
    Gable(f64),
    /// Four slopes.
    Hip(f64),
    /// One slope.
    Shed(f64),
}

/// A building on a yawed footprint: centre, half sizes along (c, s) and across, height of the
/// walls above the highest ground under it, storey height.
#[allow(clippy::too_many_arguments)]
pub fn building(
    ctx: &mut Ctx,
    (x, y): (f64, f64),
    (ha, hb): (f64, f64),
    (c, s): (f64, f64),
    height: f64,
    storey: f64,
    roof: Roof,
    seed: u32,
    balconies: bool,
) {
    let corner = |sa: f64, sb: f64| (x + c * ha * sa - s * hb * sb, y + s * ha * sa + c * hb * sb);
    let pts = [corner(-1.0, -1.0), corner(1.0, -1.0), corner(-1.0, 1.0), corner(1.0, 1.0), (x, y)];
    if pts.iter().any(|&(px, py)| ctx.layout.water(px, py).0 < 1.0) {
        return;
    }
    let (glo, ghi) = ctx.ground_range(&pts);
    let base = glo - 1.0;
    let eave = ghi + height;
    let wall = pick(&ctx.pal.walls, seed);
    let wall = mix(wall, [h1(seed, 9) * 0.6 + 0.2; 3], 0.25);
    ctx.objs.begin();
    ctx.objs.push(Shape::Box { x, y, ha, hb, c, s, z0: base, z1: eave }, Mat::Building, wall, seed, storey);
    match roof {
        Roof::Flat { parapet, boxes } if height > 12.0 && ha > 8.0 && hb > 8.0 && h1(seed, 70) < 0.3 => {
            // A set-back top storey (penthouse, plant room) with its own parapet and boxes.
            let inset = 2.0 + 2.5 * h1(seed, 71);
            let top = 3.0 + 3.0 * h1(seed, 72);
            ctx.objs.push(
                Shape::Box { x, y, ha: ha - inset, hb: hb - inset, c, s, z0: eave - 0.5, z1: eave + top },
                Mat::Building,
                wall,
                seed ^ 0x70,
                storey,
            );
            let t = 0.3;
            for (dx, dy, a, b) in [(0.0, hb - t, ha, t), (0.0, -hb + t, ha, t), (ha - t, 0.0, t, hb), (-ha + t, 0.0, t, hb)] {
                let (px, py) = (x + c * dx - s * dy, y + s * dx + c * dy);
                ctx.objs.push(
                    Shape::Box { x: px, y: py, ha: a, hb: b, c, s, z0: eave - 0.5, z1: eave + parapet },
                    Mat::Building,
                    wall,
                    seed,
                    storey,
                );
            }
            for k in 0..boxes.div_ceil(2) {
                let hk = hash(seed, k as i32, 43);
                let (bw, bd) = (0.8 + 1.5 * h1(hk, 1), 0.8 + 1.5 * h1(hk, 2));
                let da = (h1(hk, 3) - 0.5) * 2.0 * (ha - inset - bw - 0.5).max(0.0);
                let db = (h1(hk, 4) - 0.5) * 2.0 * (hb - inset - bd - 0.5).max(0.0);
                let (px, py) = (x + c * da - s * db, y + s * da + c * db);
                ctx.objs.push(
                    Shape::Box { x: px, y: py, ha: bw * 0.5, hb: bd * 0.5, c, s, z0: eave + top, z1: eave + top + 0.8 + 1.5 * h1(hk, 5) },
                    Mat::RoofBox,
                    ctx.pal.metal,
                    hk,
                    0.0,
                );
            }
        }
        Roof::Flat { parapet, boxes } => {
            if parapet > 0.0 {
                let t = 0.3;
                let z1 = eave + parapet;
                for (dx, dy, a, b) in [(0.0, hb - t, ha, t), (0.0, -hb + t, ha, t), (ha - t, 0.0, t, hb), (-ha + t, 0.0, t, hb)] {
                    let (px, py) = (x + c * dx - s * dy, y + s * dx + c * dy);
                    ctx.objs.push(Shape::Box { x: px, y: py, ha: a, hb: b, c, s, z0: eave - 0.5, z1 }, Mat::Building, wall, seed, storey);
                }
            }
            for k in 0..boxes {
                let hk = hash(seed, k as i32, 41);
                let (bw, bd) = (0.6 + 2.5 * h1(hk, 1), 0.6 + 2.0 * h1(hk, 2));
                if bw > ha * 0.8 || bd > hb * 0.8 {
                    continue;
                }
                let da = (h1(hk, 3) - 0.5) * 2.0 * (ha - bw - 0.8);
                let db = (h1(hk, 4) - 0.5) * 2.0 * (hb - bd - 0.8);
                let (px, py) = (x + c * da - s * db, y + s * da + c * db);
                let tall = 0.6 + 2.2 * h1(hk, 5);
                let metal = ctx.pal.metal;
                if h1(hk, 6) < 0.15 {
                    ctx.objs.push(
                        Shape::Cylinder { x: px, y: py, r: bw.min(bd) * 0.6, z0: eave, z1: eave + tall * 1.5 },
                        Mat::RoofBox,
                        metal,
                        hk,
                        0.0,
                    );
                } else {
                    ctx.objs.push(
                        Shape::Box { x: px, y: py, ha: bw * 0.5, hb: bd * 0.5, c, s, z0: eave, z1: eave + tall },
                        Mat::RoofBox,
                        metal,
                        hk,
                        0.0,
                    );
                }
            }
        }
        Roof::Gable(rise) | Roof::Hip(rise) | Roof::Shed(rise) => {
            let tint = pick(&ctx.pal.tile_roofs, seed ^ 5);
            // Ridge along the longer side; eaves overhang by 0.4 m.
            let (a, b, cc, ss) = if ha >= hb { (ha + 0.4, hb + 0.4, c, s) } else { (hb + 0.4, ha + 0.4, -s, c) };
            let shape = match roof {
                Roof::Gable(_) => Shape::Gable { x, y, ha: a, hb: b, c: cc, s: ss, z0: eave, rise },
                Roof::Hip(_) => Shape::Hip { x, y, ha: a, hb: b, c: cc, s: ss, z0: eave, rise },
                _ => Shape::Shed { x, y, ha: a, hb: b, c: cc, s: ss, z0: eave, rise },
            };
            ctx.objs.push(shape, Mat::PitchedRoof, tint, seed ^ 5, 0.0);
            if h1(seed, 12) < 0.4 {
                // A chimney.
                let (da, db) = ((h1(seed, 13) - 0.5) * a, (h1(seed, 14) - 0.5) * b * 0.5);
                let (px, py) = (x + cc * da - ss * db, y + ss * da + cc * db);
                ctx.objs.push(
                    Shape::Box { x: px, y: py, ha: 0.35, hb: 0.35, c, s, z0: eave, z1: eave + rise + 0.8 },
                    Mat::Building,
                    wall,
                    seed,
                    storey,
                );
            }
        }
    }
    if balconies {
        // Balcony bands on the two long sides, every storey above the ground floor.
        let floors = ((height / storey) as usize).min(40);
        let (along, across, lc, ls) = if ha >= hb { (ha, hb, c, s) } else { (hb, ha, -s, c) };
        let w = along - 1.5;
        let depth = 1.3;
        let stagger = h1(seed, 15) < 0.5;
        for f in 1..floors {
            let z0 = ghi + f as f64 * storey;
            for side in [-1.0, 1.0] {
                if stagger && (f % 2 == 0) == (side > 0.0) {
                    continue;
                }
                let off = side * (across + depth * 0.5);
                let (px, py) = (x - ls * off, y + lc * off);
                ctx.objs.push(
                    Shape::Box { x: px, y: py, ha: w, hb: depth * 0.5, c: lc, s: ls, z0, z1: z0 + 1.05 },
                    Mat::Balcony,
                    wall,
                    seed ^ 7,
                    0.0,
                );
            }
        }
    }
}

/// A deciduous (ellipsoid crown) or coniferous (cone) tree with its top at `top` above the
/// ground; a trunk when `trunk`.
#[allow(clippy::too_many_arguments)]
pub fn tree(ctx: &mut Ctx, x: f64, y: f64, r: f64, top: f64, conifer: bool, tint: V3, seed: u32, trunk: bool) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    ctx.objs.begin();
    if conifer {
        // Two stacked cones: a spire over a broader skirt, so the silhouette steps.
        let h = (top * 0.75).min(r * 5.0).max(2.0 * r);
        let z0 = g + top - h;
        ctx.objs.push(Shape::Cone { x, y, z0, r, h: h * 0.72 }, Mat::Foliage, tint, seed, 1.0);
        let (ox, oy) = (0.15 * r * (h1(seed, 8) - 0.5), 0.15 * r * (h1(seed, 9) - 0.5));
        ctx.objs.push(Shape::Cone { x: x + ox, y: y + oy, z0: z0 + h * 0.42, r: r * 0.68, h: h * 0.58 }, Mat::Foliage, tint, seed ^ 1, 1.0);
        if trunk {
            ctx.objs.push(
                Shape::Cylinder { x, y, r: 0.15 + 0.04 * r, z0: g - 0.3, z1: g + top - h + 0.2 },
                Mat::Trunk,
                ctx.pal.trunk,
                seed,
                0.0,
            );
        }
    } else {
        let rz = r * (0.75 + 0.35 * h1(seed, 3));
        let cz = g + top - rz;
        let core = if r > 1.2 { 0.8 } else { 1.0 };
        ctx.objs.push(Shape::Ellipsoid { c: [x, y, cz], r: r * core, rz: rz * core }, Mat::Foliage, tint, seed, 0.0);
        // Lobes: smaller spheroids breaking the silhouette, so a crown is lumpy, not a ball.
        if r > 1.2 {
            let lobes = 2 + (h1(seed, 30) * 2.0) as u32;
            for k in 0..lobes {
                let a = h1(seed, 31 + k) * std::f64::consts::TAU;
                let (d, lr) = (r * (0.5 + 0.2 * h1(seed, 41 + k)), r * (0.4 + 0.2 * h1(seed, 51 + k)));
                let lz = cz + rz * (h1(seed, 61 + k) * 0.6 - 0.2);
                ctx.objs.push(
                    Shape::Ellipsoid { c: [x + d * a.cos(), y + d * a.sin(), lz], r: lr, rz: lr * 0.85 },
                    Mat::Foliage,
                    tint,
                    seed ^ (k + 1),
                    0.0,
                );
            }
        }
        if trunk {
            let tr = 0.12 + 0.05 * r;
            ctx.objs.push(Shape::Cylinder { x, y, r: tr, z0: g - 0.3, z1: cz - rz * 0.3 }, Mat::Trunk, ctx.pal.trunk, seed, 0.0);
        }
    }
}

/// A foliage tint for a tree, varied per tree.
pub fn leaf(ctx: &Ctx, seed: u32, conifer: bool) -> V3 {
    let base = if conifer { ctx.pal.conifer } else { pick(&ctx.pal.foliage, seed) };
    let k = 0.75 + 0.5 * h1(seed, 21);
    let warm = (h1(seed, 22) - 0.5) * 0.2;
    [base[0] * k * (1.0 + warm), base[1] * k, base[2] * k * (1.0 - warm)]
}

/// A person (about 0.5 m wide, 1.7 m tall) standing at (x, y).
pub fn person(ctx: &mut Ctx, x: f64, y: f64, seed: u32) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    let clothes = pick(&ctx.pal.clothes, seed);
    let skin = [[0.45, 0.3, 0.22], [0.25, 0.15, 0.1], [0.6, 0.45, 0.35]][(seed % 3) as usize];
    let hair = [[0.05, 0.04, 0.03], [0.3, 0.2, 0.1], [0.4, 0.35, 0.2]][((seed >> 3) % 3) as usize];
    let tall = 0.92 + 0.1 * h1(seed, 2);
    ctx.objs.begin();
    ctx.objs.push(Shape::Capsule { a: [x, y, g + 0.22], b: [x, y, g + 1.33 * tall], r: 0.22 }, Mat::Person, clothes, seed, 0.0);
    ctx.objs.push(Shape::Ellipsoid { c: [x, y, g + 1.58 * tall], r: 0.11, rz: 0.13 }, Mat::Person, mix(skin, hair, 0.6), seed, 1.0);
}

/// Vehicle kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Vehicle {
    /// A car.
    Car,
    /// A van.
    Van,
    /// A truck.
    Truck,
    /// A bus.
    Bus,
}

/// A vehicle at (x, y) heading along (c, s).
pub fn vehicle(ctx: &mut Ctx, x: f64, y: f64, (c, s): (f64, f64), kind: Vehicle, seed: u32) {
    if ctx.wet(x, y) || ctx.wet(x + 2.5 * c, y + 2.5 * s) || ctx.wet(x - 2.5 * c, y - 2.5 * s) {
        return;
    }
    let g = ctx.z(x, y);
    let colour = if kind == Vehicle::Bus {
        [[0.6, 0.55, 0.1], [0.5, 0.05, 0.04], [0.6, 0.6, 0.6]][(seed % 3) as usize]
    } else {
        pick(&ctx.pal.cars, seed)
    };
    let glass = ctx.pal.glass;
    ctx.objs.begin();
    match kind {
        Vehicle::Car => {
            let (l, w) = (2.05 + 0.3 * h1(seed, 1), 0.88 + 0.06 * h1(seed, 2));
            ctx.objs.push(Shape::Box { x, y, ha: l, hb: w, c, s, z0: g + 0.18, z1: g + 0.85 }, Mat::Vehicle, colour, seed, 0.0);
            let back = -0.2 * l;
            let (px, py) = (x + c * back, y + s * back);
            ctx.objs.push(
                Shape::Frustum { x: px, y: py, ha: l * 0.55, hb: w - 0.05, c, s, z0: g + 0.85, z1: g + 1.45, inset: 0.32 },
                Mat::VehicleGlass,
                colour,
                seed,
                0.0,
            );
        }
        Vehicle::Van => {
            ctx.objs.push(Shape::Box { x, y, ha: 2.5, hb: 1.0, c, s, z0: g + 0.2, z1: g + 2.1 }, Mat::Vehicle, colour, seed, 0.0);
            let (px, py) = (x + c * 2.45, y + s * 2.45);
            ctx.objs.push(
                Shape::Frustum { x: px, y: py, ha: 0.25, hb: 0.95, c, s, z0: g + 1.0, z1: g + 1.95, inset: 0.2 },
                Mat::VehicleGlass,
                colour,
                seed,
                0.0,
            );
        }
        Vehicle::Truck => {
            let l = 4.0 + 4.0 * h1(seed, 3);
            let (px, py) = (x - c * 1.3, y - s * 1.3);
            ctx.objs.push(
                Shape::Box { x: px, y: py, ha: l, hb: 1.25, c, s, z0: g + 0.9, z1: g + 3.8 },
                Mat::Vehicle,
                mix(colour, [0.8, 0.8, 0.8], 0.5),
                seed,
                0.0,
            );
            let (qx, qy) = (x + c * (l - 0.2), y + s * (l - 0.2));
            ctx.objs.push(Shape::Box { x: qx, y: qy, ha: 1.1, hb: 1.2, c, s, z0: g + 0.5, z1: g + 3.0 }, Mat::Vehicle, colour, seed, 0.0);
        }
        Vehicle::Bus => {
            ctx.objs.push(Shape::Box { x, y, ha: 6.0, hb: 1.27, c, s, z0: g + 0.3, z1: g + 3.1 }, Mat::Vehicle, colour, seed, 0.0);
        }
    }
    let _ = glass;
}

/// A street lamp at (x, y), its arm reaching towards (dx, dy).
pub fn lamp(ctx: &mut Ctx, x: f64, y: f64, (dx, dy): (f64, f64), height: f64, seed: u32) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    let metal = mix(ctx.pal.metal, [0.15, 0.16, 0.17], 0.5);
    ctx.objs.begin();
    ctx.objs.push(Shape::Capsule { a: [x, y, g], b: [x, y, g + height], r: 0.09 }, Mat::Other, metal, seed, 0.0);
    let (ex, ey) = (x + dx * 1.6, y + dy * 1.6);
    ctx.objs.push(Shape::Capsule { a: [x, y, g + height], b: [ex, ey, g + height + 0.2], r: 0.06 }, Mat::Other, metal, seed, 0.0);
    ctx.objs.push(Shape::Ellipsoid { c: [ex, ey, g + height + 0.1], r: 0.3, rz: 0.12 }, Mat::Other, metal, seed, 0.0);
}

/// A pole (utility pole, sign post, mast).
pub fn pole(ctx: &mut Ctx, x: f64, y: f64, height: f64, r: f64, tint: V3, seed: u32) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    ctx.objs.single(Shape::Capsule { a: [x, y, g - 0.2], b: [x, y, g + height], r }, Mat::Other, tint, seed, 0.0);
}

/// A fence from (x0, y0) to (x1, y1).
pub fn fence(ctx: &mut Ctx, (x0, y0): (f64, f64), (x1, y1): (f64, f64), height: f64, seed: u32) {
    let (dx, dy) = (x1 - x0, y1 - y0);
    let len = (dx * dx + dy * dy).sqrt();
    if len < 0.5 || ctx.wet(x0, y0) || ctx.wet(x1, y1) {
        return;
    }
    let (c, s) = (dx / len, dy / len);
    let (mx, my) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (glo, ghi) = ctx.ground_range(&[(x0, y0), (x1, y1), (mx, my)]);
    let tint = [[0.3, 0.3, 0.3], [0.25, 0.18, 0.1], [0.45, 0.45, 0.43]][(seed % 3) as usize];
    ctx.objs.single(
        Shape::Box { x: mx, y: my, ha: len / 2.0, hb: 0.04, c, s, z0: glo - 0.2, z1: ghi + height },
        Mat::Other,
        tint,
        seed,
        1.0,
    );
}

/// A bench (seat and back as one block) at (x, y) along (c, s).
pub fn bench(ctx: &mut Ctx, x: f64, y: f64, (c, s): (f64, f64), seed: u32) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    let tint = [[0.25, 0.16, 0.09], [0.2, 0.2, 0.21], [0.1, 0.18, 0.1]][(seed % 3) as usize];
    ctx.objs.single(Shape::Box { x, y, ha: 0.9, hb: 0.28, c, s, z0: g, z1: g + 0.85 }, Mat::Other, tint, seed, 0.0);
}

/// A litter bin or bollard at (x, y).
pub fn bin(ctx: &mut Ctx, x: f64, y: f64, seed: u32) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    let tint = [[0.1, 0.2, 0.12], [0.15, 0.15, 0.16], [0.4, 0.35, 0.1]][(seed % 3) as usize];
    ctx.objs.single(Shape::Cylinder { x, y, r: 0.28, z0: g, z1: g + 1.0 }, Mat::Other, tint, seed, 0.0);
}

/// A camera tripod (three legs, a head) at (x, y).
pub fn tripod(ctx: &mut Ctx, x: f64, y: f64, seed: u32) {
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    let top = [x, y, g + 1.45];
    let tint = [0.05, 0.05, 0.05];
    ctx.objs.begin();
    for k in 0..3 {
        let a = (k as f64 / 3.0 + h1(seed, 1)) * std::f64::consts::TAU;
        ctx.objs.push(Shape::Capsule { a: [x + 0.55 * a.cos(), y + 0.55 * a.sin(), g], b: top, r: 0.025 }, Mat::Other, tint, seed, 0.0);
    }
    ctx.objs.push(Shape::Box { x, y, ha: 0.12, hb: 0.08, c: 1.0, s: 0.0, z0: g + 1.45, z1: g + 1.62 }, Mat::Other, tint, seed, 0.0);
}
