//! Video in through GStreamer (the `video` feature): a video file, an RTSP or RTP/UDP stream, a
//! V4L2 camera or any GStreamer pipeline ending in an appsink, decoded, converted to RGB and scaled
//! to the nets' size inside GStreamer, and handed over one frame at a time with its capture time.
//!
//! ```no_run
//! # fn main() -> safeuav::Result<()> {
//! use safeuav::video::{Event, InputConfig, Source, VideoInput};
//! let source = Source::parse("udp://127.0.0.1:5600")?;
//! let (h, w) = (240, 320);
//! let mut input = VideoInput::open(&source, &InputConfig { size: (h, w), ..Default::default() })?;
//! let mut rgb = vec![0u8; h * w * 3]; // filled in place every frame: nothing is allocated per frame
//! let stop = std::sync::atomic::AtomicBool::new(false);
//! loop {
//!     match input.next(&mut rgb, &stop)? {
//!         Event::Frame(f) => { /* run the nets on `rgb`; f.capture is when it was captured */ let _ = f; }
//!         Event::NoFrames(n) => { /* nothing current: no decision stands */ let _ = n; }
//!         Event::End(_) => break,
//!     }
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Live sources (streams, cameras) give the newest frame first: the appsink holds one decoded
//! frame and drops older ones, and every drop is counted ([`FrameInfo::dropped`]). Files give
//! every frame, or every Nth ([`InputConfig::every`]). Decoding runs in GStreamer's threads while
//! the caller runs the nets on the previous frame. A live source that stops sending gives
//! [`Event::NoFrames`] after [`InputConfig::stall`] and is reconnected with backoff; a file that
//! cannot be decoded, or ends before its declared duration, is an error. See docs/VIDEO.md.

mod input;
mod source;
mod stats;
mod writer;

pub use input::{EndReason, Event, FrameInfo, InputConfig, InputCounts, NoFrames, VideoInput};
pub use source::Source;
pub use stats::{cpu_share_outside, CpuSplit, LatencyStats};
pub use writer::{VideoWriter, OUT_VIDEO_FORMATS};

/// The GStreamer bindings this module is built on (for callers that build their own pipelines).
pub use gstreamer as gst;

use crate::{Error, Result};

/// Initialises GStreamer once (every entry point calls it); a missing or broken installation is
/// an error that says what to install.
pub fn init() -> Result<()> {
    gst::init().map_err(|e| {
        Error::InvalidArgument(format!(
            "GStreamer could not start ({e}): install its runtime (Debian: gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-libav)"
        ))
    })
}

/// The elements named that this GStreamer lacks (a missing plugin package); empty when all are there.
pub fn missing_elements(names: &[&str]) -> Result<Vec<String>> {
    init()?;
    Ok(names.iter().filter(|n| gst::ElementFactory::find(n).is_none()).map(|n| n.to_string()).collect())
}

/// A failure of a source or output: `what` (the file or the URL) and GStreamer's words.
pub(crate) fn error(what: &str, message: impl std::fmt::Display) -> Error {
    Error::Io { path: what.into(), source: std::io::Error::other(message.to_string()) }
}
