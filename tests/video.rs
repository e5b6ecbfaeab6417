//! Video in (the `video` feature, docs/VIDEO.md), end to end through the CLI and the API: synth
//! frames encoded as H.264 (mp4) and MJPEG (avi) give the sites the PNGs give; an RTP/UDP stream
//! sent by gst-launch-1.0 is received live with its latency measured; a stream killed midway gives
//! `no-frames` and a clean exit; Ctrl-C closes every file; damaged files are errors, never hangs.
//!
//! A test that finds no GStreamer (or a plugin it needs) is skipped, saying why, unless
//! `SAFEUAV_REQUIRE_VIDEO=1` (CI), where it fails.
#![cfg(feature = "video")]

use safeuav::video::{Event, InputConfig, Source, VideoInput};
use serde_json::Value;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

mod common;

/// Counts allocations, for the frame loop's "nothing per frame". The count is of every thread (the
/// pad probe runs on GStreamer's streaming thread), so whatever else the test binary does at the
/// time must not allocate: each test takes [`serial`] first, and the tests' own helper threads are
/// [`uncounted`].
struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    // Const-initialised and without a destructor: reading it never allocates.
    static UNCOUNTED: Cell<bool> = const { Cell::new(false) };
}
fn count() {
    if !UNCOUNTED.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}
/// This thread's allocations are the test's, not the code under test's.
fn uncounted() {
    UNCOUNTED.with(|u| u.set(true));
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

const BIN: &str = env!("CARGO_BIN_EXE_safeuav");
const FRAMES: usize = 12;

/// One test at a time: each runs the nets on both cores, the live ones measure latency, and one
/// counts allocations. Taken first, before anything else a test does (the GStreamer check too: a
/// test checking beside the allocation count once added 3 to it in CI).
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/small-hvo.safetensors")
}

/// Whether GStreamer and every element the tests use are here; otherwise the test is skipped,
/// saying why, or fails where `SAFEUAV_REQUIRE_VIDEO=1`.
fn gstreamer_or_skip() -> bool {
    let need = [
        "multifilesrc",
        "pngdec",
        "videoconvert",
        "videoscale",
        "x264enc",
        "h264parse",
        "mp4mux",
        "matroskamux",
        "jpegenc",
        "avimux",
        "rtph264pay",
        "udpsink",
        "udpsrc",
        "rtpjitterbuffer",
        "rtph264depay",
        "avdec_h264",
        "decodebin",
        "appsink",
        "appsrc",
        "videotestsrc",
    ];
    let why = match safeuav::video::missing_elements(&need) {
        Ok(missing) if missing.is_empty() => match Command::new("gst-launch-1.0").arg("--version").output() {
            Ok(o) if o.status.success() => return true,
            _ => "gst-launch-1.0 does not run (gstreamer1.0-tools)".to_string(),
        },
        Ok(missing) => format!("GStreamer lacks {} (gstreamer1.0-plugins-base/-good/-bad/-ugly, gstreamer1.0-libav)", missing.join(", ")),
        Err(e) => e.to_string(),
    };
    assert!(std::env::var("SAFEUAV_REQUIRE_VIDEO").as_deref() != Ok("1"), "SAFEUAV_REQUIRE_VIDEO=1, but {why}");
    common::skipped(format_args!("{why}"));
    false
}

/// The shared fixture: synth frames with their cameras, and the same frames as an H.264 mp4 and an
/// MJPEG avi (made once per test run).
struct Clips {
    dir: PathBuf,
    mp4: PathBuf,
    avi: PathBuf,
}

