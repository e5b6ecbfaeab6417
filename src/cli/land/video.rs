//! `safeuav land --video SRC`: the landing pipeline `land` built, run on a video source's frames
//! as they come (docs/VIDEO.md). The outputs are `land`'s: a JSON line per frame (flushed), the
//! describe line on stdout, `--out` overlays and summary.png; and `--out-video`.

use super::{Args, Cameras};
use safeuav::landing::{self, LandingParams};
use safeuav::Result;

#[cfg(not(feature = "video"))]
pub(super) fn run(_: &Args, _: landing::Pipeline, _: LandingParams, _: &Cameras) -> Result<()> {
    Err(safeuav::Error::InvalidArgument("--video needs a safeuav built with --features video".into()))
}

#[cfg(feature = "video")]
pub(super) fn run(a: &Args, mut pipeline: landing::Pipeline, params: LandingParams, cameras: &Cameras) -> Result<()> {
    use super::{describe, out, write_png};
    use crate::cli::note;
    use crate::cli::video::{describe_no_frames, frame_fields, no_frames_line, stem, Loop, Next};
    use safeuav::files::{Io, LineFile};
    use safeuav::landing::{FrameStatus, Motion};
    use safeuav::video::VideoWriter;
    use safeuav::Error;

    let (h, w) = a.size;
    let mut io = Io::default();
    io.read(&a.model).read_all(&a.depth_model).read_all(&a.hazard_model).read_all(&a.no_land_mask).read_all(&a.camera);
    if let Some(json) = &a.json {
        io.write(json, "the --json file");
    }
    if let Some(v) = &a.video.out_video {
        io.write(v, "the --out-video file");
    }
    if let Some(dir) = &a.out {
        io.folder(dir).write(dir.join("summary.png"), "the summary picture");
    }
    if let Some(safeuav::video::Source::File(f)) = a.video.video.as_deref().map(safeuav::video::Source::parse).transpose()? {
        io.read(f);
    }
    io.check()?;
    // A camera folder gives frame i of a file the i-th file of the folder, by name.
    let folder: Option<Vec<String>> = match cameras {
        Cameras::PerFrame(dir) => Some(camera_stems(dir)?),
        _ => None,
    };
    let mask_size =
        a.no_land_mask.as_deref().map(|m| image::image_dimensions(m).map(|(mw, mh)| (mh as usize, mw as usize))).transpose().ok().flatten();

    // MAVLink first (it may wait for the vehicle's state): a live source's frames meanwhile are
    // dropped in GStreamer, never queued.
    let mut mav = crate::cli::mavlink::Session::open(&a.mavlink, a.camera.is_some())?;
    let mut lp = Loop::open(&a.video, a.size)?;
    if folder.is_some() && lp.input.is_live() {
        return Err(Error::InvalidArgument(
            "--camera FOLDER gives each frame of a video file its own camera; a live source takes one --camera FILE".into(),
        ));
    }
    note!(
        "landing on {} ({}) at {h}x{w} on {}",
        lp.input.source(),
        if lp.input.is_live() { "live: newest frame first" } else { "every frame" },
        pipeline.device()
    );
    let motion = if a.motion == "poses" { Motion::Poses } else { Motion::Unknown };
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let mut json = a.json.as_deref().map(LineFile::create).transpose()?;
    let mut writer: Option<VideoWriter> = None;
    let mut rgb = vec![0u8; h * w * 3];
    // The last frame and its sites, for summary.png, copied into buffers made once.
    let mut last_rgb = vec![0u8; if a.out.is_some() { h * w * 3 } else { 0 }];
    let mut last_sites: Option<landing::Sites> = None;
    let mut path = Vec::new();
    let mut times = Vec::with_capacity(1 << 16);
    let (mut refused, mut upscaled) = (0u64, 1.0f32);
    let mut checked_native = None;
    let end = loop {
        let f = match lp.next(&mut rgb)? {
            Next::End(why) => break why,
            Next::NoFrames(n) => {
                // Nothing current: no site stands, and the tracks end (the next frame starts afresh).
                pipeline.reset();
                if let Some(json) = &mut json {
                    json.line(&no_frames_line(&n).to_string())?;
                }
                out!("{}", describe_no_frames(&n))?;
                continue;
            }
            Next::Frame(f) => f,
        };
        let native = f.native.unwrap_or((h, w));
        if checked_native != Some(native) {
            check_native(native, a.size, mask_size)?;
            checked_native = Some(native);
        }
        let (fh, fw) = native;
        let mut camera = match &folder {
            Some(stems) => {
                let s = stems.get(f.index as usize).ok_or_else(|| {
                    Error::InvalidArgument(format!(
                        "--camera {}: {} camera file(s), but the video has a frame {} (the i-th file by name is frame i's camera)",
                        a.camera.as_deref().unwrap_or(std::path::Path::new("")).display(),
                        stems.len(),
                        f.index
                    ))
                })?;
                cameras.get(s, native, a.size)?
            }
            None => cameras.get("", native, a.size)?,
        };
        // The pixel limits in the frame's own pixels, as `land` counts them.
        let upscale = (h as f32 / fh as f32).max(w as f32 / fw as f32).max(1.0);
        if upscale != upscaled {
            pipeline.set_landing_params(super::in_own_pixels(&params, upscale))?;
            upscaled = upscale;
        }
        // The vehicle's pose at the frame's capture time (not at its decision): --motion poses and
        // LANDING_TARGET's time_usec follow the capture.
        let mav_frame = mav.as_mut().map(|m| m.begin_at(&mut camera, f.capture_instant));
        let step = pipeline.run(&rgb, &camera, motion)?;
        let sites = step.sites;
        let mav_line = mav.as_mut().zip(mav_frame).map(|(m, mf)| m.end(mf, sites));
        let latency_ms = f.capture_instant.elapsed().as_secs_f64() * 1e3;
        times.push(step.extract_ms);
        refused += u64::from(sites.status == FrameStatus::OutOfDomain);
        if let Some(json) = &mut json {
            let mut line = sites.to_json();
            frame_fields(&mut line, &f, latency_ms);
            line["domain"] = step.domain.map_or(serde_json::Value::Null, |d| serde_json::json!(d));
            line["refused_by"] = serde_json::json!(step.refused_by);
            line["infer_ms"] = serde_json::json!((step.infer_ms * 1000.0).round() / 1000.0);
            line["extract_ms"] = serde_json::json!((step.extract_ms * 1000.0).round() / 1000.0);
            if let Some(m) = mav_line {
                line["mavlink"] = m;
            }
            json.line(&line.to_string())?;
        }
        out!("frame {} ({latency_ms:.0} ms): {}", f.index, describe(sites, step.refused_by, step.domain))?;
        if let Some(dir) = &a.out {
            if lp.keep_picture(&f) {
                write_png(&dir.join(format!("{}.land.png", stem(f.index))), &landing::overlay(&rgb, h, w, sites), h, w)?;
            }
            if let Some(s) = sites.sites.first() {
                path.push((s.x, s.y, sites.status));
            }
            last_rgb.copy_from_slice(&rgb);
            match &mut last_sites {
                Some(l) => {
                    l.sites.clear();
                    l.sites.extend_from_slice(&sites.sites);
                    (l.status, l.diagnosis) = (sites.status, sites.diagnosis);
                }
                None => last_sites = Some(sites.clone()),
            }
        }
        if let Some(file) = &a.video.out_video {
            // Made at the first frame (its frame rate is known then).
            let out = match &mut writer {
                Some(w) => w,
                None => writer.insert(VideoWriter::create(file, a.size, f.framerate)?),
            };
            let at = if f.live { f.capture_instant.saturating_duration_since(lp.started()) } else { f.pts.unwrap_or_default() };
            out.push(landing::overlay(&rgb, h, w, sites), at)?;
        }
        lp.done(latency_ms, step.infer_ms);
    };
    // Every file closed before the summary: the JSON lines, the annotated stream, summary.png.
    if let Some(json) = json {
        json.finish()?;
    }
    if let Some(m) = mav {
        m.finish();
    }
    if let Some(writer) = writer {
        let frames = writer.frames();
        writer.finish()?;
        note!("{}: {frames} annotated frame(s)", a.video.out_video.as_deref().unwrap_or(std::path::Path::new("")).display());
    }
    if let (Some(dir), Some(sites)) = (&a.out, &last_sites) {
        write_png(&dir.join("summary.png"), &landing::summary(&last_rgb, h, w, &path, sites), h, w)?;
    }
    note!("{}; ended: {end}", lp.line(true));
    if !times.is_empty() {
        times.sort_by(f64::total_cmp);
        let (frames, resets) = pipeline.tracker().counts();
        let ood = if pipeline.guarded() { format!(", {refused} out of the model's domain") } else { String::new() };
        note!(
            "{frames} frame(s){ood}, {resets} view reset(s); site extraction and tracking {:.2} ms/frame median (max {:.2} ms)",
            times[times.len() / 2],
            times[times.len() - 1]
        );
    }
    Ok(())
}

