//! The CPU reference against PyTorch: every op alone, then both whole nets.

mod common;

use common::{net_cases, Fixtures};
use safeuav::compare::Agreement;
use safeuav::cpu::conv::{conv, ConvOut, ConvWeights, TapMap, View};
use safeuav::cpu::pool::max_pool_2x2;
use safeuav::cpu::CpuEngine;

fn check(name: &str, got: &[f32], want: &[f32], channels: usize) {
    let a = Agreement::of(got, want, channels);
    assert!(a.within_f32(), "{name}: {a}");
    if channels == 3 {
        assert!(a.argmax >= 0.999, "{name}: {a}");
    }
}

#[test]
fn every_op_matches_pytorch() {
    let fx = Fixtures::load("ops.safetensors");
    let cases = fx.cases();
    assert!(cases.len() >= 20, "only {} op cases", cases.len());
    for (name, f) in cases {
        let (xs, x) = fx.get(&format!("{name}/input"));
        let (ys, want) = fx.get(&format!("{name}/output"));
        let (n, h, w, cin) = (xs[0], xs[1], xs[2], xs[3]);
        let (oh, ow, cout) = (ys[1], ys[2], ys[3]);
        let mut got = vec![f32::NAN; want.len()];
        let input = View::dense(x, cin, h, w);
        let param = |k: &str| f[k].parse::<usize>().unwrap();
        let weights = || {
            let (_, wt) = fx.get(&format!("{name}/weight"));
            let (_, b) = fx.get(&format!("{name}/bias"));
            (wt, b)
        };
        match f["op"].as_str() {
            "conv" => {
                let (wt, b) = weights();
                let d = param("dilation");
                let map = TapMap::Conv {
                    stride: param("stride"),
                    pad: d,
                    dilation: d,
                };
                let out = ConvOut {
                    height: oh,
                    width: ow,
                    valid: (oh, ow),
                    relu: param("relu") == 1,
                };
                conv(
                    &ConvWeights::from_conv(wt, b, cin, cout, 3),
                    map,
                    input,
                    out,
                    &mut got,
                );
            }
            "convT" => {
                let (wt, b) = weights();
                let pad = param("padding");
                let valid = (
                    (2 * h + 1 - 2 * pad).min(2 * h),
                    (2 * w + 1 - 2 * pad).min(2 * w),
                );
                let out = ConvOut {
                    height: oh,
                    width: ow,
                    valid,
                    relu: true,
                };
                conv(
                    &ConvWeights::from_transposed(wt, b, cin, cout, 3),
                    TapMap::Transposed { stride: 2, pad },
                    input,
                    out,
                    &mut got,
                );
                if let Some((_, skip)) = fx.try_get(&format!("{name}/skip")) {
                    got.iter_mut().zip(skip).for_each(|(g, s)| *g += s);
                }
            }
            "head" => {
                let (wt, b) = weights();
                let out = ConvOut {
                    height: oh,
                    width: ow,
                    valid: (oh, ow),
                    relu: false,
                };
                conv(
                    &ConvWeights::from_conv(wt, b, cin, cout, 1),
                    TapMap::Conv {
                        stride: 1,
                        pad: 0,
                        dilation: 1,
                    },
                    input,
                    out,
                    &mut got,
                );
            }
            "maxpool" => max_pool_2x2(input, cin, &mut got),
            other => panic!("{name}: unknown op {other}"),
        }
        assert_eq!(got.len(), n * oh * ow * cout);
        check(&name, &got, want, 1);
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
