//! Land use of a v2 scene, as functions of (x, y): water bodies (sea with a beach, a river, a
//! lake), a rail line, towns (a street grid whose blocks are city blocks, apartments, suburbs,
//! industry, parks, parking, plazas by how urban the place is) and countryside (a second, warped
//! grid of fields, meadows, orchards, farms, forests, with roads, tracks and hedges on its lines).
//! [`Layout::ground`] answers what the ground is at a point; the object builders read the same
//! grids, so a house stands on its lot and a car on its road.

use super::math::{lerp, smooth};
use super::noise::{fbm, h1, hash, value};
use crate::synth::world::Rng;

/// What the ground is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ground {
    /// Mown grass (lawns, parks, verges).
    Grass,
    /// Wild grass, pasture.
    Meadow,
    /// A crop field with rows.
    Crop,
    /// Bare or ploughed soil.
    Soil,
    /// Sand (beach, dunes, sites).
    Sand,
    /// Snow.
    Snow,
    /// Gravel, yards, rubble.
    Gravel,
    /// Forest floor (under and between crowns).
    ForestFloor,
    /// Asphalt of a road (markings are part of it).
    Road,
    /// Pavement beside a road, paths.
    Sidewalk,
    /// A parking lot.
    Parking,
    /// Dirt track.
    Track,
    /// Rail bed: ballast, sleepers, rails.
    Rail,
    /// Sea, river, lake or pond surface.
    Water,
    /// Paved squares, courtyards, industrial yards.
    Plaza,
}

impl Ground {
    /// Its semantic class.
    pub fn semantic(self) -> u8 {
        use super::semantic::*;
        match self {
            Ground::Road | Ground::Sidewalk | Ground::Parking | Ground::Plaza => ROAD,
            Ground::Rail => RAIL,
            Ground::Water => WATER,
            _ => GROUND,
        }
    }
}

/// The ground at a point, with coordinates for its texture.
#[derive(Clone, Copy, Debug)]
pub struct At {
    /// The material.
    pub g: Ground,
    /// Along the feature (road, rows, lot), metres.
    pub a: f64,
    /// Across it (signed offset from a road's centre line), metres.
    pub b: f64,
    /// Half width of a road, or the distance to the shore in water.
    pub e: f64,
    /// A hash of the region (field, block, lot): per-region variation.
    pub id: u32,
    /// Kind detail: crop type, road class (0 street, 1 main, 2 country road), block kind.
    pub kind: u8,
}

/// The kind of a block of the town grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Block {
    /// Dense mid- and high-rise.
    City,
    /// Apartment slabs with green between.
    Apartments,
    /// Detached houses on lots.
    Suburb,
    /// Halls, yards, tanks.
    Industrial,
    /// Grass, paths, trees, maybe a pond.
    Park,
    /// A parking lot.
    Parking,
    /// A paved square.
    Plaza,
    /// Bare soil, sand, machines.
    Construction,
}

/// The kind of a countryside cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rural {
    /// Crops in strips.
    Crop,
    /// Pasture with some trees.
    Meadow,
    /// Ploughed soil.
    Soil,
    /// Trees in rows.
    Orchard,
    /// Farm buildings and a yard.
    Farm,
    /// Forest bias (the forest mask decides).
    Forest,
}

/// A rotated (and optionally warped) grid of irregularly spaced lines.
pub struct Grid {
    c: f64,
    s: f64,
    warp: f64,
    seed: u32,
    /// Positions of the lines of constant u, ascending.
    pub us: Vec<f64>,
    /// Positions of the lines of constant v.
    pub vs: Vec<f64>,
    /// Per line: kind (town: 0 street / 1 main; country: 0 none, 1 hedge, 2 track, 3 road).
    pub ku: Vec<u8>,
    /// Per line of constant v.
    pub kv: Vec<u8>,
}

/// A cell of a grid: its indices and bounds in grid coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Cell {
    /// Index along u.
    pub i: usize,
    /// Index along v.
    pub j: usize,
    /// Bounds.
    pub u0: f64,
    /// Bounds.
    pub u1: f64,
    /// Bounds.
    pub v0: f64,
    /// Bounds.
    pub v1: f64,
}

