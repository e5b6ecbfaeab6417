//! The objects of one view: parts (a shape, a material, a tint) grouped into objects with a
//! bounding box, and a uniform grid over their footprints (cells of [`CELL`] metres, stored flat)
//! that a ray walks cell by cell (2D DDA), skipping cells whose tallest object it passes above.

use super::math::V3;
use super::shapes::{slab_range, Shape};

/// Side of a grid cell, metres.
pub const CELL: f64 = 8.0;

/// What a part is made of: decides its colour, its texture and its semantic class.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mat {
    /// A building's walls and (top face) flat roof.
    Building,
    /// A pitched roof (its vertical gable ends are facade).
    PitchedRoof,
    /// Roof clutter: HVAC boxes, vents, water tanks, chimneys.
    RoofBox,
    /// A balcony slab or railing (facade).
    Balcony,
    /// Foliage: a crown, a hedge, a bush.
    Foliage,
    /// A trunk.
    Trunk,
    /// A car, a van, a bus, a truck.
    Vehicle,
    /// Glass of a vehicle cabin.
    VehicleGlass,
    /// A person's body.
    Person,
    /// Poles, lamp posts, pylons, fences, tripods, tanks, containers, benches.
    Other,
}

/// One primitive with its material.
#[derive(Clone, Copy, Debug)]
pub struct Part {
    /// The geometry.
    pub shape: Shape,
    /// The material.
    pub mat: Mat,
    /// Base colour (linear RGB), already drawn from the scene's palette.
    pub tint: [f32; 3],
    /// Per-part texture seed (and, for buildings, storey height in `aux`).
    pub seed: u32,
    /// Material-specific number (storey height of a building, window style, ...).
    pub aux: f32,
}

/// Parts sharing one bounding box.
#[derive(Clone, Copy, Debug)]
struct Obj {
    lo: V3,
    hi: V3,
    first: u32,
    count: u32,
}

/// What a ray met among the objects.
#[derive(Clone, Copy, Debug)]
pub struct ObjHit {
    /// Ray parameter.
    pub t: f64,
    /// Outward unit normal.
    pub normal: V3,
    /// Index into [`Objects::parts`].
    pub part: u32,
}

/// All objects of a view.
#[derive(Default)]
pub struct Objects {
    /// Every part.
    pub parts: Vec<Part>,
    objs: Vec<Obj>,
    open: Option<usize>,
    // Grid.
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    offsets: Vec<u32>,
    items: Vec<u32>,
    cell_top: Vec<f32>,
    /// Highest point of any object.
    pub top: f64,
}

impl Objects {
    /// Starts a new object; parts pushed until the next `begin` belong to it.
    pub fn begin(&mut self) {
        self.finish_open();
        self.objs.push(Obj { lo: [f64::MAX; 3], hi: [f64::MIN; 3], first: self.parts.len() as u32, count: 0 });
        self.open = Some(self.objs.len() - 1);
    }

    /// Adds a part to the open object (a new object of its own if none is open).
    pub fn push(&mut self, shape: Shape, mat: Mat, tint: [f64; 3], seed: u32, aux: f64) {
        if self.open.is_none() {
            self.begin();
        }
        let k = self.open.unwrap_or(0);
        let (lo, hi) = shape.bounds();
        let o = &mut self.objs[k];
        for a in 0..3 {
            o.lo[a] = o.lo[a].min(lo[a]);
            o.hi[a] = o.hi[a].max(hi[a]);
        }
        o.count += 1;
        self.parts.push(Part { shape, mat, tint: tint.map(|v| v as f32), seed, aux: aux as f32 });
    }

    /// A single-part object.
    pub fn single(&mut self, shape: Shape, mat: Mat, tint: [f64; 3], seed: u32, aux: f64) {
        self.begin();
        self.push(shape, mat, tint, seed, aux);
        self.finish_open();
    }

    fn finish_open(&mut self) {
        if let Some(k) = self.open.take() {
            if self.objs[k].count == 0 {
                self.objs.pop();
            }
        }
    }

