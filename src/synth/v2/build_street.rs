//! Along every town block's side of its streets: pavement trees, lamp posts, sign posts, parked
//! and moving vehicles, people; and the greenery, furniture and people scattered over blocks.

use super::build_town::BlockCtx;
use super::layout::{street_width, Block};
use super::math::lerp;
use super::noise::{h1, hash};
use super::props::{bench, bin, lamp, leaf, person, pole, tree, vehicle, Vehicle};
use super::scene::Ctx;

/// Benches and bins scattered over the block.
pub(super) fn furniture(ctx: &mut Ctx, b: &BlockCtx, n: u32) {
    for k in 0..n {
        let s = hash(b.id, k as i32, 310);
        let (x, y) = b.p(ctx, lerp(b.f.a0 + 1.0, b.f.a1 - 1.0, h1(s, 1)), lerp(b.f.b0 + 1.0, b.f.b1 - 1.0, h1(s, 2)));
        if h1(s, 3) < 0.6 {
            bench(ctx, x, y, b.dir(h1(s, 4) < 0.5), s);
        } else {
            bin(ctx, x, y, s);
        }
    }
}

/// Trees and bushes scattered over the block interior; `margin` keeps them off buildings.
pub(super) fn scatter_green(ctx: &mut Ctx, b: &BlockCtx, n: u32, salt: u32) {
    for k in 0..n {
        let s = hash(b.id, k as i32, 200 + salt as i32);
        let (a, bb) = (lerp(b.f.a0 + 2.0, b.f.a1 - 2.0, h1(s, 1)), lerp(b.f.b0 + 2.0, b.f.b1 - 2.0, h1(s, 2)));
        let (x, y) = b.p(ctx, a, bb);
        if ctx.layout.ground(x, y).g != super::layout::Ground::Grass && salt != 0 {
            continue;
        }
        if ctx.layout.ground(x, y).g == super::layout::Ground::Water {
            continue;
        }
        let conifer = h1(s, 3) < 0.2;
        let tint = leaf(ctx, s, conifer);
        tree(ctx, x, y, 1.5 + 3.5 * h1(s, 4), 4.0 + 14.0 * h1(s, 5), conifer, tint, s, true);
    }
}

/// People scattered over the block interior.
pub(super) fn people(ctx: &mut Ctx, b: &BlockCtx, n: u32) {
    for k in 0..n {
        let s = hash(b.id, k as i32, 300);
        let (x, y) = b.p(ctx, lerp(b.f.a0, b.f.a1, h1(s, 1)), lerp(b.f.b0, b.f.b1, h1(s, 2)));
        if ctx.layout.ground(x, y).g == super::layout::Ground::Water {
            continue;
        }
        person(ctx, x, y, s);
    }
}

/// Along the block's four edges: pavement trees, lamp posts, parked and moving vehicles, people.
pub(super) fn streets(ctx: &mut Ctx, b: &BlockCtx, block: Block) {
    let g = &ctx.layout.town;
    let cell = b.cell;
    let f = b.f;
    let id = b.id;
    let busy = b.urban;
    // (kind of line, along-axis is a, position of the line in block coords, inward sign)
    let sides = [
        (g.kv[cell.j], true, 0.0, 1.0),
        (g.kv[cell.j + 1], true, f.h, -1.0),
        (g.ku[cell.i], false, 0.0, 1.0),
        (g.ku[cell.i + 1], false, f.w, -1.0),
    ];
    for (n, &(kind, along_a, line, inward)) in sides.iter().enumerate() {
        let (w, side) = street_width(kind);
        let len = if along_a { f.w } else { f.h };
        let s0 = hash(id, n as i32, 400);
        let pt = |ctx: &Ctx, t: f64, off: f64| {
            let o = line + inward * off;
            if along_a {
                b.p(ctx, t, o)
            } else {
                b.p(ctx, o, t)
            }
        };
        let dir = b.dir(!along_a);
        let dir_in = if along_a { b.dir(true) } else { b.dir(false) };
        let dir_in = (dir_in.0 * inward, dir_in.1 * inward);
        let street_trees = block != Block::Industrial && h1(s0, 1) < 0.5 + 0.3 * (1.0 - busy);
        let spacing = 8.0 + 6.0 * h1(s0, 2);
        let mut t = w / 2.0 + side + spacing / 2.0;
        let mut k = 0;
        while t < len - w / 2.0 - side {
            k += 1;
            let s = hash(s0, k, 1);
            if street_trees && h1(s, 1) < 0.85 {
                let (x, y) = pt(ctx, t, w / 2.0 + side * 0.6);
                let tint = leaf(ctx, s, false);
                let top = 6.0 + 8.0 * h1(s, 3);
                tree(ctx, x, y, top * (0.24 + 0.14 * h1(s, 2)), top, false, tint, s, true);
            }
            if k % 3 == 0 {
                let (x, y) = pt(ctx, t + spacing / 2.0, w / 2.0 + 0.5);
                lamp(ctx, x, y, (-dir_in.0, -dir_in.1), if kind == 1 { 9.0 } else { 7.0 }, s);
            } else if h1(s, 8) < 0.06 {
                let (x, y) = pt(ctx, t + spacing / 2.0, w / 2.0 + 0.35);
                pole(ctx, x, y, 2.6, 0.04, [0.4, 0.4, 0.42], s);
            }
            t += spacing;
        }
        // Parked cars by the kerb and moving traffic on this side's lane.
        let mut t = w / 2.0 + side + 2.0 + 6.0 * h1(s0, 3);
        let parked = h1(s0, 4) < 0.75;
        let (mut k, lane) = (0, if kind == 1 { w / 2.0 - 5.0 } else { w / 4.0 });
        while t < len - w / 2.0 - side - 3.0 {
            k += 1;
            let s = hash(s0, k, 2);
            if parked && h1(s, 1) < 0.3 + 0.5 * busy {
                let (x, y) = pt(ctx, t, w / 2.0 - 1.1);
                vehicle(ctx, x, y, dir, if h1(s, 2) < 0.08 { Vehicle::Van } else { Vehicle::Car }, s);
            }
            if h1(s, 3) < 0.05 + 0.12 * busy {
                let (x, y) = pt(ctx, t, w / 2.0 - lane - 1.1 - if kind == 1 { 1.8 } else { 1.4 });
                let r = h1(s, 4);
                let kind = if r < 0.05 {
                    Vehicle::Bus
                } else if r < 0.12 {
                    Vehicle::Truck
                } else if r < 0.2 {
                    Vehicle::Van
                } else {
                    Vehicle::Car
                };
                vehicle(ctx, x, y, (-dir.0 * inward, -dir.1 * inward), kind, s);
            }
            t += 5.5 + 1.5 * h1(s, 5);
        }
        // People on the pavement.
        let walkers = (len / 100.0 * (1.0 + 12.0 * busy * busy) * h1(s0, 5)) as u32;
        for k in 0..walkers {
            let s = hash(s0, k as i32, 3);
            let (x, y) = pt(ctx, lerp(w / 2.0 + side, len - w / 2.0 - side, h1(s, 1)), w / 2.0 + side * lerp(0.2, 0.9, h1(s, 2)));
            person(ctx, x, y, s);
        }
        // A zebra crossing's waiting pedestrians at the first corner now and then.
        if h1(s0, 6) < 0.2 * busy {
            let (x, y) = pt(ctx, w / 2.0 + side + 1.0, w / 2.0 + 0.6);
            person(ctx, x, y, s0 ^ 5);
        }
    }
}
