//! A v2 scene: made whole from a seed (biome, land use, terrain, colours, light), then peopled with
//! the objects one camera can see: every town block, countryside cell and forest tile makes its
//! objects from its own seed, so the same scene seen through any camera holds the same objects,
//! and only those in (or casting shadows into) the view frustum are built.

use super::camera::{box_visible, frustum};
use super::layout::{Biome, Layout};
use super::light::Light;
use super::math::V3;
use super::objects::Objects;
use super::palette::{Palette, DR_SHARE};
use super::terrain::Terrain;
use crate::synth::trace::Camera;
use crate::synth::world::Rng;

/// How far from the camera (horizontally) objects are built, metres.
pub const OBJECT_RANGE: f64 = 1300.0;

/// One scene.
pub struct Scene {
    /// Its seed.
    pub seed: u64,
    /// Texture seed.
    pub tex: u32,
    /// The scene type.
    pub biome: Biome,
    /// Land use.
    pub layout: Layout,
    /// Ground heights.
    pub terrain: Terrain,
    /// Colours.
    pub pal: Palette,
    /// Sun, sky, haze.
    pub light: Light,
    /// The objects built for the current view.
    pub objects: Objects,
    /// No objects at all (the flat test scene).
    pub bare: bool,
    /// The camera (position, axis, size) the objects were built for.
    built_for: Option<(V3, V3, V3, (usize, usize))>,
}

impl Scene {
    /// The scene of `seed` (no objects yet: see [`Scene::populate`]).
    pub fn new(seed: u64) -> Scene {
        let mut rng = Rng::new(seed ^ 0x5CE2_E000_0000_0002);
        let tex = rng.bits() as u32;
        let biome = Biome::draw(&mut rng);
        let layout = Layout::new(&mut rng, biome);
        let level = rng.range(-5.0, 5.0);
        let terrain = Terrain::new(&mut rng, &layout, level);
        let random = rng.chance(DR_SHARE);
        let pal = Palette::new(&mut rng, random);
        let light = Light::new(&mut rng, random);
        Scene { seed, tex, biome, layout, terrain, pal, light, objects: Objects::default(), bare: false, built_for: None }
    }

    /// Level ground at height 0 with the land use of `seed` and no objects (for tests of the
    /// camera and depth against plain geometry).
    pub fn flat(seed: u64) -> Scene {
        let mut s = Scene::new(seed);
        s.terrain = Terrain::flat();
        s.bare = true;
        s
    }

    /// Builds the objects `camera` (frames of `size`) can see or see the shadows of (a bare scene
    /// keeps whatever objects were put into it by hand, indexed).
    pub fn populate(&mut self, camera: &Camera, size: (usize, usize)) {
        let key = Some((camera.position, camera.forward, camera.right, size));
        if self.built_for == key {
            return;
        }
        self.built_for = key;
        if self.bare {
            self.objects.index();
            return;
        }
        let mut objects = Objects::default();
        {
            let sun = self.light.sun;
            // A caster at height z above the ground shades the ground this far towards -sun.
            let k = 1.0 / sun[2].max(0.2);
            let mut ctx = Ctx {
                layout: &self.layout,
                terrain: &self.terrain,
                pal: &self.pal,
                objs: &mut objects,
                planes: frustum(camera, size, 0.15),
                apex: camera.position,
                shadow: (-sun[0] * k, -sun[1] * k),
                centre: (camera.position[0], camera.position[1]),
                tex: self.tex,
            };
            super::build_town::build(&mut ctx);
            super::build_country::build(&mut ctx);
            super::build_forest::build(&mut ctx);
        }
        objects.index();
        self.objects = objects;
    }
}

/// What the builders share.
pub struct Ctx<'a> {
    /// Land use.
    pub layout: &'a Layout,
    /// Heights.
    pub terrain: &'a Terrain,
    /// Colours.
    pub pal: &'a Palette,
    /// Where objects go.
    pub objs: &'a mut Objects,
    planes: [V3; 4],
    apex: V3,
    shadow: (f64, f64),
    /// The camera's ground point.
    pub centre: (f64, f64),
    /// Scene texture seed.
    pub tex: u32,
}

impl Ctx<'_> {
    /// Whether anything in the box `lo..hi` (xy) up to `top` metres above the ground can be seen
    /// or shade what can be seen.
    pub fn needed(&self, lo: [f64; 2], hi: [f64; 2], top: f64) -> bool {
        let (cx, cy) = self.centre;
        if lo[0] > cx + OBJECT_RANGE || hi[0] < cx - OBJECT_RANGE || lo[1] > cy + OBJECT_RANGE || hi[1] < cy - OBJECT_RANGE {
            return false;
        }
        let z0 = self.terrain.height(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])) - 20.0;
        let (sx, sy) = (self.shadow.0 * top, self.shadow.1 * top);
        let blo = [lo[0].min(lo[0] + sx), lo[1].min(lo[1] + sy), z0];
        let bhi = [hi[0].max(hi[0] + sx), hi[1].max(hi[1] + sy), z0 + 40.0 + top];
        box_visible(&self.planes, self.apex, blo, bhi)
    }

    /// The ground height range over a set of points.
    pub fn ground_range(&self, pts: &[(f64, f64)]) -> (f64, f64) {
        pts.iter().fold((f64::MAX, f64::MIN), |(a, b), &(x, y)| {
            let h = self.terrain.height(x, y);
            (a.min(h), b.max(h))
        })
    }

    /// Whether (x, y) is in (or within a metre of) open water.
    pub fn wet(&self, x: f64, y: f64) -> bool {
        self.layout.water(x, y).0 < 1.0
    }

    /// Ground height at a point.
    pub fn z(&self, x: f64, y: f64) -> f64 {
        self.terrain.height(x, y)
    }
}
