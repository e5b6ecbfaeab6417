//! The wgpu engine against the CPU reference and the PyTorch fixtures, on whatever adapter wgpu
//! finds (lavapipe in CI). Without an adapter the tests skip with a reason, unless
//! SAFEUAV_REQUIRE_GPU=1, where they fail.
// The GPU engine alone: nothing to run in a build without the `gpu` feature.
#![cfg(feature = "gpu")]

use crate::common;

use common::net_cases;
use safeuav::compare::Agreement;
use safeuav::{Backend, Engine, EngineConfig, Error, Precision};

/// An engine on the GPU, or `None` (skip) when there is no adapter and none is required.
fn gpu_engine(model: &safeuav::Model, h: usize, w: usize, batch: usize, precision: Precision) -> Option<Engine> {
    let config = EngineConfig { height: h, width: w, batch, backend: Backend::Gpu, precision, ..Default::default() };
    match Engine::new(model, &config) {
        Ok(e) => Some(e),
        Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
            common::skipped(format_args!("no GPU adapter ({why})"));
            None
        }
        Err(e) => panic!("GPU engine: {e}"),
    }
}

#[test]
fn whole_nets_f32_match_pytorch_and_the_cpu_reference() {
    for case in net_cases() {
        let model = case.model();
        let Some(mut gpu) = gpu_engine(&model, case.height, case.width, case.batch, Precision::F32) else {
            return;
        };
        let mut got = vec![0.0; case.output.len()];
        gpu.run(&case.input, &mut got).unwrap();
        let vs_torch = Agreement::of(&got, &case.output, case.cout);
        eprintln!("{} on {}: vs PyTorch {vs_torch}", case.name, gpu.device());
        assert!(vs_torch.within_f32(), "{}: {vs_torch}", case.name);
        if case.cout == 3 {
            assert!(vs_torch.argmax >= 0.999, "{}: {vs_torch}", case.name);
        }
        let config =
            EngineConfig { height: case.height, width: case.width, batch: case.batch, backend: Backend::Cpu, ..Default::default() };
        let mut cpu = Engine::new(&model, &config).unwrap();
        let mut reference = vec![0.0; got.len()];
        cpu.run(&case.input, &mut reference).unwrap();
        let vs_cpu = Agreement::of(&got, &reference, case.cout);
        assert!(vs_cpu.within_f32(), "{}: vs CPU {vs_cpu}", case.name);
        let mut again = vec![0.0; got.len()];
        gpu.run(&case.input, &mut again).unwrap();
        assert!(again == got, "{}: two runs differ", case.name);
    }
}

/// The f16 tolerance of a whole net against PyTorch: nmse, and for HVO the per-pixel class.
fn assert_f16_close(what: &str, a: &Agreement, cout: usize) {
    eprintln!("{what} f16 vs PyTorch: {a}");
    assert!(a.nmse <= 1e-4, "{what}: {a}");
    if cout == 3 {
        assert!(a.argmax >= 0.995, "{what}: {a}");
    }
}

#[test]
fn whole_nets_f16_stay_close() {
    for case in net_cases() {
        let model = case.model();
        let Some(mut gpu) = gpu_engine(&model, case.height, case.width, case.batch, Precision::F16) else {
            return;
        };
        let mut got = vec![0.0; case.output.len()];
        gpu.run(&case.input, &mut got).unwrap();
        assert_f16_close(&case.name, &Agreement::of(&got, &case.output, case.cout), case.cout);
    }
}

/// The batch-2 cases of both nets (every kernel, both input widths, both heads, batch offsets),
/// one Large per head (a Large engine per kernel shape costs seconds on lavapipe), each with its
/// model, a CPU config and the CPU reference's output; `large` picks one net (`None`: both).
fn batch2_cases(large: Option<bool>) -> Vec<(common::NetCase, safeuav::Model, EngineConfig, Vec<f32>)> {
    let cases = net_cases().into_iter().filter(|c| {
        c.batch == 2
            && (c.name.starts_with("small") || c.name == "large_cin3_cout3_24x32_b2" || c.name == "large_cin4_cout1_24x32_b2")
            && large.is_none_or(|l| c.name.starts_with("large") == l)
    });
    cases
        .map(|case| {
            let model = case.model();
            let config =
                EngineConfig { height: case.height, width: case.width, batch: case.batch, backend: Backend::Cpu, ..Default::default() };
            let mut reference = vec![0.0; case.output.len()];
            Engine::new(&model, &config).unwrap().run(&case.input, &mut reference).unwrap();
            (case, model, config, reference)
        })
        .collect()
}

/// One GPU run of `case` against the CPU reference's output: f32 within f32 rounding, f16 within
/// its nmse; `what` names the kernel configuration in the messages.
fn assert_runs_as_the_reference(gpu: &mut Engine, case: &common::NetCase, reference: &[f32], precision: Precision, what: &str) {
    let mut got = vec![0.0; case.output.len()];
    gpu.run(&case.input, &mut got).unwrap();
    let a = Agreement::of(&got, reference, case.cout);
    eprintln!("{} {what} {}: vs CPU {a}", case.name, precision.name());
    match precision {
        Precision::F32 => assert!(a.within_f32(), "{} {what}: vs CPU {a}", case.name),
        _ => assert!(a.nmse <= 1e-4, "{} {what} f16: vs CPU {a}", case.name),
    }
}

