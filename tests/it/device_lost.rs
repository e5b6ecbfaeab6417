//! A lost GPU device (here: destroyed under the engine) is an error value on every later run, never
//! a panic or a hang; the output is poisoned, and a new engine can be built afterwards.
// The GPU engine alone: nothing to run in a build without the `gpu` feature.
#![cfg(feature = "gpu")]

use crate::common;

use safeuav::frame::CLASS_UNKNOWN;
use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Error, Input, Model, Output};

#[test]
fn a_lost_device_is_an_error_and_the_engine_can_be_rebuilt() {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 1, DType::F32).unwrap();
    let config = EngineConfig { height: 16, width: 24, backend: Backend::Gpu, ..Default::default() };
    let Some(mut engine) = common::engine_or_skip(&model, &config) else { return };
    let rgb = vec![90u8; 16 * 24 * 3];
    let mut logits = vec![0.0f32; 16 * 24 * 3];
    engine.run_rgb8(&rgb, 72, &mut logits).unwrap();
    let good = logits.clone();
    engine.gpu().unwrap().device.destroy();
    for _ in 0..3 {
        match engine.run_rgb8(&rgb, 72, &mut logits) {
            Err(Error::Gpu(m)) => assert!(m.contains("lost") && m.contains("new engine"), "{m}"),
            other => panic!("a run on a destroyed device: {other:?}"),
        }
        assert!(logits.iter().all(|v| v.is_nan()), "a failed run left numbers in the output");
        let mut classes = vec![0u8; 16 * 24];
        assert!(matches!(engine.infer(Input::Rgb8 { data: &rgb, row_stride: 72 }, Output::Classes(&mut classes)), Err(Error::Gpu(_))));
        assert!(classes.iter().all(|&c| c == CLASS_UNKNOWN));
    }
    drop(engine);
    let mut again = Engine::new(&model, &config).unwrap();
    again.run_rgb8(&rgb, 72, &mut logits).unwrap();
    assert_eq!(logits, good, "the rebuilt engine computes what the first did");
}
