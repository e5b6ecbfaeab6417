//! Where frames come from (`--video SRC`), and the GStreamer pipeline that brings them to the nets'
//! size in RGB.

use super::{error, gst};
use crate::{Error, Result};
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use std::path::PathBuf;

/// A source of frames, as `--video` names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Source {
    /// A video file: any container and codec GStreamer's `decodebin` plays (mp4, mkv, avi, ...).
    /// `file://PATH` or a plain path.
    File(PathBuf),
    /// An RTSP stream: `rtsp://...` or `rtsps://...` (its first video stream).
    Rtsp(String),
    /// RTP carrying H.264 over UDP, received on `HOST:PORT` (`udp://HOST:PORT`; a multicast
    /// HOST is joined): the caps are [`Source::RTP_CAPS`].
    Udp {
        /// The address to receive on (`0.0.0.0` for any interface, or a multicast group).
        host: String,
        /// The UDP port.
        port: u16,
    },
    /// A V4L2 camera (`v4l2:///dev/videoN`): raw or MJPEG, whatever it offers.
    V4l2(PathBuf),
    /// A GStreamer pipeline description ending in an `appsink` (`gst:...`): its caps are set to
    /// RGB at the nets' size, so it should end in `videoconvert ! videoscale ! appsink`.
    Pipeline(String),
}

/// What a built pipeline hands over.
pub(crate) struct Built {
    pub pipeline: gst::Pipeline,
    pub sink: gst_app::AppSink,
    /// The pad whose caps are the frames' own size (before scaling), where known.
    pub native: Option<gst::Pad>,
}

/// Scales whatever is decoded to the nets' size (first: converting fewer pixels), then converts
/// it to RGB. `add-borders=false` stretches as `land` does for image files (the intrinsics are
/// scaled per axis). The conversion goes through 16 bits a channel: GStreamer 1.22's direct 8-bit
/// YUV -> RGB path darkens every channel by about 3 levels (measured: mean error -3.3 against the
/// 16-bit path's -0.5 on synth frames), which moves landing sites.
const TAIL: &str = "videoscale name=suav_scale add-borders=false ! videoconvert ! video/x-raw,format=ARGB64 ! videoconvert ! \
                    capsfilter name=suav_caps ! appsink name=suav_sink";

impl Source {
    /// The caps of an RTP/UDP stream (`udp://HOST:PORT`): H.264 in RTP (RFC 6184), 90 kHz clock,
    /// any payload type; SPS/PPS in the stream (`rtph264pay config-interval=1`).
    pub const RTP_CAPS: &'static str = "application/x-rtp,media=video,clock-rate=90000,encoding-name=H264";

