//! `safeuav land`: frames as a sequence in, landing sites per frame out (printed, JSON lines,
//! overlay pictures and a summary picture).
//!
//! Before the first output: the models load and build, every output path is checked against every
//! input (frames, models, camera files) and the others, and every frame decodes and has its camera.
//! Then frames run in order; the JSON lines are written as they come (one per frame, flushed), so a
//! run stopped midway keeps the frames it finished.

use super::infer::write_png;
use super::{note, out};
use safeuav::files::{Io, LineFile};
use safeuav::landing::{self, Camera, FrameStatus, LandingParams, Motion, TrackerParams};
use safeuav::{images, Error, Model, Result};
use std::path::{Path, PathBuf};

/// `--video SRC`: the same pipeline on a video source's frames (land/video.rs).
mod video;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The HVO model file.
    #[arg(long)]
    model: PathBuf,
    /// A depth model run on each frame too: sites get slope, roughness and metres from its depth.
    #[arg(long)]
    depth_model: Option<PathBuf>,
    #[command(flatten)]
    device: super::DeviceArgs,
    #[command(flatten)]
    mavlink: super::mavlink::MavlinkArgs,
    /// Size HxW the nets run at; frames of another size are resized (and the intrinsics with them),
    /// and the command says so. A frame smaller than half this size either way is refused: a map
    /// upscaled further shows what the frame does not have.
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// Camera JSON (fx, fy, cx, cy in the frame's pixels; altitude, tilt_deg, heading_deg,
    /// position optional), or a folder holding <frame stem>.json per frame (synth's camera/).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Clearance radius the vehicle needs, metres.
    #[arg(long, default_value_t = 1.5)]
    radius_m: f32,
    /// Clearance radius in pixels when nothing metric is known (no camera pose and no depth).
    #[arg(long, default_value_t = 8.0)]
    radius_px: f32,
    /// Most sites per frame.
    #[arg(long, default_value_t = 5)]
    top: usize,
    /// Without --depth-model, the clearance margin over flat ground below the pose: a site must
    /// clear radius x (1 + margin) (hills and roofs nearer than flat ground shrink real metres).
    #[arg(long, default_value_t = 0.1)]
    flat_ground_margin: f32,
    /// Least clearance in pixels of a site measured in metres, counted in the frame's own pixels
    /// (and never fewer map pixels): a disc of fewer pixels is no evidence of clearance, however
    /// many metres its pixels span (far from the camera).
    #[arg(long, default_value_t = 3.0)]
    min_radius_px: f32,
    /// Least P(H) of a safe pixel.
    #[arg(long, default_value_t = 0.5)]
    min_p_h: f32,
    /// With a depth model: the steepest local slope of a safe pixel, degrees (the site's plane over
    /// its disc must be within 10°; predicted depth is too noisy for that test per pixel).
    #[arg(long, default_value_t = 30.0)]
    max_pixel_slope: f32,
    /// Frames a site must be seen in, consecutively, to be confirmed.
    #[arg(long, default_value_t = 3)]
    confirm: u32,
    /// Ego-motion between frames: none (hover / slow descent; a changed view resets), or poses
    /// (from each frame's camera position, altitude, tilt and heading).
    #[arg(long, default_value = "none", value_parser = ["none", "poses"])]
    motion: String,
    /// JSON lines, one object per frame (frame, status, sites, reason, extraction milliseconds),
    /// written as each frame is done.
    #[arg(long)]
    json: Option<PathBuf>,
    /// A hazard model run beside the HVO model: pixels it gives P(no-land) above --max-no-land
    /// (water, roads, rail, vehicles, people) are unsafe as V pixels are.
    #[arg(long)]
    hazard_model: Option<PathBuf>,
    /// Largest P(no-land) of a safe pixel (hazard model and mask).
    #[arg(long, default_value_t = 0.5)]
    max_no_land: f32,
    /// Least confidence of a site (the estimated probability that it is truly safe, from this
    /// frame's own map): a candidate below it is not offered (reason low-confidence); 0 offers
    /// every candidate.
    #[arg(long, default_value_t = safeuav::landing::MIN_CONFIDENCE)]
    min_confidence: f32,
    /// Least radius, in pixels, of the vehicle's own disc (--radius-m) where a site is centred,
    /// when metres are known: no site is centred on ground whose pixels span more than radius /
    /// this (far or oblique: too coarse for the maps to show the vehicle fits; reason coarse when
    /// only such areas were wide enough); 0 trusts any pixel.
    #[arg(long, default_value_t = safeuav::landing::MIN_DISC_PX)]
    min_disc_px: f32,
    /// Areas where no site may be, whatever the nets say: an 8-bit single-channel PNG, 0 allowed,
    /// anything else forbidden, in the frames' pixels (their own size, or --size), fixed in the
    /// image (it does not follow the ground as the camera moves).
    #[arg(long)]
    no_land_mask: Option<PathBuf>,
    /// Folder for <stem>.land.png (sites drawn on the frame) and summary.png.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    video: super::video::VideoArgs,
    /// PNG or JPEG frames, run in the order of their file names (or --video SRC).
    #[arg(required_unless_present = "video", conflicts_with = "video")]
    images: Vec<PathBuf>,
}

