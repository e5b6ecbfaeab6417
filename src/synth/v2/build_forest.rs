//! Forests: on tiles of [`TILE`] metres, crowns on a jittered lattice wherever the ground is
//! forest floor — deciduous spheroids and conifer cones of varied size, height and shade, their
//! canopy height following a slow noise, with gaps where the jitter leaves them — so a forest is a
//! continuous rough canopy with real edges.

use super::layout::Ground;
use super::noise::{fbm, h01, h1, hash, value};
use super::props::{leaf, tree};
use super::scene::Ctx;

/// Forest tile side.
pub const TILE: f64 = 32.0;

/// Builds every visible forest tile.
pub fn build(ctx: &mut Ctx) {
    let (cx, cy) = ctx.centre;
    let r = super::scene::OBJECT_RANGE;
    let seed = ctx.tex ^ 0xF0_4E57;
    let spacing = 3.6 + 2.2 * h1(seed, 1);
    let conifer_share = h1(seed, 2);
    let canopy = 12.0 + 12.0 * h1(seed, 3);
    let (i0, i1) = (((cx - r) / TILE).floor() as i64, ((cx + r) / TILE).ceil() as i64);
    let (j0, j1) = (((cy - r) / TILE).floor() as i64, ((cy + r) / TILE).ceil() as i64);
    let per = (TILE / spacing).ceil() as i64;
    for j in j0..j1 {
        for i in i0..i1 {
            let (x0, y0) = (i as f64 * TILE, j as f64 * TILE);
            // Cheap reject: no forest anywhere near this tile.
            let mid = (x0 + TILE / 2.0, y0 + TILE / 2.0);
            if ctx.layout.forest_at(mid.0, mid.1, true) < -0.12 {
                continue;
            }
            if !ctx.needed([x0 - 6.0, y0 - 6.0], [x0 + TILE + 6.0, y0 + TILE + 6.0], canopy + 12.0) {
                continue;
            }
            for b in 0..per {
                for a in 0..per {
                    let (gi, gj) = (i * per + a, j * per + b);
                    let s = hash(seed, gi as i32, gj as i32);
                    if h1(s, 1) < 0.07 {
                        continue; // a gap
                    }
                    let x = x0 + (a as f64 + 0.15 + 0.7 * h1(s, 2)) * spacing;
                    let y = y0 + (b as f64 + 0.15 + 0.7 * h1(s, 3)) * spacing;
                    if x >= x0 + TILE || y >= y0 + TILE {
                        continue;
                    }
                    let gk = ctx.layout.ground(x, y).g;
                    if gk != Ground::ForestFloor && !(gk == Ground::Snow && ctx.layout.forest_floor_under_snow(x, y)) {
                        continue;
                    }
                    let local_conifer = fbm(seed ^ 4, x, y, 180.0, 2) < conifer_share;
                    let conifer = local_conifer != (h01(s, 7, 7) < 0.12);
                    let height = canopy * (0.75 + 0.5 * value(seed ^ 5, x / 60.0, y / 60.0)) * (0.8 + 0.35 * h1(s, 4));
                    let r = if conifer { spacing * (0.55 + 0.3 * h1(s, 5)) } else { spacing * (0.55 + 0.55 * h1(s, 5)) };
                    let tint = leaf(ctx, s, conifer);
                    tree(ctx, x, y, r, height, conifer, tint, s, false);
                }
            }
        }
    }
}
