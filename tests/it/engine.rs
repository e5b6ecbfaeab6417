//! The Engine API on both backends: RGB8 frames normalised on the GPU as on the CPU, class maps and
//! softmax, adapter choice, and errors for buffers that do not fit.

use crate::common;

use safeuav::compare::Agreement;
use safeuav::model::{ColorOrder, DType, ModelMeta, Normalize, Task};
use safeuav::{Arch, Backend, ConfigError, Engine, EngineConfig, Error, Model, Output, Precision};

fn require_gpu() -> bool {
    std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() == Ok("1")
}

fn engine(model: &Model, backend: Backend, batch: usize, softmax: bool) -> Option<Engine> {
    common::engine_or_skip(model, &EngineConfig { height: 16, width: 24, batch, backend, softmax, ..Default::default() })
}

/// A frame with a row stride wider than the row, and values that do not span 0..255.
fn frames(batch: usize, stride: usize) -> Vec<u8> {
    let (h, w) = (16, 24);
    let mut rng = safeuav::model::seeded::SplitMix64(5);
    (0..batch * h * stride).map(|i| if i % stride < w * 3 { 40 + (rng.next_u64() % 150) as u8 } else { 0 }).collect()
}

#[test]
fn rgb8_frames_are_normalised_alike_on_both_backends() {
    for (order, norm) in [(ColorOrder::Rgb, Normalize::Div255), (ColorOrder::Bgr, Normalize::MinMaxFrame)] {
        let mut meta = ModelMeta::new(Arch::Small, Task::Hvo, 3);
        meta.color_order = order;
        meta.normalize = norm;
        let model = Model::seeded(meta, 3, DType::F32).unwrap();
        let stride = 24 * 3 + 5;
        let rgb = frames(2, stride);
        let mut cpu = engine(&model, Backend::Cpu, 2, false).unwrap();
        let Some(mut gpu) = engine(&model, Backend::Gpu, 2, false) else {
            return;
        };
        let (mut a, mut b) = (vec![0.0; 2 * 16 * 24 * 3], vec![0.0; 2 * 16 * 24 * 3]);
        cpu.run_rgb8(&rgb, stride, &mut a).unwrap();
        gpu.run_rgb8(&rgb, stride, &mut b).unwrap();
        let agree = Agreement::of(&b, &a, 3);
        assert!(agree.within_f32() && agree.argmax >= 0.999, "{order:?} {norm:?}: {agree}");
        // The second frame normalised on its own: running it alone gives the same output.
        let mut single = engine(&model, Backend::Cpu, 1, false).unwrap();
        let mut c = vec![0.0; 16 * 24 * 3];
        single.run_rgb8(&rgb[16 * stride..], stride, &mut c).unwrap();
        assert_eq!(&a[16 * 24 * 3..], &c[..]);
    }
}

#[test]
fn class_maps_and_softmax_agree_across_backends() {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 9, DType::F32).unwrap();
    let input = safeuav::model::seeded::seeded_input(11, 2 * 16 * 24 * 3);
    let mut cpu = engine(&model, Backend::Cpu, 2, true).unwrap();
    let Some(mut gpu) = engine(&model, Backend::Gpu, 2, true) else {
        return;
    };
    let (mut pc, mut pg) = (vec![0.0; input.len()], vec![0.0; input.len()]);
    cpu.run(&input, &mut pc).unwrap();
    gpu.run(&input, &mut pg).unwrap();
    let a = Agreement::of(&pg, &pc, 3);
    assert!(a.max_abs < 1e-5, "softmax {a}");
    for px in pc.chunks_exact(3) {
        assert!((px.iter().sum::<f32>() - 1.0).abs() < 1e-5 && px.iter().all(|&p| p >= 0.0));
    }
    let (mut kc, mut kg) = (vec![9u8; 2 * 16 * 24], vec![9u8; 2 * 16 * 24]);
    cpu.infer(safeuav::Input::F32(&input), Output::Classes(&mut kc)).unwrap();
    gpu.infer(safeuav::Input::F32(&input), Output::Classes(&mut kg)).unwrap();
    let same = kc.iter().zip(&kg).filter(|(a, b)| a == b).count();
    assert!(same as f64 >= 0.999 * kc.len() as f64, "{same} of {}", kc.len());
    assert!(kc.iter().all(|&k| k < 3) && kc.iter().any(|&k| k != kc[0]));
    let from_probs: Vec<u8> = pc.chunks_exact(3).map(|p| safeuav::compare::argmax(p) as u8).collect();
    assert_eq!(from_probs, kc);
}

