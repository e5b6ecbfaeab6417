//! `safeuav infer`: frames in, depth or HVO pictures (and optionally raw outputs) out.

use image::ImageEncoder;
use npyz::WriterBuilder;
use safeuav::model::{write_atomic, Task};
use safeuav::{frame, Engine, Error, Model, Output, Result, TwoStage};
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// Also write <stem>.npy: the unprocessed output, float32, shape [H, W, Cout] (with --stage2 also
    /// <stem>.stage1.npy, the first model's).
    #[arg(long)]
    raw: bool,
    /// A second model fed with the frame and the first model's output (e.g. HVO from RGB + depth),
    /// run with it on the GPU without the intermediate leaving the device.
    #[arg(long)]
    stage2: Option<PathBuf>,
    /// PNG or JPEG frames.
    #[arg(required = true)]
    images: Vec<PathBuf>,
}

/// Runs one frame: the model alone, or both stages.
enum Runner {
    One(Engine),
    Two { stages: TwoStage, second: Model, first_out: Vec<f32> },
}

pub fn run(a: Args) -> Result<()> {
    let model = Model::load(&a.model)?;
    let (height, width) = a.size;
    let config = a.device.config(a.size, 1);
    let (mut runner, device) = match &a.stage2 {
        None => {
            let e = Engine::new(&model, &config)?;
            let d = e.device().to_string();
            (Runner::One(e), d)
        }
        Some(path) => {
            let second = Model::load(path)?;
            let stages = TwoStage::new(&model, &second, &config)?;
            let d = stages.device().to_string();
            let first_out = vec![0.0; height * width * model.meta.out_channels];
            (Runner::Two { stages, second, first_out }, d)
        }
    };
    let stems = check_inputs(&a.images)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Error::Io { path: a.out.clone(), source: e })?;
    let second_desc = match &runner {
        Runner::Two { second, .. } => {
            format!(" -> {} ({} {})", a.stage2.as_ref().unwrap().display(), second.meta.arch, second.meta.task.name())
        }
        Runner::One(_) => String::new(),
    };
    eprintln!("{} ({} {}){second_desc} at {height}x{width} on {device}", a.model.display(), model.meta.arch, model.meta.task.name());

    let bar = indicatif::ProgressBar::new(a.images.len() as u64);
    if a.images.len() < 2 {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let final_channels = match &runner {
        Runner::One(_) => model.meta.out_channels,
        Runner::Two { second, .. } => second.meta.out_channels,
    };
    let mut output = vec![0.0f32; height * width * final_channels];
    let mut times = Vec::new();
    for (path, stem) in a.images.iter().zip(&stems) {
        let rgb = load_frame(path, height, width, &bar)?;
        let start = Instant::now();
        match &mut runner {
            Runner::One(e) => e.run_rgb8(&rgb, width * 3, &mut output)?,
            Runner::Two { stages, first_out, .. } => stages.run_rgb8(&rgb, width * 3, first_out, Output::F32(&mut output))?,
        }
        times.push(start.elapsed().as_secs_f64());
        match &runner {
            Runner::One(_) => write_outputs(&a.out, stem, &model, &rgb, &output, (height, width), a.raw)?,
            Runner::Two { second, first_out, .. } => {
                write_outputs(&a.out, &format!("{stem}.stage1"), &model, &rgb, first_out, (height, width), a.raw)?;
                write_outputs(&a.out, stem, second, &rgb, &output, (height, width), a.raw)?;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let min = times.iter().cloned().fold(f64::INFINITY, f64::min);
    eprintln!("{} frame(s), {:.1} ms/frame (min {:.1} ms) on {device}; outputs in {}", times.len(), mean * 1e3, min * 1e3, a.out.display());
    Ok(())
}

/// Every input is a readable image with a distinct stem, before anything is written.
fn check_inputs(images: &[PathBuf]) -> Result<Vec<String>> {
    let mut stems = Vec::new();
    for p in images {
        let bad = |m: String| Error::Image { path: p.clone(), message: m };
        let reader = image::ImageReader::open(p).map_err(|e| Error::Io { path: p.clone(), source: e })?;
        let reader = reader.with_guessed_format().map_err(|e| Error::Io { path: p.clone(), source: e })?;
        if reader.format().is_none() {
            return Err(bad("not a PNG or JPEG file".into()));
        }
        reader.into_dimensions().map_err(|e| bad(e.to_string()))?;
        let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned()).ok_or_else(|| bad("no file name".into()))?;
        if stems.contains(&stem) {
            return Err(bad(format!("another input has the same stem '{stem}': their outputs would collide")));
        }
        stems.push(stem);
    }
    Ok(stems)
}

/// Decodes a frame to RGB8 at the net's size, resizing (and saying so) when it differs.
fn load_frame(path: &Path, height: usize, width: usize, bar: &indicatif::ProgressBar) -> Result<Vec<u8>> {
    let img = image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|e| Error::Io { path: path.into(), source: e })?
        .decode()
        .map_err(|e| Error::Image { path: path.into(), message: e.to_string() })?
        .to_rgb8();
    if (img.height() as usize, img.width() as usize) == (height, width) {
        return Ok(img.into_raw());
    }
    bar.suspend(|| {
        eprintln!("{}: {}x{} resized to {height}x{width} (bilinear)", path.display(), img.height(), img.width());
    });
    let resized = image::imageops::resize(&img, width as u32, height as u32, image::imageops::FilterType::Triangle);
    Ok(resized.into_raw())
}

fn write_outputs(dir: &Path, stem: &str, model: &Model, rgb: &[u8], output: &[f32], (h, w): (usize, usize), raw: bool) -> Result<()> {
    match model.meta.task {
        Task::Depth => write_png(&dir.join(format!("{stem}.depth.png")), &frame::depth_picture(output), h, w)?,
        Task::Hvo => {
            let classes = frame::hvo_picture(output);
            write_png(&dir.join(format!("{stem}.hvo.png")), &classes, h, w)?;
            write_png(&dir.join(format!("{stem}.overlay.png")), &frame::blend(rgb, &classes, 0.45), h, w)?;
        }
    }
    if raw {
        let mut bytes = Vec::new();
        let shape = [h as u64, w as u64, model.meta.out_channels as u64];
        let mut writer = npyz::WriteOptions::<f32>::new().default_dtype().shape(&shape).writer(&mut bytes).begin_nd().map_err(npy_err)?;
        writer.extend(output.iter().copied()).map_err(npy_err)?;
        writer.finish().map_err(npy_err)?;
        write_atomic(&dir.join(format!("{stem}.npy")), &bytes)?;
    }
    Ok(())
}

fn npy_err(e: std::io::Error) -> Error {
    Error::InvalidArgument(format!("cannot encode .npy: {e}"))
}

fn write_png(path: &Path, rgb: &[u8], h: usize, w: usize) -> Result<()> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Image { path: path.into(), message: e.to_string() })?;
    write_atomic(path, &bytes)
}