    /// Number of objects.
    pub fn len(&self) -> usize {
        self.objs.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.objs.is_empty()
    }

    /// Builds the grid over every object (call once, after the last push).
    pub fn index(&mut self) {
        self.finish_open();
        if self.objs.is_empty() {
            self.nx = 0;
            self.ny = 0;
            self.top = f64::MIN;
            return;
        }
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        let mut top = f64::MIN;
        for o in &self.objs {
            for a in 0..2 {
                lo[a] = lo[a].min(o.lo[a]);
                hi[a] = hi[a].max(o.hi[a]);
            }
            top = top.max(o.hi[2]);
        }
        self.top = top;
        self.x0 = lo[0] - 0.01;
        self.y0 = lo[1] - 0.01;
        self.nx = (((hi[0] - self.x0) / CELL).ceil() as usize).max(1);
        self.ny = (((hi[1] - self.y0) / CELL).ceil() as usize).max(1);
        let n = self.nx * self.ny;
        let mut counts = vec![0u32; n + 1];
        let span = |o: &Obj, x0: f64, y0: f64, nx: usize, ny: usize| {
            let c = |v: f64, v0: f64, m: usize| (((v - v0) / CELL).floor().max(0.0) as usize).min(m - 1);
            (c(o.lo[0], x0, nx), c(o.hi[0], x0, nx), c(o.lo[1], y0, ny), c(o.hi[1], y0, ny))
        };
        for o in &self.objs {
            let (i0, i1, j0, j1) = span(o, self.x0, self.y0, self.nx, self.ny);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    counts[j * self.nx + i + 1] += 1;
                }
            }
        }
        for k in 0..n {
            counts[k + 1] += counts[k];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[n] as usize];
        let mut cell_top = vec![f32::MIN; n];
        for (idx, o) in self.objs.iter().enumerate() {
            let (i0, i1, j0, j1) = span(o, self.x0, self.y0, self.nx, self.ny);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let c = j * self.nx + i;
                    items[fill[c] as usize] = idx as u32;
                    fill[c] += 1;
                    cell_top[c] = cell_top[c].max(o.hi[2] as f32);
                }
            }
        }
        self.offsets = counts;
        self.items = items;
        self.cell_top = cell_top;
    }

    /// The nearest part along `o + t d` with `t` in (t_min, t_max).
    pub fn trace(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> Option<ObjHit> {
        self.walk(o, d, t_min, t_max, false)
    }

    /// Walks the grid along the ray; `any`: stop at the first hit found, nearest or not.
    fn walk(&self, o: V3, d: V3, t_min: f64, t_max: f64, any: bool) -> Option<ObjHit> {
        if self.nx == 0 {
            return None;
        }
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        // Clip the ray to the grid's box (up to the top of everything).
        let lo = [self.x0, self.y0, f64::MIN / 4.0];
        let hi = [self.x0 + self.nx as f64 * CELL, self.y0 + self.ny as f64 * CELL, self.top];
        let (enter, exit) = slab_range(o, inv, lo, hi);
        let (mut t, t_end) = (enter.max(t_min), exit.min(t_max));
        if t >= t_end {
            return None;
        }
        let p = [o[0] + d[0] * t, o[1] + d[1] * t];
        let clampc = |v: f64, m: usize| ((v / CELL).floor().max(0.0) as usize).min(m - 1);
        let (mut i, mut j) = (clampc(p[0] - self.x0, self.nx), clampc(p[1] - self.y0, self.ny));
        let step = |dir: f64| if dir > 0.0 { 1i64 } else { -1 };
        let (si, sj) = (step(d[0]), step(d[1]));
        let next = |c: usize, dir: f64, orig: f64, inv: f64, base: f64| {
            if dir.abs() < 1e-15 {
                f64::INFINITY
            } else {
                let edge = base + (c as f64 + if dir > 0.0 { 1.0 } else { 0.0 }) * CELL;
                (edge - orig) * inv
            }
        };
        let mut tx = next(i, d[0], o[0], inv[0], self.x0);
        let mut ty = next(j, d[1], o[1], inv[1], self.y0);
        let (dtx, dty) = ((CELL * inv[0]).abs(), (CELL * inv[1]).abs());
        let mut best: Option<ObjHit> = None;
        let mut best_t = t_end;
        loop {
            let cell_exit = tx.min(ty).min(t_end);
            let c = j * self.nx + i;
            // The lowest the ray gets inside this cell.
            let zmin = (o[2] + d[2] * t).min(o[2] + d[2] * cell_exit);
            if zmin <= self.cell_top[c] as f64 {
                for &k in &self.items[self.offsets[c] as usize..self.offsets[c + 1] as usize] {
                    let ob = &self.objs[k as usize];
                    let (a, b) = slab_range(o, inv, ob.lo, ob.hi);
                    if a > b || b < t_min || a >= best_t {
                        continue;
                    }
                    for pi in ob.first..ob.first + ob.count {
                        if let Some((th, n)) = self.parts[pi as usize].shape.hit(o, d) {
                            if th > t_min && th < best_t {
                                best_t = th;
                                best = Some(ObjHit { t: th, normal: n, part: pi });
                                if any {
                                    return best;
                                }
                            }
                        }
                    }
                }
            }
            if best_t <= cell_exit || cell_exit >= t_end {
                return best;
            }
            t = cell_exit;
            if tx < ty {
                tx += dtx;
                let ni = i as i64 + si;
                if ni < 0 || ni >= self.nx as i64 {
                    return best;
                }
                i = ni as usize;
            } else {
                ty += dty;
                let nj = j as i64 + sj;
                if nj < 0 || nj >= self.ny as i64 {
                    return best;
                }
                j = nj as usize;
            }
        }
    }

    /// The highest object top whose box reaches within `r` (horizontally) of (x, y), if any.
    pub fn top_near(&self, x: f64, y: f64, r: f64) -> Option<f64> {
        if self.nx == 0 {
            return None;
        }
        let c = |v: f64, v0: f64, m: usize| (((v - v0) / CELL).floor().max(0.0) as usize).min(m - 1);
        let (i0, i1) = (c(x - r, self.x0, self.nx), c(x + r, self.x0, self.nx));
        let (j0, j1) = (c(y - r, self.y0, self.ny), c(y + r, self.y0, self.ny));
        let mut top: Option<f64> = None;
        for j in j0..=j1 {
            for i in i0..=i1 {
                let k = j * self.nx + i;
                for &o in &self.items[self.offsets[k] as usize..self.offsets[k + 1] as usize] {
                    let o = &self.objs[o as usize];
                    if o.lo[0] <= x + r && o.hi[0] >= x - r && o.lo[1] <= y + r && o.hi[1] >= y - r {
                        top = Some(top.map_or(o.hi[2], |t: f64| t.max(o.hi[2])));
                    }
                }
            }
        }
        top
    }

    /// Whether `p` lies inside (or within `margin` of) the bounding box of an object.
    pub fn blocked(&self, p: V3, margin: f64) -> bool {
        if self.nx == 0 {
            return false;
        }
        let (i, j) = ((p[0] - self.x0) / CELL, (p[1] - self.y0) / CELL);
        if i < 0.0 || j < 0.0 || i >= self.nx as f64 || j >= self.ny as f64 {
            return false;
        }
        let c = j as usize * self.nx + i as usize;
        self.items[self.offsets[c] as usize..self.offsets[c + 1] as usize].iter().any(|&k| {
            let o = &self.objs[k as usize];
            (0..3).all(|a| p[a] >= o.lo[a] - margin && p[a] <= o.hi[a] + margin)
        })
    }

    /// True when anything blocks `o + t d` for t in (t_min, t_max) (shadow rays).
    pub fn occluded(&self, o: V3, d: V3, t_min: f64, t_max: f64) -> bool {
        self.walk(o, d, t_min, t_max, true).is_some()
    }
}