impl Grid {
    fn new(rng: &mut Rng, extent: f64, spacing: (f64, f64), warp: f64, kinds: &dyn Fn(&mut Rng) -> u8) -> Grid {
        let angle = rng.range(0.0, std::f64::consts::PI);
        let lines = |rng: &mut Rng| {
            let mut v = vec![-extent - rng.range(0.0, spacing.1)];
            while *v.last().unwrap_or(&0.0) < extent {
                let last = *v.last().unwrap_or(&0.0);
                v.push(last + rng.range(spacing.0, spacing.1));
            }
            v
        };
        let us = lines(rng);
        let vs = lines(rng);
        let ku = us.iter().map(|_| kinds(rng)).collect();
        let kv = vs.iter().map(|_| kinds(rng)).collect();
        Grid { c: angle.cos(), s: angle.sin(), warp, seed: rng.bits() as u32, us, vs, ku, kv }
    }

    /// The unit direction of the u axis in the world.
    pub fn axis(&self) -> (f64, f64) {
        (self.c, self.s)
    }

    fn warp_at(&self, x: f64, y: f64) -> (f64, f64) {
        if self.warp == 0.0 {
            return (0.0, 0.0);
        }
        let wx = (value(self.seed, x / 260.0, y / 260.0) - 0.5) * 2.0 * self.warp;
        let wy = (value(self.seed ^ 0x55, x / 260.0, y / 260.0) - 0.5) * 2.0 * self.warp;
        (wx, wy)
    }

    /// World (x, y) to grid (u, v).
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let (wx, wy) = self.warp_at(x, y);
        let (x, y) = (x + wx, y + wy);
        (self.c * x + self.s * y, -self.s * x + self.c * y)
    }

    /// Grid (u, v) to world (x, y) (the warp inverted by fixed-point iteration).
    pub fn world(&self, u: f64, v: f64) -> (f64, f64) {
        let (qx, qy) = (self.c * u - self.s * v, self.s * u + self.c * v);
        let (mut x, mut y) = (qx, qy);
        for _ in 0..4 {
            let (wx, wy) = self.warp_at(x, y);
            x = qx - wx;
            y = qy - wy;
        }
        (x, y)
    }

    /// The cell holding grid point (u, v) (clamped to the grid).
    pub fn cell(&self, u: f64, v: f64) -> Cell {
        let find = |ls: &[f64], p: f64| ls.partition_point(|&l| l <= p).clamp(1, ls.len() - 1) - 1;
        let (i, j) = (find(&self.us, u), find(&self.vs, v));
        Cell { i, j, u0: self.us[i], u1: self.us[i + 1], v0: self.vs[j], v1: self.vs[j + 1] }
    }

    /// A cell by index.
    pub fn cell_at(&self, i: usize, j: usize) -> Cell {
        Cell { i, j, u0: self.us[i], u1: self.us[i + 1], v0: self.vs[j], v1: self.vs[j + 1] }
    }

    /// A hash of cell (i, j).
    pub fn cell_hash(&self, i: usize, j: usize) -> u32 {
        hash(self.seed ^ 0xce11, i as i32, j as i32)
    }
}

/// Street and sidewalk widths of a town line of kind `k`.
pub fn street_width(k: u8) -> (f64, f64) {
    if k == 1 {
        (16.0, 4.0)
    } else {
        (9.0, 2.5)
    }
}

/// Width of a country line of kind `k`.
pub fn country_width(k: u8) -> f64 {
    match k {
        3 => 6.5,
        2 => 3.2,
        1 => 2.5,
        _ => 0.0,
    }
}

/// A settlement: centre, radius, peak urbanity.
#[derive(Clone, Copy, Debug)]
pub struct Town {
    /// Centre.
    pub x: f64,
    /// Centre.
    pub y: f64,
    /// Radius.
    pub r: f64,
    /// Peak value of [`Layout::urban`] (0..1).
    pub k: f64,
}

