use super::*;

fn plan(arch: Arch, cin: usize, cout: usize, h: usize, w: usize) -> Plan {
    Plan::new(NetConfig::new(arch, cin, cout).with_size(h, w, 1)).unwrap()
}

#[test]
fn parameter_counts_match_the_paper() {
    assert_eq!(plan(Arch::Large, 3, 1, 240, 320).param_count(), 23_894_977);
    assert_eq!(plan(Arch::Small, 3, 1, 240, 320).param_count(), 1_029_249);
}

#[test]
fn macs_at_240x320_match_the_paper() {
    let large = plan(Arch::Large, 3, 1, 240, 320).macs() as f64 / 1e9;
    let small = plan(Arch::Small, 3, 1, 240, 320).macs() as f64 / 1e9;
    assert!((large - 63.84).abs() < 0.005, "large {large} GMAC");
    assert!((small - 2.11).abs() < 0.005, "small {small} GMAC");
}

#[test]
fn largest_weight_is_the_bottleneck_transposed_conv() {
    let p = plan(Arch::Large, 3, 1, 240, 320);
    let biggest = p.params().max_by_key(|s| s.len()).unwrap();
    assert_eq!(biggest.name, "bottleneck.finalLayer.convt.upSampleLayer.upSample.weight");
    assert_eq!(biggest.shape, vec![3072, 256, 3, 3]);
}

#[test]
fn macs_scale_with_batch_and_channels() {
    let one = Plan::new(NetConfig::new(Arch::Small, 4, 3).with_size(16, 24, 1)).unwrap();
    let two = Plan::new(NetConfig::new(Arch::Small, 4, 3).with_size(16, 24, 2)).unwrap();
    assert_eq!(two.macs(), 2 * one.macs());
    assert_eq!(one.params().next().unwrap().shape, vec![16, 4, 3, 3]);
    assert_eq!(one.params().last().unwrap().shape, vec![3]);
}

#[test]
fn every_slice_is_inside_its_tensor_and_shapes_chain() {
    for arch in [Arch::Large, Arch::Small] {
        let p = plan(arch, 4, 3, 24, 40);
        for l in &p.layers {
            for s in [Some(l.input), Some(l.output), l.epilogue.add, l.epilogue.sum_into.map(|s| s.dst)].into_iter().flatten() {
                assert!(s.offset + s.channels <= p.tensors[s.tensor].channels, "{}", l.name);
            }
            let (ih, iw) = l.in_size;
            let expect = match l.op {
                Op::Conv3x3 { stride, .. } => (ih / stride, iw / stride),
                Op::MaxPool2x2 => (ih / 2, iw / 2),
                Op::ConvTranspose3x3 { .. } => (ih * 2, iw * 2),
                Op::Conv1x1 => (ih, iw),
            };
            assert_eq!(l.out_size, expect, "{}", l.name);
        }
        assert_eq!(p.tensors[p.output].channels, 3);
    }
}

#[test]
fn transposed_conv_regions_follow_crop_and_pad() {
    let large = plan(Arch::Large, 3, 1, 16, 24);
    let t = large.layers.iter().find(|l| l.name == "up1.convt.upSampleLayer.upSample").unwrap();
    assert_eq!((t.in_size, t.out_size, t.valid_out()), ((8, 12), (16, 24), (16, 24)));
    let small = plan(Arch::Small, 3, 1, 16, 24);
    let t = small.layers.iter().find(|l| l.name == "up1_tr").unwrap();
    assert_eq!((t.in_size, t.out_size, t.valid_out()), ((8, 12), (16, 24), (15, 23)));
}

#[test]
fn bad_configs_are_typed_errors() {
    let base = NetConfig::new(Arch::Small, 3, 1);
    assert_eq!(Plan::new(base.with_size(100, 320, 1)).unwrap_err(), ConfigError::SizeNotMultipleOf8 { dim: "height", found: 100 });
    assert!(matches!(Plan::new(base.with_size(240, 0, 1)), Err(ConfigError::SizeNotMultipleOf8 { dim: "width", .. })));
    assert!(matches!(Plan::new(base.with_size(8192, 8, 1)), Err(ConfigError::TooLarge { what: "height", .. })));
    assert!(matches!(Plan::new(base.with_size(4096, 4096, 2)), Err(ConfigError::TooLarge { .. })));
    assert!(matches!(Plan::new(base.with_size(240, 320, 0)), Err(ConfigError::OutOfRange { what: "batch", .. })));
    let bad_cin = NetConfig { in_channels: 9, ..base };
    assert!(matches!(Plan::new(bad_cin), Err(ConfigError::OutOfRange { what: "in_channels", found: 9, .. })));
    let bad_cout = NetConfig { out_channels: 0, ..base };
    assert!(matches!(Plan::new(bad_cout), Err(ConfigError::OutOfRange { what: "out_channels", .. })));
    assert_eq!("medium".parse::<Arch>().unwrap_err().to_string(), "unknown arch 'medium', expected one of: large, small");
    assert_eq!(parse_size("240x320").unwrap(), (240, 320));
    assert!(parse_size("240").is_err() && parse_size("ax3").is_err());
}