/// The most a frame may be upscaled, per axis, to the nets' size.
pub const MAX_UPSCALE: f64 = 2.0;

pub fn run(mut a: Args) -> Result<()> {
    a.images.sort_by(|x, y| x.file_name().cmp(&y.file_name()).then(x.cmp(y)));
    let (h, w) = a.size;
    a.device.check()?;
    let model = Model::load(&a.model)?;
    let depth_model = a.depth_model.as_ref().map(Model::load).transpose()?;
    let hazard_model = a.hazard_model.as_ref().map(Model::load).transpose()?;
    let params = LandingParams {
        radius_m: a.radius_m,
        radius_px: a.radius_px,
        top: a.top,
        min_p_h: a.min_p_h,
        flat_ground_margin: a.flat_ground_margin,
        min_radius_px: a.min_radius_px,
        max_pixel_slope_deg: a.max_pixel_slope,
        max_no_land: a.max_no_land,
        min_confidence: a.min_confidence,
        min_disc_px: a.min_disc_px,
        ..Default::default()
    };
    let config = landing::PipelineConfig {
        engine: a.device.config(a.size, 1)?,
        landing: params,
        tracker: TrackerParams { confirm_frames: a.confirm, ..Default::default() },
    };
    let cameras = Cameras::new(&a.camera)?;
    let stems = check_outputs(&a, &cameras)?;
    let models = landing::Models { hvo: &model, depth: depth_model.as_ref(), hazard: hazard_model.as_ref() };
    let mut pipeline = landing::Pipeline::new(models, &config)?;
    pipeline.warnings().iter().for_each(|w| note!("warning: {w}"));
    if let Some(mask) = &a.no_land_mask {
        pipeline.set_no_land_mask(Some(read_mask(mask, a.size, &a.images)?))?;
    }
    if !pipeline.guarded() {
        note!(
            "warning: {} has no out-of-domain guard (safeuav calibrate fits one): frames outside its world are not refused",
            a.model.display()
        );
    }
    if a.video.video.is_some() {
        return video::run(&a, pipeline, params, &cameras);
    }
    // Every frame and its camera before the first output: a bad third frame fails the run here,
    // not after two frames' pictures exist.
    let frames = check_frames(&a, &stems, &cameras)?;
    let mut mav = super::mavlink::Session::open(&a.mavlink, a.camera.is_some())?;
    note!("landing on {} frame(s) at {h}x{w} on {}", a.images.len(), pipeline.device());
    let motion = if a.motion == "poses" { Motion::Poses } else { Motion::Unknown };
    let mut times = Vec::with_capacity(a.images.len());
    let mut path = Vec::with_capacity(a.images.len());
    let mut last: Option<(Vec<u8>, landing::Sites)> = None;
    let mut refused = 0;
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let mut json = a.json.as_deref().map(LineFile::create).transpose()?;
    for ((image, stem), kept) in a.images.iter().zip(&stems).zip(frames) {
        let (frame, mut camera) = match kept {
            Some(k) => k,
            None => load_frame(image, stem, &cameras, a.size)?,
        };
        let (fh, fw) = frame.resized_from.unwrap_or((h, w));
        let upscale = (h as f32 / fh as f32).max(w as f32 / fw as f32).max(1.0);
        pipeline.set_landing_params(in_own_pixels(&params, upscale))?;
        let mav_frame = mav.as_mut().map(|m| m.begin(&mut camera));
        let step = pipeline.run(&frame.rgb, &camera, motion)?;
        let sites = step.sites;
        let mav_line = mav.as_mut().zip(mav_frame).map(|(m, f)| m.end(f, sites));
        times.push(step.extract_ms);
        refused += usize::from(sites.status == FrameStatus::OutOfDomain);
        if let Some(json) = &mut json {
            let mut line = sites.to_json();
            line["frame"] = serde_json::json!(image.display().to_string());
            line["domain"] = step.domain.map_or(serde_json::Value::Null, |d| serde_json::json!(d));
            line["refused_by"] = serde_json::json!(step.refused_by);
            line["infer_ms"] = serde_json::json!((step.infer_ms * 1000.0).round() / 1000.0);
            line["extract_ms"] = serde_json::json!((step.extract_ms * 1000.0).round() / 1000.0);
            if let Some(m) = mav_line {
                line["mavlink"] = m;
            }
            json.line(&line.to_string())?;
        }
        out!("{stem}: {}", describe(sites, step.refused_by, step.domain))?;
        if let Some(s) = sites.sites.first() {
            path.push((s.x, s.y, sites.status));
        }
        if let Some(dir) = &a.out {
            write_png(&dir.join(format!("{stem}.land.png")), &landing::overlay(&frame.rgb, h, w, sites), h, w)?;
        }
        last = Some((frame.rgb, sites.clone()));
    }
    if let (Some(dir), Some((rgb, sites))) = (&a.out, &last) {
        write_png(&dir.join("summary.png"), &landing::summary(rgb, h, w, &path, sites), h, w)?;
    }
    if let Some(json) = json {
        json.finish()?;
    }
    if let Some(m) = mav {
        m.finish();
    }
    times.sort_by(f64::total_cmp);
    let (frames, resets) = pipeline.tracker().counts();
    let ood = if pipeline.guarded() { format!(", {refused} out of the model's domain") } else { String::new() };
    note!(
        "{frames} frame(s){ood}, {resets} view reset(s); site extraction and tracking {:.2} ms/frame median (max {:.2} ms)",
        times[times.len() / 2],
        times[times.len() - 1]
    );
    Ok(())
}

