//! A synthetic aerial world: procedural 3D scenes seen by a tilted pinhole camera 30-90 m up, the
//! way SafeUAV's data was captured, rendered with exact depth and HVO labels from exact normals.
//!
//! Every frame is its own scene, made whole from one seed ([`frame_seed`]): terrain with gentle
//! slopes and hills, parcels of lawn, crops, soil, parking and water between roads, buildings with
//! flat (H) or pitched (O) roofs and vertical walls (V), trees (O), a sun with cast shadows and sky
//! light, mild sensor noise. [`render`] makes one frame; [`write_dataset`] a folder in the layout
//! `safeuav eval` and the training tools read (docs/CLI.md: "Datasets").

mod dataset;
mod labels;
mod trace;
pub mod v2;
mod world;

pub use dataset::{write_dataset, write_frame, write_set, DatasetInfo, Generator, SetSpec, SetStatus, MAX_FRAMES};
pub use labels::{H, O, V};
pub use trace::Camera;
pub use v2::semantic;
pub use world::World;

use crate::error::{Error, Result};
use serde::Serialize;

/// Written into every `dataset.json`: what made the frames (bump it when a frame would change).
pub const GENERATOR: &str = "safeuav-synth 1";

/// Which part of a dataset: each draws its scenes from its own seed stream, so a test split never
/// shares a scene with a training split of the same seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training frames.
    Train,
    /// Validation frames.
    Val,
    /// Held-out test frames.
    Test,
}

impl Split {
    /// `train`, `val`, `test`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl std::str::FromStr for Split {
    type Err = Error;
    fn from_str(s: &str) -> Result<Split> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            _ => Err(Error::InvalidArgument(format!("split must be train, val or test, found '{s}'"))),
        }
    }
}

/// The scene seed of frame `index` of `split` in a dataset of seed `seed`.
pub fn frame_seed(seed: u64, split: Split, index: u64) -> u64 {
    let salt = match split {
        Split::Train => 0x7472_6169_6e00_0000,
        Split::Val => 0x7661_6c00_0000_0000,
        Split::Test => 0x7465_7374_0000_0000,
    };
    let mut s = crate::model::seeded::SplitMix64(seed ^ salt);
    s.next_u64() ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// One rendered frame.
pub struct SynthFrame {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
    /// RGB8, row-major.
    pub rgb: Vec<u8>,
    /// Metres along the optical axis, per pixel.
    pub depth: Vec<f32>,
    /// Class per pixel: 0 = H, 1 = V, 2 = O.
    pub hvo: Vec<u8>,
    /// Semantic class per pixel ([`semantic`]); empty for world v1, which has none.
    pub semantic: Vec<u8>,
    /// The camera.
    pub camera: Camera,
}

/// Renders the scene of `scene_seed` at `height x width`.
pub fn render(scene_seed: u64, height: usize, width: usize) -> SynthFrame {
    let world = World::new(scene_seed);
    let mut rng = world::Rng::new(scene_seed ^ 0xC0FF_EE00);
    let camera =
        Camera::new(&world, (height, width), rng.range(30.0, 90.0), rng.range(35.0, 55.0), rng.range(0.0, 360.0), rng.range(55.0, 70.0));
    render_with(&world, &camera, height, width, rng.bits())
}

/// Renders `world` through `camera`; `noise_seed` seeds the sensor noise.
pub fn render_with(world: &World, camera: &Camera, height: usize, width: usize, noise_seed: u64) -> SynthFrame {
    let mut rgb = vec![0u8; height * width * 3];
    let mut depth = vec![f32::NAN; height * width];
    let mut theta = vec![f32::NAN; height * width];
    let mut noise = world::Rng::new(noise_seed);
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let dir = camera.ray(x, y);
            let colour = match trace::trace(world, camera.position, dir, 4000.0, true) {
                Some(hit) => {
                    let rel = [0, 1, 2].map(|k| hit.point[k] - camera.position[k]);
                    depth[i] = trace::dot(rel, camera.forward) as f32;
                    theta[i] = hit.normal[2].clamp(-1.0, 1.0).acos().to_degrees() as f32;
                    trace::shade(world, &hit)
                }
                None => [0.62, 0.7, 0.8],
            };
            for (c, v) in colour.iter().enumerate() {
                // Display gamma, then sensor noise of about 1.5 levels.
                let n = (noise.f() + noise.f() + noise.f() - 1.5) * 2.1;
                rgb[i * 3 + c] = (v.clamp(0.0, 1.0).powf(1.0 / 2.2) * 255.0 + n).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let hvo = labels::hvo(&theta, height, width);
    SynthFrame { height, width, rgb, depth, hvo, semantic: Vec::new(), camera: *camera }
}