fn clips() -> &'static Clips {
    static CLIPS: OnceLock<Clips> = OnceLock::new();
    CLIPS.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("video-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let data = dir.join("synth");
        let out =
            Command::new(BIN).args(["synth", "--count", &FRAMES.to_string(), "--size", "240x320", "--out"]).arg(&data).output().unwrap();
        assert!(out.status.success(), "synth: {}", String::from_utf8_lossy(&out.stderr));
        let frames = format!(
            "multifilesrc location={}/rgb/train_%06d.png index=0 stop-index={} caps=image/png,framerate=10/1 ! pngdec ! videoconvert",
            data.display(),
            FRAMES - 1
        );
        let mp4 = dir.join("clip.mp4");
        let avi = dir.join("clip.avi");
        // Broadcast quality (x264's quantizer 12, JPEG quality 95): "within decode error" is what a
        // good recording loses, not a starved one.
        gst(&format!(
            "{frames} ! x264enc pass=quant quantizer=12 key-int-max=10 ! h264parse ! mp4mux ! filesink location={}",
            mp4.display()
        ));
        gst(&format!("{frames} ! jpegenc quality=95 ! avimux ! filesink location={}", avi.display()));
        Clips { dir, mp4, avi }
    })
}

fn gst(pipeline: &str) {
    let out = Command::new("gst-launch-1.0").arg("-q").args(pipeline.split_whitespace()).output().unwrap();
    assert!(out.status.success(), "gst-launch-1.0 {pipeline}: {}", String::from_utf8_lossy(&out.stderr));
}

/// `safeuav ARGS`, killed (and the test failed) after `limit`: never a hang.
fn safeuav(args: &[&str], limit: Duration) -> Output {
    let child = Command::new(BIN).args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    wait_for(child, limit, &args.join(" "))
}

fn wait_for(mut child: Child, limit: Duration, what: &str) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!("safeuav {what}: still running after {limit:?} (a hang); stderr:\n{}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{}: {e}: {l}", path.display())))
        .collect()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Frame lines against frame lines: same statuses, same site counts, frame numbers in order, and
/// (with `within_px`) every site's centre within that of the PNG run's site of the same rank.
/// Without it the displacements are printed, not asserted: after a lossy codec the lander's
/// lower-ranked sites reorder where their scores are near-tied (measured on these clips: x264 at
/// quantizer 0 in 4:4:4, mean |error| 0.6 levels, still moves a best site 15 px on 1 frame of 12,
/// where the PNG's two best scores differ by 0.007), so a pixel tolerance there would test the
/// lander's sensitivity, not the video path; the lossless gst: form holds the video path exactly.
fn same_sites(video: &[Value], pngs: &[Value], within_px: Option<f64>, what: &str) {
    assert_eq!(video.len(), pngs.len(), "{what}: frame lines");
    let (mut worst, mut worst_first, mut moved) = (0.0f64, 0.0f64, 0usize);
    for (i, (v, p)) in video.iter().zip(pngs).enumerate() {
        assert_eq!(v["frame"], i, "{what}: frame numbers in order");
        assert_eq!(v["status"], p["status"], "{what}: frame {i}'s status");
        let (vs, ps) = (v["sites"].as_array().unwrap(), p["sites"].as_array().unwrap());
        assert_eq!(vs.len(), ps.len(), "{what}: frame {i}'s site count");
        for (rank, (a, b)) in vs.iter().zip(ps).enumerate() {
            let d = (a["x"].as_f64().unwrap() - b["x"].as_f64().unwrap()).hypot(a["y"].as_f64().unwrap() - b["y"].as_f64().unwrap());
            worst = worst.max(d);
            moved += usize::from(d > 2.0);
            if rank == 0 {
                worst_first = worst_first.max(d);
            }
            if let Some(px) = within_px {
                assert!(
                    d <= px,
                    "{what}: frame {i}: site at ({}, {}) from the video, ({}, {}) from the PNG",
                    a["x"],
                    a["y"],
                    b["x"],
                    b["y"]
                );
            }
        }
    }
    let sites: usize = video.iter().map(|v| v["sites"].as_array().unwrap().len()).sum();
    eprintln!(
        "{what}: {} frames, {sites} sites, same statuses and counts; best sites within {worst_first:.2} px, all within {worst:.2} px, {moved} of {sites} moved more than 2 px",
        video.len()
    );
}