/// A meandering river.
#[derive(Clone, Copy, Debug)]
pub struct River {
    c: f64,
    s: f64,
    off: f64,
    half: f64,
    amp: f64,
    wave: f64,
    phase: f64,
}

/// One scene's land use.
pub struct Layout {
    seed: u32,
    /// Settlements.
    pub towns: Vec<Town>,
    /// The town grid.
    pub town: Grid,
    /// The countryside grid.
    pub country: Grid,
    /// Sea: unit normal towards the open sea and offset of the shore line (sd = n·p - off).
    pub sea: Option<(f64, f64, f64)>,
    /// Beach width.
    pub beach: f64,
    /// A river.
    pub river: Option<River>,
    /// A lake: centre and radius.
    pub lake: Option<(f64, f64, f64)>,
    /// Rail: unit direction, offset, half width of the bed.
    pub rail: Option<(f64, f64, f64, f64)>,
    /// Forest threshold on the forest noise (lower = more forest).
    pub forest: f64,
    /// Forest noise feature size.
    pub forest_size: f64,
    /// Share of industrial blocks among mid-urban ones.
    pub industry: f64,
    /// Snow: 0 none .. 1 everywhere natural.
    pub snow: f64,
    /// Town blocks threshold on urbanity.
    pub town_threshold: f64,
    /// Zebra crossings at the junctions.
    pub zebras: bool,
    /// Per town cell (row-major over the town grid): its block kind.
    blocks: Vec<Option<Block>>,
}

/// Scene types: the mixture of land uses a scene is drawn around.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Biome {
    /// Fields, hedges, forest patches, a village.
    Rural,
    /// Houses and gardens.
    Suburban,
    /// A dense city centre.
    Urban,
    /// Mostly forest.
    Forest,
    /// Sea, beach, a town.
    Coast,
    /// Halls, yards, rail.
    Industrial,
}

impl Biome {
    /// Draws a biome: rural 24 %, suburban 20 %, urban 20 %, forest 14 %, coast 12 %, industrial 10 %.
    pub fn draw(rng: &mut Rng) -> Biome {
        let r = rng.f();
        match r {
            _ if r < 0.24 => Biome::Rural,
            _ if r < 0.44 => Biome::Suburban,
            _ if r < 0.64 => Biome::Urban,
            _ if r < 0.78 => Biome::Forest,
            _ if r < 0.90 => Biome::Coast,
            _ => Biome::Industrial,
        }
    }
}

