//! The wgpu engine against the CPU reference and the PyTorch fixtures, on whatever adapter wgpu
//! finds (lavapipe in CI). Without an adapter the tests skip with a reason, unless
//! SAFEUAV_REQUIRE_GPU=1, where they fail.

mod common;

use common::net_cases;
use safeuav::compare::Agreement;
use safeuav::{Backend, Engine, EngineConfig, Error, Precision};

/// An engine on the GPU, or `None` (skip) when there is no adapter and none is required.
fn gpu_engine(model: &safeuav::Model, h: usize, w: usize, batch: usize, precision: Precision) -> Option<Engine> {
    let config = EngineConfig { height: h, width: w, batch, backend: Backend::Gpu, precision, ..Default::default() };
    match Engine::new(model, &config) {
        Ok(e) => Some(e),
        Err(Error::NoDevice(why)) if std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1") => {
            eprintln!("skipped: no GPU adapter ({why})");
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

#[test]
fn whole_nets_f16_stay_close() {
    for case in net_cases() {
        let model = case.model();
        let Some(mut gpu) = gpu_engine(&model, case.height, case.width, case.batch, Precision::F16) else {
            return;
        };
        let mut got = vec![0.0; case.output.len()];
        gpu.run(&case.input, &mut got).unwrap();
        let a = Agreement::of(&got, &case.output, case.cout);
        eprintln!("{} f16: {a}", case.name);
        assert!(a.nmse <= 1e-4, "{}: {a}", case.name);
        if case.cout == 3 {
            assert!(a.argmax >= 0.995, "{}: {a}", case.name);
        }
    }
}
