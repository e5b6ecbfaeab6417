//! Dataset folders: `rgb/`, `depth/`, `hvo/`, `camera/` (and `semantic/` for world v2) per frame,
//! `dataset.json` last. A set can be written by several processes, each given a range of its
//! frames: each writes its own frames, and whichever finds every frame of the set on disk when it
//! is done writes `dataset.json` (a folder with one is complete).

use super::{frame_seed, render, Split, SynthFrame, GENERATOR};
use crate::error::{Error, Result};
use serde::Serialize;
use std::ops::Range;
use std::path::Path;

/// The most frames one dataset may hold (its `dataset.json` lists them all).
pub const MAX_FRAMES: usize = 1_000_000;

/// Which world renders the frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Generator {
    /// World v1 (`safeuav-synth 1`), bit-exact as it was.
    V1,
    /// World v2 (`safeuav-synth 2`).
    V2,
}

impl Generator {
    /// The `generator` string of `dataset.json`.
    pub fn name(self) -> &'static str {
        match self {
            Generator::V1 => GENERATOR,
            Generator::V2 => super::v2::GENERATOR,
        }
    }

    /// Renders frame `scene_seed`.
    pub fn render(self, scene_seed: u64, (h, w): (usize, usize)) -> SynthFrame {
        match self {
            Generator::V1 => render(scene_seed, h, w),
            Generator::V2 => super::v2::render(scene_seed, h, w),
        }
    }
}

impl std::str::FromStr for Generator {
    type Err = Error;
    fn from_str(s: &str) -> Result<Generator> {
        match s {
            "v1" => Ok(Generator::V1),
            "v2" => Ok(Generator::V2),
            _ => Err(Error::InvalidArgument(format!("generator must be v1 or v2, found '{s}'"))),
        }
    }
}

/// What `dataset.json` says of a folder (world v1: exactly as before world v2).
#[derive(Serialize)]
pub struct DatasetInfo<'a> {
    /// The generator string.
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

/// `dataset.json` of a world v2 folder.
#[derive(Serialize)]
struct DatasetInfoV2<'a> {
    generator: &'a str,
    seed: u64,
    split: Split,
    count: usize,
    height: usize,
    width: usize,
    frames: Vec<String>,
    classes: [&'a str; 3],
    depth: String,
    depth_cap: f32,
    sky: String,
    semantic: &'a str,
    semantic_classes: [&'a str; 11],
    views: &'a str,
}

/// One set of frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct SetSpec {
    /// The world.
    pub generator: Generator,
    /// The dataset seed.
    pub seed: u64,
    /// The split.
    pub split: Split,
    /// Frames in the whole set.
    pub count: usize,
    /// Frame height.
    pub height: usize,
    /// Frame width.
    pub width: usize,
}

/// Where a folder stands after [`write_set`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SetStatus {
    /// Frames of the set on disk.
    pub present: usize,
    /// Whether `dataset.json` was written (every frame present).
    pub complete: bool,
}

/// Writes `count` world v1 frames of `split` into `dir` (made if missing): `rgb/`, `depth/`, `hvo/`,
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
    let spec = SetSpec { generator: Generator::V1, seed, split, count, height, width };
    write_set(dir, &spec, None, progress).map(|_| ())
}

fn frame_names(spec: &SetSpec) -> Vec<String> {
    (0..spec.count).map(|i| format!("{}_{i:06}", spec.split.name())).collect()
}

const MANIFEST: &str = "synth-set.json";

/// How world v2 draws its views (`dataset.json`'s `views`; [`super::v2::View::draw`]).
const VIEWS: &str = "altitude above ground: 65 % log-uniform 20-120 m, 20 % log-uniform 15-300 m, 15 % log-uniform 100-300 m \
(raised to fly 12 m above objects within 30 m); tilt from nadir: 12 % 0-10, 58 % 15-60, 20 % 55-80, 10 % 0-80 degrees; \
heading uniform; hfov uniform 50-90 degrees; roll triangular +-10 degrees about the optical axis \
(right' = cos r right + sin r down, down' = -sin r right + cos r down)";

