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

/// Mean absolute depth error of the engine's depth model on frame `f`, as a share of its mean true
/// depth (sky and rays that meet nothing left out, as `eval` leaves them out).
fn depth_error(e: &mut Engine, scale: f32, f: &safeuav::synth::SynthFrame, out: &mut [f32]) -> f64 {
    e.run_rgb8(&f.rgb, 320 * 3, out).unwrap();
    let (mut err, mut sum) = (0.0f64, 0.0f64);
    for (i, (&p, &t)) in out.iter().zip(&f.depth).enumerate() {
        // World v1 has no semantic labels (and no sky: its rays that miss are NaN).
        if t.is_finite() && f.semantic.get(i) != Some(&safeuav::synth::semantic::SKY) {
            err += ((p * scale) as f64 - t as f64).abs();
            sum += t as f64;
        }
    }
    err / sum
}

/// The shipped depth net (worlds v2 and v1) against its measured figures: mean error 18 % of the
/// mean depth on world v1 test and 39 % on world v2 test (weights/README.md); on two held-out
/// frames, one of each world, within twice those. The world-v1-only net it replaced made 84 % on
/// world v2 test, and an untrained net is further off still.
#[test]
fn small_depth_and_two_stage_predict_a_held_out_frame() {
    let f = held_out();
    let depth_model = weights("small-depth.safetensors");
    let scale = depth_model.meta.depth_scale.unwrap();
    let mut e = Engine::new(&depth_model, &config()).unwrap();
    let mut out = vec![0.0f32; 240 * 320];
    let v1 = depth_error(&mut e, scale, &f, &mut out);
    assert!(v1 < 2.0 * 0.18, "world v1 frame: depth mean absolute error {:.0} % of the mean depth", v1 * 100.0);
    let f2 = safeuav::synth::Generator::V2.render(frame_seed(3, Split::Test, 0), (240, 320));
    let v2 = depth_error(&mut e, scale, &f2, &mut out);
    assert!(v2 < 2.0 * 0.39, "world v2 frame: depth mean absolute error {:.0} % of the mean depth", v2 * 100.0);
    let mut two = TwoStage::new(&depth_model, &weights("small-rgbd-hvo.safetensors"), &config()).unwrap();
    let mut classes = vec![0u8; 240 * 320];
    two.run_rgb8(&f.rgb, 320 * 3, &mut out, Output::Classes(&mut classes)).unwrap();
    let acc = classes.iter().zip(&f.hvo).filter(|(a, b)| a == b).count() as f64 / classes.len() as f64;
    assert!(acc > 0.9, "two-stage pixel accuracy {acc:.3}");
    eprintln!("depth error: world v1 frame {v1:.3}, world v2 frame {v2:.3}; two-stage pixel accuracy {acc:.3}");
}
