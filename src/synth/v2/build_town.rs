//! Town blocks: which are built for a view, and dense city blocks (perimeter blocks and towers
//! with parapets, roof boxes, roof gardens), apartment slabs with balconies, industrial halls and
//! tanks, parks, parking lots, plazas, building sites. Suburbs are in `build_suburb`, what lines
//! the streets in `build_street`.

use super::build_street::{furniture, people, scatter_green, streets};
use super::layout::{street_width, Block, Cell, Layout};
use super::math::{lerp, mix};
use super::noise::{h1, hash};
use super::props::{building, fence, lamp, leaf, tree, tripod, vehicle, Roof, Vehicle};
use super::scene::Ctx;

/// A block's interior in block coordinates (a from u0, b from v0): where the pavements end.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// Cell size along u.
    pub w: f64,
    /// Cell size along v.
    pub h: f64,
    /// Interior: a0..a1 x b0..b1.
    pub a0: f64,
    pub a1: f64,
    pub b0: f64,
    pub b1: f64,
}

/// The interior of town cell `cell`.
pub fn frame(layout: &Layout, cell: &Cell) -> Frame {
    let g = &layout.town;
    let ins = |k: u8| {
        let (w, side) = street_width(k);
        w / 2.0 + side
    };
    let (w, h) = (cell.u1 - cell.u0, cell.v1 - cell.v0);
    Frame { w, h, a0: ins(g.ku[cell.i]), a1: w - ins(g.ku[cell.i + 1]), b0: ins(g.kv[cell.j]), b1: h - ins(g.kv[cell.j + 1]) }
}

/// Builds every visible town block.
pub fn build(ctx: &mut Ctx) {
    let layout = ctx.layout;
    let g = &layout.town;
    let (cx, cy) = ctx.centre;
    let (uc, vc) = g.local(cx, cy);
    let r = super::scene::OBJECT_RANGE;
    let i0 = g.us.partition_point(|&p| p < uc - r).saturating_sub(1);
    let i1 = g.us.partition_point(|&p| p < uc + r).min(g.us.len() - 1);
    let j0 = g.vs.partition_point(|&p| p < vc - r).saturating_sub(1);
    let j1 = g.vs.partition_point(|&p| p < vc + r).min(g.vs.len() - 1);
    for j in j0..j1 {
        for i in i0..i1 {
            let Some(block) = layout.block(i, j) else { continue };
            let cell = g.cell_at(i, j);
            let id = g.cell_hash(i, j);
            let top = block_top(block, id, layout, &cell);
            let corners = [(cell.u0, cell.v0), (cell.u1, cell.v0), (cell.u0, cell.v1), (cell.u1, cell.v1)].map(|(u, v)| g.world(u, v));
            let lo = [corners.iter().map(|p| p.0).fold(f64::MAX, f64::min), corners.iter().map(|p| p.1).fold(f64::MAX, f64::min)];
            let hi = [corners.iter().map(|p| p.0).fold(f64::MIN, f64::max), corners.iter().map(|p| p.1).fold(f64::MIN, f64::max)];
            if !ctx.needed(lo, hi, top) {
                continue;
            }
            let f = frame(layout, &cell);
            let b = BlockCtx { cell, f, id, axis: g.axis(), urban: urban_at(layout, &cell) };
            match block {
                Block::City => city(ctx, &b, top),
                Block::Apartments => apartments(ctx, &b),
                Block::Suburb => super::build_suburb::suburb(ctx, &b),
                Block::Industrial => industrial(ctx, &b),
                Block::Park => park(ctx, &b),
                Block::Parking => parking(ctx, &b),
                Block::Plaza => plaza(ctx, &b),
                Block::Construction => construction(ctx, &b),
            }
            streets(ctx, &b, block);
        }
    }
}

fn urban_at(layout: &Layout, cell: &Cell) -> f64 {
    let (x, y) = layout.town.world(0.5 * (cell.u0 + cell.u1), 0.5 * (cell.v0 + cell.v1));
    layout.urban(x, y)
}

