//! Building surfaces: facades (punched windows, ribbon windows or curtain walls, floor slabs,
//! frames, ground-floor shop fronts, hall cladding, grime) and flat roofs (membrane sheets,
//! gravel, stains, edge dirt, skylights, solar panels).

use super::math::{mix, scale, smooth, V3};
use super::noise::{band, fbm_lod, h01, h1, hash, stripes, vis, worley};
use super::objects::Part;
use super::palette::{pick, Palette};
use super::shapes::Shape;

/// A facade's colour and how glassy it is (the reflection strength the shader applies).
pub fn facade(pal: &Palette, part: &Part, p: V3, n: V3, fp: f64, wall: V3) -> (V3, f64) {
    let seed = part.seed;
    let storey = part.aux.max(2.5) as f64;
    let base = match part.shape {
        Shape::Box { z0, .. } => z0 + 1.0,
        _ => 0.0,
    };
    let along = -n[1] * p[0] + n[0] * p[1];
    let z = p[2] - base;
    // Plaster or brick texture, rain streaks, grime at the foot.
    let brick = h1(seed, 60) < 0.25;
    let mut wall_c = scale(wall, 1.0 + 0.18 * (fbm_lod(seed ^ 50, along, z * 0.4, 5.0, 4, fp) - 0.5));
    if brick && vis(0.3, fp) > 0.0 {
        let course = 1.0 - stripes(z, 0.075, 0.85, fp) * 0.0 - (1.0 - stripes(z, 0.075, 0.85, fp)) * 0.25;
        wall_c = scale(
            wall_c,
            course
                * (1.0 + 0.15 * (h01(hash(seed, (along / 0.24).floor() as i32, (z / 0.075).floor() as i32), 2, 2) - 0.5) * vis(0.25, fp)),
        );
    }
    let streaks = fbm_lod(seed ^ 51, along * 3.0, z * 0.08, 2.0, 2, fp);
    wall_c = scale(wall_c, 1.0 - 0.12 * smooth(0.55, 0.8, streaks) - 0.15 * (1.0 - (z / 4.0).clamp(0.0, 1.0)));
    if storey > 5.0 {
        // A hall: vertical cladding ribs, a band of windows high up, a few doors.
        let ribs = stripes(along, 0.9, 0.5, fp) - 0.5;
        let band_win = band(z - (storey - 1.5), 0.5, fp) * stripes(along, 4.0, 0.7, fp);
        let door = band(z - 2.2, 2.2, fp) * band((along.rem_euclid(30.0)) - 15.0, 2.5, fp) * f64::from(u8::from(h1(seed, 61) < 0.6));
        let c = scale(wall_c, 1.0 + 0.1 * ribs);
        let c = mix(c, scale(pal.metal, 0.8), door);
        return (mix(c, pal.glass, band_win), 0.5 * band_win);
    }
    let style = h1(seed, 62);
    let floor = (z / storey).floor();
    let fz = (z / storey).rem_euclid(1.0);
    let pane_tint = |cell: u32| {
        let r = h1(cell, 1);
        if r < 0.08 {
            mix(pal.glass, [0.55, 0.5, 0.4], 0.5) // lit or curtains
        } else if r < 0.25 {
            mix(pal.glass, wall, 0.45) // blinds
        } else {
            scale(pal.glass, 0.8 + 0.4 * h1(cell, 2))
        }
    };
    // Floor slabs: a band at each storey line.
    let slab = band((fz - 0.02) * storey, 0.15, fp) * f64::from(u8::from(h1(seed, 63) < 0.6));
    let slab_c = scale(wall_c, 0.85);
    if style < 0.15 && storey < 3.7 && part_height(part) > 25.0 {
        // Curtain wall: glass between thin mullions.
        let col = 1.5;
        let mull = 1.0 - stripes(along, col, 0.92, fp) + band((fz - 0.5) * storey, 0.06, fp);
        let cell = hash(seed, (along / col).floor() as i32, floor as i32);
        let glass = mix(scale(pal.glass, 1.1), pane_tint(cell), 0.3);
        let c = mix(glass, scale(pal.metal, 0.9), mull.min(1.0));
        return (mix(c, slab_c, slab * 0.5), 0.6 * (1.0 - mull.min(1.0)));
    }
    let ground_floor = floor < 1.0 && h1(seed, 54) < 0.6;
    let glass = if style < 0.4 && !ground_floor {
        // Ribbon windows.
        let h = 0.45 + 0.2 * h1(seed, 53);
        let cov_z = if vis(storey, fp) <= 0.0 { h } else { band((fz - 0.5) * storey, h * storey / 2.0, fp) };
        let frames = 1.0 - 0.6 * (1.0 - stripes(along, 1.4, 0.9, fp));
        (cov_z * frames).clamp(0.0, 1.0)
    } else {
        let col = 2.4 + 2.0 * h1(seed, 51);
        let (ww, wh) = if ground_floor { (0.85, 0.72) } else { (0.35 + 0.35 * h1(seed, 52), 0.4 + 0.25 * h1(seed, 53)) };
        let fu = (along / col).rem_euclid(1.0);
        let cov_x = if vis(col, fp) <= 0.0 { ww } else { band((fu - 0.5) * col, ww * col / 2.0, fp) };
        let cov_z = if vis(storey, fp) <= 0.0 { wh } else { band((fz - 0.47) * storey, wh * storey / 2.0, fp) };
        // Frame and sill: a lighter rim around each opening.
        let rim_x = if vis(col, fp) <= 0.0 { 0.0 } else { band((fu - 0.5) * col, ww * col / 2.0 + 0.1, fp) };
        let rim_z = if vis(storey, fp) <= 0.0 { 0.0 } else { band((fz - 0.47) * storey, wh * storey / 2.0 + 0.1, fp) };
        let rim = (rim_x * rim_z - cov_x * cov_z).max(0.0);
        wall_c = mix(wall_c, scale(wall_c, 1.25), rim);
        (cov_x * cov_z).clamp(0.0, 1.0)
    };
    let col = 2.4 + 2.0 * h1(seed, 51);
    let cell = hash(seed, (along / col).floor() as i32, floor as i32);
    let c = mix(mix(wall_c, slab_c, slab), pane_tint(cell), glass);
    (c, 0.55 * glass)
}