/// Writes frames `range` (all when None) of the set `spec` into `dir`, then `dataset.json` if
/// every frame of the set is there. The folder keeps the set's description in `synth-set.json`;
/// a folder that holds anything else (another set, other files) is refused. Ranges of one set may
/// be written at once by several processes, started together or not.
pub fn write_set(dir: &Path, spec: &SetSpec, range: Option<Range<usize>>, progress: &(dyn Fn() + Sync)) -> Result<SetStatus> {
    let count = spec.count;
    if !(1..=MAX_FRAMES).contains(&count) {
        return Err(Error::InvalidArgument(format!("count must be in 1..={MAX_FRAMES}, found {count}")));
    }
    for (dim, v) in [("height", spec.height), ("width", spec.width)] {
        if !(16..=4096).contains(&v) || v % 8 != 0 {
            return Err(Error::InvalidArgument(format!("{dim} must be a multiple of 8 in 16..=4096 (the nets' sizes), found {v}")));
        }
    }
    let range = range.unwrap_or(0..count);
    if range.start >= range.end || range.end > count {
        return Err(Error::InvalidArgument(format!("range {}..{} must be a non-empty part of 0..{count}", range.start, range.end)));
    }
    if dir.exists() && !dir.is_dir() {
        return Err(Error::InvalidArgument(format!("{} exists and is not a folder", dir.display())));
    }
    let manifest = serde_json::to_vec_pretty(spec).map_err(|e| Error::InvalidArgument(e.to_string()))?;
    let manifest_path = dir.join(MANIFEST);
    // A folder that already holds anything but this set's own frames is refused: frames of
    // another set left beside this one's would be read as part of it by anything that lists
    // the folder (a larger old set's extra frames, another generator's files). A manifest being
    // written by a process started beside this one (a temporary file of ours) is not "anything":
    // two ranges started together on a new folder both go on.
    let holds_other = |entries: std::fs::ReadDir| entries.flatten().any(|e| !crate::files::is_temp_name(&e.file_name()));
    if dir.is_dir() && holds_other(std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?) {
        let same = std::fs::read(&manifest_path).is_ok_and(|old| old == manifest);
        if !same {
            return Err(Error::InvalidArgument(format!(
                "{} is not empty and does not hold this set ({} missing or of another set): write a set into a new or empty folder, or rerun its own command",
                dir.display(),
                manifest_path.display()
            )));
        }
    }
    // The manifest before anything else: a process started beside this one that finds the
    // folder not empty then finds the manifest too (it once found the subfolders first, and
    // refused the folder as another set's).
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    crate::files::write_atomic(&manifest_path, &manifest)?;
    let v2 = spec.generator == Generator::V2;
    let subs: &[&str] = if v2 { &["rgb", "depth", "hvo", "semantic", "camera"] } else { &["rgb", "depth", "hvo", "camera"] };
    for sub in subs {
        std::fs::create_dir_all(dir.join(sub)).map_err(|e| Error::io(dir.join(sub), e))?;
    }
    // A folder being (re)written has no description until it is whole again.
    let described = dir.join("dataset.json");
    match std::fs::remove_file(&described) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(described, e)),
        _ => {}
    }
    let names = frame_names(spec);
    let next = std::sync::atomic::AtomicUsize::new(range.start);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(range.len());
    std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| -> Result<()> {
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        if i >= range.end {
                            return Ok(());
                        }
                        let frame = spec.generator.render(frame_seed(spec.seed, spec.split, i as u64), (spec.height, spec.width));
                        write_frame(dir, &names[i], &frame)?;
                        progress();
                    }
                })
            })
            .collect();
        workers.into_iter().try_for_each(|w| w.join().unwrap_or_else(|_| Err(Error::InvalidArgument("a render thread panicked".into()))))
    })?;
    // Every frame's camera file is written last: its presence means the frame is whole.
    let present = names.iter().filter(|n| dir.join("camera").join(format!("{n}.json")).is_file()).count();
    if present < count || std::fs::read(&manifest_path).ok().as_deref() != Some(&manifest[..]) {
        return Ok(SetStatus { present, complete: false });
    }
    let json = if v2 {
        let cap = super::v2::DEPTH_CAP;
        serde_json::to_vec_pretty(&DatasetInfoV2 {
            generator: spec.generator.name(),
            seed: spec.seed,
            split: spec.split,
            count,
            height: spec.height,
            width: spec.width,
            frames: names,
            classes: ["H", "V", "O"],
            depth: format!("metres along the optical axis, float32 [H, W], capped at {cap}"),
            depth_cap: cap,
            sky: format!("O (not a landable surface), semantic code {}, depth = depth_cap", super::semantic::SKY),
            semantic: "semantic/NAME.png, 8-bit gray: the class code per pixel, exact (no majority filter)",
            semantic_classes: super::semantic::NAMES,
            views: VIEWS,
        })
    } else {
        serde_json::to_vec_pretty(&DatasetInfo {
            generator: GENERATOR,
            seed: spec.seed,
            split: spec.split,
            count,
            height: spec.height,
            width: spec.width,
            frames: names,
            classes: ["H", "V", "O"],
            depth: "metres along the optical axis, float32 [H, W]",
        })
    }
    .map_err(|e| Error::InvalidArgument(e.to_string()))?;
    crate::files::write_atomic(&described, &json)?;
    Ok(SetStatus { present, complete: true })
}

/// One frame's files (`semantic/` too when the frame has a semantic map), the camera last.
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
    if !f.semantic.is_empty() {
        png(&dir.join("semantic").join(format!("{name}.png")), &f.semantic, image::ExtendedColorType::L8)?;
    }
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
