//! Rays through a [`World`]: the camera, the nearest surface along a ray (terrain by marching the
//! height grid, buildings and roofs as convex polytopes, tree crowns as spheres, found through the
//! object grid), and its colour under the sun with cast shadows.

use super::world::{hash01, noise, normalize, Building, Ground, Roof, World, HALF, OBJECT_CELL};
use serde::Serialize;

/// A pinhole camera above the scene.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Camera {
    /// Focal length in pixels, x.
    pub fx: f64,
    /// Focal length in pixels, y.
    pub fy: f64,
    /// Principal point, x (pixels from the left edge).
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
    /// Metres above the ground below the camera.
    pub altitude: f64,
    /// Degrees between the optical axis and straight down.
    pub tilt_deg: f64,
    /// Degrees of the optical axis's ground direction, anticlockwise from the world's x axis.
    pub heading_deg: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Degrees of roll about the optical axis (world v2; 0 in v1): after tilt and heading give
    /// (right, down, forward), `right' = cos r right + sin r down`, `down' = -sin r right + cos r down`.
    pub roll_deg: f64,
    /// Camera position in the world (metres, z up).
    pub position: [f64; 3],
    /// Optical axis (unit).
    #[serde(skip)]
    pub forward: [f64; 3],
    /// Image x direction (unit).
    #[serde(skip)]
    pub right: [f64; 3],
    /// Image y direction (unit).
    #[serde(skip)]
    pub down: [f64; 3],
}

impl Camera {
    /// A camera `altitude` metres above the ground at the origin, tilted and headed as given.
    pub fn new(world: &World, (height, width): (usize, usize), altitude: f64, tilt_deg: f64, heading_deg: f64, hfov_deg: f64) -> Camera {
        let (t, h) = (tilt_deg.to_radians(), heading_deg.to_radians());
        let forward = [t.sin() * h.cos(), t.sin() * h.sin(), -t.cos()];
        let right = normalize(cross(forward, [0.0, 0.0, 1.0]));
        let down = cross(forward, right);
        let fx = width as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Camera {
            fx,
            fy: fx,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            altitude,
            tilt_deg,
            heading_deg,
            hfov_deg,
            roll_deg: 0.0,
            position: [0.0, 0.0, world.height(0.0, 0.0) + altitude],
            forward,
            right,
            down,
        }
    }

    /// The unit ray through the centre of pixel (x, y).
    pub fn ray(&self, x: usize, y: usize) -> [f64; 3] {
        let (u, v) = ((x as f64 + 0.5 - self.cx) / self.fx, (y as f64 + 0.5 - self.cy) / self.fy);
        normalize(add(self.forward, add(scale(self.right, u), scale(self.down, v))))
    }
}

/// What a ray met.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Surface {
    /// The ground.
    Terrain,
    /// A wall (or gable end) of building `i`.
    Wall(usize),
    /// The roof of building `i`.
    Roof(usize),
    /// Tree `i`'s crown.
    Tree(usize),
}

/// The nearest surface along a ray.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Distance along the ray.
    pub t: f64,
    /// The point.
    pub point: [f64; 3],
    /// Unit surface normal, facing the ray.
    pub normal: [f64; 3],
    /// What it is.
    pub surface: Surface,
}

/// The nearest surface along `origin + t * dir`, `t` in `(0, t_max)`; `terrain`: also the ground.
pub fn trace(world: &World, origin: [f64; 3], dir: [f64; 3], t_max: f64, terrain: bool) -> Option<Hit> {
    let ground = if terrain { march_terrain(world, origin, dir, t_max) } else { None };
    let limit = ground.map_or(t_max, |h| h.t);
    match objects(world, origin, dir, limit) {
        Some(hit) => Some(hit),
        None => ground,
    }
}

