//! `--video SRC` for `land` and `infer` (the `video` feature; docs/VIDEO.md): the flags, the frame
//! loop's bookkeeping (Ctrl-C, figures, the live summary line) and the JSON fields every frame
//! line carries. The commands' own parts are in land/video.rs and infer/video.rs.

#[cfg(feature = "video")]
pub use with::*;

/// Without the feature, `--video` is a usage error that says how to get it.
#[cfg(not(feature = "video"))]
#[derive(clap::Args, Debug)]
pub struct VideoArgs {
    /// Frames from a video file, rtsp://..., udp://HOST:PORT (RTP H.264), v4l2:///dev/videoN or
    /// gst:PIPELINE ! appsink, instead of image files (needs a safeuav built with --features video).
    #[arg(long, value_parser = no_video)]
    pub video: Option<String>,
}

#[cfg(not(feature = "video"))]
fn no_video(_: &str) -> std::result::Result<String, String> {
    Err("this safeuav was built without video support: build it with `cargo build --release --features video` (needs GStreamer's development files; docs/VIDEO.md)".into())
}

#[cfg(feature = "video")]
mod with {
    use crate::cli::note;
    use safeuav::video::{CpuSplit, EndReason, Event, FrameInfo, InputConfig, LatencyStats, NoFrames, Source, VideoInput};
    use safeuav::{Error, Result};
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::{Duration, Instant, SystemTime};

    /// `--video SRC` and the flags of a video run.
    #[derive(clap::Args, Debug)]
    pub struct VideoArgs {
        /// Frames from a video source instead of image files: a video file (mp4, mkv, avi, ...),
        /// rtsp://..., udp://HOST:PORT (RTP H.264), v4l2:///dev/videoN, or gst:PIPELINE ending in
        /// `videoconvert ! videoscale ! appsink` (docs/VIDEO.md). Live sources give the newest frame.
        #[arg(long, value_name = "SRC")]
        pub video: Option<String>,
        /// A file: run every Nth frame (the others are decoded and skipped). A live source (always
        /// the newest frame): write the --out pictures of every Nth frame.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..), requires = "video")]
        pub every: u64,
        /// The annotated stream: .mkv, .mp4/.mov (H.264) or .avi (MJPEG).
        #[arg(long, value_name = "FILE", requires = "video")]
        pub out_video: Option<PathBuf>,
        /// A live source that gives no frame for this long: a `no-frames` status line (again each
        /// time as long passes), the tracks dropped, and the source reconnected with backoff.
        #[arg(long, default_value_t = 1000, value_name = "MS", requires = "video")]
        pub no_frames_ms: u64,
        /// A live source that gives no frame for this long: the run ends (with its summary);
        /// without it, a live run goes on until Ctrl-C.
        #[arg(long, value_name = "SECONDS", requires = "video")]
        pub give_up_s: Option<f64>,
        /// Stop after this many frames.
        #[arg(long, value_name = "N", requires = "video")]
        pub max_frames: Option<u64>,
        /// RTP sources (udp://, rtsp://): the jitter buffer's latency in milliseconds (waits for late
        /// or reordered packets; adds to every frame's latency).
        #[arg(long, default_value_t = 50, value_name = "MS", requires = "video")]
        pub jitter_ms: u32,
        /// A summary line on stderr (frames/s, dropped, latency p50/p99) every this many seconds
        /// of a run; 0: only the final one.
        #[arg(long, default_value_t = 5.0, value_name = "SECONDS", requires = "video")]
        pub stats_s: f64,
    }

    static STOP: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_signal(_: libc::c_int) {
        STOP.store(true, Ordering::Relaxed);
    }