#[test]
fn a_file_gives_the_sites_its_pngs_give() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    let m = model();
    let cameras = c.dir.join("synth/camera");
    let pngs_json = c.dir.join("pngs.jsonl");
    let mut args: Vec<String> = ["land", "--backend", "cpu", "--model"].iter().map(|s| s.to_string()).collect();
    args.extend([
        m.display().to_string(),
        "--camera".into(),
        cameras.display().to_string(),
        "--json".into(),
        pngs_json.display().to_string(),
    ]);
    for i in 0..FRAMES {
        args.push(c.dir.join(format!("synth/rgb/train_{i:06}.png")).display().to_string());
    }
    let o = safeuav(&args.iter().map(String::as_str).collect::<Vec<_>>(), Duration::from_secs(120));
    assert!(o.status.success(), "land on the PNGs: {}", stderr(&o));
    let pngs = lines(&pngs_json);
    // The PNGs themselves through a gst: pipeline: the whole video path (appsink, scaling and RGB
    // tail, frame order, the CLI loop) with nothing lossy in it gives exactly the same sites.
    let json = c.dir.join("lossless.jsonl");
    let frames = format!(
        "gst:multifilesrc location={}/rgb/train_%06d.png index=0 stop-index={} caps=image/png,framerate=10/1 ! pngdec ! videoconvert ! videoscale ! appsink",
        c.dir.join("synth").display(),
        FRAMES - 1
    );
    let o = safeuav(
        &[
            "land",
            "--backend",
            "cpu",
            "--model",
            m.to_str().unwrap(),
            "--camera",
            cameras.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
            "--stats-s",
            "0",
            "--video",
            &frames,
        ],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "land --video gst:...pngdec: {}", stderr(&o));
    same_sites(&lines(&json), &pngs, Some(0.0), "PNGs through gst:");
    for (clip, what) in [(&c.mp4, "H.264 mp4"), (&c.avi, "MJPEG avi")] {
        let json = c.dir.join(format!("{}.jsonl", clip.extension().unwrap().to_str().unwrap()));
        let annotated = c.dir.join(format!("annotated-{}.mkv", clip.extension().unwrap().to_str().unwrap()));
        let out_dir = c.dir.join(format!("out-{}", clip.extension().unwrap().to_str().unwrap()));
        let o = safeuav(
            &[
                "land",
                "--backend",
                "cpu",
                "--model",
                m.to_str().unwrap(),
                "--camera",
                cameras.to_str().unwrap(),
                "--json",
                json.to_str().unwrap(),
                "--video",
                clip.to_str().unwrap(),
                "--out-video",
                annotated.to_str().unwrap(),
                "--out",
                out_dir.to_str().unwrap(),
                "--stats-s",
                "0",
            ],
            Duration::from_secs(120),
        );
        let err = stderr(&o);
        assert!(o.status.success(), "land --video {what}: {err}");
        eprintln!("{what}: {}", err.lines().filter(|l| l.starts_with("video summary")).collect::<Vec<_>>().join(""));
        assert!(err.contains(&format!("video summary: {FRAMES} frame(s)")) && err.contains("ended: the end of the file"), "{err}");
        let video = lines(&json);
        same_sites(&video, &pngs, None, what);
        for v in &video {
            assert!(v["latency_ms"].as_f64().unwrap() >= 0.0 && v["capture_unix_s"].as_f64().unwrap() > 1.6e9, "{v}");
            assert_eq!(v["dropped"], 0, "a file drops nothing");
        }
        // The annotated stream holds every frame, and the overlays and summary are there.
        assert_eq!(count_frames(&annotated), FRAMES, "{}", annotated.display());
        assert!(out_dir.join("frame-000000.land.png").is_file() && out_dir.join(format!("frame-{:06}.land.png", FRAMES - 1)).is_file());
        assert!(out_dir.join("summary.png").is_file());
    }
    // --every 4: frames 0, 4, 8, with their own cameras (the folder's i-th file for frame i).
    let json = c.dir.join("every.jsonl");
    let o = safeuav(
        &[
            "land",
            "--backend",
            "cpu",
            "--model",
            m.to_str().unwrap(),
            "--camera",
            cameras.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
            "--video",
            c.mp4.to_str().unwrap(),
            "--every",
            "4",
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let every = lines(&json);
    assert_eq!(every.iter().map(|v| v["frame"].as_u64().unwrap()).collect::<Vec<_>>(), [0, 4, 8]);
    for v in &every {
        let i = v["frame"].as_u64().unwrap() as usize;
        assert_eq!(v["status"], pngs[i]["status"]);
        assert_eq!(v["sites"].as_array().unwrap().len(), pngs[i]["sites"].as_array().unwrap().len(), "frame {i}");
    }
    // infer --video: the class pictures of every frame and a JSON line each.
    let out_dir = c.dir.join("infer");
    let json = c.dir.join("infer.jsonl");
    let o = safeuav(
        &[
            "infer",
            "--backend",
            "cpu",
            "--model",
            m.to_str().unwrap(),
            "--video",
            c.avi.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(lines(&json).len(), FRAMES);
    assert!(out_dir.join("frame-000000.hvo.png").is_file() && out_dir.join(format!("frame-{:06}.overlay.png", FRAMES - 1)).is_file());
}

/// Frames in a video file, through the API.
fn count_frames(path: &Path) -> usize {
    let mut input = VideoInput::open(&Source::File(path.into()), &InputConfig { size: (240, 320), ..Default::default() }).unwrap();
    let mut rgb = vec![0u8; 240 * 320 * 3];
    let stop = AtomicBool::new(false);
    let mut n = 0;
    loop {
        match input.next(&mut rgb, &stop).unwrap() {
            Event::Frame(_) => n += 1,
            Event::End(_) => return n,
            Event::NoFrames(_) => panic!("a file never stalls"),
        }
    }
}

#[test]
fn the_api_gives_frames_in_order_at_the_nets_size_without_allocating() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    // Sources parse from what --video takes.
    assert_eq!(Source::parse("udp://0.0.0.0:5600").unwrap(), Source::Udp { host: "0.0.0.0".into(), port: 5600 });
    assert_eq!(Source::parse("udp://[::1]:5600").unwrap(), Source::Udp { host: "::1".into(), port: 5600 });
    assert_eq!(Source::parse("v4l2:///dev/video0").unwrap(), Source::V4l2("/dev/video0".into()));
    assert_eq!(Source::parse("rtsp://cam.local:8554/main").unwrap(), Source::Rtsp("rtsp://cam.local:8554/main".into()));
    assert_eq!(Source::parse("flight.mp4").unwrap(), Source::File("flight.mp4".into()));
    assert!(matches!(Source::parse("gst:videotestsrc ! appsink").unwrap(), Source::Pipeline(_)));
    for bad in ["udp://127.0.0.1", "udp://127.0.0.1:0", "udp://:5600", "v4l2://video0", "http://example.com/a.mp4", "gst:", ""] {
        assert!(Source::parse(bad).is_err(), "{bad} parsed");
    }
    // Every 3rd frame of the mp4, the PNG's pixels within decode error, and no allocation per frame.
    let (h, w) = (240, 320);
    let mut input = VideoInput::open(&Source::File(c.mp4.clone()), &InputConfig { size: (h, w), every: 3, ..Default::default() }).unwrap();
    assert!(!input.is_live());
    let mut rgb = vec![0u8; h * w * 3];
    let stop = AtomicBool::new(false);
    let mut seen = Vec::new();
    let mut counted = None;
    loop {
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let event = input.next(&mut rgb, &stop).unwrap();
        let allocated = ALLOCATIONS.load(Ordering::Relaxed) - before;
        match event {
            Event::Frame(f) => {
                assert_eq!((f.native, f.live, f.dropped), (Some((h, w)), false, 0));
                assert!(f.capture_instant.elapsed() < Duration::from_secs(5));
                let png = image::open(c.dir.join(format!("synth/rgb/train_{:06}.png", f.index))).unwrap().into_rgb8();
                let mean_abs = png.as_raw().iter().zip(&rgb).map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs() as f64).sum::<f64>()
                    / rgb.len() as f64;
                let mse =
                    png.as_raw().iter().zip(&rgb).map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2)).sum::<f64>() / rgb.len() as f64;
                let psnr = 10.0 * (255.0f64 * 255.0 / mse.max(1e-9)).log10();
                // x264 at quantizer 12 (4:2:0) measured 43-45 dB, mean |error| 1.0-1.4 levels.
                assert!(mean_abs < 2.0 && psnr >= 40.0, "frame {}: mean |PNG - decoded| = {mean_abs:.2}, PSNR {psnr:.1} dB", f.index);
                if !seen.is_empty() {
                    *counted.get_or_insert(0) += allocated;
                }
                seen.push(f.index);
            }
            Event::End(_) => break,
            Event::NoFrames(_) => panic!("a file never stalls"),
        }
    }
    assert_eq!(seen, [0, 3, 6, 9]);
    assert_eq!(input.counts().skipped, 8);
    assert_eq!(counted, Some(0), "Rust allocations in VideoInput::next after the first frame");
}