    /// Parses `--video`'s value: `gst:PIPELINE`, `rtsp://...`, `udp://HOST:PORT`,
    /// `v4l2:///dev/videoN`, `file://PATH` or a file path.
    pub fn parse(s: &str) -> Result<Source> {
        let bad = |m: &str| Error::InvalidArgument(format!("--video {s}: {m}"));
        if let Some(p) = s.strip_prefix("gst:") {
            if p.trim().is_empty() {
                return Err(bad("an empty pipeline: give gst:ELEMENTS ! videoconvert ! videoscale ! appsink"));
            }
            return Ok(Source::Pipeline(p.trim().to_string()));
        }
        if let Some(rest) = s.strip_prefix("rtsp://").or_else(|| s.strip_prefix("rtsps://")) {
            if rest.is_empty() || rest.starts_with('/') {
                return Err(bad("no host: expected rtsp://HOST[:PORT]/PATH"));
            }
            return Ok(Source::Rtsp(s.to_string()));
        }
        if let Some(rest) = s.strip_prefix("udp://") {
            let (host, port) = rest.rsplit_once(':').ok_or_else(|| bad("expected udp://HOST:PORT (e.g. udp://0.0.0.0:5600)"))?;
            let host = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host);
            let port: u16 = port.parse().ok().filter(|&p| p > 0).ok_or_else(|| bad("the port is not a number in 1..=65535"))?;
            if host.is_empty() || host.contains(['/', ' ', '!', '"']) {
                return Err(bad("expected udp://HOST:PORT with HOST an address (0.0.0.0 for any interface)"));
            }
            return Ok(Source::Udp { host: host.to_string(), port });
        }
        if let Some(dev) = s.strip_prefix("v4l2://") {
            if !dev.starts_with('/') {
                return Err(bad("expected v4l2:///dev/videoN (three slashes: the device's absolute path)"));
            }
            return Ok(Source::V4l2(dev.into()));
        }
        if let Some(path) = s.strip_prefix("file://") {
            return Ok(Source::File(path.into()));
        }
        if let Some((scheme, _)) = s.split_once("://") {
            if !scheme.is_empty() && scheme.chars().all(|c| c.is_ascii_alphanumeric() || c == '+') {
                return Err(bad(&format!(
                    "{scheme}:// is not a source safeuav opens: give a file, rtsp://..., udp://HOST:PORT, v4l2:///dev/videoN or gst:PIPELINE ! appsink"
                )));
            }
        }
        if s.is_empty() {
            return Err(bad("empty"));
        }
        Ok(Source::File(s.into()))
    }

    /// Whether the source is live (a stream or a camera: newest frame first); `None` for a
    /// `gst:` pipeline, which says so itself when it starts.
    pub fn is_live(&self) -> Option<bool> {
        match self {
            Source::File(_) => Some(false),
            Source::Rtsp(_) | Source::Udp { .. } | Source::V4l2(_) => Some(true),
            Source::Pipeline(_) => None,
        }
    }

    /// The pipeline description (`gst-launch-1.0` syntax) this source is built from; the
    /// locations are set as properties afterwards, never spliced into the text.
    pub fn description(&self) -> String {
        match self {
            Source::File(_) => format!("filesrc name=suav_src ! decodebin ! {TAIL}"),
            Source::Rtsp(_) => format!("rtspsrc name=suav_src ! decodebin ! {TAIL}"),
            // Slice threads only: frame threads hold frames back (one per thread) on a live stream.
            Source::Udp { .. } => format!(
                "udpsrc name=suav_src caps=\"{}\" ! rtpjitterbuffer name=suav_jitter ! rtph264depay ! h264parse ! avdec_h264 thread-type=slice ! {TAIL}",
                Self::RTP_CAPS
            ),
            Source::V4l2(_) => format!("v4l2src name=suav_src ! decodebin ! {TAIL}"),
            Source::Pipeline(p) => p.clone(),
        }
    }

    /// Builds the pipeline (not started): frames RGB at `(h, w)`; `jitter_ms` of RTP jitter buffer.
    pub(crate) fn build(&self, (h, w): (usize, usize), jitter_ms: u32) -> Result<Built> {
        let what = self.to_string();
        if let Source::File(path) = self {
            let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
            if !meta.is_file() {
                return Err(error(&what, "not a regular file (give a video file, or a stream's URL)"));
            }
        }
        let launched = gst::parse::launch_full(&self.description(), None, gst::ParseFlags::FATAL_ERRORS).map_err(|e| {
            let hint = match self {
                Source::Pipeline(_) => " (a gst: pipeline is gst-launch-1.0 syntax ending in appsink)",
                _ => " (install gstreamer1.0-plugins-base, -good, -bad and gstreamer1.0-libav)",
            };
            error(&what, format!("cannot build the pipeline: {e}{hint}"))
        })?;
        let pipeline = match launched.downcast::<gst::Pipeline>() {
            Ok(p) => p,
            Err(element) => {
                let p = gst::Pipeline::new();
                p.add(&element).map_err(|e| error(&what, e))?;
                p
            }
        };
        let by_name = |name: &str| pipeline.by_name(name);
        match self {
            Source::File(path) => {
                by_name("suav_src").ok_or_else(|| error(&what, "no filesrc"))?.set_property("location", path.to_string_lossy().as_ref())
            }
            Source::Rtsp(url) => {
                let src = by_name("suav_src").ok_or_else(|| error(&what, "no rtspsrc"))?;
                src.set_property("location", url.as_str());
                src.set_property("latency", jitter_ms);
            }
            Source::Udp { host, port } => {
                let src = by_name("suav_src").ok_or_else(|| error(&what, "no udpsrc"))?;
                src.set_property("address", host.as_str());
                src.set_property("port", i32::from(*port));
                by_name("suav_jitter").ok_or_else(|| error(&what, "no rtpjitterbuffer"))?.set_property("latency", jitter_ms);
            }
            Source::V4l2(dev) => {
                by_name("suav_src").ok_or_else(|| error(&what, "no v4l2src"))?.set_property("device", dev.to_string_lossy().as_ref())
            }
            Source::Pipeline(_) => {}
        }
        let caps = gst::Caps::builder("video/x-raw").field("format", "RGB").field("width", w as i32).field("height", h as i32).build();
        if let Some(filter) = by_name("suav_caps") {
            filter.set_property("caps", &caps);
        }
        let sink = find_appsink(&pipeline).map_err(|m| error(&what, m))?;
        sink.set_caps(Some(&caps));
        let native = by_name("suav_scale").and_then(|c| c.static_pad("sink"));
        Ok(Built { pipeline, sink, native })
    }
}

/// The one appsink of a pipeline.
fn find_appsink(pipeline: &gst::Pipeline) -> std::result::Result<gst_app::AppSink, String> {
    let mut sinks = Vec::new();
    for element in pipeline.iterate_recurse().into_iter().flatten() {
        if let Ok(sink) = element.downcast::<gst_app::AppSink>() {
            sinks.push(sink);
        }
    }
    match sinks.len() {
        1 => Ok(sinks.pop().expect("one")),
        0 => Err("the pipeline has no appsink: end it in '! videoconvert ! videoscale ! appsink'".into()),
        n => Err(format!("the pipeline has {n} appsinks: give it one")),
    }
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Source::File(p) => write!(f, "{}", p.display()),
            Source::Rtsp(u) => write!(f, "{u}"),
            Source::Udp { host, port } if host.contains(':') => write!(f, "udp://[{host}]:{port}"),
            Source::Udp { host, port } => write!(f, "udp://{host}:{port}"),
            Source::V4l2(d) => write!(f, "v4l2://{}", d.display()),
            Source::Pipeline(p) => write!(f, "gst:{p}"),
        }
    }
}