    /// Ctrl-C (and SIGTERM) set the stop flag: the run ends after the frame in hand, with its
    /// summary and every file closed. A second Ctrl-C ends the process at once.
    fn stop_on_signals() -> &'static AtomicBool {
        // SAFETY: the handler only stores to an atomic; SA_RESETHAND gives the next signal its default.
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            action.sa_flags = libc::SA_RESETHAND;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
            libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
        }
        &STOP
    }

    /// What the loop gives the command.
    pub enum Next {
        Frame(FrameInfo),
        NoFrames(NoFrames),
        /// The end, in words (for the summary).
        End(String),
    }

    /// The input and the run's figures.
    pub struct Loop {
        pub input: VideoInput,
        stop: &'static AtomicBool,
        every: u64,
        max_frames: Option<u64>,
        stats_every: Option<Duration>,
        latency: LatencyStats,
        started: Instant,
        cpu0: Option<CpuSplit>,
        /// The last summary line: when, frames and latencies by then, CPU split then.
        line_at: Instant,
        line_frames: u64,
        line_latency: usize,
        line_dropped: u64,
        line_cpu: Option<CpuSplit>,
        frames: u64,
        no_frames: u64,
        infer_ms: f64,
    }

    impl Loop {
        /// Opens `--video`'s source at the nets' size.
        pub fn open(args: &VideoArgs, size: (usize, usize)) -> Result<Loop> {
            let src = args.video.as_deref().ok_or_else(|| Error::InvalidArgument("no --video".into()))?;
            let source = Source::parse(src)?;
            let bad = |m: String| Error::InvalidArgument(m);
            if !(args.stats_s.is_finite() && args.stats_s >= 0.0) {
                return Err(bad(format!("--stats-s {}: expected 0 or more seconds", args.stats_s)));
            }
            let give_up = match args.give_up_s {
                Some(s) if !(s.is_finite() && s > 0.0) => {
                    return Err(bad(format!("--give-up-s {s}: expected a positive number of seconds")))
                }
                s => s.map(Duration::from_secs_f64),
            };
            if args.no_frames_ms < 50 {
                return Err(bad(format!("--no-frames-ms {}: at least 50", args.no_frames_ms)));
            }
            let config = InputConfig {
                size,
                every: if source.is_live() == Some(true) { 1 } else { args.every },
                stall: Duration::from_millis(args.no_frames_ms),
                give_up,
                jitter_ms: args.jitter_ms,
                ..Default::default()
            };
            let stop = stop_on_signals();
            let input = VideoInput::open(&source, &config)?;
            let now = Instant::now();
            let cpu0 = CpuSplit::now();
            Ok(Loop {
                every: args.every,
                max_frames: args.max_frames,
                stats_every: (args.stats_s > 0.0).then(|| Duration::from_secs_f64(args.stats_s)),
                latency: LatencyStats::with_capacity(1 << 16),
                started: now,
                cpu0,
                line_at: now,
                line_frames: 0,
                line_latency: 0,
                line_dropped: 0,
                line_cpu: cpu0,
                frames: 0,
                no_frames: 0,
                infer_ms: 0.0,
                input,
                stop,
            })
        }

        /// The next frame (into `rgb`), stall or end; prints the summary line when it is due.
        pub fn next(&mut self, rgb: &mut [u8]) -> Result<Next> {
            if self.max_frames.is_some_and(|m| self.frames >= m) {
                return Ok(Next::End(format!("{} frame(s), as --max-frames asked", self.frames)));
            }
            let event = self.input.next(rgb, self.stop)?;
            if let Some(every) = self.stats_every {
                if self.line_at.elapsed() >= every {
                    note!("{}", self.line(false));
                }
            }
            Ok(match event {
                Event::Frame(f) => Next::Frame(f),
                Event::NoFrames(n) => {
                    self.no_frames += 1;
                    Next::NoFrames(n)
                }
                Event::End(EndReason::Eos) => Next::End("the end of the file".into()),
                Event::End(EndReason::GaveUp(d)) => Next::End(format!("no frame for {:.1} s: gave up (--give-up-s)", d.as_secs_f64())),
                Event::End(EndReason::Stopped) => Next::End("stopped (Ctrl-C)".into()),
            })
        }

        /// Whether a frame's pictures go to --out: every frame of a file that ran (a file's
        /// --every already chose them), every Nth frame of a live source.
        pub fn keep_picture(&self, f: &FrameInfo) -> bool {
            !f.live || self.frames.is_multiple_of(self.every)
        }

        /// A frame's decision is out: its latency and the nets' time.
        pub fn done(&mut self, latency_ms: f64, infer_ms: f64) {
            self.latency.push(latency_ms as f32);
            self.infer_ms += infer_ms;
            self.frames += 1;
        }

        /// When the loop started (the origin of a live stream's annotated timestamps).
        pub fn started(&self) -> Instant {
            self.started
        }

        /// The summary line: since the last one (`final_ = false`) or over the run.
        pub fn line(&mut self, final_: bool) -> String {
            let now = Instant::now();
            let counts = self.input.counts();
            let cpu = CpuSplit::now();
            let (since, frames, from, dropped, cpu_from) = if final_ {
                (self.started, self.frames, 0, counts.dropped, self.cpu0)
            } else {
                (self.line_at, self.frames - self.line_frames, self.line_latency, counts.dropped - self.line_dropped, self.line_cpu)
            };
            let secs = (now - since).as_secs_f64().max(1e-9);
            let lat = self
                .latency
                .percentiles(from, [50.0, 99.0])
                .map_or("latency -".into(), |[p50, p99]| format!("latency p50 {p50:.1} ms p99 {p99:.1} ms"));
            let share = match (cpu, cpu_from) {
                (Some(c), Some(f)) => c.since(&f).others_share().map_or(String::new(), |s| format!(", decode {:.0}% of CPU", s * 100.0)),
                _ => String::new(),
            };
            let nets = if frames > 0 && final_ { format!(", nets {:.1} ms/frame", self.infer_ms / frames as f64) } else { String::new() };
            let mut extra = String::new();
            if counts.skipped > 0 {
                extra += &format!(", {} skipped (--every)", counts.skipped);
            }
            if counts.reconnects > 0 || self.no_frames > 0 {
                extra += &format!(", {} no-frames status(es), {} reconnect(s)", self.no_frames, counts.reconnects);
            }
            if counts.warnings > 0 {
                extra += &format!(", {} GStreamer warning(s) (last: {})", counts.warnings, self.input.last_warning().unwrap_or(""));
            }
            self.line_at = now;
            self.line_frames = self.frames;
            self.line_latency = self.latency.len();
            self.line_dropped = counts.dropped;
            self.line_cpu = cpu;
            format!(
                "video{}: {frames} frame(s) in {secs:.1} s ({:.1} frames/s), {dropped} dropped, {lat}{share}{nets}{extra}",
                if final_ { " summary" } else { "" },
                frames as f64 / secs
            )
        }
    }

    /// Seconds since the Unix epoch.
    fn unix_s(t: SystemTime) -> f64 {
        t.duration_since(SystemTime::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
    }

    fn round3(v: f64) -> serde_json::Value {
        serde_json::json!((v * 1000.0).round() / 1000.0)
    }

    /// The fields every frame's JSON line carries: `frame` (its number in the stream), `pts_s`,
    /// `capture_unix_s`, `latency_ms` (capture to decision) and `dropped` (since the line before).
    pub fn frame_fields(line: &mut serde_json::Value, f: &FrameInfo, latency_ms: f64) {
        line["frame"] = serde_json::json!(f.index);
        line["pts_s"] = f.pts.map_or(serde_json::Value::Null, |p| serde_json::json!((p.as_secs_f64() * 1e6).round() / 1e6));
        line["capture_unix_s"] = serde_json::json!((unix_s(f.capture) * 1e6).round() / 1e6);
        line["latency_ms"] = round3(latency_ms);
        line["dropped"] = serde_json::json!(f.dropped);
    }

    /// A `no-frames` line: no frame for a while, so no site stands.
    pub fn no_frames_line(n: &NoFrames) -> serde_json::Value {
        serde_json::json!({
            "frame": null, "status": "no-frames", "sites": [], "reason": "no-frames",
            "reason_detail": format!("no frame from the source for {:.1} s", n.since.as_secs_f64()),
            "time_unix_s": (unix_s(SystemTime::now()) * 1e6).round() / 1e6,
            "since_frame_s": round3(n.since.as_secs_f64()), "reconnects": n.reconnects, "error": n.error,
        })
    }

    /// The stdout line of a `no-frames` status.
    pub fn describe_no_frames(n: &NoFrames) -> String {
        let error = n.error.as_deref().map_or(String::new(), |e| format!("; last error: {e}"));
        format!("no-frames: nothing from the source for {:.1} s ({} reconnect(s) so far{error})", n.since.as_secs_f64(), n.reconnects)
    }

    /// The name pictures of frame `index` take in --out.
    pub fn stem(index: u64) -> String {
        format!("frame-{index:06}")
    }
}