/// A free UDP port on the loopback.
fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// gst-launch-1.0 sending the synth frames, upscaled to 640x480 at 30 frames/s, as RTP H.264 to
/// 127.0.0.1:port, looping until killed.
fn sender(port: u16) -> Child {
    let c = clips();
    let desc = format!(
        "multifilesrc location={}/synth/rgb/train_%06d.png index=0 stop-index={} loop=true caps=image/png,framerate=30/1 ! pngdec ! videoconvert ! videoscale ! \
         video/x-raw,width=640,height=480 ! x264enc tune=zerolatency speed-preset=ultrafast key-int-max=30 ! rtph264pay config-interval=1 pt=96 ! \
         udpsink host=127.0.0.1 port={port}",
        c.dir.display(),
        FRAMES - 1
    );
    Command::new("gst-launch-1.0").arg("-q").args(desc.split_whitespace()).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap()
}

/// `land --video udp://127.0.0.1:PORT ...`, started, and the time it said it was receiving.
fn receiver(port: u16, extra: &[&str]) -> Child {
    let m = model();
    let src = format!("udp://127.0.0.1:{port}");
    let mut child = Command::new(BIN)
        .args(["land", "--backend", "cpu", "--model", m.to_str().unwrap(), "--video", &src])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it listens (the models load first), keeping what it printed for later.
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        uncounted();
        let mut said = String::new();
        for line in BufReader::new(stderr).lines().map_while(|l| l.ok()) {
            if line.starts_with("landing on") {
                let _ = tx.send(());
            }
            said += &line;
            said += "\n";
        }
        RECEIVER_STDERR.lock().unwrap().push_str(&said);
    });
    rx.recv_timeout(Duration::from_secs(60)).expect("the receiver never started");
    child
}