/// The first crossing of the terrain: steps that grow with distance, then bisection.
fn march_terrain(world: &World, o: [f64; 3], d: [f64; 3], t_max: f64) -> Option<Hit> {
    let above = |t: f64| o[2] + t * d[2] - world.height(o[0] + t * d[0], o[1] + t * d[1]);
    // Start where the ray comes down to the highest ground.
    let mut t = if o[2] > world.height_range.1 && d[2] < 0.0 { (o[2] - world.height_range.1) / -d[2] } else { 0.0 };
    if d[2] >= 0.0 && o[2] > world.height_range.1 {
        return None;
    }
    let mut prev = t;
    while t < t_max {
        if above(t) <= 0.0 {
            let (mut a, mut b) = (prev, t);
            for _ in 0..24 {
                let m = 0.5 * (a + b);
                if above(m) > 0.0 {
                    a = m;
                } else {
                    b = m;
                }
            }
            let point = at(o, d, b);
            if point[0].abs() > HALF || point[1].abs() > HALF {
                return None;
            }
            return Some(Hit { t: b, point, normal: world.terrain_normal(point[0], point[1]), surface: Surface::Terrain });
        }
        prev = t;
        t += 0.25 + 0.004 * t;
    }
    None
}

/// The nearest building or tree before `limit`, visiting the object grid cells the ray crosses.
fn objects(world: &World, o: [f64; 3], d: [f64; 3], limit: f64) -> Option<Hit> {
    // Only the stretch of the ray below the top of everything can meet an object.
    let t0 = if o[2] > world.top {
        if d[2] >= 0.0 {
            return None;
        } else {
            (o[2] - world.top) / -d[2]
        }
    } else {
        0.0
    };
    if t0 >= limit {
        return None;
    }
    let start = at(o, d, t0);
    let (mut i, mut j) = world.cell_of(start[0], start[1]);
    let n = world.cells_side() as i64;
    let edge = |c: usize, s: f64| (c as f64 + if s > 0.0 { 1.0 } else { 0.0 }) * OBJECT_CELL - HALF;
    let axis = |dir: f64, pos: f64, c: usize| -> (f64, f64) {
        if dir.abs() < 1e-12 {
            (f64::INFINITY, f64::INFINITY)
        } else {
            ((edge(c, dir) - pos) / dir, OBJECT_CELL / dir.abs())
        }
    };
    let (mut next_x, step_x) = axis(d[0], o[0], i);
    let (mut next_y, step_y) = axis(d[1], o[1], j);
    let mut best: Option<Hit> = None;
    let mut cell_entry = t0;
    loop {
        for &k in world.cell(i, j) {
            let k = k as usize;
            let hit = if k < world.buildings.len() { building(world, k, o, d) } else { tree(world, k - world.buildings.len(), o, d) };
            if let Some(h) = hit {
                if h.t > 1e-6 && h.t < limit && best.is_none_or(|b| h.t < b.t) {
                    best = Some(h);
                }
            }
        }
        let cell_exit = next_x.min(next_y);
        if best.is_some_and(|b| b.t <= cell_exit) || cell_exit >= limit || cell_entry >= limit {
            return best;
        }
        cell_entry = cell_exit;
        if next_x < next_y {
            next_x += step_x;
            let ni = i as i64 + if d[0] > 0.0 { 1 } else { -1 };
            if ni < 0 || ni >= n {
                return best;
            }
            i = ni as usize;
        } else {
            next_y += step_y;
            let nj = j as i64 + if d[1] > 0.0 { 1 } else { -1 };
            if nj < 0 || nj >= n {
                return best;
            }
            j = nj as usize;
        }
    }
}

/// Entry into the convex region `n · p <= c` of every plane: `(t, the entering plane's normal)`.
fn convex(planes: &[([f64; 3], f64)], o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f64; 3])> {
    let (mut enter, mut exit, mut normal) = (f64::NEG_INFINITY, f64::INFINITY, [0.0; 3]);
    for &(n, c) in planes {
        let denom = dot(n, d);
        let dist = c - dot(n, o);
        if denom.abs() < 1e-12 {
            if dist < 0.0 {
                return None;
            }
        } else if denom < 0.0 {
            let t = dist / denom;
            if t > enter {
                enter = t;
                normal = n;
            }
        } else {
            exit = exit.min(dist / denom);
        }
    }
    (enter <= exit && enter > 0.0).then_some((enter, normal))
}

