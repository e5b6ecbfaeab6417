//! The CPU reference against PyTorch on both whole nets (single ops: tests/it/ops.rs).

use crate::common;

use common::{net_cases, Fixtures};
use safeuav::compare::Agreement;
use safeuav::fast::{FastEngine, Isa, Winograd};
use safeuav::host::HostNet;
use safeuav::reference::CpuEngine;

fn check(name: &str, got: &[f32], want: &[f32], channels: usize) {
    let a = Agreement::of(got, want, channels);
    assert!(a.within_f32(), "{name}: {a}");
    if channels == 3 {
        assert!(a.argmax >= 0.999, "{name}: {a}");
    }
}

#[test]
fn fixture_parameter_order_is_the_plan_order() {
    let fx = Fixtures::load("nets.safetensors");
    for arch in [safeuav::Arch::Large, safeuav::Arch::Small] {
        let plan = safeuav::Plan::new(safeuav::NetConfig::new(arch, 3, 1)).unwrap();
        let ours: Vec<_> = plan.params().map(|p| p.name.as_str()).collect();
        assert_eq!(fx.meta[&format!("{arch}.params")], ours.join(","), "{arch}");
    }
}

#[test]
fn both_whole_nets_match_pytorch() {
    let cases = net_cases();
    assert_eq!(cases.len(), 16);
    for case in cases {
        let model = case.model();
        let plan = model.plan(case.height, case.width, case.batch).unwrap();
        let mut engine = CpuEngine::new(&model, plan).unwrap();
        let mut got = vec![0.0; case.output.len()];
        engine.run(&case.input, &mut got).unwrap();
        check(&case.name, &got, &case.output, case.cout);
        let a = Agreement::of(&got, &case.output, case.cout);
        eprintln!("{}: {a}", case.name);
    }
}

/// The fast CPU engine on every instruction set this CPU runs: both nets, every Cin/Cout/size/batch
/// of the fixtures, against PyTorch.
#[test]
fn both_whole_nets_on_the_fast_cpu_engine_match_pytorch() {
    for case in net_cases() {
        let model = case.model();
        for isa in Isa::all_supported() {
            for winograd in [Winograd::Auto, Winograd::All, Winograd::Off] {
                let plan = model.plan(case.height, case.width, case.batch).unwrap();
                let weights = plan.layers.iter().map(|l| safeuav::model::layer_weights(&model, l)).collect();
                let mut engine = FastEngine::with_options(plan, weights, isa, winograd).unwrap();
                let mut got = vec![f32::NAN; case.output.len()];
                engine.run(&case.input, &mut got).unwrap();
                check(&format!("{} on {} (winograd {winograd:?})", case.name, isa.name()), &got, &case.output, case.cout);
            }
        }
    }
}