impl Layout {
    /// The land use of a scene of `biome`, from `rng`.
    pub fn new(rng: &mut Rng, biome: Biome) -> Layout {
        let seed = rng.bits() as u32;
        let mut towns = Vec::new();
        let near = |rng: &mut Rng, d: f64| (rng.range(-d, d), rng.range(-d, d));
        let (n_towns, k, r) = match biome {
            Biome::Urban => (1, rng.range(0.8, 1.0), rng.range(700.0, 1500.0)),
            Biome::Suburban => (1, rng.range(0.4, 0.62), rng.range(600.0, 1300.0)),
            Biome::Industrial => (1, rng.range(0.5, 0.7), rng.range(500.0, 1000.0)),
            Biome::Coast => (1, rng.range(0.25, 0.9), rng.range(300.0, 900.0)),
            Biome::Rural => (usize::from(rng.chance(0.6)), rng.range(0.25, 0.5), rng.range(150.0, 400.0)),
            Biome::Forest => (usize::from(rng.chance(0.25)), rng.range(0.2, 0.4), rng.range(100.0, 250.0)),
        };
        for n in 0..n_towns {
            let (x, y) = if n == 0 && matches!(biome, Biome::Urban | Biome::Suburban | Biome::Industrial) {
                near(rng, 200.0)
            } else {
                near(rng, 700.0)
            };
            towns.push(Town { x, y, r, k });
        }
        // A second, smaller settlement now and then.
        if rng.chance(0.35) {
            let (x, y) = near(rng, 1200.0);
            towns.push(Town { x, y, r: rng.range(150.0, 450.0), k: rng.range(0.2, 0.6) });
        }
        let block = if biome == Biome::Urban { (55.0, 130.0) } else { (50.0, 110.0) };
        let town = Grid::new(rng, 3000.0, block, 0.0, &|r: &mut Rng| u8::from(r.chance(0.18)));
        let warp = rng.range(5.0, 30.0);
        let country = Grid::new(rng, 3000.0, (60.0, 240.0), warp, &|r: &mut Rng| {
            let x = r.f();
            match x {
                _ if x < 0.10 => 3,
                _ if x < 0.25 => 2,
                _ if x < 0.55 => 1,
                _ => 0,
            }
        });
        let sea = (biome == Biome::Coast || (biome == Biome::Rural && rng.chance(0.05))).then(|| {
            let a = rng.range(0.0, std::f64::consts::TAU);
            (a.cos(), a.sin(), rng.range(-250.0, 300.0))
        });
        let river = rng.chance(if biome == Biome::Coast { 0.1 } else { 0.22 }).then(|| {
            let a = rng.range(0.0, std::f64::consts::PI);
            River {
                c: a.cos(),
                s: a.sin(),
                off: rng.range(-500.0, 500.0),
                half: rng.range(6.0, 45.0),
                amp: rng.range(20.0, 150.0),
                wave: rng.range(400.0, 1400.0),
                phase: rng.range(0.0, 7.0),
            }
        });
        let lake = rng.chance(if biome == Biome::Forest || biome == Biome::Rural { 0.3 } else { 0.1 }).then(|| {
            let (x, y) = near(rng, 900.0);
            (x, y, rng.range(40.0, 350.0))
        });
        let rail = rng.chance(if biome == Biome::Industrial { 0.7 } else { 0.22 }).then(|| {
            let a = rng.range(0.0, std::f64::consts::PI);
            (a.cos(), a.sin(), rng.range(-600.0, 600.0), if rng.chance(0.5) { 3.0 } else { 5.5 })
        });
        let forest = match biome {
            Biome::Forest => rng.range(0.25, 0.42),
            Biome::Rural => rng.range(0.5, 0.68),
            Biome::Coast => rng.range(0.55, 0.75),
            _ => rng.range(0.58, 0.8),
        };
        let snow = if rng.chance(0.1) { rng.range(0.2, 1.0) } else { 0.0 };
        let mut layout = Layout {
            seed,
            towns,
            town,
            country,
            sea,
            beach: rng.range(8.0, 45.0),
            river,
            lake,
            rail,
            forest,
            forest_size: rng.range(250.0, 600.0),
            industry: if biome == Biome::Industrial { 0.75 } else { rng.range(0.0, 0.3) },
            snow,
            town_threshold: 0.14,
            zebras: rng.chance(0.6),
            blocks: Vec::new(),
        };
        let (nu, nv) = (layout.town.us.len() - 1, layout.town.vs.len() - 1);
        layout.blocks = (0..nu * nv).map(|k| layout.compute_block(k % nu, k / nu)).collect();
        layout
    }

    /// How urban a point is (0 countryside .. 1 city centre).
    pub fn urban(&self, x: f64, y: f64) -> f64 {
        let mut u: f64 = 0.0;
        for t in &self.towns {
            let d = ((x - t.x).powi(2) + (y - t.y).powi(2)).sqrt() / t.r;
            if d > 1.6 {
                continue;
            }
            let wobble = 0.35 * (value(self.seed ^ 3, x / 230.0, y / 230.0) - 0.5);
            u = u.max(t.k * (1.0 - smooth(0.35, 1.15, d + wobble)));
        }
        u
    }