static RECEIVER_STDERR: Mutex<String> = Mutex::new(String::new());

fn receiver_stderr() -> String {
    std::thread::sleep(Duration::from_millis(200));
    std::mem::take(&mut *RECEIVER_STDERR.lock().unwrap())
}

fn wait_exit(mut child: Child, limit: Duration, what: &str) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{what}: still running after {limit:?}; stderr:\n{}", receiver_stderr());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn frame_lines(json: &[Value]) -> Vec<&Value> {
    json.iter().filter(|v| v["status"] != "no-frames").collect()
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((p / 100.0 * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

#[test]
fn an_rtp_stream_is_received_live_with_its_latency() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    let port = free_port();
    let json = c.dir.join("live.jsonl");
    let rx = receiver(port, &["--json", json.to_str().unwrap(), "--max-frames", "60", "--give-up-s", "20", "--stats-s", "1"]);
    let started = std::time::SystemTime::now();
    let mut tx = sender(port);
    let status = wait_exit(rx, Duration::from_secs(60), "the receiver");
    let _ = tx.kill();
    let _ = tx.wait();
    let err = receiver_stderr();
    assert!(status.success(), "{err}");
    eprintln!("{}", err.lines().filter(|l| l.starts_with("video")).collect::<Vec<_>>().join("\n"));
    let all = lines(&json);
    let frames = frame_lines(&all);
    assert_eq!(frames.len(), 60, "{err}");
    let t0 = started.duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    let mut latency: Vec<f64> = Vec::new();
    let mut last = None;
    for f in &frames {
        let index = f["frame"].as_u64().unwrap();
        assert!(last.is_none_or(|l| index > l), "frame numbers grow: {index} after {last:?}");
        last = Some(index);
        let capture = f["capture_unix_s"].as_f64().unwrap();
        assert!(capture > t0 - 1.0 && capture < t0 + 60.0, "capture time {capture} outside the run (from {t0})");
        latency.push(f["latency_ms"].as_f64().unwrap());
    }
    let dropped: u64 = frames.iter().map(|f| f["dropped"].as_u64().unwrap()).sum();
    let (p50, p99) = (percentile(&mut latency, 50.0), percentile(&mut latency, 99.0));
    eprintln!("live: 60 frames, {dropped} dropped, latency p50 {p50:.1} ms p99 {p99:.1} ms (from the JSON lines)");
    assert!(latency[0] > 0.0 && p50 < 1000.0, "latency p50 {p50} ms: frames are not taken newest first");
    assert!(err.contains("video summary: 60 frame(s)") && err.contains(&format!("{dropped} dropped")), "{err}");
}

#[test]
fn a_stream_killed_midway_gives_no_frames_then_a_clean_exit() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    let port = free_port();
    let json = c.dir.join("killed.jsonl");
    let rx = receiver(port, &["--json", json.to_str().unwrap(), "--no-frames-ms", "500", "--give-up-s", "3"]);
    let mut tx = sender(port);
    // Until the receiver has decided on 15 frames, then the sender dies.
    let start = Instant::now();
    while std::fs::read_to_string(&json).map_or(0, |t| t.lines().filter(|l| l.contains("\"latency_ms\"")).count()) < 15 {
        assert!(start.elapsed() < Duration::from_secs(30), "no frames received: {}", receiver_stderr());
        std::thread::sleep(Duration::from_millis(50));
    }
    tx.kill().unwrap();
    tx.wait().unwrap();
    let killed = Instant::now();
    let status = wait_exit(rx, Duration::from_secs(20), "the receiver after the stream died");
    let err = receiver_stderr();
    assert!(status.success(), "{err}");
    assert!(killed.elapsed() < Duration::from_secs(10), "gave up after {:?}", killed.elapsed());
    let all = lines(&json);
    let first_gap = all.iter().position(|v| v["status"] == "no-frames").unwrap_or_else(|| panic!("no no-frames line: {err}"));
    assert!(first_gap >= 15);
    // After the stream stopped: only no-frames lines, with no site, about every 500 ms.
    let gaps = &all[first_gap..];
    for g in gaps {
        assert_eq!(g["status"], "no-frames", "a frame after the stream died: {g}");
        assert_eq!(g["sites"].as_array().unwrap().len(), 0);
        assert!(g["since_frame_s"].as_f64().unwrap() >= 0.5);
    }
    assert!((3..=8).contains(&gaps.len()), "{} no-frames lines in 3 s at 500 ms", gaps.len());
    assert!(gaps.last().unwrap()["reconnects"].as_u64().unwrap() >= 1, "never reconnected");
    assert!(err.contains("gave up (--give-up-s)") && err.contains("video summary:"), "{err}");
    eprintln!(
        "killed: {} frame lines, then {} no-frames lines; {}",
        first_gap,
        gaps.len(),
        err.lines().find(|l| l.starts_with("video summary")).unwrap_or("")
    );
}