#[test]
fn f16_runs_stay_close_to_f32_and_are_repeatable() {
    let model = Model::seeded(ModelMeta::new(Arch::Large, Task::Depth, 4), 2, DType::F32).unwrap();
    let input = safeuav::model::seeded::seeded_input(12, 16 * 24 * 4);
    let config = EngineConfig { height: 16, width: 24, backend: Backend::Gpu, precision: Precision::F16, ..Default::default() };
    let mut gpu = match Engine::new(&model, &config) {
        Ok(e) => e,
        Err(Error::NoDevice(_)) if !require_gpu() => return,
        Err(e) => panic!("{e}"),
    };
    let mut cpu = engine(&model, Backend::Cpu, 1, false).unwrap();
    let (mut a, mut b, mut c) = (vec![0.0; 16 * 24], vec![0.0; 16 * 24], vec![0.0; 16 * 24]);
    cpu.run(&input, &mut a).unwrap();
    gpu.run(&input, &mut b).unwrap();
    gpu.run(&input, &mut c).unwrap();
    assert!(Agreement::of(&b, &a, 1).nmse <= 1e-4, "{}", Agreement::of(&b, &a, 1));
    assert!(b == c, "two f16 runs differ");
    let mem = gpu.device_memory().unwrap();
    assert!(mem.weights > 0 && mem.activations > 0 && mem.staging > 0);
}

#[test]
fn bad_buffers_options_and_adapters_are_errors() {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Depth, 3), 1, DType::F32).unwrap();
    let mut cpu = engine(&model, Backend::Cpu, 1, false).unwrap();
    let mut out = vec![0.0; 16 * 24];
    match cpu.run(&[0.0; 10], &mut out) {
        Err(Error::BufferLength { what, unit: "f32 elements", expected: 1152, found: 10 }) if what == "input" => {}
        other => panic!("expected the input's length refused, found {other:?}"),
    }
    assert!(cpu.run_rgb8(&[0; 100], 72, &mut out).unwrap_err().to_string().contains("expected at least 1152 bytes"));
    assert!(cpu.run_rgb8(&[0; 2000], 10, &mut out).unwrap_err().to_string().contains("row stride"));
    // Strides whose span overflows (before: `row_stride * (h - 1)` wrapped and the slice index
    // panicked) are errors on both entry points.
    for stride in [1usize << 58, usize::MAX / 3, usize::MAX] {
        let e = cpu.run_rgb8(&[0; 2000], stride, &mut out).unwrap_err().to_string();
        assert!(e.contains("overflows"), "{e}");
    }
    // A class map is counted in bytes (before: "f32 elements").
    let mut classes = vec![0u8; 7];
    match cpu.infer(safeuav::Input::Rgb8 { data: &[0; 1152], row_stride: 72 }, Output::Classes(&mut classes)) {
        Err(e @ Error::BufferLength { unit: "bytes", expected: 384, found: 7, .. }) => {
            assert_eq!(e.to_string(), "invalid argument: class map buffer: expected 384 bytes, found 7")
        }
        other => panic!("expected the class map's length refused, found {other:?}"),
    }
    let config = EngineConfig { height: 16, width: 24, backend: Backend::Cpu, softmax: true, ..Default::default() };
    assert!(matches!(Engine::new(&model, &config), Err(Error::InvalidArgument(_))));
    let config = EngineConfig { height: 12, width: 24, backend: Backend::Cpu, ..Default::default() };
    assert!(
        matches!(Engine::new(&model, &config), Err(Error::Config(ConfigError::SizeNotMultipleOf8 { dim: "height", found: 12 }))),
        "a height of 12 is not refused as such"
    );

    let config =
        EngineConfig { height: 16, width: 24, backend: Backend::Gpu, adapter: Some("no-such-adapter-xyz".into()), ..Default::default() };
    match Engine::new(&model, &config) {
        Err(Error::NoDevice(msg)) => assert!(names_the_adapter_or_the_build(&msg), "{msg}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("a missing adapter was found"),
    }
    // auto does not fall back to the CPU when the adapter asked for by name does not exist: the
    // caller asked for a device, and silently running elsewhere would hide the mistake (issue 9).
    let config =
        EngineConfig { adapter: Some("no-such-adapter-xyz".into()), backend: Backend::Auto, height: 16, width: 24, ..Default::default() };
    match Engine::new(&model, &config) {
        Err(Error::NoDevice(msg)) => assert!(names_the_adapter_or_the_build(&msg), "{msg}"),
        Err(e) => panic!("{e}"),
        Ok(e) => panic!("auto with a missing adapter ran on {}", e.device()),
    }
}