fn building(world: &World, k: usize, o: [f64; 3], d: [f64; 3]) -> Option<Hit> {
    let b: &Building = &world.buildings[k];
    let walls = [
        ([-1.0, 0.0, 0.0], -b.min[0]),
        ([1.0, 0.0, 0.0], b.max[0]),
        ([0.0, -1.0, 0.0], -b.min[1]),
        ([0.0, 1.0, 0.0], b.max[1]),
        ([0.0, 0.0, -1.0], -b.base),
        ([0.0, 0.0, 1.0], b.eave),
    ];
    let mut best = convex(&walls, o, d).map(|(t, n)| (t, n, if n[2] > 0.5 { Surface::Roof(k) } else { Surface::Wall(k) }));
    if let Roof::Gable { along_x, rise } = b.roof {
        // The prism over the eaves: two slopes meeting at the ridge, two vertical gable ends.
        let (lo, hi, a) = if along_x { (b.min[1], b.max[1], 1) } else { (b.min[0], b.max[0], 0) };
        let half = (hi - lo) / 2.0;
        let mid = lo + half;
        let mut s1 = [0.0; 3];
        s1[a] = -rise / half;
        s1[2] = 1.0;
        let mut s2 = [0.0; 3];
        s2[a] = rise / half;
        s2[2] = 1.0;
        let (n1, n2) = (normalize(s1), normalize(s2));
        let apex = |n: [f64; 3]| {
            let mut p = [0.0, 0.0, b.eave + rise];
            p[a] = mid;
            dot(n, p)
        };
        let e = 1 - a;
        let mut end1 = [0.0; 3];
        end1[e] = -1.0;
        let mut end2 = [0.0; 3];
        end2[e] = 1.0;
        let prism = [(n1, apex(n1)), (n2, apex(n2)), (end1, -b.min[e]), (end2, b.max[e]), ([0.0, 0.0, -1.0], -b.eave)];
        if let Some((t, n)) = convex(&prism, o, d) {
            if best.is_none_or(|(bt, _, _)| t < bt) {
                best = Some((t, n, if n[2].abs() < 0.5 { Surface::Wall(k) } else { Surface::Roof(k) }));
            }
        }
    }
    best.map(|(t, normal, surface)| Hit { t, point: at(o, d, t), normal, surface })
}

fn tree(world: &World, k: usize, o: [f64; 3], d: [f64; 3]) -> Option<Hit> {
    let tr = &world.trees[k];
    let oc = sub(o, tr.centre);
    let b = dot(oc, d);
    let c = dot(oc, oc) - tr.radius * tr.radius;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    if t <= 0.0 {
        return None;
    }
    let point = at(o, d, t);
    // Foliage: leaves and clumps a few tens of centimetres across, so the crown's normals are
    // the sphere's bent every few pixels; by the labelling rule its pixels are then O (irregular),
    // as a tree is, and not H at its top.
    let s = world.seed ^ (k as u64).wrapping_mul(0x2545_F491_4F6C_DD1D);
    let p = [point[0] / 0.25, point[1] / 0.25, point[2] / 0.25];
    let bend = [noise(s ^ 1, p[0], p[2]) - 0.5, noise(s ^ 2, p[1], p[2]) - 0.5, noise(s ^ 3, p[0], p[1]) - 0.5];
    let n = normalize(add(scale(sub(point, tr.centre), 1.0 / tr.radius), scale(bend, 2.6)));
    Some(Hit { t, point, normal: n, surface: Surface::Tree(k) })
}