#[test]
fn ctrl_c_gives_the_summary_and_closes_every_file() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    let port = free_port();
    let json = c.dir.join("sigint.jsonl");
    let annotated = c.dir.join("sigint.mkv");
    let rx = receiver(port, &["--json", json.to_str().unwrap(), "--out-video", annotated.to_str().unwrap()]);
    let mut tx = sender(port);
    let start = Instant::now();
    while std::fs::read_to_string(&json).map_or(0, |t| t.lines().count()) < 20 {
        assert!(start.elapsed() < Duration::from_secs(30), "no frames received: {}", receiver_stderr());
        std::thread::sleep(Duration::from_millis(50));
    }
    // SAFETY: a signal to the child this test started.
    assert_eq!(unsafe { libc::kill(rx.id() as libc::pid_t, libc::SIGINT) }, 0);
    let status = wait_exit(rx, Duration::from_secs(20), "the receiver after Ctrl-C");
    let _ = tx.kill();
    let _ = tx.wait();
    let err = receiver_stderr();
    assert!(status.success(), "{err}");
    assert!(err.contains("ended: stopped (Ctrl-C)"), "{err}");
    let all = lines(&json);
    let frames = frame_lines(&all).len();
    let annotated_frames = count_frames(&annotated);
    assert_eq!(annotated_frames, frames, "the annotated stream holds every frame decided");
    eprintln!("Ctrl-C after {frames} frames: JSON whole, {} holds {annotated_frames} frames", annotated.display());
}