/// Why an engine on a missing adapter could not be had: the adapter it looked for, or (a build
/// without the `gpu` feature) that there is no GPU engine at all.
fn names_the_adapter_or_the_build(msg: &str) -> bool {
    if cfg!(feature = "gpu") {
        msg.contains("no-such-adapter-xyz") || msg.contains("no adapter")
    } else {
        msg.contains("without the `gpu` feature")
    }
}

/// A gray (Cin 1) model takes the luma of RGB8 frames alike on both backends.
#[test]
fn gray_models_take_rgb8_frames_alike_on_both_backends() {
    for norm in [Normalize::Div255, Normalize::MinMaxFrame] {
        let mut meta = ModelMeta::new(Arch::Small, Task::Hvo, 1);
        meta.normalize = norm;
        meta.color_order = ColorOrder::Bgr; // must not change the luma
        let model = Model::seeded(meta, 6, DType::F32).unwrap();
        let stride = 24 * 3 + 5;
        let rgb = frames(1, stride);
        let mut cpu = engine(&model, Backend::Cpu, 1, false).unwrap();
        let Some(mut gpu) = engine(&model, Backend::Gpu, 1, false) else { return };
        let (mut a, mut b) = (vec![0.0; 16 * 24 * 3], vec![0.0; 16 * 24 * 3]);
        cpu.run_rgb8(&rgb, stride, &mut a).unwrap();
        gpu.run_rgb8(&rgb, stride, &mut b).unwrap();
        let agree = Agreement::of(&b, &a, 3);
        assert!(agree.within_f32() && agree.argmax >= 0.999, "{norm:?}: {agree}");
    }
}

/// `auto` takes a hardware GPU, and never a software rasteriser (lavapipe here) over the fast CPU
/// engine, which runs the same cores natively; it says why it chose the CPU. An adapter asked for
/// by name is still used, software or not.
#[cfg(feature = "gpu")]
#[test]
fn auto_never_prefers_a_software_adapter_to_the_cpu_engine() {
    let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 2, DType::F32).unwrap();
    let auto = EngineConfig { height: 16, width: 24, backend: Backend::Auto, ..Default::default() };
    if std::env::var("SAFEUAV_ADAPTER").is_ok_and(|a| !a.trim().is_empty()) {
        common::skipped("SAFEUAV_ADAPTER names an adapter, which auto then uses");
        return;
    }
    let e = Engine::new(&model, &auto).unwrap();
    match safeuav::gpu::best_adapter() {
        Some(info) if info.device_type != wgpu::DeviceType::Cpu => assert!(e.is_gpu(), "auto left {} for the CPU", info.name),
        Some(info) => {
            assert!(!e.is_gpu() && e.device().starts_with("cpu fast"), "{}", e.device());
            assert!(e.device().contains("software rasteriser") && e.device().contains(&info.name), "{}", e.device());
            // Named, the software adapter is used; so it is for f16, which the CPU engines lack.
            let named = EngineConfig { adapter: Some("cpu".into()), ..auto.clone() };
            assert!(Engine::new(&model, &named).unwrap().is_gpu());
            match Engine::new(&model, &EngineConfig { precision: Precision::F16, ..auto.clone() }) {
                Ok(e) => assert!(e.is_gpu(), "{}", e.device()),
                Err(e) => assert!(!e.to_string().contains("f32 only"), "auto f16 went to the CPU: {e}"),
            }
        }
        None => {
            assert!(!require_gpu(), "SAFEUAV_REQUIRE_GPU=1 but wgpu finds no adapter");
            assert!(e.device().starts_with("cpu fast") && e.device().contains("no GPU adapter"), "{}", e.device());
        }
    }
}
