//! What the ground is at a point of a v2 scene's land use ([`Layout::ground`]): water (with river
//! bridges), beaches, rail, town streets and pavements with their markings' coordinates, town
//! blocks' grounds (plazas, lawns, drives, pools, yards), countryside fields in strips, meadows,
//! forest floor, tracks and roads, a far patchwork past the grids, and snow over it all.

use super::layout::{country_width, street_width, At, Block, Cell, Ground, Layout, Rural, FAR_LAYOUT};
use super::noise::{fbm, h1, hash, value};

impl Layout {
    /// Whether the snow at (x, y) lies on forest floor.
    pub fn forest_floor_under_snow(&self, x: f64, y: f64) -> bool {
        self.ground_base(x, y).g == Ground::ForestFloor
    }

    /// What the ground is at (x, y).
    pub fn ground(&self, x: f64, y: f64) -> At {
        let at = self.ground_base(x, y);
        if self.snow > 0.0
            && matches!(
                at.g,
                Ground::Grass | Ground::Meadow | Ground::Crop | Ground::Soil | Ground::ForestFloor | Ground::Gravel | Ground::Track
            )
        {
            let n = fbm(self.seed ^ 11, x, y, 40.0, 4);
            if n > 1.0 - self.snow * 0.75 {
                return At { g: Ground::Snow, ..at };
            }
        }
        at
    }

    fn ground_base(&self, x: f64, y: f64) -> At {
        let plain = |g: Ground, id: u32| At { g, a: x, b: y, e: 0.0, id, kind: 0 };
        let (sd, sea) = self.water(x, y);
        if sd < 0.0 {
            if !sea && self.river_sd(x, y) < 0.0 {
                if let Some(at) = self.bridge(x, y) {
                    return at;
                }
            }
            return At { g: Ground::Water, a: x, b: y, e: -sd, id: u32::from(sea), kind: u8::from(sea) };
        }
        if sea && sd < self.beach {
            return At { g: Ground::Sand, a: x, b: y, e: sd, id: 7, kind: 0 };
        }
        if let Some((c, s, off, half)) = self.rail {
            let b = -s * x + c * y - off;
            if b.abs() < half + 2.0 {
                let a = c * x + s * y;
                return if b.abs() < half { At { g: Ground::Rail, a, b, e: half, id: 0, kind: 0 } } else { plain(Ground::Gravel, 3) };
            }
        }
        if x.abs() > FAR_LAYOUT || y.abs() > FAR_LAYOUT {
            return self.far_ground(x, y);
        }
        // Town.
        let (u, v) = self.town.local(x, y);
        let cell = self.town.cell(u, v);
        let here = self.block(cell.i, cell.j);
        // The nearest line of each direction and the block across it.
        let (du0, du1, dv0, dv1) = (u - cell.u0, cell.u1 - u, v - cell.v0, cell.v1 - v);
        let (du, ku, ni) =
            if du0 < du1 { (du0, self.town.ku[cell.i], cell.i.wrapping_sub(1)) } else { (du1, self.town.ku[cell.i + 1], cell.i + 1) };
        let (dv, kv, nj) =
            if dv0 < dv1 { (dv0, self.town.kv[cell.j], cell.j.wrapping_sub(1)) } else { (dv1, self.town.kv[cell.j + 1], cell.j + 1) };
        let street = |d: f64, k: u8, other: Option<Block>| -> Option<(f64, f64)> {
            let (w, side) = street_width(k);
            (d < w / 2.0 + side && (here.is_some() || other.is_some())).then_some((w, side))
        };
        let (other_u, other_v) = (self.block(ni, cell.j), self.block(cell.i, nj));
        let su = if du < 30.0 { street(du, ku, other_u) } else { None };
        let sv = if dv < 30.0 { street(dv, kv, other_v) } else { None };
        if su.is_some() || sv.is_some() {
            // The nearer street decides; at crossings both are asphalt.
            let pick_u = match (su, sv) {
                (Some((wu, _)), Some((wv, _))) => du - wu / 2.0 < dv - wv / 2.0,
                (Some(_), None) => true,
                _ => false,
            };
            let (d, k, (w, _), along, line) = if pick_u {
                (du, ku, su.unwrap_or((9.0, 2.5)), v, if du0 < du1 { cell.u0 } else { cell.u1 })
            } else {
                (dv, kv, sv.unwrap_or((9.0, 2.5)), u, if dv0 < dv1 { cell.v0 } else { cell.v1 })
            };
            let signed = if pick_u { u - line } else { v - line };
            let crossing = su.is_some_and(|(wu, _)| du < wu / 2.0) && sv.is_some_and(|(wv, _)| dv < wv / 2.0);
            // A zebra crossing where a street's asphalt meets the pavement band of the street across.
            let zebra = match (pick_u, su, sv) {
                (true, Some(_), Some((wv, side))) => dv >= wv / 2.0 + 0.3 && dv < wv / 2.0 + side.min(3.5),
                (false, Some((wu, side)), Some(_)) => du >= wu / 2.0 + 0.3 && du < wu / 2.0 + side.min(3.5),
                _ => false,
            };
            let g = if d < w / 2.0 || crossing { Ground::Road } else { Ground::Sidewalk };
            let id = if pick_u { cell.i as u32 * 2 } else { cell.j as u32 * 2 + 1 };
            let kind = k + if crossing {
                10
            } else if zebra && g == Ground::Road && self.zebras {
                20
            } else {
                0
            };
            return At { g, a: along, b: signed, e: w / 2.0, id, kind };
        }
        if let Some(block) = here {
            return self.block_ground(block, &cell, u, v, x, y);
        }
        self.country_ground(x, y)
    }

