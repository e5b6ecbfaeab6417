//! `safeuav infer`: frames in, depth or HVO pictures (and optionally raw outputs) out.
//!
//! Nothing is written until everything that can be checked has been: the model(s) load and build,
//! every frame decodes whole, and every output path is known, distinct from every other output and
//! from every input (by path and by file identity). Only then is the output folder made.

use super::note;
use image::ImageEncoder;
use npyz::WriterBuilder;
use safeuav::files::write_atomic;
use safeuav::images::{self, Frame};
use safeuav::model::{ModelMeta, Task};
use safeuav::{frame, Chain, Error, Model, Output, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `--video SRC`: the same run on a video source's frames (infer/video.rs).
mod video;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The model file (safetensors, see weights/README.md).
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    device: super::DeviceArgs,
    /// Size HxW the net runs at; frames of another size are resized (bilinear).
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// Folder for the pictures.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Also write the output as .npy, float32 [H, W, Cout]: <stem>.npy, an HVO model's logits, or
    /// <stem>.depth_m.npy, a depth model's depth in metres (NaN where the net gave no positive
    /// depth); with --stage2 the first model's as <stem>.stage1.*.
    #[arg(long)]
    raw: bool,
    /// Also write <stem>.probs.npy for a class model: its probabilities, float32 [H, W, 3], each
    /// pixel's row summing to 1 (softmax at the model's calibrated temperature).
    #[arg(long)]
    probs: bool,
    /// JSON lines, one object per frame: frame, whether it is in the model's domain (its score and
    /// the threshold, the outlier head's logit and threshold; null without a calibrated guard),
    /// output files.
    #[arg(long)]
    json: Option<PathBuf>,
    /// A second model fed with the frame and the first model's output (e.g. HVO from RGB + depth),
    /// run with it on the GPU without the intermediate leaving the device.
    #[arg(long)]
    stage2: Option<PathBuf>,
    #[command(flatten)]
    video: super::video::VideoArgs,
    /// PNG or JPEG frames (or --video SRC).
    #[arg(required_unless_present = "video", conflicts_with = "video")]
    images: Vec<PathBuf>,
}

/// Decoded frames kept for the run after the check, up to this many bytes; beyond, they are
/// decoded again when their turn comes (memory stays bounded for any number of frames).
const KEEP_DECODED: usize = 256 << 20;

