//! One procedural suburban/urban scene, made whole from a seed: terrain, ground parcels and roads,
//! buildings with flat or pitched roofs, trees, a sun. Distances are metres; z is up.
//!
//! Everything the renderer asks (`height`, `ground`, the objects near a point) is answered from
//! what is built here once per scene: a height grid, the parcel grid and a uniform grid over the
//! objects' footprints.

use crate::model::seeded::SplitMix64;

/// Half the side of the square the scene covers, centred on the camera's ground point.
pub const HALF: f64 = 640.0;
/// Spacing of the height grid.
const HEIGHT_CELL: f64 = 2.0;
/// Side of an object-grid cell.
pub const OBJECT_CELL: f64 = 16.0;

/// Uniform random numbers from a seed.
pub struct Rng(SplitMix64);

impl Rng {
    /// The stream of `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(SplitMix64(seed))
    }
    /// Uniform in [0, 1).
    pub fn f(&mut self) -> f64 {
        self.0.uniform()
    }
    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f()
    }
    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.f() < p
    }
    /// 64 random bits.
    pub fn bits(&mut self) -> u64 {
        self.0.next_u64()
    }
}

/// A hash of integer lattice coordinates to [0, 1).
pub fn hash01(seed: u64, x: i64, y: i64) -> f64 {
    let mut s = SplitMix64(seed ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    s.uniform()
}

/// Smooth value noise in [0, 1) with features of size 1 (lattice spacing 1).
pub fn noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (xi, yi) = (xi as i64, yi as i64);
    let a = hash01(seed, xi, yi);
    let b = hash01(seed, xi + 1, yi);
    let c = hash01(seed, xi, yi + 1);
    let d = hash01(seed, xi + 1, yi + 1);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// What the ground is made of, per point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ground {
    /// Mown grass.
    Lawn,
    /// Crops in rows.
    Field,
    /// Bare soil.
    Soil,
    /// Asphalt with stall lines.
    Parking,
    /// A pond.
    Water,
    /// Asphalt with a centre line.
    Road,
}

/// A roof.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Roof {
    /// Flat, at the eave height.
    Flat,
    /// Two planes meeting at a ridge along x (`along_x`) or y, `rise` metres above the eaves.
    Gable {
        /// The ridge runs along x.
        along_x: bool,
        /// Ridge height above the eaves.
        rise: f64,
    },
}

/// An axis-aligned building on the terrain.
#[derive(Clone, Copy, Debug)]
pub struct Building {
    /// Footprint `[x0, x1] x [y0, y1]`.
    pub min: [f64; 2],
    /// Footprint upper corner.
    pub max: [f64; 2],
    /// Bottom of the walls (below the lowest ground under the footprint).
    pub base: f64,
    /// Top of the walls.
    pub eave: f64,
    /// The roof.
    pub roof: Roof,
    /// Wall colour (linear RGB).
    pub wall: [f64; 3],
    /// Roof colour.
    pub roof_colour: [f64; 3],
}

/// A tree: a roughly spherical crown.
#[derive(Clone, Copy, Debug)]
pub struct Tree {
    /// Crown centre.
    pub centre: [f64; 3],
    /// Crown radius.
    pub radius: f64,
    /// Crown colour.
    pub colour: [f64; 3],
}

/// A whole scene.
pub struct World {
    /// Texture and detail noise seed.
    pub seed: u64,
    heights: Vec<f32>,
    side: usize,
    /// Lowest and highest terrain.
    pub height_range: (f64, f64),
    /// Parcel grid: spacing and per-parcel ground.
    parcel: f64,
    road_width: f64,
    grounds: Vec<Ground>,
    parcels_side: usize,
    /// Buildings.
    pub buildings: Vec<Building>,
    /// Trees.
    pub trees: Vec<Tree>,
    /// Object grid: per cell, buildings (index) and trees (index + buildings.len()).
    cells: Vec<Vec<u32>>,
    cells_side: usize,
    /// Tallest thing above the terrain's top.
    pub top: f64,
    /// Unit vector towards the sun.
    pub sun: [f64; 3],
}