    /// Beyond the grids: a patchwork of fields and meadows, and forests by the forest mask.
    fn far_ground(&self, x: f64, y: f64) -> At {
        if self.forest_at(x, y, false) > 0.0 {
            return At { g: Ground::ForestFloor, a: x, b: y, e: 0.0, id: 1, kind: 0 };
        }
        let (u, v) = self.country.local(x, y);
        let (i, j) = ((u / 190.0).floor() as i32, (v / 150.0).floor() as i32);
        let id = hash(self.seed ^ 0xFA2, i, j);
        let g = match h1(id, 1) {
            r if r < 0.55 => Ground::Crop,
            r if r < 0.85 => Ground::Meadow,
            _ => Ground::Soil,
        };
        At { g, a: u, b: v, e: 0.0, id, kind: (id % 7) as u8 }
    }

    fn block_ground(&self, block: Block, cell: &Cell, u: f64, v: f64, x: f64, y: f64) -> At {
        let id = self.town.cell_hash(cell.i, cell.j);
        let (a, b) = (u - cell.u0, v - cell.v0);
        let at = |g: Ground| At { g, a, b, e: 0.0, id, kind: block as u8 };
        let (w, h) = (cell.u1 - cell.u0, cell.v1 - cell.v0);
        match block {
            Block::City => at(if h1(id, 5) < 0.4 && (a - w / 2.0).abs() < w * 0.22 && (b - h / 2.0).abs() < h * 0.22 {
                Ground::Grass
            } else {
                Ground::Plaza
            }),
            Block::Apartments => at(if value(id, a / 9.0, b / 9.0) < 0.25 { Ground::Sidewalk } else { Ground::Grass }),
            Block::Suburb => {
                let f = super::build_town::frame(self, cell);
                let lot = super::build_suburb::suburb_lot(id, &f, a, b);
                match lot {
                    Some(l) if l.driveway => at(Ground::Plaza),
                    Some(l) if l.pool => At { g: Ground::Water, a, b, e: 0.5, id, kind: 2 },
                    _ => at(Ground::Grass),
                }
            }
            Block::Industrial => at(if value(id, a / 30.0, b / 30.0) < 0.3 { Ground::Gravel } else { Ground::Plaza }),
            Block::Park => {
                let path = (a / w - b / h).abs() * w.min(h) < 1.8 || ((a / w + b / h) - 1.0).abs() * w.min(h) < 1.8;
                let pond = h1(id, 6) < 0.3 && ((a - w / 2.0) / (0.25 * w)).powi(2) + ((b - h / 2.0) / (0.2 * h)).powi(2) < 1.0;
                if pond {
                    At { g: Ground::Water, a, b, e: 1.0, id, kind: 2 }
                } else {
                    at(if path { Ground::Sidewalk } else { Ground::Grass })
                }
            }
            Block::Parking => at(Ground::Parking),
            Block::Plaza => at(Ground::Plaza),
            Block::Construction => at(if fbm(id, x, y, 25.0, 2) < 0.5 { Ground::Soil } else { Ground::Sand }),
        }
    }

