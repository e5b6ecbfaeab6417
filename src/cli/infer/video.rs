//! `safeuav infer --video SRC`: the model (or both stages) on a video source's frames as they come
//! (docs/VIDEO.md). The outputs are `infer`'s, named `frame-NNNNNN.*` in `--out` (every frame a
//! file runs; every Nth frame of a live source with --every N), a JSON line per frame, and
//! `--out-video` (the HVO overlay or the depth picture).

use super::Args;
use safeuav::model::ModelMeta;
use safeuav::{Chain, Result};

#[cfg(not(feature = "video"))]
pub(super) fn run(_: &Args, _: Chain, _: &ModelMeta, _: &str) -> Result<()> {
    Err(safeuav::Error::InvalidArgument("--video needs a safeuav built with --features video".into()))
}

#[cfg(feature = "video")]
pub(super) fn run(a: &Args, mut chain: Chain, model: &ModelMeta, device: &str) -> Result<()> {
    use super::{outputs_of, write_outputs, Outputs};
    use crate::cli::video::{describe_no_frames, frame_fields, no_frames_line, stem, Loop, Next};
    use crate::cli::{note, out};
    use safeuav::files::{Io, LineFile};
    use safeuav::model::Task;
    use safeuav::video::VideoWriter;
    use safeuav::{frame, Error, Output};
    use std::time::Instant;

    let (h, w) = a.size;
    let mut io = Io::default();
    io.read(&a.model).read_all(&a.stage2).folder(&a.out);
    if let Some(json) = &a.json {
        io.write(json, "the --json file");
    }
    if let Some(v) = &a.video.out_video {
        io.write(v, "the --out-video file");
    }
    if let Some(safeuav::video::Source::File(f)) = a.video.video.as_deref().map(safeuav::video::Source::parse).transpose()? {
        io.read(f);
    }
    io.check()?;
    // The model whose output the annotated stream shows: the last stage.
    let (last_task, depth_scale, channels) = {
        let last = chain.last();
        (last.task, last.depth_scale.unwrap_or(1.0), last.out_channels)
    };
    let mut lp = Loop::open(&a.video, a.size)?;
    note!("{} ({} {}) on {} at {h}x{w} on {device}", a.model.display(), model.arch, model.task.name(), lp.input.source());
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;
    let mut json = a.json.as_deref().map(LineFile::create).transpose()?;
    let mut writer: Option<VideoWriter> = None;
    let mut rgb = vec![0u8; h * w * 3];
    let mut output = vec![0.0f32; h * w * channels];
    let (mut judged, mut outside) = (0u64, 0u64);
    let end = loop {
        let f = match lp.next(&mut rgb)? {
            Next::End(why) => break why,
            Next::NoFrames(n) => {
                if let Some(json) = &mut json {
                    json.line(&no_frames_line(&n).to_string())?;
                }
                out!("{}", describe_no_frames(&n))?;
                continue;
            }
            Next::Frame(f) => f,
        };
        let start = Instant::now();
        chain.run_rgb8(&rgb, w * 3, Output::F32(&mut output))?;
        let ms = start.elapsed().as_secs_f64() * 1e3;
        let latency_ms = f.capture_instant.elapsed().as_secs_f64() * 1e3;
        let domain = chain.domain().map(|d| d[0]);
        if let Some(d) = domain {
            judged += 1;
            outside += u64::from(!d.in_domain);
        }
        let stem = stem(f.index);
        let keep = lp.keep_picture(&f);
        let outputs: Vec<Outputs> = if keep { outputs_of(a, model, &chain, &stem) } else { Vec::new() };
        if let Some(json) = &mut json {
            let files: Vec<String> = outputs.iter().flat_map(Outputs::paths).map(|p| p.display().to_string()).collect();
            let mut line = serde_json::json!({
                "in_domain": domain.map(|d| d.in_domain),
                "domain_score": domain.map(|d| d.score),
                "domain_threshold": domain.map(|d| d.threshold),
                "domain_outlier": domain.and_then(|d| d.outlier),
                "domain_outlier_threshold": domain.and_then(|d| d.outlier_threshold),
                "featureless": domain.map(|d| d.featureless),
                "colourless": domain.map(|d| d.colourless),
                "ms": (ms * 1e3).round() / 1e3,
                "outputs": files,
            });
            frame_fields(&mut line, &f, latency_ms);
            json.line(&line.to_string())?;
        }
        match (chain.first_output(), outputs.as_slice()) {
            (None, [o]) => {
                write_outputs(o, model, &rgb, &output, (h, w))?;
            }
            (Some(first_out), [o1, o2]) => {
                write_outputs(o1, model, &rgb, first_out, (h, w))?;
                write_outputs(o2, chain.last(), &rgb, &output, (h, w))?;
            }
            _ => {}
        }
        if let Some(file) = &a.video.out_video {
            // Made at the first frame (its frame rate is known then).
            let out = match &mut writer {
                Some(w) => w,
                None => writer.insert(VideoWriter::create(file, a.size, f.framerate)?),
            };
            let picture = match last_task {
                Task::Depth => {
                    let metres: Vec<f32> =
                        output.iter().map(|&v| if v.is_finite() && v > 0.0 { v * depth_scale } else { f32::NAN }).collect();
                    frame::depth_picture_m(&metres, h, w).0
                }
                Task::Hvo | Task::Hazard => {
                    let colors = if last_task == Task::Hvo { frame::HVO_COLORS } else { frame::HAZARD_COLORS };
                    frame::blend(&rgb, &frame::class_picture(&output, &colors), 0.45)
                }
            };
            let at = if f.live { f.capture_instant.saturating_duration_since(lp.started()) } else { f.pts.unwrap_or_default() };
            out.push(picture, at)?;
        }
        lp.done(latency_ms, ms);
    };
    if let Some(json) = json {
        json.finish()?;
    }
    if let Some(writer) = writer {
        let frames = writer.frames();
        writer.finish()?;
        note!("{}: {frames} frame(s)", a.video.out_video.as_deref().unwrap_or(std::path::Path::new("")).display());
    }
    note!("{}; ended: {end}", lp.line(true));
    if judged > 0 {
        note!("out of the model's domain: {outside} of {judged} frame(s)");
    }
    note!("outputs in {}", a.out.display());
    Ok(())
}
