//! Countryside cells: hedges (rows of overlapping bushes, now and then a tree) on hedge lines,
//! utility poles along country roads, isolated trees and bushes in meadows, orchards in rows,
//! farmsteads (barns, houses, silos, a tractor), and rare people and tripods in the open.

use super::layout::{country_width, Ground, Rural};
use super::math::lerp;
use super::noise::{h1, hash};
use super::props::{building, leaf, person, pole, tree, tripod, vehicle, Roof, Vehicle};
use super::scene::Ctx;

/// Builds every visible countryside cell.
pub fn build(ctx: &mut Ctx) {
    let layout = ctx.layout;
    let g = &layout.country;
    let (cx, cy) = ctx.centre;
    let (uc, vc) = g.local(cx, cy);
    let r = super::scene::OBJECT_RANGE;
    let i0 = g.us.partition_point(|&p| p < uc - r).saturating_sub(1);
    let i1 = g.us.partition_point(|&p| p < uc + r).min(g.us.len() - 1);
    let j0 = g.vs.partition_point(|&p| p < vc - r).saturating_sub(1);
    let j1 = g.vs.partition_point(|&p| p < vc + r).min(g.vs.len() - 1);
    for j in j0..j1 {
        for i in i0..i1 {
            let cell = g.cell_at(i, j);
            let corners = [(cell.u0, cell.v0), (cell.u1, cell.v0), (cell.u0, cell.v1), (cell.u1, cell.v1)].map(|(u, v)| g.world(u, v));
            let lo =
                [corners.iter().map(|p| p.0).fold(f64::MAX, f64::min) - 5.0, corners.iter().map(|p| p.1).fold(f64::MAX, f64::min) - 5.0];
            let hi =
                [corners.iter().map(|p| p.0).fold(f64::MIN, f64::max) + 5.0, corners.iter().map(|p| p.1).fold(f64::MIN, f64::max) + 5.0];
            if !ctx.needed(lo, hi, 25.0) {
                continue;
            }
            let id = g.cell_hash(i, j);
            let kind = layout.rural(i, j);
            // The cell's low u and low v lines (each line is built by one cell).
            edge(ctx, id, g.ku[i], true, cell.u0, cell.v0, cell.v1);
            edge(ctx, id ^ 0x77, g.kv[j], false, cell.v0, cell.u0, cell.u1);
            let (w, h) = (cell.u1 - cell.u0, cell.v1 - cell.v0);
            let at = |ctx: &Ctx, a: f64, b: f64| ctx.layout.country.world(cell.u0 + a, cell.v0 + b);
            match kind {
                Rural::Meadow => {
                    for k in 0..(h1(id, 1) * h1(id, 2) * 12.0) as u32 {
                        let s = hash(id, k as i32, 3);
                        let (x, y) = at(ctx, lerp(3.0, w - 3.0, h1(s, 1)), lerp(3.0, h - 3.0, h1(s, 2)));
                        if ctx.layout.ground(x, y).g != Ground::Meadow {
                            continue;
                        }
                        let bush = h1(s, 3) < 0.4;
                        let conifer = h1(s, 4) < 0.2;
                        let tint = leaf(ctx, s, conifer);
                        if bush {
                            tree(ctx, x, y, 1.0 + 1.5 * h1(s, 5), 1.5 + 2.0 * h1(s, 6), false, tint, s, false);
                        } else {
                            tree(ctx, x, y, 2.5 + 4.0 * h1(s, 5), 8.0 + 14.0 * h1(s, 6), conifer, tint, s, true);
                        }
                    }
                }
                Rural::Orchard => {
                    let sp = 5.0 + 3.0 * h1(id, 4);
                    let mut a = 4.0;
                    while a < w - 4.0 {
                        let mut b = 4.0;
                        while b < h - 4.0 {
                            let s = hash(id, (a * 10.0) as i32, (b * 10.0) as i32);
                            let (x, y) = at(ctx, a, b);
                            if h1(s, 1) < 0.93 && ctx.layout.ground(x, y).g == Ground::Meadow {
                                let tint = leaf(ctx, id ^ (s & 3), false);
                                tree(ctx, x, y, 1.4 + 0.8 * h1(s, 2), 3.5 + 1.5 * h1(s, 3), false, tint, s, true);
                            }
                            b += sp;
                        }
                        a += sp * 1.3;
                    }
                }
                Rural::Farm => {
                    let (ca, cb) = (w / 2.0, h / 2.0);
                    let (c, s) = g.axis();
                    for k in 0..(2 + (h1(id, 5) * 3.0) as u32) {
                        let sd = hash(id, k as i32, 6);
                        let (da, db) = ((h1(sd, 1) - 0.5) * 45.0, (h1(sd, 2) - 0.5) * 35.0);
                        let (x, y) = at(ctx, ca + da, cb + db);
                        if ctx.layout.ground(x, y).g == Ground::Water {
                            continue;
                        }
                        let barn = h1(sd, 3) < 0.6;
                        let (ha, hb) = if barn {
                            (8.0 + 10.0 * h1(sd, 4), 6.0 + 5.0 * h1(sd, 5))
                        } else {
                            (5.0 + 2.0 * h1(sd, 4), 4.0 + 1.5 * h1(sd, 5))
                        };
                        let height = if barn { 5.0 + 3.0 * h1(sd, 6) } else { 5.8 };
                        let rise = hb * (0.4 + 0.4 * h1(sd, 7));
                        building(ctx, (x, y), (ha, hb), (c, s), height, if barn { height } else { 2.9 }, Roof::Gable(rise), sd, false);
                    }
                    if h1(id, 7) < 0.5 {
                        let (x, y) = at(ctx, ca + 25.0, cb - 12.0);
                        if !ctx.wet(x, y) {
                            let z = ctx.z(x, y);
                            ctx.objs.single(
                                super::shapes::Shape::Cylinder { x, y, r: 3.0, z0: z - 0.5, z1: z + 14.0 },
                                super::objects::Mat::Other,
                                [0.5, 0.5, 0.5],
                                id,
                                0.0,
                            );
                        }
                    }
                    let (x, y) = at(ctx, ca - 10.0, cb + 14.0);
                    vehicle(ctx, x, y, (c, s), Vehicle::Van, id ^ 3);
                    let (x, y) = at(ctx, ca + 4.0, cb + 16.0);
                    person(ctx, x, y, id ^ 4);
                }
                _ => {}
            }
            // Rare people and tripods in the open (surveyors, walkers).
            for k in 0..2 {
                let s = hash(id, k, 9);
                if h1(s, 1) < 0.08 {
                    let (x, y) = at(ctx, lerp(5.0, w - 5.0, h1(s, 2)), lerp(5.0, h - 5.0, h1(s, 3)));
                    let gk = ctx.layout.ground(x, y).g;
                    if gk == Ground::Water || gk == Ground::ForestFloor {
                        continue;
                    }
                    person(ctx, x, y, s);
                    if h1(s, 4) < 0.4 {
                        tripod(ctx, x + 1.2, y + 0.5, s);
                    }
                }
            }
        }
    }
}

