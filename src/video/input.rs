//! Frames from a [`Source`]: the GStreamer pipeline, newest-first delivery on live sources, capture
//! times, stall detection and reconnection.

use super::source::{Built, Source};
use super::{error, gst};
use crate::{Error, Result};
use gstreamer::prelude::*;
use gstreamer_app as gst_app;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

/// How a [`VideoInput`] takes frames.
#[derive(Clone, Debug)]
pub struct InputConfig {
    /// `(height, width)` the frames are converted to (the nets' size).
    pub size: (usize, usize),
    /// Files: every Nth frame is given (1: every frame); the others are decoded and skipped.
    /// Live sources always give the newest frame.
    pub every: u64,
    /// Live sources: no frame for this long gives [`Event::NoFrames`] (and again each time as
    /// long again passes), and the pipeline is restarted.
    pub stall: Duration,
    /// Live sources: no frame for this long ends the input ([`EndReason::GaveUp`]); `None`: never.
    pub give_up: Option<Duration>,
    /// RTP sources (`udp://`, `rtsp://`): the jitter buffer's latency, milliseconds (what it waits
    /// for late or reordered packets; it adds to every frame's latency).
    pub jitter_ms: u32,
    /// Files: no frame (nor the end) for this long is an error, never a hang.
    pub file_timeout: Duration,
    /// Live sources: the first wait before restarting a pipeline that still gives nothing; it
    /// doubles on every restart up to `max_backoff`, and comes back down with the first frame.
    pub backoff: Duration,
    /// The longest wait between restarts.
    pub max_backoff: Duration,
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            size: (240, 320),
            every: 1,
            stall: Duration::from_millis(1000),
            give_up: None,
            jitter_ms: 50,
            file_timeout: Duration::from_secs(10),
            backoff: Duration::from_millis(500),
            max_backoff: Duration::from_secs(8),
        }
    }
}

impl InputConfig {
    fn check(&self) -> Result<()> {
        let (h, w) = self.size;
        if h == 0 || w == 0 || h > 4096 || w > 4096 {
            return Err(Error::InvalidArgument(format!("video: a size of {h}x{w}: expected 1..=4096 each way")));
        }
        if self.every == 0 {
            return Err(Error::InvalidArgument("video: every must be at least 1".into()));
        }
        if self.stall < Duration::from_millis(50)
            || self.file_timeout.is_zero()
            || self.backoff.is_zero()
            || self.max_backoff < self.backoff
        {
            return Err(Error::InvalidArgument(format!(
                "video: stall {:?} (at least 50 ms), file timeout {:?}, backoff {:?}..{:?} (positive, the first no longer than the last)",
                self.stall, self.file_timeout, self.backoff, self.max_backoff
            )));
        }
        Ok(())
    }
}

/// One frame given: where it is in the stream and when it was captured.
#[derive(Clone, Copy, Debug)]
pub struct FrameInfo {
    /// The frame's number: in a file, from 0 in decode order; on a live source, counted at the
    /// appsink from the start of the input (across reconnections), dropped frames included.
    pub index: u64,
    /// The stream's timestamp of the frame (the file's position; on a live source, running time).
    pub pts: Option<Duration>,
    /// When the frame was captured, on the system clock: on a live source, the buffer's timestamp
    /// mapped to it (the source's capture or arrival time: see docs/VIDEO.md); on a file, when
    /// the frame came out of the decoder.
    pub capture: SystemTime,
    /// The same instant on the monotonic clock: `capture_instant.elapsed()` is the latency so far.
    pub capture_instant: Instant,
    /// Frames decoded and dropped (newest first) since the frame given before this one.
    pub dropped: u64,
    /// The source's own size `(height, width)` before scaling, where the pipeline shows it (not
    /// for `gst:` pipelines).
    pub native: Option<(usize, usize)>,
    /// Frames per second the source declares (`None` when it declares none).
    pub framerate: Option<f64>,
    /// Whether the source is live.
    pub live: bool,
}