/// The linear-RGB colour a camera sees at `hit` along `dir`: albedo with texture, sun with cast
/// shadows, ambient sky light, and haze with distance.
pub fn shade(world: &World, hit: &Hit) -> [f64; 3] {
    let p = hit.point;
    let albedo = match hit.surface {
        Surface::Terrain => ground_colour(world, p),
        Surface::Wall(k) => {
            let b = &world.buildings[k];
            let along = if hit.normal[0].abs() > 0.5 { p[1] } else { p[0] };
            let (u, v) = ((along / 3.2).rem_euclid(1.0), ((p[2] - b.base) / 3.0).rem_euclid(1.0));
            if (0.3..0.7).contains(&u) && (0.35..0.75).contains(&v) && p[2] < b.eave - 0.5 {
                [0.12, 0.15, 0.19]
            } else {
                b.wall
            }
        }
        Surface::Roof(k) => {
            let b = &world.buildings[k];
            let grain = 0.85 + 0.3 * noise(world.seed ^ 40 ^ k as u64, p[0] / 0.5, p[1] / 0.5);
            let tiles = if matches!(b.roof, Roof::Gable { .. }) && ((p[0] + p[1]) / 0.4).rem_euclid(1.0) < 0.15 { 0.8 } else { 1.0 };
            scale(b.roof_colour, grain * tiles)
        }
        Surface::Tree(k) => scale(world.trees[k].colour, 0.7 + 0.6 * noise(world.seed ^ 41, p[0] / 0.4, p[1] / 0.4)),
    };
    let n = hit.normal;
    let sun = world.sun;
    let direct = dot(n, sun).max(0.0);
    let lit = if direct > 0.0 {
        let from = add(p, scale(n, 0.05));
        if trace(world, from, sun, 150.0, false).is_some() {
            0.0
        } else {
            direct
        }
    } else {
        0.0
    };
    let light = 0.32 + 0.12 * n[2] + 0.95 * lit;
    let haze = 1.0 - (-hit.t / 1800.0).exp();
    let sky = [0.62, 0.7, 0.8];
    [0, 1, 2].map(|c| albedo[c] * light * (1.0 - haze) + sky[c] * haze)
}

fn ground_colour(world: &World, p: [f64; 3]) -> [f64; 3] {
    let s = world.seed;
    let (x, y) = (p[0], p[1]);
    let fine = noise(s ^ 50, x / 1.5, y / 1.5);
    let broad = noise(s ^ 51, x / 35.0, y / 35.0);
    let (u, v, parcel) = world.parcel_position(x, y);
    let parcel_hash = hash01(s ^ 52, ((x + HALF) / parcel).floor() as i64, ((y + HALF) / parcel).floor() as i64);
    match world.ground(x, y) {
        Ground::Lawn => {
            let g = 0.75 + 0.25 * fine + 0.3 * broad;
            [0.2 * g, 0.38 * g, 0.13 * g]
        }
        Ground::Field => {
            let rows = if parcel_hash < 0.5 { u } else { v };
            let stripe = (rows / 1.3).rem_euclid(1.0) < 0.5;
            let crop = [[0.42, 0.4, 0.16], [0.3, 0.42, 0.15], [0.5, 0.45, 0.25]][(parcel_hash * 3.0) as usize % 3];
            scale(crop, if stripe { 1.0 } else { 0.75 } * (0.9 + 0.2 * fine))
        }
        Ground::Soil => scale([0.42, 0.32, 0.22], 0.8 + 0.3 * fine + 0.15 * broad),
        Ground::Parking => {
            let line = (u / 2.7).rem_euclid(1.0) < 0.05 && (v / 12.0).rem_euclid(1.0) > 0.2;
            if line {
                [0.8, 0.8, 0.78]
            } else {
                scale([0.3, 0.3, 0.31], 0.9 + 0.2 * fine)
            }
        }
        Ground::Water => scale([0.08, 0.16, 0.22], 0.9 + 0.15 * broad),
        Ground::Road => {
            // The centre line lies on the parcel boundary; dashes along the road.
            let (across, along) = if u.min(parcel - u) < v.min(parcel - v) { (u.min(parcel - u), v) } else { (v.min(parcel - v), u) };
            if across < 0.12 && (along / 6.0).rem_euclid(1.0) < 0.5 {
                [0.85, 0.85, 0.8]
            } else {
                scale([0.22, 0.22, 0.23], 0.9 + 0.2 * fine)
            }
        }
    }
}

fn at(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    add(o, scale(d, t))
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// `a · b`.
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