/// A user's no-land mask: an 8-bit single-channel PNG, 0 = allowed and anything else forbidden,
/// in the frames' pixels (of the frames' own size, which every frame must then have, or of the
/// nets' --size), fixed in the image; nearest-resized to the nets' size.
/// The pixel limits counted in the frame's own pixels: an upscaled frame's map pixels are smaller
/// than what the frame can show, so the least clearance and the vehicle's least disc in map pixels
/// grow with the upscale (`upscale` >= 1; each capped at the most its check allows).
pub(crate) fn in_own_pixels(params: &LandingParams, upscale: f32) -> LandingParams {
    LandingParams {
        min_radius_px: (params.min_radius_px * upscale).min(64.0),
        min_disc_px: (params.min_disc_px * upscale).min(16.0),
        ..*params
    }
}

fn read_mask(path: &Path, (h, w): (usize, usize), images: &[PathBuf]) -> Result<Vec<f32>> {
    let bytes = safeuav::files::read_limited(path, safeuav::images::MAX_IMAGE_FILE)?;
    let bad = |m: String| Error::Image { path: path.into(), message: m };
    if !bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return Err(bad(
            "--no-land-mask: expected an 8-bit single-channel PNG (0 allowed, other values forbidden), found another format".into()
        ));
    }
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| bad(e.to_string()))?;
    if img.color() != image::ColorType::L8 {
        return Err(bad(format!("--no-land-mask: expected an 8-bit single-channel (L8) PNG, found {:?}", img.color())));
    }
    let (mh, mw) = (img.height() as usize, img.width() as usize);
    if (mh, mw) != (h, w) {
        for image in images {
            let f = safeuav::images::load(image, h, w)?;
            let (fh, fw) = f.resized_from.unwrap_or((h, w));
            if (fh, fw) != (mh, mw) {
                return Err(bad(format!(
                    "--no-land-mask: {mh}x{mw}, but frame {} is {fh}x{fw}: a mask is of the frames' size or of --size ({h}x{w})",
                    image.display()
                )));
            }
        }
    }
    let gray = img.into_luma8();
    Ok((0..h * w)
        .map(|i| {
            let (y, x) = (i / w * mh / h, i % w * mw / w);
            if gray.get_pixel(x as u32, y as u32)[0] != 0 {
                1.0
            } else {
                0.0
            }
        })
        .collect())
}