/// Nothing came from a live source for a while: no decision stands on its last frame.
#[derive(Clone, Debug)]
pub struct NoFrames {
    /// Time since the last frame (since the input opened, before any frame).
    pub since: Duration,
    /// Pipeline restarts so far.
    pub reconnects: u64,
    /// The last error the source gave, if any.
    pub error: Option<String>,
}

/// Why an input ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndReason {
    /// The end of a file (or of a non-live `gst:` pipeline).
    Eos,
    /// A live source gave nothing for [`InputConfig::give_up`].
    GaveUp(Duration),
    /// The caller's stop flag was set (Ctrl-C).
    Stopped,
}

/// What [`VideoInput::next`] gives.
#[derive(Clone, Debug)]
pub enum Event {
    /// A frame, in the caller's buffer.
    Frame(FrameInfo),
    /// No frame from a live source for [`InputConfig::stall`] (repeated while it lasts).
    NoFrames(NoFrames),
    /// The input ended (no more events).
    End(EndReason),
}

/// A frame as it reached the appsink, recorded by a pad probe (for its number and arrival time).
#[derive(Clone, Copy)]
struct Arrival {
    pts: Option<gst::ClockTime>,
    at: Instant,
    index: u64,
}

/// The last arrivals, and how many there were.
struct Ring {
    slots: [Option<Arrival>; 16],
    next: u64,
}

impl Ring {
    fn push(&mut self, pts: Option<gst::ClockTime>) {
        let i = (self.next % self.slots.len() as u64) as usize;
        self.slots[i] = Some(Arrival { pts, at: Instant::now(), index: self.next });
        self.next += 1;
    }

    /// The arrival of a buffer of `pts`, the newest such one.
    fn find(&self, pts: Option<gst::ClockTime>) -> Option<Arrival> {
        let n = self.slots.len() as u64;
        (0..n.min(self.next)).filter_map(|k| self.slots[((self.next - 1 - k) % n) as usize]).find(|a| pts.is_none() || a.pts == pts)
    }
}

/// A started pipeline.
struct Running {
    pipeline: gst::Pipeline,
    sink: gst_app::AppSink,
    bus: gst::Bus,
    native: Option<gst::Pad>,
    /// The appsink caps the stride was read from, and the native caps the size was read from.
    caps: Option<gst::Caps>,
    stride: usize,
    native_caps: Option<gst::Caps>,
    native_size: Option<(usize, usize)>,
    framerate: Option<f64>,
    started: Instant,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

/// Frames from a source, one at a time into the caller's buffer (see the module docs).
pub struct VideoInput {
    source: Source,
    what: String,
    config: InputConfig,
    live: bool,
    run: Option<Running>,
    ring: Arc<Mutex<Ring>>,
    opened: Instant,
    last_frame: Option<Instant>,
    /// The last time a file made progress (a frame, skipped or not).
    progress: Instant,
    next_no_frames: Instant,
    reconnect_at: Option<Instant>,
    backoff: Duration,
    reconnects: u64,
    last_error: Option<String>,
    last_index: Option<u64>,
    last_pts: Option<Duration>,
    duration: Option<Duration>,
    /// The frames a file's header declares (AVI), where it does.
    declared_frames: Option<u64>,
    delivered: u64,
    dropped: u64,
    skipped: u64,
    warnings: u64,
    last_warning: Option<String>,
}

/// Counts of an input so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InputCounts {
    /// Frames given.
    pub delivered: u64,
    /// Frames decoded and dropped to give the newest (live sources).
    pub dropped: u64,
    /// Frames decoded and skipped by [`InputConfig::every`] (files).
    pub skipped: u64,
    /// Pipeline restarts.
    pub reconnects: u64,
    /// GStreamer warnings (decode errors the decoder concealed, ...).
    pub warnings: u64,
}

const SLICE: Duration = Duration::from_millis(20);

