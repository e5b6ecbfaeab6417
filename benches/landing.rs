//! Landing-site extraction and tracking on a 240x320 synth frame (its true classes as soft
//! probabilities), with a pose, with depth, and through the tracker; on the default threads (as
//! many as the machine has, at most 4) and on one. `cargo bench --bench landing`.

use criterion::{criterion_group, criterion_main, Criterion};
use safeuav::landing::{Camera, Intrinsics, Lander, LandingParams, LandingTracker, Motion, Pose, TrackerParams};

fn landing(c: &mut Criterion) {
    let (h, w) = (240, 320);
    let f = safeuav::synth::render(2024, h, w);
    let probs: Vec<f32> = f.hvo.iter().flat_map(|&k| [0, 1, 2].map(|j| if j == k { 0.8 } else { 0.1 })).collect();
    let camera = Camera {
        intrinsics: Some(Intrinsics { fx: f.camera.fx as f32, fy: f.camera.fy as f32, cx: f.camera.cx as f32, cy: f.camera.cy as f32 }),
        pose: Some(Pose {
            altitude_m: f.camera.altitude as f32,
            tilt_deg: f.camera.tilt_deg as f32,
            heading_deg: 0.0,
            roll_deg: 0.0,
            position_m: None,
        }),
    };
    let mut group = c.benchmark_group("landing/240x320");
    for threads in [Lander::new(h, w, LandingParams::default()).unwrap().threads(), 1] {
        let t = format!("{threads}t");
        let mut lander = Lander::with_threads(h, w, LandingParams::default(), threads).unwrap();
        group.bench_function(format!("extract-pose/{t}"), |b| b.iter(|| lander.extract(&probs, None, &camera).unwrap().sites.len()));
        group.bench_function(format!("extract-depth/{t}"), |b| {
            b.iter(|| lander.extract(&probs, Some(&f.depth), &camera).unwrap().sites.len())
        });
    }
    let mut tracker = LandingTracker::new(h, w, LandingParams::default(), TrackerParams::default()).unwrap();
    group.bench_function("track-pose", |b| {
        b.iter(|| tracker.update(&probs, None, &camera, Motion::Unknown, Some(&f.rgb)).unwrap().sites.len())
    });
    group.finish();
}

criterion_group!(benches, landing);
criterion_main!(benches);
