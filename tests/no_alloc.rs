//! The frame loop allocates nothing: a counting global allocator around many runs after the engine
//! is built (and warmed by one run). On the GPU the engine itself allocates nothing per frame, but
//! wgpu 30 does inside its calls (command encoder, pass, submit, the map callback): that test pins
//! the count per frame as bounded and every byte freed again, so nothing grows over a flight.

use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Error, Input, Model, Output};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

mod common;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static LIVE_BYTES: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(layout.size(), Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        LIVE_BYTES.fetch_add(new_size, Ordering::Relaxed);
        LIVE_BYTES.fetch_sub(layout.size(), Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The counters are global: the two tests must not run at the same time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn allocations_in(runs: usize, engine: &mut Engine, rgb: &[u8], out: &mut [f32], classes: &mut [u8]) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for i in 0..runs {
        if i % 2 == 0 {
            engine.run_rgb8(rgb, 24 * 3, out).unwrap();
        } else {
            engine.infer(Input::Rgb8 { data: rgb, row_stride: 24 * 3 }, Output::Classes(classes)).unwrap();
        }
    }
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

fn setup(backend: Backend) -> Option<(Engine, Vec<u8>, Vec<f32>, Vec<u8>)> {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 4, DType::F32).unwrap();
    let config = EngineConfig { height: 16, width: 24, backend, ..Default::default() };
    let engine = match Engine::new(&model, &config) {
        Ok(e) => e,
        Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
            common::skipped(format_args!("{why}"));
            return None;
        }
        Err(e) => panic!("{e}"),
    };
    Some((engine, (0..16 * 24 * 3).map(|i| (i * 7 % 256) as u8).collect(), vec![0.0; 16 * 24 * 3], vec![0; 16 * 24]))
}

#[test]
fn cpu_frame_loops_allocate_nothing() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    for backend in [Backend::Cpu, Backend::Reference] {
        let (mut e, rgb, mut out, mut classes) = setup(backend).unwrap();
        allocations_in(2, &mut e, &rgb, &mut out, &mut classes);
        let n = allocations_in(200, &mut e, &rgb, &mut out, &mut classes);
        assert_eq!(n, 0, "{n} allocations in 200 runs on {}", e.device());
    }
}

#[test]
fn gpu_frame_loop_allocations_are_bounded_and_freed() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let Some((mut e, rgb, mut out, mut classes)) = setup(Backend::Gpu) else { return };
    // wgpu's internal vectors reach their steady size within the first few hundred frames, but a
    // capacity can still double once later (a high-water mark that depends on timing: seen once in
    // CI as +10 KiB after 1,000 frames). A leak grows in every window; a high-water mark does not:
    // the heap must come to rest (two windows in a row without growth) and stay within 64 KiB.
    allocations_in(1000, &mut e, &rgb, &mut out, &mut classes);
    let start = LIVE_BYTES.load(Ordering::Relaxed) as i64;
    let first = allocations_in(200, &mut e, &rgb, &mut out, &mut classes);
    let second = allocations_in(200, &mut e, &rgb, &mut out, &mut classes);
    assert!(first <= 200 * 250 && second <= first + 200, "allocations per run grow: {first} then {second}");
    let (mut quiet, mut windows, mut last) = (0, 2, LIVE_BYTES.load(Ordering::Relaxed) as i64);
    let mut grew = vec![last - start];
    while quiet < 2 && windows < 12 {
        allocations_in(200, &mut e, &rgb, &mut out, &mut classes);
        let now = LIVE_BYTES.load(Ordering::Relaxed) as i64;
        quiet = if now > last { 0 } else { quiet + 1 };
        grew.push(now - last);
        last = now;
        windows += 1;
    }
    eprintln!("wgpu allocations: {first} then {second} in 200 runs; live-byte growth per 200-run window: {grew:?}");
    assert!(quiet >= 2, "the heap kept growing over {windows} windows of 200 runs: {grew:?}");
    assert!(last - start <= 64 << 10, "live heap grew by {} bytes", last - start);
}