/// The tallest a block's buildings get above the ground (decided before building it).
fn block_top(block: Block, id: u32, layout: &Layout, cell: &Cell) -> f64 {
    match block {
        Block::City => {
            let u = urban_at(layout, cell);
            let tower = h1(id, 40) < 0.15 + 0.45 * (u - 0.6).max(0.0) / 0.4;
            if tower {
                lerp(40.0, 160.0, h1(id, 41).powi(2))
            } else {
                lerp(14.0, 30.0, h1(id, 41))
            }
        }
        Block::Apartments => lerp(15.0, 40.0, h1(id, 41)),
        Block::Construction => 45.0,
        Block::Industrial => 25.0,
        Block::Park => 25.0,
        _ => 14.0,
    }
}

/// A block being built: its cell, interior, hash, grid axis and urbanity.
pub(super) struct BlockCtx {
    pub(super) cell: Cell,
    pub(super) f: Frame,
    pub(super) id: u32,
    pub(super) axis: (f64, f64),
    pub(super) urban: f64,
}

impl BlockCtx {
    /// World point of block point (a, b).
    pub(super) fn p(&self, ctx: &Ctx, a: f64, b: f64) -> (f64, f64) {
        ctx.layout.town.world(self.cell.u0 + a, self.cell.v0 + b)
    }
    /// The block's u axis turned by 90° when `swap`.
    pub(super) fn dir(&self, swap: bool) -> (f64, f64) {
        if swap {
            (-self.axis.1, self.axis.0)
        } else {
            self.axis
        }
    }
}

fn city(ctx: &mut Ctx, b: &BlockCtx, top: f64) {
    let f = &b.f;
    let id = b.id;
    let storey = 3.0 + 0.6 * h1(id, 42);
    let (w, h) = (f.a1 - f.a0, f.b1 - f.b0);
    let flat = |k: u32| Roof::Flat { parapet: 0.6 + 0.8 * h1(k, 1), boxes: (h1(k, 2) * 7.0) as u32 };
    if top > 35.0 {
        // One or two towers on a podium.
        let podium = storey * (1.0 + (h1(id, 43) * 3.0).floor());
        let (cx, cy) = b.p(ctx, 0.5 * (f.a0 + f.a1), 0.5 * (f.b0 + f.b1));
        building(ctx, (cx, cy), (w / 2.0, h / 2.0), b.axis, podium, storey, flat(id ^ 1), id ^ 1, false);
        let towers = if w.max(h) > 70.0 && h1(id, 44) < 0.5 { 2 } else { 1 };
        for t in 0..towers {
            let k = hash(id, t, 45);
            let (tw, th) = ((w / towers as f64) * (0.3 + 0.15 * h1(k, 1)), h * (0.3 + 0.15 * h1(k, 2)));
            let a = f.a0 + (t as f64 + 0.5) * w / towers as f64;
            let (x, y) = b.p(ctx, a, 0.5 * (f.b0 + f.b1));
            let height = top * (0.6 + 0.4 * h1(k, 3));
            building(ctx, (x, y), (tw, th), b.axis, height, storey, flat(k), k, h1(k, 4) < 0.3);
        }
        return;
    }
    // A perimeter block: bars along the four sides, split into buildings of their own height.
    let depth = 11.0 + 6.0 * h1(id, 46);
    let courtyard = w > 2.0 * depth + 8.0 && h > 2.0 * depth + 8.0;
    let mut bars: Vec<[f64; 4]> = Vec::new();
    if courtyard {
        bars.push([f.a0, f.a1, f.b0, f.b0 + depth]);
        bars.push([f.a0, f.a1, f.b1 - depth, f.b1]);
        bars.push([f.a0, f.a0 + depth, f.b0 + depth, f.b1 - depth]);
        bars.push([f.a1 - depth, f.a1, f.b0 + depth, f.b1 - depth]);
    } else {
        bars.push([f.a0, f.a1, f.b0, f.b1]);
    }
    for (n, r) in bars.iter().enumerate() {
        let along_a = r[1] - r[0] >= r[3] - r[2];
        let len = if along_a { r[1] - r[0] } else { r[3] - r[2] };
        let parts = ((len / (14.0 + 16.0 * h1(id, 47 + n as u32))).round() as usize).max(1);
        for k in 0..parts {
            let s = hash(id, n as i32, k as i32);
            let (t0, t1) = (k as f64 / parts as f64, (k + 1) as f64 / parts as f64);
            let q = if along_a {
                [lerp(r[0], r[1], t0), lerp(r[0], r[1], t1), r[2], r[3]]
            } else {
                [r[0], r[1], lerp(r[2], r[3], t0), lerp(r[2], r[3], t1)]
            };
            let (x, y) = b.p(ctx, 0.5 * (q[0] + q[1]), 0.5 * (q[2] + q[3]));
            let storeys = (top / storey * (0.6 + 0.4 * h1(s, 1))).round().max(3.0);
            let roof = if h1(s, 3) < 0.12 { Roof::Hip(3.0 + 2.0 * h1(s, 4)) } else { flat(s) };
            building(
                ctx,
                (x, y),
                (0.5 * (q[1] - q[0]) - 0.05, 0.5 * (q[3] - q[2]) - 0.05),
                b.axis,
                storeys * storey,
                storey,
                roof,
                s,
                h1(s, 2) < 0.35,
            );
        }
    }
    if courtyard && h1(id, 50) < 0.7 {
        for k in 0..(2 + (h1(id, 51) * 5.0) as u32) {
            let s = hash(id, k as i32, 52);
            let (a, bb) = (lerp(f.a0 + depth + 3.0, f.a1 - depth - 3.0, h1(s, 1)), lerp(f.b0 + depth + 3.0, f.b1 - depth - 3.0, h1(s, 2)));
            let (x, y) = b.p(ctx, a, bb);
            let tint = leaf(ctx, s, false);
            tree(ctx, x, y, 2.0 + 2.5 * h1(s, 3), 6.0 + 8.0 * h1(s, 4), false, tint, s, true);
        }
    }
}

