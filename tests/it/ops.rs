//! Every op alone, through both engines' own runners, against PyTorch (tests/fixtures/ops.safetensors).

use crate::common;

use common::op_cases;
use safeuav::compare::Agreement;
use safeuav::fast::{FastEngine, Isa, Winograd};
#[cfg(feature = "gpu")]
use safeuav::gpu::{GpuEngine, KernelConfig};
use safeuav::host::HostNet;
#[cfg(feature = "gpu")]
use safeuav::model::{ModelMeta, Task};
use safeuav::reference::CpuEngine;
use safeuav::Error;
#[cfg(feature = "gpu")]
use safeuav::{Arch, Precision};

#[test]
fn every_op_on_the_cpu_matches_pytorch() {
    let cases = op_cases();
    assert!(cases.len() >= 20);
    for case in cases {
        let mut e = CpuEngine::with_weights(case.plan.clone(), case.weights.clone()).unwrap();
        if let Some((t, s)) = &case.skip {
            e.write_tensor(*t, s).unwrap();
        }
        let mut got = vec![f32::NAN; case.output.len()];
        e.run(&case.input, &mut got).unwrap();
        let a = Agreement::of(&got, &case.output, 1);
        assert!(a.within_f32(), "{}: {a}", case.name);
    }
}

/// The fast CPU engine on every instruction set this CPU runs, against PyTorch and the reference.
#[test]
fn every_op_on_the_fast_cpu_engine_matches_pytorch_and_the_reference() {
    let isas = Isa::all_supported();
    assert!(isas.contains(&Isa::Portable));
    for case in op_cases() {
        let mut reference = CpuEngine::with_weights(case.plan.clone(), case.weights.clone()).unwrap();
        if let Some((t, s)) = &case.skip {
            reference.write_tensor(*t, s).unwrap();
        }
        let mut want = vec![0.0; case.output.len()];
        reference.run(&case.input, &mut want).unwrap();
        for &isa in &isas {
            // Winograd on every stride-1 undilated conv, then on none: both paths on every shape.
            for winograd in [Winograd::All, Winograd::Off] {
                let mut e = FastEngine::with_options(case.plan.clone(), case.weights.clone(), isa, winograd).unwrap();
                if let Some((t, s)) = &case.skip {
                    e.write_tensor(*t, s).unwrap();
                }
                let mut got = vec![f32::NAN; case.output.len()];
                e.run(&case.input, &mut got).unwrap();
                let what = format!("{} on {} (winograd {winograd:?})", case.name, isa.name());
                let a = Agreement::of(&got, &case.output, 1);
                assert!(a.within_f32(), "{what} vs PyTorch: {a}");
                let b = Agreement::of(&got, &want, 1);
                assert!(b.within_f32(), "{what} vs the reference: {b}");
            }
        }
    }
}

#[cfg(feature = "gpu")]
#[test]
fn every_op_on_the_gpu_matches_pytorch_and_the_cpu() {
    every_op_matches(&KernelConfig::default());
}

#[cfg(feature = "gpu")]
/// The same single-op cases (odd widths, 1xN maps, dilation past the map, both transposed convs,
/// stride 2, channel tails) on the workgroup-tiled kernel at every block the tuner can choose.
#[test]
fn every_op_on_every_tiled_block_matches_pytorch_and_the_cpu() {
    for block in safeuav::gpu::select::BLOCKS {
        every_op_matches(&KernelConfig { block: Some(block), ..Default::default() });
    }
}

#[cfg(feature = "gpu")]
fn every_op_matches(kernels: &KernelConfig) {
    for case in op_cases() {
        let Some(mut gpu) = gpu_engine(&case, Precision::F32, kernels) else {
            return;
        };
        let mut cpu = CpuEngine::with_weights(case.plan.clone(), case.weights.clone()).unwrap();
        if let Some((t, s)) = &case.skip {
            gpu.write_tensor(*t, s).unwrap();
            cpu.write_tensor(*t, s).unwrap();
        }
        let mut got = vec![f32::NAN; case.output.len()];
        gpu.run(safeuav::gpu::GpuInput::F32(&case.input), safeuav::Output::F32(&mut got)).unwrap();
        let a = Agreement::of(&got, &case.output, 1);
        let kernel = gpu.kernels().collect::<Vec<_>>().join(",");
        assert!(a.within_f32(), "{} ({kernel}) vs PyTorch: {a}", case.name);
        let mut reference = vec![0.0; got.len()];
        cpu.run(&case.input, &mut reference).unwrap();
        let b = Agreement::of(&got, &reference, 1);
        assert!(b.within_f32(), "{} ({kernel}) vs CPU: {b}", case.name);
    }
}

#[cfg(feature = "gpu")]
fn gpu_engine(case: &common::OpCase, precision: Precision, kernels: &KernelConfig) -> Option<GpuEngine> {
    let meta = ModelMeta::new(Arch::Small, Task::Hvo, 3);
    match GpuEngine::with_weights(case.plan.clone(), case.weights.clone(), &meta, precision, (None, kernels), false) {
        Ok(e) => Some(e),
        Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
            common::skipped(format_args!("no GPU adapter ({why})"));
            None
        }
        Err(e) => panic!("{}: {e}", case.name),
    }
}

