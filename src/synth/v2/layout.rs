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
    pub(super) seed: u32,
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
    pub(super) fn river_sd(&self, x: f64, y: f64) -> f64 {
        let Some(r) = self.river else { return f64::MAX };
        let a = r.c * x + r.s * y;
        let b = -r.s * x + r.c * y - r.off;
        let w = std::f64::consts::TAU / r.wave;
        let centre = r.amp * (a * w + r.phase).sin() + 0.35 * r.amp * (2.3 * a * w + 1.7 * r.phase).sin();
        let slope = r.amp * w * (a * w + r.phase).cos() + 0.8 * r.amp * w * (2.3 * a * w + 1.7 * r.phase).cos();
        (b - centre).abs() / (1.0 + slope * slope).sqrt() - r.half * (0.85 + 0.3 * value(self.seed ^ 6, a / 200.0, 0.5))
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
}

/// Beyond this (|x| or |y|, metres) the ground is a generic far patchwork.
pub const FAR_LAYOUT: f64 = 2900.0;

/// Urbanity below which terrain keeps all its relief.
pub fn flatten(u: f64) -> f64 {
    lerp(1.0, 0.25, smooth(0.1, 0.5, u))
}