    fn country_ground(&self, x: f64, y: f64) -> At {
        let (u, v) = self.country.local(x, y);
        let cell = self.country.cell(u, v);
        let id = self.country.cell_hash(cell.i, cell.j);
        let (du0, du1, dv0, dv1) = (u - cell.u0, cell.u1 - u, v - cell.v0, cell.v1 - v);
        let (du, ku, lu) = if du0 < du1 { (du0, self.country.ku[cell.i], cell.u0) } else { (du1, self.country.ku[cell.i + 1], cell.u1) };
        let (dv, kv, lv) = if dv0 < dv1 { (dv0, self.country.kv[cell.j], cell.v0) } else { (dv1, self.country.kv[cell.j + 1], cell.v1) };
        for (d, k, along, signed) in [(du, ku, v, u - lu), (dv, kv, u, v - lv)] {
            let w = country_width(k);
            if k >= 2 && d < w / 2.0 {
                let g = if k == 3 { Ground::Road } else { Ground::Track };
                return At { g, a: along, b: signed, e: w / 2.0, id: 0, kind: 2 };
            }
            if k >= 1 && d < w / 2.0 + 1.5 {
                return At { g: Ground::Meadow, a: along, b: signed, e: 0.0, id, kind: 0 };
            }
        }
        let kind = self.rural(cell.i, cell.j);
        if self.forest_at(x, y, kind == Rural::Forest) > 0.0 {
            return At { g: Ground::ForestFloor, a: x, b: y, e: 0.0, id, kind: 0 };
        }
        let (a, b) = (u - cell.u0, v - cell.v0);
        let (w, h) = (cell.u1 - cell.u0, cell.v1 - cell.v0);
        match kind {
            Rural::Crop | Rural::Forest => {
                // Strips across the longer side, each its own crop.
                let strips = 1 + (h1(id, 7) * 3.0) as u32;
                let (along, across, len) = if w > h { (b, a, w) } else { (a, b, h) };
                let k = ((across / len) * strips as f64).floor().clamp(0.0, strips as f64 - 1.0) as u32;
                let sid = hash(id, k as i32, 1);
                At {
                    g: if h1(sid, 8) < 0.12 { Ground::Soil } else { Ground::Crop },
                    a: along,
                    b: across,
                    e: 0.0,
                    id: sid,
                    kind: (sid % 7) as u8,
                }
            }
            Rural::Meadow | Rural::Orchard => At { g: Ground::Meadow, a, b, e: 0.0, id, kind: 0 },
            Rural::Soil => At { g: Ground::Soil, a: if w > h { b } else { a }, b: 0.0, e: 0.0, id, kind: 1 },
            Rural::Farm => {
                let yard = (a - w / 2.0).abs() < 30.0 && (b - h / 2.0).abs() < 25.0;
                At { g: if yard { Ground::Gravel } else { Ground::Meadow }, a, b, e: 0.0, id, kind: 0 }
            }
        }
    }

    /// A bridge deck where a country road or a town's main street crosses the river.
    fn bridge(&self, x: f64, y: f64) -> Option<At> {
        let (u, v) = self.country.local(x, y);
        let cell = self.country.cell(u, v);
        for (d, k, along, signed) in [
            ((u - cell.u0).abs(), self.country.ku[cell.i], v, u - cell.u0),
            ((cell.u1 - u).abs(), self.country.ku[cell.i + 1], v, u - cell.u1),
            ((v - cell.v0).abs(), self.country.kv[cell.j], u, v - cell.v0),
            ((cell.v1 - v).abs(), self.country.kv[cell.j + 1], u, v - cell.v1),
        ] {
            if k == 3 && d < country_width(3) / 2.0 && self.urban(x, y) < self.town_threshold {
                return Some(At { g: Ground::Road, a: along, b: signed, e: country_width(3) / 2.0, id: 0, kind: 2 });
            }
        }
        if self.urban(x, y) < self.town_threshold {
            return None;
        }
        let (u, v) = self.town.local(x, y);
        let cell = self.town.cell(u, v);
        for (d, k, along, signed) in [
            ((u - cell.u0).abs(), self.town.ku[cell.i], v, u - cell.u0),
            ((cell.u1 - u).abs(), self.town.ku[cell.i + 1], v, u - cell.u1),
            ((v - cell.v0).abs(), self.town.kv[cell.j], u, v - cell.v0),
            ((cell.v1 - v).abs(), self.town.kv[cell.j + 1], u, v - cell.v1),
        ] {
            let (w, _) = street_width(k);
            if k == 1 && d < w / 2.0 {
                return Some(At { g: Ground::Road, a: along, b: signed, e: w / 2.0, id: 0, kind: 1 });
            }
        }
        None
    }
}
