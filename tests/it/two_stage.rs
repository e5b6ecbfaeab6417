//! The two-stage pipeline (depth from RGB, then HVO from RGB + depth) equals running the two models
//! separately, on the CPU and on the GPU (where the depth never leaves the device).

use safeuav::compare::Agreement;
use safeuav::model::{DType, ModelMeta, Normalize, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Error, Input, Model, Output, TwoStage};

use crate::common;

const H: usize = 16;
const W: usize = 24;

fn models() -> (Model, Model) {
    let depth = Model::seeded(ModelMeta::new(Arch::Small, Task::Depth, 3), 31, DType::F32).unwrap();
    let mut meta = ModelMeta::new(Arch::Small, Task::Hvo, 4);
    meta.normalize = Normalize::MinMaxFrame; // the stages may normalise differently
    (depth, Model::seeded(meta, 32, DType::F32).unwrap())
}

/// The two models run one after the other through the public API, the input built on the host.
fn separately(first: &Model, second: &Model, rgb: &[u8], batch: usize) -> (Vec<f32>, Vec<f32>) {
    let cfg = EngineConfig { height: H, width: W, batch, backend: Backend::Cpu, ..Default::default() };
    let mut depth = vec![0.0; batch * H * W];
    Engine::new(first, &cfg).unwrap().run_rgb8(rgb, W * 3, &mut depth).unwrap();
    let mut input = vec![0.0; batch * H * W * 4];
    for n in 0..batch {
        let dst = &mut input[n * H * W * 4..][..H * W * 4];
        safeuav::frame::normalize_rgb8(&second.meta, &rgb[n * H * W * 3..], H, W, W * 3, 4, dst);
    }
    for (px, d) in input.chunks_exact_mut(4).zip(&depth) {
        px[3] = *d;
    }
    let mut hvo = vec![0.0; batch * H * W * 3];
    Engine::new(second, &cfg).unwrap().run(&input, &mut hvo).unwrap();
    (depth, hvo)
}

fn frames(batch: usize) -> Vec<u8> {
    let mut rng = safeuav::model::seeded::SplitMix64(77);
    (0..batch * H * W * 3).map(|_| 30 + (rng.next_u64() % 180) as u8).collect()
}

#[test]
fn two_stages_equal_the_models_run_separately() {
    let (first, second) = models();
    for batch in [1, 2] {
        let rgb = frames(batch);
        let (want_depth, want_hvo) = separately(&first, &second, &rgb, batch);
        for backend in [Backend::Cpu, Backend::Gpu] {
            let cfg = EngineConfig { height: H, width: W, batch, backend, ..Default::default() };
            let mut two = match TwoStage::new(&first, &second, &cfg) {
                Ok(t) => t,
                Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
                    common::skipped(format_args!("the GPU case: {why}"));
                    continue;
                }
                Err(e) => panic!("{e}"),
            };
            let (mut depth, mut hvo) = (vec![0.0; want_depth.len()], vec![0.0; want_hvo.len()]);
            two.run_rgb8(&rgb, W * 3, &mut depth, Output::F32(&mut hvo)).unwrap();
            let (a, b) = (Agreement::of(&depth, &want_depth, 1), Agreement::of(&hvo, &want_hvo, 3));
            assert!(a.within_f32() && b.within_f32() && b.argmax >= 0.999, "{backend:?} batch {batch}: depth {a}; hvo {b}");
            let mut classes = vec![0u8; batch * H * W];
            two.run_rgb8(&rgb, W * 3, &mut depth, Output::Classes(&mut classes)).unwrap();
            let want: Vec<u8> = want_hvo.chunks_exact(3).map(|p| safeuav::compare::argmax(p) as u8).collect();
            let same = classes.iter().zip(&want).filter(|(x, y)| x == y).count();
            assert!(same as f64 >= 0.999 * want.len() as f64, "{backend:?}: {same} of {} classes", want.len());
        }
    }
}

