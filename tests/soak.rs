//! Soak: many frames in a row on the CPU and on the GPU (lavapipe in CI) with memory that stays
//! flat: the heap (counted by a global allocator) and the resident set measured after a warm-up
//! and at the end. CI runs 1,000 frames per backend; `SAFEUAV_SOAK_FRAMES=10000 cargo test --release
//! --test soak -- --nocapture` is the long run whose figures docs/BENCHMARKS.md quotes.

mod common;

use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Input, Model, Output};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, Ordering};

struct Counting;

static LIVE_BYTES: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LIVE_BYTES.fetch_add(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LIVE_BYTES.fetch_add(new_size as isize - layout.size() as isize, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The two soaks share the counters: one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn resident_bytes() -> i64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: i64 = statm.split_whitespace().nth(1).and_then(|p| p.parse().ok()).unwrap_or(0);
    pages * 4096
}

fn soak(backend: Backend) {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let frames: usize = std::env::var("SAFEUAV_SOAK_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(1000);
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 1, DType::F32).unwrap();
    let config = EngineConfig { height: 16, width: 24, backend, ..Default::default() };
    let Some(mut engine) = common::engine_or_skip(&model, &config) else { return };
    let mut rgb = vec![0u8; 16 * 24 * 3];
    let mut logits = vec![0.0f32; 16 * 24 * 3];
    let mut classes = vec![0u8; 16 * 24];
    let mut step = |i: usize, engine: &mut Engine| {
        // A different frame each time, so nothing is cached by accident.
        rgb.iter_mut().enumerate().for_each(|(k, v)| *v = ((k * 7 + i * 13) % 256) as u8);
        if i.is_multiple_of(2) {
            engine.run_rgb8(&rgb, 72, &mut logits).unwrap();
        } else {
            engine.infer(Input::Rgb8 { data: &rgb, row_stride: 72 }, Output::Classes(&mut classes)).unwrap();
        }
    };
    let warmup = 100.min(frames / 10);
    for i in 0..warmup {
        step(i, &mut engine);
    }
    let (heap0, rss0) = (LIVE_BYTES.load(Ordering::Relaxed), resident_bytes());
    let start = std::time::Instant::now();
    for i in warmup..frames {
        step(i, &mut engine);
    }
    let secs = start.elapsed().as_secs_f64();
    let (heap1, rss1) = (LIVE_BYTES.load(Ordering::Relaxed), resident_bytes());
    eprintln!(
        "soak {}: {} frames after {warmup} warm-up at 16x24, {:.0} frames/s; heap {} -> {} bytes ({:+}), resident {:.1} -> {:.1} MiB ({:+} KiB)",
        engine.device(),
        frames - warmup,
        (frames - warmup) as f64 / secs,
        heap0,
        heap1,
        heap1 - heap0,
        rss0 as f64 / 1048576.0,
        rss1 as f64 / 1048576.0,
        (rss1 - rss0) / 1024
    );
    assert!(classes.iter().all(|&c| c < 3));
    // The heap is back where it was: nothing of ours, nor of wgpu's, accumulates per frame.
    assert!((heap1 - heap0).abs() <= 64 << 10, "the heap grew by {} bytes over {} frames", heap1 - heap0, frames - warmup);
    // The resident set may move by allocator pages, not by a leak's worth (0.5 KiB a frame).
    assert!(rss1 - rss0 <= 8 << 20, "resident memory grew by {} KiB", (rss1 - rss0) / 1024);
}

#[test]
fn cpu_memory_stays_flat_over_many_frames() {
    soak(Backend::Cpu);
}

#[test]
fn reference_memory_stays_flat_over_many_frames() {
    soak(Backend::Reference);
}

#[test]
fn gpu_memory_stays_flat_over_many_frames() {
    soak(Backend::Gpu);
}