pub fn run(a: Args) -> Result<()> {
    a.device.check()?;
    let model = Model::load(&a.model)?;
    let (height, width) = a.size;
    let config = a.device.config(a.size, 1)?;
    let second = a.stage2.as_ref().map(Model::load).transpose()?;
    if second.is_none() && !frame::takes_rgb8(&model.meta) {
        return Err(Error::InvalidArgument(format!(
            "{} takes inputs '{}': infer feeds RGB frames alone, so it runs 'rgb' and 'gray' models (use --stage2 for a model that also takes depth)",
            a.model.display(),
            model.meta.inputs_string()
        )));
    }
    let mut chain = Chain::new(&model, second.as_ref(), &config)?;
    chain.warnings().iter().for_each(|w| note!("warning: {w}"));
    let device = chain.device().to_string();
    if a.video.video.is_some() {
        return video::run(&a, chain, &model.meta, &device);
    }
    let stems = stems(&a.images)?;
    let plans = plan_outputs(&a, &model.meta, &chain, &stems)?;
    let frames = decode_all(&a.images, (height, width))?;

    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let second_desc = match &a.stage2 {
        Some(path) => format!(" -> {} ({} {})", path.display(), chain.last().arch, chain.last().task.name()),
        None => String::new(),
    };
    note!("{} ({} {}){second_desc} at {height}x{width} on {device}", a.model.display(), model.meta.arch, model.meta.task.name());

    let bar = indicatif::ProgressBar::new(a.images.len() as u64);
    if a.images.len() < 2 {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let mut output = vec![0.0f32; height * width * chain.last().out_channels];
    let mut times = Vec::new();
    let mut json = a.json.as_deref().map(safeuav::files::LineFile::create).transpose()?;
    let (mut judged, mut outside) = (0usize, Vec::new());
    for ((path, outputs), kept) in a.images.iter().zip(&plans).zip(frames) {
        let frame = match kept {
            Some(f) => f,
            None => images::load(path, height, width)?,
        };
        let rgb = &frame.rgb;
        let start = Instant::now();
        chain.run_rgb8(rgb, width * 3, Output::F32(&mut output))?;
        times.push(start.elapsed().as_secs_f64());
        // The out-of-domain verdict of the (first) model, when it carries a calibrated guard.
        let domain = chain.domain().map(|d| d[0]);
        if let Some(d) = domain {
            judged += 1;
            if !d.in_domain {
                outside.push(path.display().to_string());
            }
        }
        if let Some(json) = &mut json {
            let files: Vec<String> = outputs.iter().flat_map(Outputs::paths).map(|p| p.display().to_string()).collect();
            let line = serde_json::json!({
                "frame": path.display().to_string(),
                "in_domain": domain.map(|d| d.in_domain),
                "domain_score": domain.map(|d| d.score),
                "domain_threshold": domain.map(|d| d.threshold),
                "domain_outlier": domain.and_then(|d| d.outlier),
                "domain_outlier_threshold": domain.and_then(|d| d.outlier_threshold),
                "featureless": domain.map(|d| d.featureless),
                "colourless": domain.map(|d| d.colourless),
                "ms": (times[times.len() - 1] * 1e6).round() / 1e3,
                "outputs": files,
            });
            json.line(&line.to_string())?;
        }
        let bad = match chain.first_output() {
            None => write_outputs(&outputs[0], &model.meta, rgb, &output, (height, width))?,
            Some(first_out) => {
                write_outputs(&outputs[0], &model.meta, rgb, first_out, (height, width))?
                    + write_outputs(&outputs[1], chain.last(), rgb, &output, (height, width))?
            }
        };
        if bad > 0 {
            note!(
                "{}: {bad} depth pixel(s) negative, zero or not finite (the frame may be outside the model's domain): drawn cyan, NaN in the raw file",
                path.display()
            );
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(json) = json {
        json.finish()?;
    }
    if chain.has_guard() {
        note!(
            "out of the model's domain: {} of {judged} frame(s){}",
            outside.len(),
            if outside.is_empty() { String::new() } else { format!(": {}", outside.join(", ")) }
        );
    } else {
        note!("the model has no out-of-domain guard (safeuav calibrate fits one): frames are not checked against its domain");
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
    note!("{} frame(s), {:.1} ms/frame (min {:.1} ms) on {device}; outputs in {}", times.len(), mean * 1e3, min * 1e3, a.out.display());
    Ok(())
}

/// The stem of each input's outputs.
fn stems(images: &[PathBuf]) -> Result<Vec<String>> {
    images
        .iter()
        .map(|p| {
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .ok_or_else(|| Error::Image { path: p.clone(), message: "no file name".into() })
        })
        .collect()
}

/// The files one model's output for one frame becomes.
struct Outputs {
    /// `<stem>.depth.png`, or `<stem>.hvo.png` (`.hazard.png`) and `<stem>.overlay.png`.
    pictures: Vec<PathBuf>,
    /// `<stem>.npy` (`.depth_m.npy` for depth) with `--raw`.
    raw: Option<PathBuf>,
    /// `<stem>.probs.npy` with `--probs` (class models).
    probs: Option<PathBuf>,
}

impl Outputs {
    fn new(dir: &Path, stem: &str, task: Task, raw: bool, probs: bool) -> Self {
        let pictures = match task {
            Task::Depth => vec![dir.join(format!("{stem}.depth.png"))],
            Task::Hvo | Task::Hazard => vec![dir.join(format!("{stem}.{}.png", task.name())), dir.join(format!("{stem}.overlay.png"))],
        };
        // A depth model's raw output is written in metres, and named so.
        let raw_name = match task {
            Task::Depth => format!("{stem}.depth_m.npy"),
            Task::Hvo | Task::Hazard => format!("{stem}.npy"),
        };
        let probs = (probs && task.is_classes()).then(|| dir.join(format!("{stem}.probs.npy")));
        Outputs { pictures, raw: raw.then(|| dir.join(raw_name)), probs }
    }

    fn paths(&self) -> impl Iterator<Item = &PathBuf> {
        self.pictures.iter().chain(&self.raw).chain(&self.probs)
    }
}

/// The outputs of one frame: the model's, or with two, the first's as `<stem>.stage1.*` and the
/// second's.
fn outputs_of(a: &Args, first: &ModelMeta, chain: &Chain, stem: &str) -> Vec<Outputs> {
    if chain.is_two() {
        vec![
            Outputs::new(&a.out, &format!("{stem}.stage1"), first.task, a.raw, false),
            Outputs::new(&a.out, stem, chain.last().task, a.raw, a.probs),
        ]
    } else {
        vec![Outputs::new(&a.out, stem, first.task, a.raw, a.probs)]
    }
}

/// Every output path of every frame, checked before anything is written: no two outputs are one
/// file, and no output is an input (a frame or a model), however either is spelled.
fn plan_outputs(a: &Args, first: &ModelMeta, chain: &Chain, stems: &[String]) -> Result<Vec<Vec<Outputs>>> {
    let plans: Vec<Vec<Outputs>> = stems.iter().map(|stem| outputs_of(a, first, chain, stem)).collect();
    let mut io = safeuav::files::Io::default();
    io.read_all(&a.images).read(&a.model).read_all(&a.stage2).folder(&a.out);
    for (image, outputs) in a.images.iter().zip(&plans) {
        for path in outputs.iter().flat_map(Outputs::paths) {
            io.write(path, format!("an output of {}", image.display()));
        }
    }
    if let Some(json) = &a.json {
        io.write(json, "the --json file");
    }
    io.check()?;
    Ok(plans)
}

/// Decodes every frame whole before anything is written (a truncated file is an error here, not
/// after earlier frames' outputs exist), keeping them while they fit [`KEEP_DECODED`].
fn decode_all(images: &[PathBuf], (height, width): (usize, usize)) -> Result<Vec<Option<Frame>>> {
    let mut kept = 0;
    images
        .iter()
        .map(|path| {
            let frame = images::load(path, height, width)?;
            if let Some((h, w)) = frame.resized_from {
                note!("{}: {h}x{w} resized to {height}x{width} (bilinear)", path.display());
            }
            kept += frame.rgb.len();
            Ok((kept <= KEEP_DECODED).then_some(frame))
        })
        .collect()
}

/// Writes one model's outputs for one frame; returns how many depth pixels were not a depth
/// (negative, zero or not finite: the net is out of its domain there).
fn write_outputs(outputs: &Outputs, model: &ModelMeta, rgb: &[u8], output: &[f32], (h, w): (usize, usize)) -> Result<usize> {
    let mut not_depth = 0;
    let mut metres = Vec::new();
    let raw: &[f32] = match model.task {
        Task::Depth => {
            // Metres, from the model's declared scale; what is not a depth is NaN in the raw file.
            let scale = model.depth_scale.unwrap_or(1.0);
            metres = output.iter().map(|&v| if v.is_finite() && v > 0.0 { v * scale } else { f32::NAN }).collect();
            let (picture, bad) = frame::depth_picture_m(&metres, h, w);
            not_depth = bad;
            write_png(&outputs.pictures[0], &picture, h, w)?;
            &metres
        }
        Task::Hvo | Task::Hazard => {
            let colors = if model.task == Task::Hvo { frame::HVO_COLORS } else { frame::HAZARD_COLORS };
            let classes = frame::class_picture(output, &colors);
            write_png(&outputs.pictures[0], &classes, h, w)?;
            write_png(&outputs.pictures[1], &frame::blend(rgb, &classes, 0.45), h, w)?;
            output
        }
    };
    if let Some(path) = &outputs.probs {
        // softmax(logits / T) at the model's calibrated temperature: each pixel's row sums to 1.
        let inv = 1.0 / safeuav::model::temperature(model);
        let mut probs = output.to_vec();
        probs.chunks_exact_mut(model.out_channels).for_each(|p| safeuav::engine::softmax_at(p, inv));
        write_npy(path, &probs, [h as u64, w as u64, model.out_channels as u64])?;
    }
    if let Some(path) = &outputs.raw {
        write_npy(path, raw, [h as u64, w as u64, model.out_channels as u64])?;
    }
    drop(metres);
    Ok(not_depth)
}

/// float32 values of `shape` as a .npy, written atomically.
fn write_npy(path: &Path, values: &[f32], shape: [u64; 3]) -> Result<()> {
    let mut bytes = Vec::new();
    let mut writer = npyz::WriteOptions::<f32>::new().default_dtype().shape(&shape).writer(&mut bytes).begin_nd().map_err(npy_err)?;
    writer.extend(values.iter().copied()).map_err(npy_err)?;
    writer.finish().map_err(npy_err)?;
    write_atomic(path, &bytes)
}

fn npy_err(e: std::io::Error) -> Error {
    Error::InvalidArgument(format!("cannot encode .npy: {e}"))
}

/// An RGB8 picture as a PNG, written atomically (also `land`'s overlays).
pub(super) fn write_png(path: &Path, rgb: &[u8], h: usize, w: usize) -> Result<()> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Image { path: path.into(), message: e.to_string() })?;
    write_atomic(path, &bytes)
}
