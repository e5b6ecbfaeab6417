//! Batches whose activations exceed the adapter's largest storage binding run as slices of the
//! batch (one dispatch per slice), with the same results as one dispatch over the whole batch.
//! The binding limit the engine assumes is lowered here so that small shapes split on lavapipe;
//! a real split of Large at batch 8 (a 157 MB first activation against lavapipe's 128 MiB) is in
//! the notes of issue 13.
// The GPU engine alone: nothing to run in a build without the `gpu` feature.
#![cfg(feature = "gpu")]

use safeuav::compare::Agreement;
use safeuav::frame::Output;
use safeuav::gpu::{Gpu, GpuEngine, GpuInput, KernelConfig};
use safeuav::model::{layer_weights, DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Error, Model, Precision};
use std::sync::Arc;

use crate::common;

fn open_gpu() -> Option<Gpu> {
    match Gpu::open(None, &KernelConfig::default()) {
        Ok(g) => Some(g),
        Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
            common::skipped(format_args!("no GPU adapter ({why})"));
            None
        }
        Err(e) => panic!("{e}"),
    }
}

/// A seeded Small net at a size where its activations outweigh its weights.
struct Case {
    name: &'static str,
    model: Model,
    height: usize,
    width: usize,
    batch: usize,
    cout: usize,
    input: Vec<f32>,
}

fn cases() -> Vec<Case> {
    [(Task::Hvo, 3, 2), (Task::Depth, 4, 3)]
        .into_iter()
        .map(|(task, cin, batch)| {
            let model = Model::seeded(ModelMeta::new(Arch::Small, task, cin), 7, DType::F32).unwrap();
            let (height, width) = (96, 128);
            let n = batch * height * width * cin;
            let input = (0..n).map(|i| ((i * 7919 % 1000) as f32 / 500.0) - 1.0).collect();
            let name = if task == Task::Hvo { "small hvo b2" } else { "small depth cin4 b3" };
            Case { name, model, height, width, batch, cout: if task == Task::Hvo { 3 } else { 1 }, input }
        })
        .collect()
}

/// Runs `case` with the binding limit set to `limit` bytes (None: the adapter's own).
fn run(case: &Case, limit: Option<u64>, precision: Precision) -> Option<(Vec<f32>, Vec<usize>)> {
    let mut gpu = open_gpu()?;
    if let Some(l) = limit {
        gpu.limits.max_storage_buffer_binding_size = l;
    }
    let model = &case.model;
    let plan = model.plan(case.height, case.width, case.batch).unwrap();
    let weights = plan.layers.iter().map(|l| layer_weights(model, l)).collect();
    let mut engine =
        GpuEngine::on_device(Arc::new(gpu), plan, weights, &model.meta, (precision, &safeuav::gpu::Post::default()), None).unwrap();
    let mut got = vec![0.0; case.batch * case.height * case.width * case.cout];
    engine.run(GpuInput::F32(&case.input), Output::F32(&mut got)).unwrap();
    Some((got, engine.batch_slices()))
}

#[test]
fn split_batches_match_whole_ones_and_the_cpu_reference() {
    for (i, case) in cases().into_iter().enumerate() {
        let model = &case.model;
        let plan = model.plan(case.height, case.width, case.batch).unwrap();
        // f16 halves the activations but not the f32 input the input stage binds whole: at batch 3
        // that input outgrows a one-f16-image limit.
        let precisions: &[Precision] = if i == 0 { &[Precision::F32, Precision::F16] } else { &[Precision::F32] };
        for &precision in precisions {
            let size = if precision == Precision::F32 { 4 } else { 2 };
            let image = binding_for(model, &plan, size);
            let whole = plan.tensors.iter().map(|t| t.image_len() as u64 * size * case.batch as u64).max().unwrap();
            assert!(whole > image, "{}: no tensor exceeds {image} bytes", case.name);
            let Some((whole, slices)) = run(&case, None, precision) else { return };
            assert!(slices.iter().all(|&s| s == 1), "{}: {slices:?}", case.name);
            let (split, slices) = run(&case, Some(image), precision).unwrap();
            assert!(slices.contains(&case.batch), "{}: nothing was split: {slices:?}", case.name);
            assert!(
                split == whole,
                "{} {}: split and whole runs differ: {}",
                case.name,
                precision.name(),
                Agreement::of(&split, &whole, case.cout)
            );
            eprintln!("{} {}: slices {slices:?}", case.name, precision.name());
        }
        let (split, _) = run(&case, Some(binding_for(model, &plan, 4)), Precision::F32).unwrap();
        let config =
            EngineConfig { height: case.height, width: case.width, batch: case.batch, backend: Backend::Cpu, ..Default::default() };
        let mut reference = vec![0.0; split.len()];
        Engine::new(model, &config).unwrap().run(&case.input, &mut reference).unwrap();
        let a = Agreement::of(&split, &reference, case.cout);
        assert!(a.within_f32(), "{}: split vs CPU {a}", case.name);
    }
}

/// One image of the largest tensor (`size`-byte elements), or the largest layer's packed weights
/// (which must fit one binding) if more: every layer binding a bigger tensor runs in slices.
fn binding_for(model: &Model, plan: &safeuav::Plan, size: u64) -> u64 {
    let image = plan.tensors.iter().map(|t| t.image_len() as u64 * size).max().unwrap();
    let weights = plan
        .layers
        .iter()
        .filter_map(|l| layer_weights(model, l))
        .map(|w| (w.taps.len() / w.cout * w.cout.div_ceil(64) * 64) as u64 * size)
        .max()
        .unwrap();
    image.max(weights)
}

/// A limit below one image of a tensor cannot be split around: a clear error, not a bad run.
#[test]
fn a_binding_smaller_than_one_image_is_refused() {
    let case = cases().remove(0);
    let Some(mut gpu) = open_gpu() else { return };
    let model = &case.model;
    let plan = model.plan(case.height, case.width, case.batch).unwrap();
    let image = plan.tensors.iter().map(|t| t.image_len() as u64 * 4).max().unwrap();
    assert!(binding_for(model, &plan, 4) == image, "the weights would fail first");
    gpu.limits.max_storage_buffer_binding_size = image - 4;
    let weights = plan.layers.iter().map(|l| layer_weights(model, l)).collect();
    match GpuEngine::on_device(Arc::new(gpu), plan, weights, &model.meta, (Precision::F32, &safeuav::gpu::Post::default()), None) {
        Err(e @ Error::TooLarge { .. }) => assert!(e.to_string().contains("one image of tensor"), "{e}"),
        Err(e) => panic!("expected TooLarge, found {e}"),
        Ok(_) => panic!("an engine was built with a binding smaller than one image"),
    }
}