/// Objects along one line of the countryside grid between `t0` and `t1`: `const_u` lines have
/// u = `pos`.
fn edge(ctx: &mut Ctx, id: u32, kind: u8, const_u: bool, pos: f64, t0: f64, t1: f64) {
    let g = &ctx.layout.country;
    let at = |t: f64, off: f64| if const_u { g.world(pos + off, t) } else { g.world(t, pos + off) };
    match kind {
        1 => {
            // A hedge: overlapping bushes every ~1.3 m, gaps now and then, some trees.
            let height = 1.6 + 2.0 * h1(id, 20);
            let mut t = t0;
            let mut k = 0;
            while t < t1 {
                k += 1;
                let s = hash(id, k, 21);
                let gap = super::noise::value(id, t / 25.0, 0.3) < 0.18;
                let (x, y) = at(t, (h1(s, 1) - 0.5) * 0.6);
                if !gap && ctx.layout.ground(x, y).g == Ground::Meadow {
                    let tint = leaf(ctx, s, false);
                    if h1(s, 2) < 0.04 {
                        tree(ctx, x, y, 3.0 + 2.5 * h1(s, 3), 10.0 + 8.0 * h1(s, 4), false, tint, s, true);
                    } else {
                        tree(ctx, x, y, 1.0 + 0.5 * h1(s, 3), height * (0.8 + 0.4 * h1(s, 4)), false, tint, s, false);
                    }
                }
                t += 1.1 + 0.5 * h1(s, 5);
            }
        }
        3 => {
            // Utility poles beside a country road.
            let off = country_width(3) / 2.0 + 1.5;
            let sp = 45.0 + 15.0 * h1(id, 22);
            let mut t = t0 + sp * h1(id, 23);
            let wood = [0.18, 0.13, 0.08];
            let with_poles = h1(id, 24) < 0.5;
            let mut k = 0;
            while t < t1 {
                k += 1;
                let s = hash(id, k, 25);
                let (x, y) = at(t, off);
                if with_poles && ctx.layout.ground(x, y).g == Ground::Meadow {
                    pole(ctx, x, y, 8.0 + 2.0 * h1(s, 1), 0.13, wood, s);
                }
                // Traffic on the road, sometimes.
                if h1(s, 2) < 0.15 {
                    let (x, y) = at(t + 10.0, if h1(s, 3) < 0.5 { 1.6 } else { -1.6 });
                    if ctx.layout.ground(x, y).g == Ground::Road {
                        let (dx, dy) = if const_u {
                            let (c, sn) = g.axis();
                            (-sn, c)
                        } else {
                            g.axis()
                        };
                        vehicle(ctx, x, y, (dx, dy), if h1(s, 4) < 0.2 { Vehicle::Truck } else { Vehicle::Car }, s);
                    }
                }
                t += sp;
            }
        }
        _ => {}
    }
}