    /// Signed distance to the river's banks (negative in it; +inf without a river).
    fn river_sd(&self, x: f64, y: f64) -> f64 {
        let Some(r) = self.river else { return f64::MAX };
        let a = r.c * x + r.s * y;
        let b = -r.s * x + r.c * y - r.off;
        let w = std::f64::consts::TAU / r.wave;
        let centre = r.amp * (a * w + r.phase).sin() + 0.35 * r.amp * (2.3 * a * w + 1.7 * r.phase).sin();
        let slope = r.amp * w * (a * w + r.phase).cos() + 0.8 * r.amp * w * (2.3 * a * w + 1.7 * r.phase).cos();
        (b - centre).abs() / (1.0 + slope * slope).sqrt() - r.half * (0.85 + 0.3 * value(self.seed ^ 6, a / 200.0, 0.5))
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

    /// Signed distance to the nearest shore (negative in water), metres, and whether it is the sea.
    pub fn water(&self, x: f64, y: f64) -> (f64, bool) {
        let mut sd = f64::MAX;
        let mut sea = false;
        if let Some((nx, ny, off)) = self.sea {
            let s = nx * x + ny * y - off + 70.0 * (fbm(self.seed ^ 5, x, y, 500.0, 3) - 0.5);
            // In water the value is -s.
            sd = -s;
            sea = true;
        }
        let d = self.river_sd(x, y);
        if d < sd {
            sd = d;
            sea = false;
        }
        if let Some((cx, cy, rad)) = self.lake {
            let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
            let d = d - rad * (0.75 + 0.5 * fbm(self.seed ^ 7, x, y, rad * 0.8, 3));
            if d < sd {
                sd = d;
                sea = false;
            }
        }
        (sd, sea)
    }

    /// The forest mask value at a point (forest where above 0).
    pub fn forest_at(&self, x: f64, y: f64, rural_forest: bool) -> f64 {
        let n = fbm(self.seed ^ 9, x, y, self.forest_size, 4);
        n + if rural_forest { 0.18 } else { 0.0 } - self.forest
    }

    /// The kind of town block (i, j), or None when it is countryside.
    pub fn block(&self, i: usize, j: usize) -> Option<Block> {
        let nu = self.town.us.len() - 1;
        if i >= nu || j >= self.town.vs.len() - 1 {
            return None;
        }
        self.blocks[j * nu + i]
    }

    fn compute_block(&self, i: usize, j: usize) -> Option<Block> {
        let c = self.town.cell_at(i, j);
        let (x, y) = self.town.world(0.5 * (c.u0 + c.u1), 0.5 * (c.v0 + c.v1));
        let u = self.urban(x, y);
        if u < self.town_threshold || self.water(x, y).0 < 10.0 {
            return None;
        }
        let h = self.town.cell_hash(i, j);
        let r = h1(h, 1);
        let ind = h1(h, 2) < self.industry;
        Some(if u > 0.62 {
            match r {
                _ if r < 0.06 => Block::Park,
                _ if r < 0.11 => Block::Plaza,
                _ if r < 0.16 => Block::Parking,
                _ => Block::City,
            }
        } else if u > 0.38 {
            match r {
                _ if ind => Block::Industrial,
                _ if r < 0.08 => Block::Park,
                _ if r < 0.16 => Block::Parking,
                _ if r < 0.2 => Block::Construction,
                _ if r < 0.62 => Block::Apartments,
                _ => Block::Suburb,
            }
        } else {
            match r {
                _ if ind && r < 0.3 => Block::Industrial,
                _ if r < 0.07 => Block::Park,
                _ if r < 0.1 => Block::Parking,
                _ if r < 0.13 => Block::Construction,
                _ => Block::Suburb,
            }
        })
    }

    /// The kind of countryside cell (i, j).
    pub fn rural(&self, i: usize, j: usize) -> Rural {
        let r = h1(self.country.cell_hash(i, j), 3);
        match r {
            _ if r < 0.46 => Rural::Crop,
            _ if r < 0.66 => Rural::Meadow,
            _ if r < 0.76 => Rural::Soil,
            _ if r < 0.81 => Rural::Orchard,
            _ if r < 0.86 => Rural::Farm,
            _ => Rural::Forest,
        }
    }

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
                let lot = super::build_town::suburb_lot(id, &f, a, b);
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
}

/// Beyond this (|x| or |y|, metres) the ground is a generic far patchwork.
pub const FAR_LAYOUT: f64 = 2900.0;

/// Urbanity below which terrain keeps all its relief.
pub fn flatten(u: f64) -> f64 {
    lerp(1.0, 0.25, smooth(0.1, 0.5, u))
}
