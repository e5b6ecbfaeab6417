//! World v2: a synthetic aerial world meant to transfer to real drone footage. Every frame is one
//! scene from one seed: a biome mix (rural, suburban, urban, forest, coast, industrial) with terrain
//! to the horizon (distant hills in most scenes), forests as continuous canopies, water with waves
//! and glint, dense cities, suburbs, industry, roads, rail, fields, people, vehicles, poles and
//! fences at real size; sky with clouds; per-scene palettes (12 % deliberately unrealistic); sun
//! with soft shadows or an overcast day; ambient occlusion; haze; and camera effects per frame
//! ([`Effects`]).
//!
//! Labels stay exact, per pixel centre:
//! - depth along the optical axis, capped at [`DEPTH_CAP`]; the sky's depth is the cap;
//! - HVO from exact normals by the v1 rule (`synth::labels`, its 5x5 majority included);
//!   water is H (level); crowns are O (their normals are bent by foliage clumps, as in v1; a cone's
//!   first tilted halfway up); forest beyond the objects' range, drawn as canopy texture, has
//!   canopy normals (O); the sky is O whatever its neighbours;
//! - a semantic class ([`semantic`]), with no majority filter.
//!
//! Thin hazards and the HVO majority: a person is about 0.5 x 1.7 m, 2-4 pixels across at
//! 240x320 from 20-60 m, so the 5x5 majority mostly folds people into the ground around them —
//! over 200-frame sets, 60-72 % of person pixels are H below 40 m altitude and about 89 % above
//! (poles, lamp posts and other small objects: about half). The semantic map keeps every one of
//! them exactly (classes 8 and 10).
//!
//! Views: [`View::draw`] (altitude 15-300 m, tilt 0-80°, hfov 50-90°, roll ±10°); [`render()`]
//! raises a drawn camera that would fly less than `render::CLEARANCE` metres above nearby
//! objects. Objects are built per view, only those in (or shading) the view frustum, each town
//! block, countryside cell and forest tile from its own seed, so a scene is the same through any
//! camera. [`render_view`] renders any scene through any pose (a ground-level view included).

mod build_country;
mod build_forest;
mod build_street;
mod build_suburb;
mod build_town;
pub mod camera;
pub mod effects;
mod facades;
mod ground;
pub mod layout;
mod light;
mod materials;
pub mod math;
pub mod noise;
pub mod objects;
mod palette;
mod props;
pub mod render;
pub mod scene;
pub mod shade;
pub mod shapes;
pub mod terrain;

pub use camera::View;
pub use effects::Effects;
pub use layout::{Biome, Ground};
pub use render::render_camera;
pub use scene::Scene;

use crate::synth::world::Rng;
use crate::synth::SynthFrame;

/// Written into `dataset.json` by the v2 generator.
pub const GENERATOR: &str = "safeuav-synth 2";

/// Depth of the sky and the largest depth stored, metres along the optical axis.
pub const DEPTH_CAP: f32 = 1000.0;

/// Semantic classes of `semantic/*.png`.
pub mod semantic {
    /// Lawn, meadow, fields, soil, sand, snow, gravel, forest floor, bare ground.
    pub const GROUND: u8 = 0;
    /// Every paved surface for traffic or walking: roads and their markings, parking lots,
    /// pavements, plazas, paved yards.
    pub const ROAD: u8 = 1;
    /// The rail bed: ballast, sleepers, rails.
    pub const RAIL: u8 = 2;
    /// Roofs, flat or pitched.
    pub const ROOF: u8 = 3;
    /// Walls, gable ends, balconies.
    pub const FACADE: u8 = 4;
    /// Trees, forest canopy, hedges, bushes, roof gardens.
    pub const VEGETATION: u8 = 5;
    /// Sea, rivers, lakes, ponds, pools.
    pub const WATER: u8 = 6;
    /// Cars, vans, trucks, buses.
    pub const VEHICLE: u8 = 7;
    /// People.
    pub const PERSON: u8 = 8;
    /// Sky (no surface).
    pub const SKY: u8 = 9;
    /// Poles, lamp posts, fences, tripods, roof boxes (HVAC), tanks, containers, cranes.
    pub const OTHER: u8 = 10;
    /// Names by code.
    pub const NAMES: [&str; 11] = ["ground", "road", "rail", "roof", "facade", "vegetation", "water", "vehicle", "person", "sky", "other"];
}

/// The view and effects seed a v2 frame of `scene_seed` draws.
pub fn draw_view(scene_seed: u64) -> (View, u64) {
    let mut rng = Rng::new(scene_seed ^ 0xCAFE_F00D_0000_0002);
    let view = View::draw(&mut rng);
    (view, rng.bits())
}

/// The v2 frame of `scene_seed`: its own view ([`View::draw`], above the scene's origin, raised
/// where needed to fly `render::CLEARANCE` metres above the objects around it) and camera
/// effects.
pub fn render(scene_seed: u64, height: usize, width: usize) -> SynthFrame {
    let (view, effects_seed) = draw_view(scene_seed);
    let mut scene = Scene::new(scene_seed);
    let camera = render::place_clear(&mut scene, &view, (0.0, 0.0), (height, width));
    render_camera(&mut scene, &camera, (height, width), &Effects::draw(effects_seed))
}

/// The scene of `scene_seed` seen through `view` from above its origin, with the camera effects
/// of `effects_seed` (see [`render_view_at`]).
pub fn render_view(scene_seed: u64, size: (usize, usize), view: View, effects_seed: u64) -> SynthFrame {
    render_view_at(scene_seed, size, view, (0.0, 0.0), effects_seed)
}

/// The scene of `scene_seed` seen through `view` from `view.altitude` metres above ground point
/// (x, y) (any pose: altitude 1.5 m and tilt 90° is a person's view). A camera that would sit
/// inside an object is moved sideways to the nearest free spot (the frame's `camera.position`
/// says where it went). `effects_seed` draws the camera effects ([`Effects::draw`]).
pub fn render_view_at(scene_seed: u64, size: (usize, usize), view: View, at: (f64, f64), effects_seed: u64) -> SynthFrame {
    let mut scene = Scene::new(scene_seed);
    let camera = render::place(&mut scene, &view, at, size);
    render_camera(&mut scene, &camera, size, &Effects::draw(effects_seed))
}