impl World {
    /// The scene of `seed`.
    pub fn new(seed: u64) -> World {
        let mut rng = Rng::new(seed);
        let seed = rng.bits();
        // Terrain: a gentle tilt, some hills, small undulations.
        let (gx, gy) = (rng.range(-0.03, 0.03), rng.range(-0.03, 0.03));
        let hills = rng.range(0.0, 14.0);
        let hill_size = rng.range(150.0, 400.0);
        let side = (2.0 * HALF / HEIGHT_CELL) as usize + 2;
        let mut heights = vec![0.0f32; side * side];
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for j in 0..side {
            for i in 0..side {
                let (x, y) = (i as f64 * HEIGHT_CELL - HALF, j as f64 * HEIGHT_CELL - HALF);
                let h = gx * x
                    + gy * y
                    + hills * (noise(seed ^ 1, x / hill_size, y / hill_size) - 0.5) * 2.0
                    + 1.2 * (noise(seed ^ 2, x / 40.0, y / 40.0) - 0.5);
                heights[j * side + i] = h as f32;
                lo = lo.min(h);
                hi = hi.max(h);
            }
        }
        let mut world = World {
            seed,
            heights,
            side,
            height_range: (lo, hi),
            parcel: rng.range(45.0, 85.0),
            road_width: rng.range(6.0, 10.0),
            grounds: Vec::new(),
            parcels_side: 0,
            buildings: Vec::new(),
            trees: Vec::new(),
            cells: Vec::new(),
            cells_side: 0,
            top: 0.0,
            sun: [0.0; 3],
        };
        let elevation = rng.range(30f64.to_radians(), 70f64.to_radians());
        let azimuth = rng.range(0.0, std::f64::consts::TAU);
        world.sun = [elevation.cos() * azimuth.cos(), elevation.cos() * azimuth.sin(), elevation.sin()];
        world.parcels_side = (2.0 * HALF / world.parcel).ceil() as usize + 1;
        let density = rng.range(0.3, 1.0);
        world.grounds = (0..world.parcels_side * world.parcels_side)
            .map(|_| {
                let r = rng.f();
                match r {
                    _ if r < 0.08 => Ground::Water,
                    _ if r < 0.22 => Ground::Field,
                    _ if r < 0.32 => Ground::Soil,
                    _ if r < 0.42 => Ground::Parking,
                    _ => Ground::Lawn,
                }
            })
            .collect();
        world.place_buildings(&mut rng, density);
        world.place_trees(&mut rng, density);
        world.index();
        world
    }

    /// The scene of `seed` flattened: level ground at height 0, no buildings or trees (for
    /// checking the camera and the depth against plain geometry).
    pub fn flat(seed: u64) -> World {
        let mut w = World::new(seed);
        w.heights.fill(0.0);
        w.height_range = (0.0, 0.0);
        w.buildings.clear();
        w.trees.clear();
        w.index();
        w
    }

