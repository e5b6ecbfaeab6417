//! Numerical faults never read as "safe to land" (issue 9, finding 1): on both backends and every
//! precision, a NaN or infinity in the input, inside the net or in its output is an error, and the
//! output is poisoned (NaN values, unknown classes), never a class map of H.

use crate::common;

use safeuav::frame::CLASS_UNKNOWN;
use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Error, Input, Model, Output, Precision, TwoStage};

const H: usize = 16;
const W: usize = 24;

fn require_gpu() -> bool {
    std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() == Ok("1")
}

fn engine(model: &Model, backend: Backend, precision: Precision) -> Option<Engine> {
    common::engine_or_skip(model, &EngineConfig { height: H, width: W, backend, precision, ..Default::default() })
}

fn scaled(task: Task, scale: impl Fn(&str) -> f32) -> Model {
    let mut m = Model::seeded(ModelMeta::new(Arch::Small, task, 3), 4, DType::F32).unwrap();
    for (name, t) in m.tensors.iter_mut() {
        let k = scale(name);
        t.values.iter_mut().for_each(|v| *v *= k);
    }
    Model::new(m.meta, m.tensors).unwrap()
}

fn frame() -> Vec<u8> {
    (0..H * W * 3).map(|i| (i * 37 % 251) as u8).collect()
}

fn assert_fault(r: safeuav::Result<()>, what: &str) -> String {
    match r {
        Err(e @ Error::NonFinite { .. }) => e.to_string(),
        Err(e) => panic!("{what}: expected a numerical fault, got {e}"),
        Ok(()) => panic!("{what}: a numerical fault passed as success"),
    }
}

/// Finite but huge weights (3e38) make every value infinite: before, the class map came back 100 % H
/// with success status, on both backends.
#[test]
fn huge_weights_are_a_fault_and_never_h() {
    // Seeded weights are below 1 in magnitude: scaled, they reach ~1e38, as large as f32 holds.
    let model = scaled(Task::Hvo, |_| 2e38);
    let backends = [
        (Backend::Cpu, Precision::F32),
        (Backend::Reference, Precision::F32),
        (Backend::Gpu, Precision::F32),
        (Backend::Gpu, Precision::F16),
    ];
    for (backend, precision) in backends {
        if precision == Precision::F16 {
            // Beyond f16's range: refused when the engine is built, naming the tensor.
            let config = EngineConfig { height: H, width: W, backend, precision, ..Default::default() };
            match Engine::new(&model, &config) {
                Err(Error::InvalidArgument(m)) => assert!(m.contains("down1.weight") && m.contains("f16"), "{m}"),
                Err(Error::NoDevice(_)) if !require_gpu() => continue,
                other => panic!("f16 with weights of 1e37: {other:?}"),
            }
            continue;
        }
        let Some(mut e) = engine(&model, backend, precision) else { continue };
        let what = format!("{backend:?} {precision:?}");
        let mut classes = vec![0u8; H * W];
        let msg = assert_fault(e.infer(Input::Rgb8 { data: &frame(), row_stride: W * 3 }, Output::Classes(&mut classes)), &what);
        assert!(msg.contains("layer '"), "{what}: {msg}");
        assert!(classes.iter().all(|&c| c == CLASS_UNKNOWN), "{what}: a faulty run left classes other than unknown");
        let mut logits = vec![0.0f32; H * W * 3];
        assert_fault(e.run_rgb8(&frame(), W * 3, &mut logits), &what);
        assert!(logits.iter().all(|v| v.is_nan()), "{what}: a faulty run left numbers in the output");
    }
}

/// Weights that fit f16 but whose activations do not: f32 runs, f16 is a fault in the layer that
/// overflowed (before: channel 0 became NaN and the pixel read as H).
#[test]
fn f16_activation_overflow_is_a_fault_naming_the_layer() {
    let model = scaled(Task::Hvo, |name| if name.starts_with("down1") || name.starts_with("down2") { 300.0 } else { 1.0 });
    let Some(mut f32_engine) = engine(&model, Backend::Gpu, Precision::F32) else { return };
    let mut logits = vec![0.0f32; H * W * 3];
    f32_engine.run_rgb8(&frame(), W * 3, &mut logits).unwrap();
    let Some(mut f16_engine) = engine(&model, Backend::Gpu, Precision::F16) else { return };
    let mut classes = vec![0u8; H * W];
    let msg = assert_fault(f16_engine.infer(Input::Rgb8 { data: &frame(), row_stride: W * 3 }, Output::Classes(&mut classes)), "f16");
    assert!(msg.contains("layer 'down"), "{msg}");
    assert!(classes.iter().all(|&c| c == CLASS_UNKNOWN));
}