fn apartments(ctx: &mut Ctx, b: &BlockCtx) {
    let f = &b.f;
    let id = b.id;
    let storey = 2.9;
    let storeys = (5.0 + 8.0 * h1(id, 41)).round();
    let along_a = h1(id, 53) < 0.5;
    let (len, span) = if along_a { (f.a1 - f.a0, f.b1 - f.b0) } else { (f.b1 - f.b0, f.a1 - f.a0) };
    let depth = 12.0 + 4.0 * h1(id, 54);
    let gap = 18.0 + 14.0 * h1(id, 55);
    let n = ((span + gap) / (depth + gap)).floor().max(1.0) as usize;
    let used = n as f64 * depth + (n - 1) as f64 * gap;
    for k in 0..n {
        let s = hash(id, k as i32, 56);
        let c = (span - used) / 2.0 + depth / 2.0 + k as f64 * (depth + gap);
        let l = len * (0.7 + 0.25 * h1(s, 1));
        let (a, bb) = if along_a { (f.a0 + len / 2.0, f.b0 + c) } else { (f.a0 + c, f.b0 + len / 2.0) };
        let (x, y) = b.p(ctx, a, bb);
        let half = if along_a { (l / 2.0, depth / 2.0) } else { (depth / 2.0, l / 2.0) };
        let roof = Roof::Flat { parapet: 0.5, boxes: (h1(s, 2) * 4.0) as u32 };
        building(ctx, (x, y), half, b.axis, storeys * storey, storey, roof, s, h1(s, 3) < 0.7);
    }
    scatter_green(ctx, b, 6 + (h1(id, 57) * 10.0) as u32, 3);
    people(ctx, b, (2.0 + 8.0 * b.urban) as u32);
}