#[test]
fn mismatched_stages_are_rejected() {
    let (first, _) = models();
    let rgb_only = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 1, DType::F32).unwrap();
    let cfg = EngineConfig { height: H, width: W, backend: Backend::Cpu, ..Default::default() };
    let e = TwoStage::new(&first, &rgb_only, &cfg).err().expect("an RGB-only second stage must be refused").to_string();
    assert!(e.contains("RGB plus the first stage's 1 channel(s)") && e.contains("'rgb' (3 channels)"), "{e}");
    let rgbd = Model::seeded(ModelMeta::new(Arch::Small, Task::Depth, 4), 1, DType::F32).unwrap();
    let e = TwoStage::new(&rgbd, &rgbd, &cfg).err().unwrap().to_string();
    assert!(e.contains("first stage must take RGB alone"), "{e}");
    let mut two = TwoStage::new(&first, &models().1, &cfg).unwrap();
    let mut d = vec![0.0; H * W];
    let mut c = vec![0u8; H * W];
    assert!(two.run_rgb8(&[0; 10], W * 3, &mut d, Output::Classes(&mut c)).is_err());
    let _ = Input::F32(&[]);
}

/// The first model judges the frame: with a guard fitted on it, the two stages report the verdict
/// the first model's own engine gives, on the CPU and on the GPU (whose first stage pools its
/// taps on the device), and a flat grey frame is out of the domain on both.
#[test]
fn two_stages_report_the_first_models_domain_verdict() {
    let (mut first, second) = models();
    let cfg = EngineConfig { height: H, width: W, backend: Backend::Cpu, features: true, ..Default::default() };
    let mut e = Engine::new(&first, &cfg).unwrap();
    let mut out = vec![0.0; H * W];
    let mut rng = safeuav::model::seeded::SplitMix64(5);
    let mut fit = Vec::new();
    for _ in 0..40 {
        let rgb: Vec<u8> = (0..H * W * 3).map(|_| 30 + (rng.next_u64() % 180) as u8).collect();
        e.run_rgb8(&rgb, W * 3, &mut out).unwrap();
        fit.push(e.features().unwrap().to_vec());
    }
    first.meta.guard = Some(safeuav::guard::Guard::fit(&fit[..30], &fit[30..], 0.5, 0.01, "{}".into()).unwrap());
    let plain = EngineConfig { features: false, ..cfg };
    let mut alone = Engine::new(&first, &plain).unwrap();
    let grey = vec![128u8; H * W * 3];
    for backend in [Backend::Cpu, Backend::Gpu] {
        let mut two = match TwoStage::new(&first, &second, &EngineConfig { backend, ..plain.clone() }) {
            Ok(t) => t,
            Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
                common::skipped(format_args!("the GPU case: {why}"));
                continue;
            }
            Err(e) => panic!("{e}"),
        };
        assert!(two.has_guard());
        let (mut depth, mut hvo) = (vec![0.0; H * W], vec![0.0; H * W * 3]);
        for rgb in [frames(1), grey.clone()] {
            alone.run_rgb8(&rgb, W * 3, &mut out).unwrap();
            let want = alone.domain().unwrap()[0];
            two.run_rgb8(&rgb, W * 3, &mut depth, Output::F32(&mut hvo)).unwrap();
            let got = two.domain().expect("a verdict after a run")[0];
            assert_eq!((got.in_domain, got.featureless), (want.in_domain, want.featureless), "{backend:?}: {got:?} against {want:?}");
            assert!((got.score - want.score).abs() <= 1e-3 * want.score.abs().max(1.0), "{backend:?}: {got:?} against {want:?}");
        }
        assert!(!two.domain().unwrap()[0].in_domain, "{backend:?}: the grey frame is accepted");
        // A failed run leaves no verdict.
        assert!(two.run_rgb8(&grey[1..], W * 3, &mut depth, Output::F32(&mut hvo)).is_err());
        assert!(two.domain().is_none(), "{backend:?}: a verdict after a failed run");
    }
}