/// A frame's own size against the nets' and a no-land mask's, as `land` checks image files.
#[cfg(feature = "video")]
fn check_native((fh, fw): (usize, usize), (h, w): (usize, usize), mask: Option<(usize, usize)>) -> Result<()> {
    use safeuav::Error;
    if (h as f64 / fh as f64).max(w as f64 / fw as f64) > super::MAX_UPSCALE {
        return Err(Error::InvalidArgument(format!(
            "the video's frames are {fh}x{fw}, more than {}x smaller than the nets' {h}x{w}: give a smaller --size (e.g. --size {}x{})",
            super::MAX_UPSCALE,
            (fh / 8 * 8).max(8),
            (fw / 8 * 8).max(8)
        )));
    }
    if let Some((mh, mw)) = mask {
        if (mh, mw) != (h, w) && (mh, mw) != (fh, fw) {
            return Err(Error::InvalidArgument(format!(
                "--no-land-mask: {mh}x{mw}, but the video's frames are {fh}x{fw}: a mask is of the frames' size or of --size ({h}x{w})"
            )));
        }
    }
    Ok(())
}

/// The stems of a camera folder's JSON files, in name order.
#[cfg(feature = "video")]
fn camera_stems(dir: &std::path::Path) -> Result<Vec<String>> {
    let mut stems: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| safeuav::Error::io(dir, e))?
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            (p.extension().and_then(|x| x.to_str()) == Some("json")).then(|| p.file_stem()?.to_str().map(str::to_string)).flatten()
        })
        .collect();
    stems.sort();
    if stems.is_empty() {
        return Err(safeuav::Error::InvalidArgument(format!("--camera {}: a folder without camera files (*.json)", dir.display())));
    }
    Ok(stems)
}