/// Landing sites on a synth frame (true classes as soft probabilities): single frames with a pose,
/// with depth, and the tracker with and without a homography allocate nothing once built.
#[test]
fn landing_allocates_nothing_per_frame() {
    use safeuav::landing::{Camera, Intrinsics, Lander, LandingParams, LandingTracker, Motion, Pose, TrackerParams};
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let (h, w) = (96, 128);
    let f = safeuav::synth::render(77, h, w);
    let probs: Vec<f32> = f.hvo.iter().flat_map(|&k| [0, 1, 2].map(|j| if j == k { 0.8 } else { 0.1 })).collect();
    let camera = Camera {
        intrinsics: Some(Intrinsics { fx: f.camera.fx as f32, fy: f.camera.fy as f32, cx: f.camera.cx as f32, cy: f.camera.cy as f32 }),
        pose: Some(Pose {
            altitude_m: f.camera.altitude as f32,
            tilt_deg: f.camera.tilt_deg as f32,
            heading_deg: 0.0,
            roll_deg: 0.0,
            position_m: Some([0.0, 0.0, 50.0]),
        }),
    };
    // Three threads whatever the machine: the pool's hand-off is part of what must not allocate.
    let mut lander = Lander::with_threads(h, w, LandingParams::default(), 3).unwrap();
    let mut tracker = LandingTracker::new(h, w, LandingParams::default(), TrackerParams::default()).unwrap();
    let shift = [[1.0, 0.0, 1.0], [0.0, 1.0, 0.5], [0.0, 0.0, 1.0]];
    let mut sites = 0;
    let mut run = |sites: &mut usize| {
        *sites += lander.extract(&probs, None, &camera).unwrap().sites.len();
        *sites += lander.extract(&probs, Some(&f.depth), &camera).unwrap().sites.len();
        *sites += tracker.update(&probs, None, &camera, Motion::Unknown, Some(&f.rgb)).unwrap().sites.len();
        *sites += tracker.update(&probs, Some(&f.depth), &camera, Motion::Homography(shift), None).unwrap().sites.len();
        *sites += tracker.update(&probs, None, &camera, Motion::Poses, None).unwrap().sites.len();
    };
    run(&mut sites);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..20 {
        run(&mut sites);
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert!(sites > 0, "no site found: the test would prove nothing");
    assert_eq!(allocations, 0, "{allocations} allocations in 100 landing calls");
}

/// The whole landing pipeline on the CPU, with a guard (features pooled and judged every frame), a
/// hazard model and a mask: after the first frames, a frame allocates nothing of ours.
#[test]
fn the_landing_pipeline_allocates_nothing_per_frame() {
    use safeuav::landing::{Camera, Intrinsics, LandingParams, Models, Motion, Pipeline, PipelineConfig, Pose, TrackerParams};
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let (h, w) = (48, 64);
    let mut hvo = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 4, DType::F32).unwrap();
    let dim = safeuav::guard::arch_dim(Arch::Small);
    let fit: Vec<Vec<f32>> = (0..30).map(|i| (0..dim).map(|j| ((i * 5 + j) % 13) as f32 * 0.1).collect()).collect();
    hvo.meta.guard = Some(safeuav::guard::Guard::fit(&fit, &fit[..5], 0.5, 0.0, "{}".into()).unwrap());
    hvo.meta.temperature = Some(1.2);
    let hazard = Model::seeded(ModelMeta::new(Arch::Small, Task::Hazard, 3), 6, DType::F32).unwrap();
    let config = PipelineConfig {
        engine: EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() },
        landing: LandingParams::default(),
        tracker: TrackerParams::default(),
    };
    let mut p = Pipeline::new(Models { hvo: &hvo, depth: None, hazard: Some(&hazard) }, &config).unwrap();
    p.set_no_land_mask(Some((0..h * w).map(|i| if i % w < 8 { 1.0 } else { 0.0 }).collect())).unwrap();
    let camera = Camera {
        intrinsics: Some(Intrinsics { fx: 50.0, fy: 50.0, cx: 32.0, cy: 24.0 }),
        pose: Some(Pose { altitude_m: 40.0, tilt_deg: 30.0, heading_deg: 0.0, roll_deg: 2.0, position_m: Some([0.0, 0.0, 40.0]) }),
    };
    let rgb: Vec<u8> = (0..h * w * 3).map(|i| (i * 13 % 200) as u8).collect();
    for _ in 0..3 {
        p.run(&rgb, &camera, Motion::Poses).unwrap();
        p.extract(&rgb, &camera).unwrap();
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..10 {
        p.run(&rgb, &camera, Motion::Poses).unwrap();
        p.extract(&rgb, &camera).unwrap();
    }
    let n = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(n, 0, "{n} allocations in 20 pipeline frames");
}