/// A single weight of 1e5 is fine in f32 and beyond f16: the f16 engine refuses to build.
#[test]
fn a_weight_beyond_f16_is_refused_at_f16_only() {
    let mut m = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 4, DType::F32).unwrap();
    m.tensors.get_mut("up1_tr.weight").unwrap().values[5] = 1e5;
    let model = Model::new(m.meta, m.tensors).unwrap();
    let Some(_) = engine(&model, Backend::Gpu, Precision::F32) else { return };
    let config = EngineConfig { height: H, width: W, backend: Backend::Gpu, precision: Precision::F16, ..Default::default() };
    let msg = Engine::new(&model, &config).unwrap_err().to_string();
    assert!(msg.contains("up1_tr.weight") && msg.contains("100000") && msg.contains("65504"), "{msg}");
}

/// NaN or infinite inputs to the f32 entry point are refused: the nets would have turned them
/// into plausible logits (ReLU maps NaN to 0).
#[test]
fn non_finite_inputs_are_refused_on_every_backend() {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 2, DType::F32).unwrap();
    for backend in [Backend::Cpu, Backend::Reference, Backend::Gpu] {
        let Some(mut e) = engine(&model, backend, Precision::F32) else { continue };
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut input = vec![0.5f32; H * W * 3];
            input[100] = bad;
            let mut out = vec![0.0f32; H * W * 3];
            let msg = assert_fault(e.run(&input, &mut out), &format!("{backend:?} {bad}"));
            assert!(msg.contains("input") && msg.contains("element 100"), "{msg}");
            assert!(out.iter().all(|v| v.is_nan()));
            let mut classes = vec![0u8; H * W];
            assert_fault(e.infer(Input::F32(&input), Output::Classes(&mut classes)), "classes");
            assert!(classes.iter().all(|&c| c == CLASS_UNKNOWN));
        }
        // And a good input right after runs normally.
        let mut out = vec![0.0f32; H * W * 3];
        e.run(&vec![0.5f32; H * W * 3], &mut out).unwrap();
        assert!(out.iter().all(|v| v.is_finite()));
    }
}

/// A fault in the first stage of a two-stage pipeline poisons both outputs.
#[test]
fn a_first_stage_fault_poisons_both_stages() {
    let depth = scaled(Task::Depth, |_| 2e38);
    let mut meta = ModelMeta::new(Arch::Small, Task::Hvo, 4);
    meta.inputs = vec![safeuav::model::InputMap::Rgb, safeuav::model::InputMap::Depth];
    let hvo = Model::seeded(meta, 3, DType::F32).unwrap();
    for backend in [Backend::Cpu, Backend::Reference, Backend::Gpu] {
        let config = EngineConfig { height: H, width: W, backend, ..Default::default() };
        let mut stages = match TwoStage::new(&depth, &hvo, &config) {
            Ok(s) => s,
            Err(Error::NoDevice(_)) if !require_gpu() => continue,
            Err(e) => panic!("{e}"),
        };
        let mut first = vec![0.0f32; H * W];
        let mut classes = vec![0u8; H * W];
        assert_fault(stages.run_rgb8(&frame(), W * 3, &mut first, Output::Classes(&mut classes)), &format!("{backend:?}"));
        assert!(first.iter().all(|v| v.is_nan()) && classes.iter().all(|&c| c == CLASS_UNKNOWN), "{backend:?}");
    }
}

/// An invalid argument is refused before anything runs and leaves the caller's buffer alone.
#[test]
fn argument_errors_touch_nothing() {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 2, DType::F32).unwrap();
    let mut e = engine(&model, Backend::Cpu, Precision::F32).unwrap();
    let mut out = vec![7.0f32; 5];
    match e.run(&[0.0; 3], &mut out) {
        // The output is checked first: 16 x 24 x 3 classes' values, 5 given.
        Err(Error::BufferLength { what, unit: "f32 elements", expected: 1152, found: 5 }) if what == "output" => {}
        other => panic!("expected the output's length refused, found {other:?}"),
    }
    assert_eq!(out, [7.0; 5]);
}