/// Decoded frames kept between the check and the run, up to this many bytes; beyond, they are
/// decoded again when their turn comes (memory stays bounded for any number of frames).
const KEEP_DECODED: usize = 256 << 20;

/// A frame at the nets' size and its camera (intrinsics scaled to it); refuses a frame that would
/// be upscaled more than [`MAX_UPSCALE`].
fn load_frame(image: &Path, stem: &str, cameras: &Cameras, (h, w): (usize, usize)) -> Result<(images::Frame, Camera)> {
    let frame = images::load(image, h, w)?;
    let (fh, fw) = frame.resized_from.unwrap_or((h, w));
    if (h as f64 / fh as f64).max(w as f64 / fw as f64) > MAX_UPSCALE {
        return Err(Error::InvalidArgument(format!(
            "{}: {fh}x{fw} is more than {MAX_UPSCALE}x smaller than the nets' {h}x{w}: a map upscaled that far shows what the frame does not have; \
             give a smaller --size (e.g. --size {}x{})",
            image.display(),
            (fh / 8 * 8).max(8),
            (fw / 8 * 8).max(8)
        )));
    }
    let camera = cameras.get(stem, (fh, fw), (h, w))?;
    Ok((frame, camera))
}

/// Every frame decoded whole and its camera read, before anything is written; says which are
/// resized; keeps them while they fit [`KEEP_DECODED`].
fn check_frames(a: &Args, stems: &[String], cameras: &Cameras) -> Result<Vec<Option<(images::Frame, Camera)>>> {
    let mut kept = 0;
    a.images
        .iter()
        .zip(stems)
        .map(|(image, stem)| {
            let (frame, camera) = load_frame(image, stem, cameras, a.size)?;
            if let Some((fh, fw)) = frame.resized_from {
                let (h, w) = a.size;
                let how = if fh > h || fw > w { "downscaled" } else { "upscaled" };
                note!("{}: {fh}x{fw} {how} to {h}x{w} (bilinear; intrinsics scaled with it)", image.display());
            }
            kept += frame.rgb.len();
            Ok((kept <= KEEP_DECODED).then_some((frame, camera)))
        })
        .collect()
}