    /// Terrain height at (x, y), bilinear in the height grid (clamped at the edge).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        let gx = ((x + HALF) / HEIGHT_CELL).clamp(0.0, (self.side - 2) as f64);
        let gy = ((y + HALF) / HEIGHT_CELL).clamp(0.0, (self.side - 2) as f64);
        let (i, j) = (gx.floor() as usize, gy.floor() as usize);
        let (fx, fy) = (gx - i as f64, gy - j as f64);
        let h = |i: usize, j: usize| self.heights[j * self.side + i] as f64;
        let top = h(i, j) + (h(i + 1, j) - h(i, j)) * fx;
        let bottom = h(i, j + 1) + (h(i + 1, j + 1) - h(i, j + 1)) * fx;
        top + (bottom - top) * fy
    }

    /// Unit terrain normal at (x, y), from the height's central differences.
    pub fn terrain_normal(&self, x: f64, y: f64) -> [f64; 3] {
        let e = HEIGHT_CELL * 0.5;
        let dx = (self.height(x + e, y) - self.height(x - e, y)) / (2.0 * e);
        let dy = (self.height(x, y + e) - self.height(x, y - e)) / (2.0 * e);
        normalize([-dx, -dy, 1.0])
    }

    /// The parcel of (x, y) and the position inside it (0..parcel on each axis).
    fn parcel_of(&self, x: f64, y: f64) -> ((usize, usize), (f64, f64)) {
        let (px, py) = ((x + HALF) / self.parcel, (y + HALF) / self.parcel);
        let clamp = |v: f64| (v.max(0.0) as usize).min(self.parcels_side - 1);
        ((clamp(px), clamp(py)), ((px - px.floor()) * self.parcel, (py - py.floor()) * self.parcel))
    }

    /// The ground material at (x, y): roads along the parcel edges, else the parcel's.
    pub fn ground(&self, x: f64, y: f64) -> Ground {
        let ((i, j), (u, v)) = self.parcel_of(x, y);
        let half = self.road_width / 2.0;
        let edge = |w: f64| w < half || w > self.parcel - half;
        if edge(u) || edge(v) {
            return Ground::Road;
        }
        self.grounds[j * self.parcels_side + i]
    }

    /// Position inside the parcel, for textures (stall lines, crop rows, road markings).
    pub fn parcel_position(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (_, (u, v)) = self.parcel_of(x, y);
        (u, v, self.parcel)
    }

    fn place_buildings(&mut self, rng: &mut Rng, density: f64) {
        let margin = self.road_width / 2.0 + 3.0;
        for j in 0..self.parcels_side {
            for i in 0..self.parcels_side {
                let ground = self.grounds[j * self.parcels_side + i];
                if ground != Ground::Lawn && !(ground == Ground::Parking && rng.chance(0.3)) {
                    continue;
                }
                let (x0, y0) = (i as f64 * self.parcel - HALF + margin, j as f64 * self.parcel - HALF + margin);
                let inner = self.parcel - 2.0 * margin;
                // Up to 2x2 lots per parcel; a tall block takes the whole parcel.
                let tall = rng.chance(0.18 * density);
                let lots = if tall { 1 } else { 2 };
                let lot = inner / lots as f64;
                for ly in 0..lots {
                    for lx in 0..lots {
                        if !rng.chance(0.45 + 0.5 * density) {
                            continue;
                        }
                        let w = rng.range(0.45, 0.9) * lot;
                        let d = rng.range(0.45, 0.9) * lot;
                        let cx = x0 + (lx as f64 + 0.5) * lot + rng.range(-0.5, 0.5) * (lot - w);
                        let cy = y0 + (ly as f64 + 0.5) * lot + rng.range(-0.5, 0.5) * (lot - d);
                        let (min, max) = ([cx - w / 2.0, cy - d / 2.0], [cx + w / 2.0, cy + d / 2.0]);
                        let corners = [(min[0], min[1]), (max[0], min[1]), (min[0], max[1]), (max[0], max[1]), (cx, cy)];
                        let (glo, ghi) = corners.iter().fold((f64::MAX, f64::MIN), |(a, b), &(x, y)| {
                            let h = self.height(x, y);
                            (a.min(h), b.max(h))
                        });
                        let storeys = if tall { rng.range(4.0, 12.0).floor() } else { rng.range(1.0, 3.0).floor() };
                        let eave = ghi + storeys * 3.0 + 0.5;
                        let pitched = !tall && rng.chance(0.6);
                        let roof = if pitched {
                            let along_x = w > d;
                            let span = if along_x { d } else { w };
                            let slope = rng.range(25f64.to_radians(), 45f64.to_radians());
                            Roof::Gable { along_x, rise: span / 2.0 * slope.tan() }
                        } else {
                            Roof::Flat
                        };
                        let shade = rng.range(0.55, 0.85);
                        let wall = [shade, shade * rng.range(0.9, 1.0), shade * rng.range(0.78, 0.95)];
                        let roof_colour = if pitched {
                            [[0.45, 0.16, 0.1], [0.3, 0.22, 0.18], [0.22, 0.22, 0.24]][(rng.bits() % 3) as usize]
                        } else {
                            let g = rng.range(0.35, 0.6);
                            [g, g, g * 0.97]
                        };
                        self.buildings.push(Building { min, max, base: glo - 1.0, eave, roof, wall, roof_colour });
                    }
                }
            }
        }
    }

    fn place_trees(&mut self, rng: &mut Rng, density: f64) {
        let count = (2000.0 * rng.range(0.3, 1.0) * (1.2 - 0.5 * density)) as usize;
        let mut tries = 0;
        while self.trees.len() < count && tries < 4 * count {
            tries += 1;
            let (x, y) = (rng.range(-HALF, HALF), rng.range(-HALF, HALF));
            let g = self.ground(x, y);
            if !(g == Ground::Lawn || g == Ground::Soil && rng.chance(0.2)) {
                continue;
            }
            let radius = rng.range(1.5, 5.0);
            let clear = |b: &Building| {
                x < b.min[0] - radius - 1.0 || x > b.max[0] + radius + 1.0 || y < b.min[1] - radius - 1.0 || y > b.max[1] + radius + 1.0
            };
            if !self.buildings.iter().all(clear) {
                continue;
            }
            let z = self.height(x, y) + radius + rng.range(0.5, 4.0);
            let g = rng.range(0.6, 1.0);
            self.trees.push(Tree { centre: [x, y, z], radius, colour: [0.1 * g, 0.27 * g, 0.08 * g] });
        }
    }

    /// Fills the object grid and the top of everything.
    fn index(&mut self) {
        self.cells_side = (2.0 * HALF / OBJECT_CELL).ceil() as usize;
        self.cells = vec![Vec::new(); self.cells_side * self.cells_side];
        let building_top = self.buildings.iter().map(|b| b.eave + if let Roof::Gable { rise, .. } = b.roof { rise } else { 0.0 });
        let tree_top = self.trees.iter().map(|t| t.centre[2] + t.radius);
        let top = building_top.chain(tree_top).fold(self.height_range.1, f64::max);
        let boxes: Vec<([f64; 2], [f64; 2])> = self
            .buildings
            .iter()
            .map(|b| (b.min, b.max))
            .chain(
                self.trees
                    .iter()
                    .map(|t| ([t.centre[0] - t.radius, t.centre[1] - t.radius], [t.centre[0] + t.radius, t.centre[1] + t.radius])),
            )
            .collect();
        for (k, (min, max)) in boxes.iter().enumerate() {
            let (i0, j0) = self.cell_of(min[0], min[1]);
            let (i1, j1) = self.cell_of(max[0], max[1]);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    self.cells[j * self.cells_side + i].push(k as u32);
                }
            }
        }
        self.top = top;
    }

    /// The object cell holding (x, y), clamped to the grid.
    pub fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        let c = |v: f64| (((v + HALF) / OBJECT_CELL).max(0.0) as usize).min(self.cells_side - 1);
        (c(x), c(y))
    }

    /// Objects overlapping cell (i, j): indices below `buildings.len()` are buildings, the rest trees.
    pub fn cell(&self, i: usize, j: usize) -> &[u32] {
        &self.cells[j * self.cells_side + i]
    }

    /// Cells per side of the object grid.
    pub fn cells_side(&self) -> usize {
        self.cells_side
    }
}

/// `v / |v|`.
pub fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}
