//! The shipped weights (weights/*.safetensors) are trained: on a held-out synth frame (the example
//! aerial_0.png, seed 3 of the test split, never trained on) they predict its true classes and depth,
//! and they carry their provenance.

use safeuav::synth::{frame_seed, render, Split};
use safeuav::{Backend, Engine, EngineConfig, Model, Output, TwoStage};

fn weights(name: &str) -> Model {
    Model::load(format!("{}/weights/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

fn held_out() -> safeuav::synth::SynthFrame {
    let f = render(frame_seed(3, Split::Test, 0), 240, 320);
    let png =
        safeuav::images::load(std::path::Path::new(&format!("{}/examples/frames/aerial_0.png", env!("CARGO_MANIFEST_DIR"))), 240, 320)
            .unwrap();
    assert_eq!(png.rgb, f.rgb, "examples/frames/aerial_0.png is synth seed 3, test split, frame 0");
    f
}

fn config() -> EngineConfig {
    EngineConfig { height: 240, width: 320, backend: Backend::Cpu, ..Default::default() }
}

#[test]
fn shipped_models_carry_provenance() {
    for name in ["small-hvo.safetensors", "small-hazard.safetensors", "small-depth.safetensors", "small-rgbd-hvo.safetensors"] {
        let m = weights(name);
        for key in ["train.command", "train.dataset", "train.validation", "safeuav.source_sha256"] {
            assert!(m.meta.extra.contains_key(key), "{name}: no {key}");
        }
        assert!(m.meta.extra["train.dataset"].contains("\"seed\": 1"), "{name}: trained on another seed than the README says");
    }
}

#[test]
fn small_hvo_predicts_a_held_out_frame() {
    let f = held_out();
    let mut e = Engine::new(&weights("small-hvo.safetensors"), &config()).unwrap();
    let mut classes = vec![0u8; 240 * 320];
    e.infer(safeuav::Input::Rgb8 { data: &f.rgb, row_stride: 320 * 3 }, Output::Classes(&mut classes)).unwrap();
    let right = classes.iter().zip(&f.hvo).filter(|(a, b)| a == b).count();
    let acc = right as f64 / classes.len() as f64;
    assert!(acc > 0.9, "pixel accuracy {acc:.3} on a held-out frame: not the trained model");
}

#[test]
fn small_depth_and_two_stage_predict_a_held_out_frame() {
    let f = held_out();
    let depth_model = weights("small-depth.safetensors");
    let scale = depth_model.meta.depth_scale.unwrap();
    let mut e = Engine::new(&depth_model, &config()).unwrap();
    let mut out = vec![0.0f32; 240 * 320];
    e.run_rgb8(&f.rgb, 320 * 3, &mut out).unwrap();
    let (mut err, mut sum, mut n) = (0.0f64, 0.0f64, 0usize);
    for (&p, &t) in out.iter().zip(&f.depth) {
        if t.is_finite() {
            err += ((p * scale) as f64 - t as f64).abs();
            sum += t as f64;
            n += 1;
        }
    }
    let rel = err / sum;
    assert!(rel < 0.2, "depth mean absolute error {:.1} m is {:.0} % of the mean depth", err / n as f64, rel * 100.0);
    let mut two = TwoStage::new(&depth_model, &weights("small-rgbd-hvo.safetensors"), &config()).unwrap();
    let mut classes = vec![0u8; 240 * 320];
    two.run_rgb8(&f.rgb, 320 * 3, &mut out, Output::Classes(&mut classes)).unwrap();
    let acc = classes.iter().zip(&f.hvo).filter(|(a, b)| a == b).count() as f64 / classes.len() as f64;
    assert!(acc > 0.9, "two-stage pixel accuracy {acc:.3}");
}