/// One frame's line: its status and best site, or why it has none (and which model's guard
/// refused it, when one did, and why when the frame itself says: no colour, nothing to see).
fn describe(s: &landing::Sites, refused_by: Option<landing::Role>, domain: Option<safeuav::guard::Domain>) -> String {
    if s.sites.is_empty() {
        let why = domain.and_then(|d| d.unjudgeable()).map_or(String::new(), |w| format!(": {w}"));
        let by = refused_by.map_or(String::new(), |r| format!(" (the {} model's guard{why})", r.name()));
        return format!("{}: {}{by}", s.status.name(), s.diagnosis.describe());
    }
    let first = s.sites[0];
    let radius = first.radius_m.map_or(format!("{:.0} px", first.radius_px), |m| format!("{m:.1} m"));
    let bearing = match (first.angle_x, first.angle_y) {
        (Some(ax), Some(ay)) => format!(", bearing ({:.1}, {:.1}) deg", ax.to_degrees(), ay.to_degrees()),
        _ => String::new(),
    };
    let dist = first.distance_m.map_or(String::new(), |d| format!(", {d:.1} m away"));
    format!(
        "{} ({} site(s)): best at ({:.0}, {:.0}), clearance {radius}, confidence {:.2}{bearing}{dist}",
        s.status.name(),
        s.sites.len(),
        first.x,
        first.y,
        first.confidence
    )
}

/// The camera of a frame, its intrinsics scaled to the net's size.
/// Where each frame's camera comes from: nowhere, one file read once, or a folder of per-frame files.
enum Cameras {
    None,
    One(Camera),
    PerFrame(PathBuf),
}

impl Cameras {
    fn new(arg: &Option<PathBuf>) -> Result<Cameras> {
        Ok(match arg {
            None => Cameras::None,
            Some(p) if p.is_dir() => Cameras::PerFrame(p.clone()),
            Some(p) => Cameras::One(Camera::read(p)?),
        })
    }

    /// The file frame `stem`'s camera is read from.
    fn file(&self, stem: &str) -> Option<PathBuf> {
        match self {
            Cameras::PerFrame(dir) => Some(dir.join(format!("{stem}.json"))),
            _ => None,
        }
    }

    /// The camera of frame `stem`, its intrinsics scaled from the frame's `(fh, fw)` to the nets' `(h, w)`.
    fn get(&self, stem: &str, (fh, fw): (usize, usize), (h, w): (usize, usize)) -> Result<Camera> {
        let mut cam = match self {
            Cameras::None => return Ok(Camera::default()),
            Cameras::One(c) => *c,
            Cameras::PerFrame(dir) => Camera::read(&dir.join(format!("{stem}.json")))?,
        };
        if let Some(k) = &mut cam.intrinsics {
            let (sx, sy) = (w as f32 / fw as f32, h as f32 / fh as f32);
            (k.fx, k.cx, k.fy, k.cy) = (k.fx * sx, k.cx * sx, k.fy * sy, k.cy * sy);
        }
        Ok(cam)
    }
}

/// Stems of the frames; refuses outputs that would overwrite an input (a frame, a model, a camera
/// file) or each other, or that cannot be written.
fn check_outputs(a: &Args, cameras: &Cameras) -> Result<Vec<String>> {
    let stems: Vec<String> = a
        .images
        .iter()
        .map(|p| {
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .ok_or_else(|| Error::Image { path: p.clone(), message: "no file name".into() })
        })
        .collect::<Result<_>>()?;
    let mut io = Io::default();
    io.read_all(&a.images).read(&a.model).read_all(&a.depth_model).read_all(&a.hazard_model).read_all(&a.no_land_mask).read_all(&a.camera);
    io.read_all(stems.iter().filter_map(|s| cameras.file(s)));
    if let Some(json) = &a.json {
        io.write(json, "the --json file");
    }
    if let Some(dir) = &a.out {
        io.folder(dir);
        for (stem, image) in stems.iter().zip(&a.images) {
            io.write(dir.join(format!("{stem}.land.png")), format!("the overlay of {}", image.display()));
        }
        io.write(dir.join("summary.png"), "the summary picture");
    }
    io.check()?;
    Ok(stems)
}
