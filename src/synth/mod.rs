//! A synthetic aerial world: procedural 3D scenes seen by a tilted pinhole camera 30-90 m up, the
//! way SafeUAV's data was captured, rendered with exact depth and HVO labels from exact normals.
//!
//! Every frame is its own scene, made whole from one seed ([`frame_seed`]): terrain with gentle
//! slopes and hills, parcels of lawn, crops, soil, parking and water between roads, buildings with
//! flat (H) or pitched (O) roofs and vertical walls (V), trees (O), a sun with cast shadows and sky
//! light, mild sensor noise. [`render`] makes one frame; [`write_dataset`] a folder in the layout
//! `safeuav eval` and the training tools read (README: "Datasets").

mod labels;
mod trace;
mod world;

pub use labels::{H, O, V};
pub use trace::Camera;
pub use world::World;

use crate::error::{Error, Result};
use serde::Serialize;
use std::path::Path;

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
    SynthFrame { height, width, rgb, depth, hvo, camera: *camera }
}

/// The most frames one dataset may hold (its `dataset.json` lists them all).
pub const MAX_FRAMES: usize = 1_000_000;

/// What `dataset.json` says of a folder.
#[derive(Serialize)]
pub struct DatasetInfo<'a> {
    /// [`GENERATOR`].
    pub generator: &'a str,
    /// The dataset seed.
    pub seed: u64,
    /// The split.
    pub split: Split,
    /// Frames.
    pub count: usize,
    /// Frame height.
    pub height: usize,
    /// Frame width.
    pub width: usize,
    /// Frame names, in order (`rgb/NAME.png`, `depth/NAME.npy`, `hvo/NAME.png`, `camera/NAME.json`).
    pub frames: Vec<String>,
    /// Class numbers of `hvo/*.png`.
    pub classes: [&'a str; 3],
    /// Units of `depth/*.npy`.
    pub depth: &'a str,
}

/// Writes `count` frames of `split` into `dir` (made if missing): `rgb/`, `depth/`, `hvo/`,
/// `camera/`, then `dataset.json` last (an old one is removed first), so a folder with one is complete. Frames are rendered on
/// every core; `progress` is called once per frame written. Every file is written atomically.
pub fn write_dataset(
    dir: &Path,
    seed: u64,
    split: Split,
    count: usize,
    (height, width): (usize, usize),
    progress: &(dyn Fn() + Sync),
) -> Result<()> {
    if !(1..=MAX_FRAMES).contains(&count) {
        return Err(Error::InvalidArgument(format!("count must be in 1..={MAX_FRAMES}, found {count}")));
    }
    for (dim, v) in [("height", height), ("width", width)] {
        if !(16..=4096).contains(&v) || v % 8 != 0 {
            return Err(Error::InvalidArgument(format!("{dim} must be a multiple of 8 in 16..=4096 (the nets' sizes), found {v}")));
        }
    }
    if dir.exists() && !dir.is_dir() {
        return Err(Error::InvalidArgument(format!("{} exists and is not a folder", dir.display())));
    }
    for sub in ["rgb", "depth", "hvo", "camera"] {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| Error::io(dir.join(sub), e))?;
    }
    // A folder being (re)written has no description until it is whole again.
    let described = dir.join("dataset.json");
    match std::fs::remove_file(&described) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(described, e)),
        _ => {}
    }
    let names: Vec<String> = (0..count).map(|i| format!("{}_{i:06}", split.name())).collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(count);
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| -> Result<()> {
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if i >= count {
                            return Ok(());
                        }
                        let frame = render(frame_seed(seed, split, i as u64), height, width);
                        write_frame(dir, &names[i], &frame)?;
                        progress();
                    }
                })
            })
            .collect();
        workers.into_iter().try_for_each(|w| w.join().unwrap_or_else(|_| Err(Error::InvalidArgument("a render thread panicked".into()))))
    })?;
    let info = DatasetInfo {
        generator: GENERATOR,
        seed,
        split,
        count,
        height,
        width,
        frames: names,
        classes: ["H", "V", "O"],
        depth: "metres along the optical axis, float32 [H, W]",
    };
    let json = serde_json::to_vec_pretty(&info).map_err(|e| Error::InvalidArgument(e.to_string()))?;
    crate::files::write_atomic(&dir.join("dataset.json"), &json)
}

/// One frame's four files.
pub fn write_frame(dir: &Path, name: &str, f: &SynthFrame) -> Result<()> {
    use image::ImageEncoder;
    use npyz::WriterBuilder;
    let png = |path: &Path, data: &[u8], colour: image::ExtendedColorType| -> Result<()> {
        let mut bytes = Vec::new();
        image::codecs::png::PngEncoder::new(&mut bytes)
            .write_image(data, f.width as u32, f.height as u32, colour)
            .map_err(|e| Error::Image { path: path.into(), message: e.to_string() })?;
        crate::files::write_atomic(path, &bytes)
    };
    png(&dir.join("rgb").join(format!("{name}.png")), &f.rgb, image::ExtendedColorType::Rgb8)?;
    png(&dir.join("hvo").join(format!("{name}.png")), &f.hvo, image::ExtendedColorType::L8)?;
    let mut npy = Vec::new();
    let npy_err = |e: std::io::Error| Error::InvalidArgument(format!("cannot encode .npy: {e}"));
    let mut w = npyz::WriteOptions::<f32>::new()
        .default_dtype()
        .shape(&[f.height as u64, f.width as u64])
        .writer(&mut npy)
        .begin_nd()
        .map_err(npy_err)?;
    w.extend(f.depth.iter().copied()).map_err(npy_err)?;
    w.finish().map_err(npy_err)?;
    crate::files::write_atomic(&dir.join("depth").join(format!("{name}.npy")), &npy)?;
    let json = serde_json::to_vec_pretty(&f.camera).map_err(|e| Error::InvalidArgument(e.to_string()))?;
    crate::files::write_atomic(&dir.join("camera").join(format!("{name}.json")), &json)
}