fn part_height(part: &Part) -> f64 {
    match part.shape {
        Shape::Box { z0, z1, .. } => z1 - z0,
        _ => 0.0,
    }
}

/// A flat roof's colour and gloss.
pub fn flat_roof(pal: &Palette, part: &Part, p: V3, fp: f64) -> (V3, f64) {
    let seed = part.seed;
    let roof = pick(&pal.flat_roofs, seed ^ 3);
    // Roof-local coordinates and the distance to the edge.
    let (u, v, edge) = match part.shape {
        Shape::Box { x, y, ha, hb, c, s, .. } => {
            let (dx, dy) = (p[0] - x, p[1] - y);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            (u, v, (ha - u.abs()).min(hb - v.abs()))
        }
        _ => (p[0], p[1], 10.0),
    };
    let kind = h1(seed, 64);
    let mut c = roof;
    if kind < 0.35 {
        // Gravel ballast.
        let (d1, _, id) = worley(seed ^ 65, u / 0.05, v / 0.05);
        let g = vis(0.05, fp);
        c = scale(c, 1.0 + g * (0.3 * (h01(id, 3, 3) - 0.5) + 0.1 * (d1 - 0.5)));
    } else if kind < 0.8 {
        // Membrane sheets with seams.
        let w = 1.0 + h1(seed, 33);
        let seam = 1.0 - stripes(if h1(seed, 66) < 0.5 { u } else { v }, w, 0.94, fp);
        let sheet = hash(seed, ((if h1(seed, 66) < 0.5 { u } else { v }) / w).floor() as i32, 9);
        c = scale(c, 1.0 - 0.1 * seam + 0.06 * (h1(sheet, 1) - 0.5));
    }
    // Stains, ponding, dirt along the parapet.
    let stain = fbm_lod(seed ^ 67, u, v, 7.0, 4, fp);
    c = scale(c, 1.0 + 0.35 * (stain - 0.5) - 0.15 * smooth(0.62, 0.75, stain));
    c = scale(c, 1.0 - 0.2 * smooth(1.5, 0.2, edge));
    let mut gloss: f64 = 0.0;
    if part.aux > 5.0 && h1(seed, 68) < 0.6 {
        // A hall's skylight strips.
        let sky = stripes(u, 8.0, 0.18, fp) * band(v, 0.8 * (edge + v.abs()), fp);
        c = mix(c, [0.45, 0.5, 0.55], sky);
        gloss = gloss.max(0.3 * sky);
    } else if h1(seed, 32) < 0.2 && edge > 1.5 {
        // Solar panels in rows.
        let rows = stripes(u, 2.4, 0.62, fp) * band(v, (edge + v.abs() - 1.5).max(0.0) * 0.8, fp);
        c = mix(c, [0.02, 0.03, 0.07], rows);
        gloss = gloss.max(0.15 * rows);
    }
    (c, gloss)
}