impl VideoInput {
    /// Builds and starts the source's pipeline. A file that does not exist, an element that is
    /// missing, a port that cannot be bound are errors here; a stream that is not up yet is not
    /// (it gives [`Event::NoFrames`] until it is).
    pub fn open(source: &Source, config: &InputConfig) -> Result<VideoInput> {
        super::init()?;
        config.check()?;
        let now = Instant::now();
        let mut input = VideoInput {
            source: source.clone(),
            what: source.to_string(),
            config: config.clone(),
            live: source.is_live().unwrap_or(false),
            run: None,
            ring: Arc::new(Mutex::new(Ring { slots: [None; 16], next: 0 })),
            opened: now,
            last_frame: None,
            progress: now,
            next_no_frames: now + config.stall,
            reconnect_at: None,
            backoff: config.backoff,
            reconnects: 0,
            last_error: None,
            last_index: None,
            last_pts: None,
            duration: None,
            declared_frames: match source {
                Source::File(path) => avi_declared_frames(path),
                _ => None,
            },
            delivered: 0,
            dropped: 0,
            skipped: 0,
            warnings: 0,
            last_warning: None,
        };
        input.run = Some(input.start()?);
        Ok(input)
    }

    /// Whether the source is live (newest frame first).
    pub fn is_live(&self) -> bool {
        self.live
    }

    /// The source.
    pub fn source(&self) -> &Source {
        &self.source
    }

    /// Counts so far.
    pub fn counts(&self) -> InputCounts {
        InputCounts {
            delivered: self.delivered,
            dropped: self.dropped,
            skipped: self.skipped,
            reconnects: self.reconnects,
            warnings: self.warnings,
        }
    }

    /// The last warning GStreamer gave (a concealed decode error, ...).
    pub fn last_warning(&self) -> Option<&str> {
        self.last_warning.as_deref()
    }

    /// Builds the pipeline and sets it playing.
    fn start(&mut self) -> Result<Running> {
        let Built { pipeline, sink, native } = self.source.build(self.config.size, self.config.jitter_ms)?;
        let ring = Arc::clone(&self.ring);
        let pad = sink.static_pad("sink").ok_or_else(|| error(&self.what, "the appsink has no sink pad"))?;
        pad.add_probe(gst::PadProbeType::BUFFER, move |_, info| {
            if let Some(buffer) = info.buffer() {
                ring.lock().unwrap_or_else(|p| p.into_inner()).push(buffer.pts());
            }
            gst::PadProbeReturn::Ok
        });
        sink.set_sync(false);
        sink.set_property("enable-last-sample", false);
        self.set_live(&sink, self.live);
        let bus = pipeline.bus().ok_or_else(|| error(&self.what, "the pipeline has no bus"))?;
        let fail = |e: gst::StateChangeError, bus: &gst::Bus| {
            let detail = bus
                .pop_filtered(&[gst::MessageType::Error])
                .and_then(|m| match m.view() {
                    gst::MessageView::Error(e) => Some(describe_error(e.error().message(), e.debug().as_deref())),
                    _ => None,
                })
                .unwrap_or_else(|| e.to_string());
            error(&self.what, format!("cannot start: {detail}"))
        };
        match pipeline.set_state(gst::State::Paused) {
            Ok(gst::StateChangeSuccess::NoPreroll) => self.live = true,
            Ok(_) => {}
            Err(e) => {
                let err = fail(e, &bus);
                let _ = pipeline.set_state(gst::State::Null);
                return Err(err);
            }
        }
        if self.source.is_live().is_none() {
            self.set_live(&sink, self.live);
        }
        if let Err(e) = pipeline.set_state(gst::State::Playing) {
            let err = fail(e, &bus);
            let _ = pipeline.set_state(gst::State::Null);
            return Err(err);
        }
        Ok(Running {
            pipeline,
            sink,
            bus,
            native,
            caps: None,
            stride: 0,
            native_caps: None,
            native_size: None,
            framerate: None,
            started: Instant::now(),
        })
    }

