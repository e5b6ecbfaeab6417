//! Every op alone, through both engines' own runners, against PyTorch (tests/fixtures/ops.safetensors).

mod common;

use common::op_cases;
use safeuav::compare::Agreement;
use safeuav::cpu::CpuEngine;
use safeuav::gpu::GpuEngine;
use safeuav::model::{ModelMeta, Task};
use safeuav::{Arch, Error, Precision};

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

#[test]
fn every_op_on_the_gpu_matches_pytorch_and_the_cpu() {
    let meta = ModelMeta::new(Arch::Small, Task::Hvo, 3);
    for case in op_cases() {
        let mut gpu = match GpuEngine::with_weights(case.plan.clone(), case.weights.clone(), &meta, Precision::F32, None, false) {
            Ok(e) => e,
            Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
                eprintln!("skipped: no GPU adapter ({why})");
                return;
            }
            Err(e) => panic!("{}: {e}", case.name),
        };
        let mut cpu = CpuEngine::with_weights(case.plan.clone(), case.weights.clone()).unwrap();
        if let Some((t, s)) = &case.skip {
            gpu.write_tensor(*t, s).unwrap();
            cpu.write_tensor(*t, s).unwrap();
        }
        let mut got = vec![f32::NAN; case.output.len()];
        gpu.run(safeuav::gpu::GpuInput::F32(&case.input), safeuav::gpu::GpuOutput::F32(&mut got)).unwrap();
        let a = Agreement::of(&got, &case.output, 1);
        assert!(a.within_f32(), "{} vs PyTorch: {a}", case.name);
        let mut reference = vec![0.0; got.len()];
        cpu.run(&case.input, &mut reference).unwrap();
        let b = Agreement::of(&got, &reference, 1);
        assert!(b.within_f32(), "{} vs CPU: {b}", case.name);
    }
}