#[test]
fn damaged_files_are_clear_errors_never_hangs() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    let m = model();
    let damaged = c.dir.join("damaged");
    std::fs::create_dir_all(&damaged).unwrap();
    let mut cases: Vec<(PathBuf, &str)> = Vec::new();
    let junk = damaged.join("junk.mp4");
    std::fs::write(&junk, (0..200_000u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8).collect::<Vec<_>>()).unwrap();
    cases.push((junk, "cannot decode"));
    let empty = damaged.join("empty.mkv");
    std::fs::write(&empty, b"").unwrap();
    cases.push((empty, "cannot decode"));
    for clip in [&c.mp4, &c.avi, &clip_mkv()] {
        let bytes = std::fs::read(clip).unwrap();
        let cut = damaged.join(format!("truncated.{}", clip.extension().unwrap().to_str().unwrap()));
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        cases.push((cut, ""));
    }
    cases.push((damaged.join("missing.mp4"), "No such file"));
    for (file, says) in &cases {
        let start = Instant::now();
        let o = safeuav(
            &["land", "--backend", "cpu", "--model", m.to_str().unwrap(), "--video", file.to_str().unwrap(), "--stats-s", "0"],
            Duration::from_secs(30),
        );
        let err = stderr(&o);
        let last = err.lines().last().unwrap_or("");
        eprintln!("{} ({:.1} s): {last}", file.file_name().unwrap().to_str().unwrap(), start.elapsed().as_secs_f64());
        assert!(!o.status.success(), "{}: exit 0\n{err}", file.display());
        assert!(last.starts_with("error: ") && last.contains(file.to_str().unwrap()) && last.contains(says), "{}: {last}", file.display());
    }
}