fn industrial(ctx: &mut Ctx, b: &BlockCtx) {
    let f = &b.f;
    let id = b.id;
    let (w, h) = (f.a1 - f.a0, f.b1 - f.b0);
    let n = 1 + (h1(id, 60) * 2.0) as usize;
    for k in 0..n {
        let s = hash(id, k as i32, 61);
        let (a0, a1) = (f.a0 + k as f64 * w / n as f64 + 4.0, f.a0 + (k + 1) as f64 * w / n as f64 - 4.0);
        let (b0, b1) = (f.b0 + 6.0, f.b0 + 6.0 + (h - 12.0) * (0.5 + 0.4 * h1(s, 1)));
        if a1 - a0 < 8.0 || b1 - b0 < 8.0 {
            continue;
        }
        let (x, y) = b.p(ctx, 0.5 * (a0 + a1), 0.5 * (b0 + b1));
        let height = 7.0 + 9.0 * h1(s, 2);
        let roof = if h1(s, 3) < 0.3 {
            Roof::Shed(2.0)
        } else if h1(s, 3) < 0.45 {
            Roof::Gable(2.5)
        } else {
            Roof::Flat { parapet: 0.4, boxes: (h1(s, 4) * 6.0) as u32 }
        };
        building(ctx, (x, y), (0.5 * (a1 - a0), 0.5 * (b1 - b0)), b.axis, height, height, roof, s | 1, false);
    }
    // Tanks, containers, trucks in the yard (the strip left along b1).
    let yard_b = f.b1 - 8.0;
    for k in 0..(h1(id, 62) * 10.0) as u32 {
        let s = hash(id, k as i32, 63);
        let a = lerp(f.a0 + 5.0, f.a1 - 5.0, h1(s, 1));
        let (x, y) = b.p(ctx, a, yard_b + 3.0 * (h1(s, 2) - 0.5));
        if ctx.wet(x, y) {
            continue;
        }
        match (h1(s, 3) * 4.0) as u32 {
            0 => {
                let r = 3.0 + 5.0 * h1(s, 4);
                let g = ctx.z(x, y);
                let tint = mix(ctx.pal.metal, [0.7, 0.7, 0.68], 0.5);
                ctx.objs.single(
                    super::shapes::Shape::Cylinder { x, y, r, z0: g - 0.5, z1: g + 6.0 + 10.0 * h1(s, 5) },
                    super::objects::Mat::Other,
                    tint,
                    s,
                    0.0,
                );
            }
            1 => {
                let g = ctx.z(x, y);
                let tint = super::palette::pick(&ctx.pal.container, s);
                let (c, sn) = b.axis;
                ctx.objs.single(
                    super::shapes::Shape::Box { x, y, ha: 6.1, hb: 1.22, c, s: sn, z0: g, z1: g + 2.6 },
                    super::objects::Mat::Other,
                    tint,
                    s,
                    2.0,
                );
            }
            _ => vehicle(ctx, x, y, b.axis, if h1(s, 6) < 0.6 { Vehicle::Truck } else { Vehicle::Van }, s),
        }
    }
    people(ctx, b, 2);
}

fn park(ctx: &mut Ctx, b: &BlockCtx) {
    scatter_green(ctx, b, 15 + (h1(b.id, 70) * 30.0) as u32, 0);
    furniture(ctx, b, 4 + (h1(b.id, 74) * 8.0) as u32);
    people(ctx, b, (3.0 + 15.0 * b.urban) as u32);
    if h1(b.id, 71) < 0.15 {
        let (x, y) = b.p(ctx, lerp(b.f.a0, b.f.a1, h1(b.id, 72)), lerp(b.f.b0, b.f.b1, h1(b.id, 73)));
        tripod(ctx, x, y, b.id);
    }
}

fn parking(ctx: &mut Ctx, b: &BlockCtx) {
    let f = &b.f;
    let id = b.id;
    let occupancy = 0.3 + 0.65 * h1(id, 80);
    // Stalls 2.5 m wide on the lot's 2.5 m lattice (cell coordinates, as the markings), rows of 5 m
    // stalls back to back with a 6.5 m aisle: a pair of rows every 16.5 m.
    let mut k = 0;
    let mut pair = (f.b0 / 16.5).ceil() * 16.5;
    while pair + 10.0 < f.b1 {
        for r in 0..2 {
            let rowc = pair + 2.5 + 5.0 * r as f64;
            let mut a = (f.a0 / 2.5).ceil() * 2.5 + 1.25;
            while a + 1.25 < f.a1 {
                k += 1;
                let s = hash(id, k, 81);
                if h1(s, 1) < occupancy {
                    let (x, y) = b.p(ctx, a, rowc);
                    let (c, sn) = b.dir(true);
                    let flip = if r == 0 { 1.0 } else { -1.0 };
                    vehicle(ctx, x, y, (c * flip, sn * flip), if h1(s, 3) < 0.1 { Vehicle::Van } else { Vehicle::Car }, s);
                }
                a += 2.5;
            }
        }
        pair += 16.5;
    }
    for n in 0..4 {
        let s = hash(id, n, 82);
        let (x, y) = b.p(ctx, lerp(f.a0, f.a1, h1(s, 1)), lerp(f.b0, f.b1, h1(s, 2)));
        lamp(ctx, x, y, (1.0, 0.0), 8.0, s);
    }
    people(ctx, b, 3);
}