/// Every workgroup block the tuner can choose runs the nets as the CPU reference does, in f32 and
/// (the default blocks, single and double-buffered) f16: the kernel real GPUs default to, which
/// lavapipe never picks itself. One test per net, so that the test threads share the work.
fn every_tiled_block_matches_the_cpu_reference(large: bool) {
    use safeuav::gpu::{select::BLOCKS, Block};
    let cases = batch2_cases(Some(large));
    assert!(!cases.is_empty(), "no batch-2 case of that net in the fixtures");
    for (case, model, config, reference) in cases {
        // Large (an engine build of many pipelines per block on lavapipe) runs the default blocks.
        let defaults = [Block::WIDE, Block::NARROW];
        let blocks = if large { &defaults[..] } else { &BLOCKS[..] };
        for &block in blocks {
            // The defaults, in one buffer and two, at both precisions.
            let default = [Block::WIDE, Block::NARROW].contains(&Block { double: false, ..block });
            let precisions: &[Precision] = if default { &[Precision::F32, Precision::F16] } else { &[Precision::F32] };
            for &precision in precisions {
                let config = EngineConfig { backend: Backend::Gpu, precision, block: Some(block), ..config.clone() };
                let Some(mut gpu) = common::engine_or_skip(&model, &config) else { return };
                assert!(gpu.kernels().iter().any(|k| k.contains("tiled")), "{:?}", gpu.kernels());
                assert_runs_as_the_reference(&mut gpu, &case, &reference, precision, &block.to_string());
            }
        }
    }
}

#[test]
fn every_tiled_block_runs_small_as_the_cpu_reference_does() {
    every_tiled_block_matches_the_cpu_reference(false);
}

#[test]
fn every_tiled_block_runs_large_as_the_cpu_reference_does() {
    every_tiled_block_matches_the_cpu_reference(true);
}

/// Every tile shape the engine can be given runs the nets as the CPU reference does, the real-GPU
/// default (`Tiles::HARDWARE`, which lavapipe would not pick) included, in f32 and f16. One test per
/// net, as above.
fn every_tile_shape_matches_the_cpu_reference(large: bool) {
    use safeuav::gpu::Tiles;
    let shapes = [
        Tiles::HARDWARE,
        Tiles::SOFTWARE,
        Tiles { px: 1, cov: 1, window_px: 1, narrow_cov: 1 },
        Tiles { px: 16, cov: 4, window_px: 16, narrow_cov: 4 },
        Tiles { px: 3, cov: 3, window_px: 5, narrow_cov: 1 },
    ];
    let cases = batch2_cases(Some(large));
    assert!(!cases.is_empty(), "no batch-2 case of that net in the fixtures");
    for (case, model, config, reference) in cases {
        for (i, tiles) in shapes.iter().enumerate() {
            let precisions: &[Precision] = if i == 0 { &[Precision::F32, Precision::F16] } else { &[Precision::F32] };
            for &precision in precisions {
                let config = EngineConfig { backend: Backend::Gpu, precision, tiles: Some(*tiles), ..config.clone() };
                let mut gpu = match Engine::new(&model, &config) {
                    Ok(e) => e,
                    Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
                        common::skipped(format_args!("no GPU adapter ({why})"));
                        return;
                    }
                    Err(e) => panic!("{}: GPU engine with {tiles:?}: {e}", case.name),
                };
                assert_runs_as_the_reference(&mut gpu, &case, &reference, precision, &format!("{tiles:?}"));
            }
        }
    }
}

#[test]
fn every_tile_shape_runs_small_as_the_cpu_reference_does() {
    every_tile_shape_matches_the_cpu_reference(false);
}

#[test]
fn every_tile_shape_runs_large_as_the_cpu_reference_does() {
    every_tile_shape_matches_the_cpu_reference(true);
}

/// A tile shape the engine cannot run is refused when the engine is built.
#[test]
fn a_zero_pixel_tile_is_refused() {
    use safeuav::gpu::Tiles;
    let bad = EngineConfig { backend: Backend::Gpu, tiles: Some(Tiles { px: 0, ..Tiles::HARDWARE }), ..Default::default() };
    let model = net_cases()[0].model();
    match Engine::new(&model, &bad) {
        Err(Error::NoDevice(_)) => {}
        Err(e) => assert!(e.to_string().contains("conv tiles: expected"), "{e}"),
        Ok(_) => panic!("a zero-pixel tile was accepted"),
    }
}

/// The cooperative-matrix kernel (f16) runs both nets as PyTorch does, at every shape the tuner
/// times on the adapter's matrix units, to the tolerance of the other f16 kernels: only where the
/// adapter has them (lavapipe of Mesa 26, tools/lavapipe-next/; a real GPU). Elsewhere, CI's
/// Mesa 22 lavapipe among them, it says it skipped; SAFEUAV_REQUIRE_MATRIX=1 makes that a failure.
#[test]
fn the_matrix_kernel_runs_both_nets_as_pytorch_does_at_f16() {
    use safeuav::gpu::{select, Matrix};
    let cases = batch2_cases(None);
    assert!(cases.iter().any(|c| c.0.name.starts_with("large")) && cases.iter().any(|c| c.0.name.starts_with("small")));
    for (case, model, config, _) in cases {
        let probe = EngineConfig { backend: Backend::Gpu, precision: Precision::F16, ..config.clone() };
        let Some(probe) = common::engine_or_skip(&model, &probe) else { return };
        let Some(unit) = common::matrix_unit_or_skip(probe.gpu().expect("a GPU engine")) else { return };
        let shapes: Vec<Matrix> = select::matrix_shapes(unit).collect();
        assert!(!shapes.is_empty(), "{unit:?}: no matrix shape to time");
        for m in shapes {
            let config = EngineConfig { backend: Backend::Gpu, precision: Precision::F16, matrix: Some(m), ..config.clone() };
            let mut gpu = Engine::new(&model, &config).unwrap();
            let mut got = vec![0.0; case.output.len()];
            gpu.run(&case.input, &mut got).unwrap();
            assert_f16_close(&format!("{} {m}", case.name), &Agreement::of(&got, &case.output, case.cout), case.cout);
        }
    }
}