/// The mp4's frames in Matroska (whose truncation keeps the declared duration).
fn clip_mkv() -> PathBuf {
    let c = clips();
    let mkv = c.dir.join("clip.mkv");
    if !mkv.exists() {
        gst(&format!("filesrc location={} ! qtdemux ! h264parse ! matroskamux ! filesink location={}", c.mp4.display(), mkv.display()));
    }
    mkv
}

#[test]
fn pipeline_and_camera_forms() {
    let _serial = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let c = clips();
    let m = model();
    // gst:...appsink: any pipeline GStreamer builds (here a test picture at 640x480, scaled).
    let json = c.dir.join("gst.jsonl");
    let o = safeuav(
        &[
            "land", "--backend", "cpu", "--model", m.to_str().unwrap(), "--json", json.to_str().unwrap(), "--stats-s", "0", "--video",
            "gst:videotestsrc num-buffers=6 pattern=smpte ! video/x-raw,width=640,height=480,framerate=30/1 ! videoconvert ! videoscale ! appsink",
        ],
        Duration::from_secs(60),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(lines(&json).len(), 6);
    // A pipeline without an appsink, and a camera that is not there: errors that say so, at once.
    let o = safeuav(
        &["land", "--backend", "cpu", "--model", m.to_str().unwrap(), "--video", "gst:videotestsrc ! fakesink"],
        Duration::from_secs(30),
    );
    assert!(!o.status.success() && stderr(&o).contains("no appsink"), "{}", stderr(&o));
    let o = safeuav(
        &["land", "--backend", "cpu", "--model", m.to_str().unwrap(), "--video", "v4l2:///dev/video-none"],
        Duration::from_secs(30),
    );
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains("v4l2:///dev/video-none") && err.contains("cannot start"), "{err}");
    eprintln!("v4l2 without the device: {}", err.lines().last().unwrap_or(""));
    // --video and image files together are refused; --every without --video too.
    let o = safeuav(&["land", "--model", m.to_str().unwrap(), "--video", c.mp4.to_str().unwrap(), "a.png"], Duration::from_secs(30));
    assert!(!o.status.success());
    let o = safeuav(&["land", "--model", m.to_str().unwrap(), "--every", "2", "a.png"], Duration::from_secs(30));
    assert!(!o.status.success());
}

/// MAVLink from a video: `land --video clip.avi --mavlink udpout:...` against the pymavlink peer
/// (`tools/mavlink/peer.py --video`: the same checks as over PNG frames — confirmed sites only,
/// PX4's local-NED target against the scene's true ground point, TIMESYNC-mapped capture times,
/// absurd and stale vehicle state). Needs the MAVLink peer's venv (`.ci/run` makes it).
#[test]
fn the_mavlink_link_over_a_video_file() {
    let _one = serial();
    if !gstreamer_or_skip() {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let py = root.join("target/pyv/bin/python");
    let has_peer = Command::new(&py).args(["-c", "import pymavlink"]).output().is_ok_and(|o| o.status.success());
    if !has_peer {
        assert!(
            std::env::var("SAFEUAV_REQUIRE_VIDEO").as_deref() != Ok("1"),
            "SAFEUAV_REQUIRE_VIDEO=1, but {} has no pymavlink",
            py.display()
        );
        common::skipped(format_args!(
            "no pymavlink at {} (python3 -m venv target/pyv && target/pyv/bin/pip install pymavlink)",
            py.display()
        ));
        return;
    }
    let work = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mavlink-video-{}", std::process::id()));
    let out = Command::new(&py)
        .arg(root.join("tools/mavlink/peer.py"))
        .args(["--autopilot", "px4", "--transport", "udpout", "--video", "--safeuav", BIN, "--work"])
        .arg(&work)
        .arg("--model")
        .arg(model())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains(" passed, 0 failed"), "the peer's checks failed:\n{text}{}", stderr(&out));
    assert!(text.contains("as an MJPEG AVI"), "{text}");
    let _ = std::fs::remove_dir_all(work);
}