fn plaza(ctx: &mut Ctx, b: &BlockCtx) {
    furniture(ctx, b, 6 + (h1(b.id, 92) * 10.0) as u32);
    people(ctx, b, (15.0 + 40.0 * b.urban) as u32);
    scatter_green(ctx, b, 4 + (h1(b.id, 90) * 8.0) as u32, 0);
    for n in 0..6 {
        let s = hash(b.id, n, 91);
        let (x, y) = b.p(ctx, lerp(b.f.a0, b.f.a1, h1(s, 1)), lerp(b.f.b0, b.f.b1, h1(s, 2)));
        lamp(ctx, x, y, (0.0, 1.0), 5.0, s);
    }
}

fn construction(ctx: &mut Ctx, b: &BlockCtx) {
    let f = &b.f;
    let id = b.id;
    // A crane: mast and jib.
    let (x, y) = b.p(ctx, lerp(f.a0, f.a1, 0.3 + 0.4 * h1(id, 100)), lerp(f.b0, f.b1, 0.3 + 0.4 * h1(id, 101)));
    if ctx.wet(x, y) {
        return;
    }
    let g = ctx.z(x, y);
    let mast = 25.0 + 15.0 * h1(id, 102);
    let yellow = [0.55, 0.4, 0.03];
    let a = h1(id, 103) * std::f64::consts::TAU;
    ctx.objs.begin();
    ctx.objs.push(
        super::shapes::Shape::Box { x, y, ha: 0.8, hb: 0.8, c: 1.0, s: 0.0, z0: g, z1: g + mast },
        super::objects::Mat::Other,
        yellow,
        id,
        3.0,
    );
    let (ex, ey) = (x + 35.0 * a.cos(), y + 35.0 * a.sin());
    let (bx, by) = (x - 10.0 * a.cos(), y - 10.0 * a.sin());
    ctx.objs.push(
        super::shapes::Shape::Capsule { a: [bx, by, g + mast], b: [ex, ey, g + mast], r: 0.6 },
        super::objects::Mat::Other,
        yellow,
        id,
        3.0,
    );
    // A half-built shell and machines.
    let (sx, sy) = b.p(ctx, lerp(f.a0, f.a1, 0.7), lerp(f.b0, f.b1, 0.6));
    building(
        ctx,
        (sx, sy),
        ((f.a1 - f.a0) * 0.18, (f.b1 - f.b0) * 0.18),
        b.axis,
        3.0 + 9.0 * h1(id, 104),
        3.0,
        Roof::Flat { parapet: 0.0, boxes: 0 },
        id ^ 77,
        false,
    );
    for k in 0..(2 + (h1(id, 105) * 4.0) as u32) {
        let s = hash(id, k as i32, 106);
        let (x, y) = b.p(ctx, lerp(f.a0 + 5.0, f.a1 - 5.0, h1(s, 1)), lerp(f.b0 + 5.0, f.b1 - 5.0, h1(s, 2)));
        vehicle(ctx, x, y, b.dir(h1(s, 3) < 0.5), if h1(s, 4) < 0.5 { Vehicle::Truck } else { Vehicle::Van }, s);
    }
    people(ctx, b, 4);
    // A site fence along the a0 side.
    let (p0, p1) = (b.p(ctx, f.a0 + 0.5, f.b0 + 0.5), b.p(ctx, f.a0 + 0.5, f.b1 - 0.5));
    fence(ctx, p0, p1, 2.0, id);
}