    /// Live: one frame held, older ones dropped. Files: a frame or two decoded ahead, none dropped.
    fn set_live(&self, sink: &gst_app::AppSink, live: bool) {
        sink.set_drop(live);
        sink.set_max_buffers(if live { 1 } else { 2 });
    }

    /// The next event: a frame (written into `rgb`, `H` rows of `W * 3` bytes), a stall of a
    /// live source, or the end. Checks `stop` at least every 20 ms.
    pub fn next(&mut self, rgb: &mut [u8], stop: &AtomicBool) -> Result<Event> {
        let (h, w) = self.config.size;
        if rgb.len() != h * w * 3 {
            return Err(Error::InvalidArgument(format!(
                "video: a frame buffer of {} bytes, expected {h}x{w}x3 = {}",
                rgb.len(),
                h * w * 3
            )));
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Event::End(EndReason::Stopped));
            }
            let now = Instant::now();
            if self.live {
                let quiet = now - self.last_frame.unwrap_or(self.opened);
                if let Some(limit) = self.config.give_up {
                    if quiet >= limit {
                        self.run = None;
                        return Ok(Event::End(EndReason::GaveUp(quiet)));
                    }
                }
                if quiet >= self.config.stall {
                    // A pipeline given `backoff` to deliver since it (re)started is restarted.
                    if self.run.as_ref().is_some_and(|r| now - r.started >= self.backoff) {
                        self.run = None;
                        self.reconnect_at = Some(now);
                    }
                    if now >= self.next_no_frames {
                        self.next_no_frames = now + self.config.stall;
                        return Ok(Event::NoFrames(NoFrames { since: quiet, reconnects: self.reconnects, error: self.last_error.clone() }));
                    }
                }
            }
            if self.run.is_none() {
                match self.reconnect_at {
                    Some(at) if now >= at => {
                        self.reconnects += 1;
                        match self.start() {
                            Ok(r) => self.run = Some(r),
                            Err(e) => {
                                self.last_error = Some(e.to_string());
                                self.schedule_reconnect(now);
                            }
                        }
                        self.backoff = (self.backoff * 2).min(self.config.max_backoff);
                    }
                    _ => std::thread::sleep(SLICE),
                }
                continue;
            }
            if let Some(event) = self.poll_bus()? {
                return Ok(event);
            }
            let Some(run) = self.run.as_ref() else { continue };
            match run.sink.try_pull_sample(gst::ClockTime::from_nseconds(SLICE.as_nanos() as u64)) {
                Some(sample) => {
                    if let Some(info) = self.take(&sample, rgb)? {
                        return Ok(Event::Frame(info));
                    }
                }
                None if run.sink.is_eos() => {
                    if !self.live {
                        self.check_complete()?;
                        self.run = None;
                        return Ok(Event::End(EndReason::Eos));
                    }
                    self.last_error = Some("the stream ended".into());
                    self.run = None;
                    self.schedule_reconnect(now);
                }
                None => {
                    if !self.live && now - self.progress >= self.config.file_timeout {
                        self.run = None;
                        return Err(error(
                            &self.what,
                            format!(
                                "no frame decoded for {:.0} s after {} frame(s): the file is damaged or not a video GStreamer can decode",
                                self.config.file_timeout.as_secs_f64(),
                                self.delivered + self.skipped
                            ),
                        ));
                    }
                }
            }
        }
    }

    fn schedule_reconnect(&mut self, now: Instant) {
        self.reconnect_at = Some(now + self.backoff);
    }

    /// Errors, warnings and the end of a live stream, from the bus.
    fn poll_bus(&mut self) -> Result<Option<Event>> {
        let Some(run) = self.run.as_ref() else { return Ok(None) };
        while let Some(msg) = run.bus.pop_filtered(&[gst::MessageType::Error, gst::MessageType::Warning, gst::MessageType::Eos]) {
            match msg.view() {
                gst::MessageView::Error(e) => {
                    let text = describe_error(e.error().message(), e.debug().as_deref());
                    if !self.live {
                        self.run = None;
                        return Err(error(&self.what, format!("cannot decode: {text}")));
                    }
                    self.last_error = Some(text);
                    self.run = None;
                    self.schedule_reconnect(Instant::now());
                    return Ok(None);
                }
                gst::MessageView::Warning(w) => {
                    self.warnings += 1;
                    self.last_warning = Some(describe_error(w.error().message(), w.debug().as_deref()));
                }
                gst::MessageView::Eos(_) if self.live => {
                    self.last_error = Some("the stream ended".into());
                    self.run = None;
                    self.schedule_reconnect(Instant::now());
                    return Ok(None);
                }
                _ => {}
            }
        }
        Ok(None)
    }

    /// A pulled sample: skipped (`every`), or copied into `rgb` with its timing.
    fn take(&mut self, sample: &gst::Sample, rgb: &mut [u8]) -> Result<Option<FrameInfo>> {
        let (h, w) = self.config.size;
        let now = Instant::now();
        let wall = SystemTime::now();
        self.progress = now;
        let buffer = sample.buffer().ok_or_else(|| error(&self.what, "a sample without a buffer"))?;
        let pts = buffer.pts();
        let arrival = self.ring.lock().unwrap_or_else(|p| p.into_inner()).find(pts);
        let index = arrival.map_or(self.last_index.map_or(0, |i| i + 1), |a| a.index);
        self.last_pts = pts.map(|p| Duration::from_nanos(p.nseconds())).or(self.last_pts);
        if !self.live && !index.is_multiple_of(self.config.every) {
            self.skipped += 1;
            self.last_index = Some(index);
            return Ok(None);
        }
        let Some(run) = self.run.as_mut() else {
            return Err(error(&self.what, "a frame without a running pipeline"));
        };
        if run.caps.as_ref().map(|c| c.as_ptr()) != sample.caps().map(|c| c.as_ptr()) {
            let caps = sample.caps().ok_or_else(|| error(&self.what, "a sample without caps"))?;
            let info = gstreamer_video::VideoInfo::from_caps(caps).map_err(|e| error(&self.what, format!("frames of caps {caps}: {e}")))?;
            if info.format() != gstreamer_video::VideoFormat::Rgb || (info.height() as usize, info.width() as usize) != (h, w) {
                return Err(error(
                    &self.what,
                    format!("frames of {}x{} {:?}, expected RGB {h}x{w}", info.height(), info.width(), info.format()),
                ));
            }
            run.stride = info.stride()[0] as usize;
            if info.fps().numer() > 0 && info.fps().denom() > 0 {
                run.framerate = Some(f64::from(info.fps().numer()) / f64::from(info.fps().denom()));
            }
            run.caps = Some(caps.to_owned());
        }
        if let Some(pad) = &run.native {
            let caps = pad.current_caps();
            if caps.as_ref().map(|c| c.as_ptr()) != run.native_caps.as_ref().map(|c| c.as_ptr()) {
                run.native_size = caps
                    .as_ref()
                    .and_then(|c| c.structure(0))
                    .and_then(|s| Some((s.get::<i32>("height").ok()? as usize, s.get::<i32>("width").ok()? as usize)));
                if let Some(fps) = caps.as_ref().and_then(|c| c.structure(0)).and_then(|s| s.get::<gst::Fraction>("framerate").ok()) {
                    if fps.numer() > 0 && fps.denom() > 0 {
                        run.framerate = Some(f64::from(fps.numer()) / f64::from(fps.denom()));
                    }
                }
                run.native_caps = caps;
            }
        }
        {
            let map = buffer.map_readable().map_err(|e| error(&self.what, e))?;
            let row = w * 3;
            if run.stride < row || map.len() < run.stride * (h - 1) + row {
                return Err(error(&self.what, format!("a frame of {} bytes, expected {h} rows of stride {}", map.len(), run.stride)));
            }
            for (y, out) in rgb.chunks_exact_mut(row).enumerate() {
                out.copy_from_slice(&map[y * run.stride..y * run.stride + row]);
            }
        }
        // The capture time: a live buffer's timestamp is running time on the pipeline's clock.
        let mut age = arrival.map_or(Duration::ZERO, |a| now.saturating_duration_since(a.at));
        if self.live {
            let running = pts.and_then(|p| sample.segment()?.downcast_ref::<gst::ClockTime>()?.to_running_time(p));
            if let (Some(running), Some(base), Some(clock)) = (running, run.pipeline.base_time(), run.pipeline.clock()) {
                let at = base + running;
                age = Duration::from_nanos(clock.time().nseconds().saturating_sub(at.nseconds()));
            }
        }
        if self.duration.is_none() && !self.live {
            self.duration = run.pipeline.query_duration::<gst::ClockTime>().map(|d| Duration::from_nanos(d.nseconds()));
        }
        let dropped = match self.last_index {
            Some(last) => index.saturating_sub(last + 1),
            None => index,
        };
        let dropped = if self.live { dropped } else { 0 };
        self.dropped += dropped;
        self.last_index = Some(index);
        self.last_frame = Some(now);
        self.next_no_frames = now + self.config.stall;
        self.backoff = self.config.backoff;
        self.delivered += 1;
        Ok(Some(FrameInfo {
            index,
            pts: pts.map(|p| Duration::from_nanos(p.nseconds())),
            capture: wall.checked_sub(age).unwrap_or(wall),
            capture_instant: now.checked_sub(age).unwrap_or(now),
            dropped,
            native: run.native_size,
            framerate: run.framerate,
            live: self.live,
        }))
    }

    /// At a file's end: it gave frames, and ended near the duration it declares (a truncated
    /// file's container often still declares the whole).
    fn check_complete(&self) -> Result<()> {
        if self.delivered + self.skipped == 0 {
            return Err(error(&self.what, "no video frame decoded: the file has no video stream GStreamer can decode, or is damaged"));
        }
        let frame =
            self.run.as_ref().and_then(|r| r.framerate).map_or(Duration::from_millis(100), |f| Duration::from_secs_f64(1.0 / f.max(1.0)));
        let decoded = self.delivered + self.skipped;
        if let Some(declared) = self.declared_frames.filter(|&n| n > decoded) {
            return Err(error(&self.what, format!("truncated: {decoded} frame(s) decoded, but the file's header declares {declared}")));
        }
        if let (Some(duration), Some(last)) = (self.duration, self.last_pts) {
            if last + frame * 3 + Duration::from_millis(100) < duration {
                return Err(error(
                    &self.what,
                    format!(
                        "truncated: decoding ended at {:.2} s, but the file declares {:.2} s ({} frame(s) decoded)",
                        last.as_secs_f64(),
                        duration.as_secs_f64(),
                        self.delivered + self.skipped
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The frame count an AVI file's main header declares (`avih`'s dwTotalFrames): avidemux replaces
/// a truncated file's duration with what its scan finds, so only the header still tells.
fn avi_declared_frames(path: &std::path::Path) -> Option<u64> {
    use std::io::Read;
    let mut head = [0u8; 64];
    std::fs::File::open(path).ok()?.read_exact(&mut head).ok()?;
    let ok = &head[0..4] == b"RIFF"
        && &head[8..12] == b"AVI "
        && &head[12..16] == b"LIST"
        && &head[20..24] == b"hdrl"
        && &head[24..28] == b"avih";
    // avih's body starts at 32: dwMicroSecPerFrame, dwMaxBytesPerSec, dwPaddingGranularity, dwFlags, dwTotalFrames.
    ok.then(|| u64::from(u32::from_le_bytes([head[48], head[49], head[50], head[51]]))).filter(|&n| n > 0)
}

/// GStreamer's message, and its debug detail where it says more.
fn describe_error(message: &str, debug: Option<&str>) -> String {
    match debug {
        Some(d) if !d.is_empty() => format!("{message} ({})", d.lines().last().unwrap_or(d).trim()),
        _ => message.to_string(),
    }
}
