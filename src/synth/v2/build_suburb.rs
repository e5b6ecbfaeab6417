//! Suburban blocks: lots in two rows facing the streets, each with a house (gable, hip, shed or
//! flat roof, sometimes an L-shaped wing), a drive with a car, garden trees and bushes, a shed,
//! fences or clipped hedges, now and then a pool.

use super::build_town::{BlockCtx, Frame};
use super::math::lerp;
use super::noise::{h1, hash};
use super::props::{building, fence, leaf, person, tree, vehicle, Roof, Vehicle};
use super::scene::Ctx;

/// One suburban lot.
#[derive(Clone, Copy, Debug)]
pub struct Lot {
    /// Lot rectangle (block coordinates).
    pub rect: [f64; 4],
    /// House centre and half sizes (block coordinates, axis-aligned in the block).
    pub house: [f64; 4],
    /// Driveway rectangle.
    pub drive: [f64; 4],
    /// Pool rectangle, if any.
    pub pool: Option<[f64; 4]>,
    /// Lot hash.
    pub seed: u32,
    /// The lot's street side is towards -b (false) or +b (true) (swapped axes when `swap`).
    pub front_high: bool,
    /// Rows run along b instead of a.
    pub swap: bool,
}

/// What a point of a suburban block is: driveway or pool.
pub struct LotGround {
    /// On the driveway.
    pub driveway: bool,
    /// In the pool.
    pub pool: bool,
}

/// Lot count along the block and lot width.
fn lot_plan(id: u32, f: &Frame) -> (bool, f64, f64, usize, f64) {
    let swap = f.h - (f.b0 + f.h - f.b1) > f.w - (f.a0 + f.w - f.a1);
    let (len0, len1) = if swap { (f.b0, f.b1) } else { (f.a0, f.a1) };
    let lw = 14.0 + 10.0 * h1(id, 30);
    let n = ((len1 - len0) / lw).floor().max(1.0) as usize;
    (swap, len0, len1, n, (len1 - len0) / n as f64)
}

/// The lots of a suburban block.
pub fn lots(id: u32, f: &Frame) -> Vec<Lot> {
    let (swap, l0, _, n, lw) = lot_plan(id, f);
    let (d0, d1) = if swap { (f.a0, f.a1) } else { (f.b0, f.b1) };
    let mid = 0.5 * (d0 + d1);
    let mut out = Vec::with_capacity(2 * n);
    for row in 0..2 {
        for k in 0..n {
            let seed = hash(id, k as i32, row);
            let (x0, x1) = (l0 + k as f64 * lw, l0 + (k + 1) as f64 * lw);
            let (y0, y1) = if row == 0 { (d0, mid) } else { (mid, d1) };
            let depth = y1 - y0;
            let hw = (lw * (0.28 + 0.12 * h1(seed, 1))).min(7.0);
            let hd = (depth * (0.22 + 0.1 * h1(seed, 2))).min(6.5);
            let setback = 4.0 + 4.0 * h1(seed, 3);
            // Row 0 faces the low side, row 1 the high side.
            let (cy, front_high) = if row == 0 { (y0 + setback + hd, false) } else { (y1 - setback - hd, true) };
            let drive_left = h1(seed, 4) < 0.5;
            let cx = 0.5 * (x0 + x1) + if drive_left { 1.8 } else { -1.8 };
            let (dx0, dx1) = if drive_left { (cx - hw - 3.2, cx - hw - 0.2) } else { (cx + hw + 0.2, cx + hw + 3.2) };
            let (dy0, dy1) = if row == 0 { (y0, cy + hd) } else { (cy - hd, y1) };
            let pool = (h1(seed, 5) < 0.15 && depth > 2.0 * hd + setback + 8.0).then(|| {
                let py = if row == 0 { y1 - 5.0 } else { y0 + 5.0 };
                [cx - 3.0, cx + 3.0, py - 2.0, py + 2.0]
            });
            out.push(Lot { rect: [x0, x1, y0, y1], house: [cx, cy, hw, hd], drive: [dx0, dx1, dy0, dy1], pool, seed, front_high, swap });
        }
    }
    out
}