#[cfg(feature = "gpu")]
/// The f16 kernels on one-op plans, whose input and output tensors stay f32: the weights must be
/// read as the f16 they were uploaded as (a plan without any f16 activation once read them as f32).
/// Same tolerance as the whole nets at f16 (tests/it/gpu_golden.rs). The adapter's default kernels and
/// every tiled block the tuner can choose, single and double-buffered.
#[test]
fn every_op_on_the_gpu_at_f16_stays_close_to_pytorch() {
    let mut configs = vec![KernelConfig::default()];
    configs.extend(safeuav::gpu::select::BLOCKS.iter().map(|&b| KernelConfig { block: Some(b), ..Default::default() }));
    for case in op_cases() {
        for kernels in &configs {
            let Some(mut gpu) = gpu_engine(&case, Precision::F16, kernels) else {
                return;
            };
            if let Some((t, s)) = &case.skip {
                gpu.write_tensor(*t, s).unwrap();
            }
            let mut got = vec![f32::NAN; case.output.len()];
            gpu.run(safeuav::gpu::GpuInput::F32(&case.input), safeuav::Output::F32(&mut got)).unwrap();
            let a = Agreement::of(&got, &case.output, 1);
            assert!(a.nmse <= 1e-4, "{} ({}) at f16 vs PyTorch: {a}", case.name, gpu.kernels().collect::<Vec<_>>().join(","));
        }
    }
}

#[cfg(feature = "gpu")]
/// The same single-op cases at f16 on the cooperative-matrix kernel, every shape the tuner times,
/// where the adapter has matrix units (lavapipe of Mesa 26, tools/lavapipe-next/; a real GPU): the
/// odd shapes, dilations, transposed convs and channel tails the nets never reach with whole
/// fragments. Elsewhere (CI's Mesa 22 lavapipe) nothing can run it, and the test says so.
#[test]
fn every_op_on_the_matrix_units_at_f16_stays_close_to_pytorch() {
    use safeuav::gpu::{select, Matrix};
    let cases = op_cases();
    let Some(probe) = gpu_engine(&cases[0], Precision::F16, &KernelConfig::default()) else { return };
    let Some(unit) = common::matrix_unit_or_skip(probe.gpu()) else { return };
    let shapes: Vec<Matrix> = select::matrix_shapes(unit).collect();
    assert!(!shapes.is_empty(), "{unit:?}: no matrix shape to time");
    for m in shapes {
        let kernels = KernelConfig { matrix: Some(m), ..Default::default() };
        for case in &cases {
            let mut gpu = gpu_engine(case, Precision::F16, &kernels).unwrap();
            if let Some((t, s)) = &case.skip {
                gpu.write_tensor(*t, s).unwrap();
            }
            let mut got = vec![f32::NAN; case.output.len()];
            gpu.run(safeuav::gpu::GpuInput::F32(&case.input), safeuav::Output::F32(&mut got)).unwrap();
            let a = Agreement::of(&got, &case.output, 1);
            eprintln!("{} {m}: vs PyTorch {a}", case.name);
            assert!(a.nmse <= 1e-4, "{} ({m}) at f16 vs PyTorch: {a}", case.name);
        }
    }
}

/// A hand-made plan the kernels cannot run safely is an error, not a write past a buffer: a slice
/// beyond its tensor, a pool larger than its input, a layer writing what it reads.
#[test]
fn the_fast_cpu_engine_refuses_plans_it_cannot_run() {
    let cases = op_cases();
    let conv = cases.iter().find(|c| c.name == "conv_odd_5x7").unwrap();
    let refused = |plan: safeuav::Plan, weights| match FastEngine::with_weights(plan, weights) {
        Err(Error::InvalidArgument(m)) => m,
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    };
    let mut plan = conv.plan.clone();
    plan.layers[0].output.offset = 2;
    assert!(refused(plan, conv.weights.clone()).contains("outside its tensor"));
    let mut plan = conv.plan.clone();
    plan.layers[0].out_size.1 += 1;
    assert!(refused(plan, conv.weights.clone()).contains("not its tensors'"));
    let mut plan = conv.plan.clone();
    plan.layers[0].output = plan.layers[0].input;
    plan.layers[0].out_size = plan.layers[0].in_size;
    let m = refused(plan, vec![Some(safeuav::model::ConvWeights::from_conv(&[0.0; 81], &[0.0; 3], 3, 3, 3))]);
    assert!(m.contains("writes a slice that it reads"), "{m}");
    let pool = cases.iter().find(|c| c.name == "maxpool_4x6").unwrap();
    let mut plan = pool.plan.clone();
    plan.tensors[1].height *= 2;
    plan.layers[0].out_size.0 *= 2;
    assert!(refused(plan, pool.weights.clone()).contains("the op gives"));
}
