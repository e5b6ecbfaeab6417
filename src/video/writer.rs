//! An annotated stream out (`--out-video FILE`): RGB frames pushed into GStreamer, encoded in its
//! threads, muxed by the file's extension; written under a temporary name and renamed into place
//! when finished, so a half-written file never has the final name.

use super::{error, gst};
use crate::{Error, Result};
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The extensions [`VideoWriter::create`] writes, and what they hold.
pub const OUT_VIDEO_FORMATS: &str = ".mkv (H.264 in Matroska: playable even if the run is killed), .mp4 or .mov (H.264), .avi (MJPEG)";

/// An annotated video being written (see the module docs).
pub struct VideoWriter {
    pipeline: gst::Pipeline,
    src: gst_app::AppSrc,
    bus: gst::Bus,
    path: PathBuf,
    tmp: PathBuf,
    size: (usize, usize),
    first: Option<Duration>,
    last: Option<Duration>,
    frames: u64,
    done: bool,
}

impl VideoWriter {
    /// Starts writing `path` (format by its extension, [`OUT_VIDEO_FORMATS`]) of `(h, w)` RGB
    /// frames at about `fps` frames per second (timestamps are the frames' own).
    pub fn create(path: &Path, (h, w): (usize, usize), fps: Option<f64>) -> Result<VideoWriter> {
        super::init()?;
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).unwrap_or_default();
        let x264 = "x264enc speed-preset=ultrafast tune=zerolatency key-int-max=30 ! h264parse";
        let (encode, mux) = match ext.as_str() {
            "mkv" => (x264, "matroskamux"),
            "mp4" | "mov" | "m4v" => (x264, "mp4mux"),
            "avi" => ("jpegenc quality=90", "avimux"),
            _ => {
                return Err(Error::InvalidArgument(format!("--out-video {}: an extension of {OUT_VIDEO_FORMATS}", path.display())));
            }
        };
        let what = path.display().to_string();
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let tmp = crate::files::temp_path_in(dir);
        let desc = format!("appsrc name=suav_src format=time block=true ! videoconvert ! {encode} ! {mux} ! filesink name=suav_sink");
        let pipeline = gst::parse::launch_full(&desc, None, gst::ParseFlags::FATAL_ERRORS)
            .map_err(|e| error(&what, format!("cannot build the encoder: {e} (install gstreamer1.0-plugins-good and -ugly)")))?
            .downcast::<gst::Pipeline>()
            .map_err(|_| error(&what, "not a pipeline"))?;
        let src =
            pipeline.by_name("suav_src").and_then(|e| e.downcast::<gst_app::AppSrc>().ok()).ok_or_else(|| error(&what, "no appsrc"))?;
        let (num, den) = fps.filter(|f| f.is_finite() && *f > 0.0).map_or((0, 1), |f| ((f * 1000.0).round() as i32, 1000));
        let caps = gst::Caps::builder("video/x-raw")
            .field("format", "RGB")
            .field("width", w as i32)
            .field("height", h as i32)
            .field("framerate", gst::Fraction::new(num, den))
            .build();
        src.set_caps(Some(&caps));
        src.set_max_bytes((h * w * 3 * 4) as u64);
        pipeline.by_name("suav_sink").ok_or_else(|| error(&what, "no filesink"))?.set_property("location", tmp.to_string_lossy().as_ref());
        let bus = pipeline.bus().ok_or_else(|| error(&what, "no bus"))?;
        let writer = VideoWriter {
            pipeline,
            src,
            bus,
            path: path.to_path_buf(),
            tmp,
            size: (h, w),
            first: None,
            last: None,
            frames: 0,
            done: false,
        };
        if writer.pipeline.set_state(gst::State::Playing).is_err() {
            return Err(writer.bus_error().unwrap_or_else(|| error(&what, "the encoder did not start")));
        }
        Ok(writer)
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Frames pushed.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// One frame (`H` rows of `W * 3` bytes, handed over without a copy) at stream time `at`
    /// (timestamps start from the first frame's); encoding runs in GStreamer's threads.
    pub fn push(&mut self, rgb: Vec<u8>, at: Duration) -> Result<()> {
        let (h, w) = self.size;
        if rgb.len() != h * w * 3 {
            return Err(Error::InvalidArgument(format!("--out-video: a frame of {} bytes, expected {h}x{w}x3", rgb.len())));
        }
        if let Some(e) = self.bus_error() {
            return Err(e);
        }
        let first = *self.first.get_or_insert(at);
        // Timestamps must grow: a frame at or before the last one is moved just after it.
        let mut t = at.saturating_sub(first);
        if let Some(last) = self.last {
            t = t.max(last + Duration::from_millis(1));
        }
        self.last = Some(t);
        let mut buffer = gst::Buffer::from_mut_slice(rgb);
        buffer.get_mut().expect("a new buffer").set_pts(gst::ClockTime::from_nseconds(t.as_nanos() as u64));
        self.src
            .push_buffer(buffer)
            .map_err(|e| self.bus_error().unwrap_or_else(|| error(&self.path.display().to_string(), format!("cannot encode: {e}"))))?;
        self.frames += 1;
        Ok(())
    }

    /// Ends the stream, waits (10 s at most) for the file to be finished, and renames it into place.
    pub fn finish(mut self) -> Result<()> {
        let what = self.path.display().to_string();
        self.done = true;
        let _ = self.src.end_of_stream();
        let msg = self.bus.timed_pop_filtered(gst::ClockTime::from_seconds(10), &[gst::MessageType::Eos, gst::MessageType::Error]);
        let _ = self.pipeline.set_state(gst::State::Null);
        let result = match msg.as_ref().map(|m| m.view()) {
            Some(gst::MessageView::Eos(_)) => std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e)),
            Some(gst::MessageView::Error(e)) => Err(error(&what, format!("cannot encode: {}", e.error()))),
            _ => Err(error(&what, "the encoder did not finish within 10 s")),
        };
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result
    }

    fn bus_error(&self) -> Option<Error> {
        let msg = self.bus.pop_filtered(&[gst::MessageType::Error])?;
        match msg.view() {
            gst::MessageView::Error(e) => {
                Some(error(&self.path.display().to_string(), format!("cannot encode: {} ({})", e.error(), e.debug().unwrap_or_default())))
            }
            _ => None,
        }
    }
}

impl Drop for VideoWriter {
    fn drop(&mut self) {
        if !self.done {
            let _ = self.pipeline.set_state(gst::State::Null);
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