/// Whether block point (a, b) of a suburban block lies on a driveway or in a pool.
pub fn suburb_lot(id: u32, f: &Frame, a: f64, b: f64) -> Option<LotGround> {
    let (swap, l0, _, n, lw) = lot_plan(id, f);
    let (x, y) = if swap { (b, a) } else { (a, b) };
    let (d0, d1) = if swap { (f.a0, f.a1) } else { (f.b0, f.b1) };
    let k = ((x - l0) / lw).floor();
    if k < 0.0 || k >= n as f64 || y < d0 || y > d1 {
        return None;
    }
    let row = i32::from(y >= 0.5 * (d0 + d1));
    let seed = hash(id, k as i32, row);
    let lots = lots(id, f);
    let lot = lots.iter().find(|l| l.seed == seed)?;
    let inside = |r: [f64; 4]| x >= r[0] && x <= r[1] && y >= r[2] && y <= r[3];
    Some(LotGround { driveway: inside(lot.drive), pool: lot.pool.is_some_and(inside) })
}

pub(super) fn suburb(ctx: &mut Ctx, b: &BlockCtx) {
    let id = b.id;
    for lot in lots(id, &b.f) {
        let s = lot.seed;
        let (hx, hy) = if lot.swap { (lot.house[1], lot.house[0]) } else { (lot.house[0], lot.house[1]) };
        let (ha, hb) = if lot.swap { (lot.house[3], lot.house[2]) } else { (lot.house[2], lot.house[3]) };
        let (x, y) = b.p(ctx, hx, hy);
        let storeys = 1.0 + (h1(s, 6) * 2.0).floor();
        let pitch = (25.0 + 20.0 * h1(s, 7)).to_radians().tan();
        let r = h1(s, 8);
        let roof = match r {
            _ if r < 0.5 => Roof::Gable(ha.min(hb) * pitch),
            _ if r < 0.82 => Roof::Hip(ha.min(hb) * pitch),
            _ if r < 0.9 => Roof::Shed(1.5),
            _ => Roof::Flat { parapet: 0.3, boxes: 1 },
        };
        building(ctx, (x, y), (ha, hb), b.axis, storeys * 2.9 + 0.3, 2.9, roof, s, false);
        // An L-shaped house: a lower wing off one end, towards the back garden.
        if h1(s, 15) < 0.35 {
            let (wa, wb) = (ha.min(hb) * 0.5, ha.max(hb) * 0.45);
            let back = if lot.front_high { -1.0 } else { 1.0 };
            let (la, lb) = (
                lot.house[0] + (lot.house[2] - wa) * if h1(s, 16) < 0.5 { 1.0 } else { -1.0 },
                lot.house[1] + back * (lot.house[3] + wb - 0.5),
            );
            let (la, lb, wa, wb) = if lot.swap { (lb, la, wb, wa) } else { (la, lb, wa, wb) };
            let (wx, wy) = b.p(ctx, la, lb);
            let pitch = (30.0f64).to_radians().tan();
            building(ctx, (wx, wy), (wa, wb), b.axis, 2.9 + 0.3, 2.9, Roof::Gable(wa.min(wb) * pitch), s ^ 0x1f, false);
        }
        // A garden shed.
        if h1(s, 17) < 0.3 {
            let r = lot.rect;
            let (sa, sb) = (lerp(r[0] + 2.0, r[1] - 2.0, h1(s, 18)), if lot.front_high { r[2] + 2.0 } else { r[3] - 2.0 });
            let (sa, sb) = if lot.swap { (sb, sa) } else { (sa, sb) };
            let (sx, sy) = b.p(ctx, sa, sb);
            building(ctx, (sx, sy), (1.3, 1.0), b.axis, 2.1, 2.1, Roof::Shed(0.3), s ^ 0x2f, false);
        }
        // A car on the driveway, sometimes.
        if h1(s, 9) < 0.6 {
            let d = lot.drive;
            let (ca, cb) = (0.5 * (d[0] + d[1]), if lot.front_high { d[3] - 3.5 } else { d[2] + 3.5 });
            let (ca, cb) = if lot.swap { (cb, ca) } else { (ca, cb) };
            let (x, y) = b.p(ctx, ca, cb);
            vehicle(ctx, x, y, b.dir(!lot.swap), Vehicle::Car, s ^ 3);
        }
        // Garden trees and bushes in the back.
        let rect = lot.rect;
        for k in 0..(h1(s, 10) * 4.0) as u32 {
            let t = hash(s, k as i32, 11);
            let (ta, tb) = (
                lerp(rect[0] + 1.5, rect[1] - 1.5, h1(t, 1)),
                if lot.front_high { lerp(rect[2] + 1.5, rect[2] + 6.0, h1(t, 2)) } else { lerp(rect[3] - 6.0, rect[3] - 1.5, h1(t, 2)) },
            );
            let (ta, tb) = if lot.swap { (tb, ta) } else { (ta, tb) };
            let (x, y) = b.p(ctx, ta, tb);
            let conifer = h1(t, 3) < 0.25;
            let small = h1(t, 4) < 0.5;
            let (rr, top) = if small { (0.8 + 0.8 * h1(t, 5), 1.2 + 1.5 * h1(t, 6)) } else { (2.0 + 2.5 * h1(t, 5), 6.0 + 8.0 * h1(t, 6)) };
            let tint = leaf(ctx, t, conifer);
            tree(ctx, x, y, rr, top, conifer, tint, t, !small);
        }
        // Fences or hedges along the side boundaries.
        if h1(s, 12) < 0.55 {
            let (fa, fb0, fb1) = (rect[1], rect[2], rect[3]);
            let (p0, p1) = if lot.swap { ((fb0, fa), (fb1, fa)) } else { ((fa, fb0), (fa, fb1)) };
            let (p0, p1) = (b.p(ctx, p0.0, p0.1), b.p(ctx, p1.0, p1.1));
            if h1(s, 19) < 0.5 {
                fence(ctx, p0, p1, 1.0 + 0.8 * h1(s, 13), s);
            } else {
                // A clipped hedge: bushes every 0.9 m.
                let len = (p1.0 - p0.0).hypot(p1.1 - p0.1);
                let n = (len / 0.9) as u32;
                let height = 1.2 + 0.8 * h1(s, 13);
                let tint = leaf(ctx, s ^ 0x3e, false);
                for k in 0..n {
                    let t = (k as f64 + 0.5) / n as f64;
                    let (x, y) = (lerp(p0.0, p1.0, t), lerp(p0.1, p1.1, t));
                    tree(ctx, x, y, 0.6, height, false, tint, hash(s, k as i32, 20), false);
                }
            }
        }
        // Bushes along the house front.
        for k in 0..(h1(s, 21) * 4.0) as u32 {
            let t = hash(s, k as i32, 22);
            let along = (h1(t, 1) - 0.5) * 2.0 * lot.house[2];
            let front = lot.house[1] + if lot.front_high { lot.house[3] + 0.9 } else { -lot.house[3] - 0.9 };
            let (ba, bb) = if lot.swap { (front, lot.house[0] + along) } else { (lot.house[0] + along, front) };
            let (x, y) = b.p(ctx, ba, bb);
            let tint = leaf(ctx, t, h1(t, 2) < 0.3);
            tree(ctx, x, y, 0.5 + 0.4 * h1(t, 3), 0.8 + 0.9 * h1(t, 4), h1(t, 2) < 0.3, tint, t, false);
        }
        if h1(s, 14) < 0.05 {
            let (x, y) =
                b.p(ctx, if lot.swap { rect[2] + 3.0 } else { rect[0] + 3.0 }, if lot.swap { rect[0] + 3.0 } else { rect[2] + 3.0 });
            person(ctx, x, y, s ^ 9);
        }
    }
}
