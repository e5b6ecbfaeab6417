//! `safeuav convert` / `inspect` on real files written by torch (tests/fixtures/make_checkpoints.py):
//! every format converts, the converted model reproduces PyTorch's output, and broken or mismatched
//! inputs are errors (never panics) that leave no output file.

use safeuav::compare::Agreement;
use safeuav::{Backend, Engine, EngineConfig, Model};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const FORMATS: [&str; 4] = ["state_dict.pth", "reference_zip.pkl", "reference_legacy.pkl", "reference_named.pkl"];

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/checkpoints/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn safeuav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_safeuav")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    crate::common::scratch("convert", name)
}

fn golden() -> (Vec<u8>, Vec<f32>) {
    let bytes = std::fs::read(fixture("golden.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let frame = st.tensor("frame").unwrap().data().to_vec();
    let out = st.tensor("output").unwrap().data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    (frame, out)
}

fn infer(model: &Path) -> Vec<f32> {
    let model = Model::load(model).unwrap();
    let config = EngineConfig { height: 16, width: 24, backend: Backend::Cpu, ..Default::default() };
    let mut e = Engine::new(&model, &config).unwrap();
    let (frame, _) = golden();
    let mut out = vec![0.0; 16 * 24 * 3];
    e.run_rgb8(&frame, 24 * 3, &mut out).unwrap();
    out
}

#[test]
fn every_format_converts_and_reproduces_pytorch() {
    let dir = scratch("formats");
    let (_, want) = golden();
    for f in FORMATS {
        let out = dir.join(format!("{f}.safetensors"));
        let o = safeuav(&["convert", &fixture(f), "-o", out.to_str().unwrap()]);
        assert!(o.status.success(), "{f}: {}", stderr(&o));
        let a = Agreement::of(&infer(&out), &want, 3);
        assert!(a.within_f32() && a.argmax >= 0.999, "{f}: {a}");
        let m = Model::load(&out).unwrap();
        assert_eq!(m.meta.extra["safeuav.source"], f);
        assert_eq!(m.meta.extra["safeuav.source_sha256"].len(), 64);
        assert!(m.meta.extra["safeuav.converter"].starts_with("safeuav convert"));
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
        assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
    }
    // safetensors in: re-validated, re-typed, metadata changed.
    let first = dir.join("state_dict.pth.safetensors");
    let f16 = dir.join("f16.safetensors");
    let o = safeuav(&["convert", first.to_str().unwrap(), "-o", f16.to_str().unwrap(), "--dtype", "f16", "--color-order", "bgr"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = Model::load(&f16).unwrap();
    assert_eq!(m.meta.color_order, safeuav::model::ColorOrder::Bgr);
    assert_eq!(m.tensor("down1.weight").dtype, safeuav::model::DType::F16);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn contradicting_options_and_wrong_nets_name_what_differs() {
    let dir = scratch("mismatch");
    let out = dir.join("m.safetensors");
    let out_s = out.to_str().unwrap();
    let sd = fixture("state_dict.pth");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--arch", "large"],
            "metadata '--arch': expected a large net (e.g. 'downBlock1.conv1.weight'), found 'a small 3->3 net (38 tensors",
        ),
        (vec!["--in-channels", "4"], "tensor 'down1.weight': expected shape [16, 4, 3, 3], found [16, 3, 3, 3]"),
        (vec!["--task", "depth", "--depth-scale", "300"], "tensor 'finalConv.weight': expected shape [1, 16, 1, 1], found [3, 16, 1, 1]"),
        (vec!["--inputs", "rgb,depth"], "safeuav.inputs"),
    ];
    for (args, msg) in cases {
        let mut all = vec!["convert", sd.as_str(), "-o", out_s];
        all.extend(&args);
        let o = safeuav(&all);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(stderr(&o).contains(msg), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} left an output");
    }
    // A positional list of the wrong length is no net either.
    let o = safeuav(&["convert", &fixture("golden.safetensors"), "-o", out_s]);
    assert!(!o.status.success() && stderr(&o).contains("no SafeUAV net found"), "{}", stderr(&o));
    assert!(!out.exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn depth_models_need_their_scale() {
    let dir = scratch("depth");
    // A depth net as a plain safetensors state_dict, without our metadata.
    let model =
        Model::seeded(safeuav::model::ModelMeta::new(safeuav::Arch::Large, safeuav::model::Task::Depth, 4), 3, safeuav::model::DType::F32)
            .unwrap();
    let data: Vec<(String, Vec<usize>, Vec<u8>)> =
        model.tensors.iter().map(|(n, t)| (n.clone(), t.shape.clone(), t.values.iter().flat_map(|v| v.to_le_bytes()).collect())).collect();
    let views: Vec<_> = data
        .iter()
        .map(|(n, s, b)| (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap()))
        .collect();
    let plain = dir.join("plain.safetensors");
    std::fs::write(&plain, safetensors::serialize(views, None).unwrap()).unwrap();
    let out = dir.join("m.safetensors");
    let o = safeuav(&["convert", plain.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(!o.status.success() && stderr(&o).contains("--depth-scale"), "{}", stderr(&o));
    assert!(!out.exists());
    let o =
        safeuav(&["convert", plain.to_str().unwrap(), "-o", out.to_str().unwrap(), "--depth-scale", "318.469", "--inputs", "rgb,depth"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = Model::load(&out).unwrap();
    assert_eq!((m.meta.arch, m.meta.in_channels, m.meta.task), (safeuav::Arch::Large, 4, safeuav::model::Task::Depth));
    assert_eq!(m.meta.depth_scale, Some(318.469));
    assert_eq!(m.tensors, model.tensors);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn truncated_and_corrupted_files_are_errors_not_panics() {
    let dir = scratch("broken");
    let out = dir.join("m.safetensors");
    for f in FORMATS {
        let bytes = std::fs::read(fixture(f)).unwrap();
        let mut variants: Vec<(String, Vec<u8>)> =
            [0, 10, 200, bytes.len() / 2, bytes.len() - 1].iter().map(|&n| (format!("cut at {n}"), bytes[..n].to_vec())).collect();
        let mut flipped = bytes.clone();
        for b in flipped.iter_mut().take(64).skip(2) {
            *b ^= 0x5a;
        }
        variants.push(("header flipped".into(), flipped));
        for (what, data) in variants {
            let path = dir.join("broken.bin");
            std::fs::write(&path, &data).unwrap();
            let o = safeuav(&["convert", path.to_str().unwrap(), "-o", out.to_str().unwrap()]);
            assert!(!o.status.success(), "{f} {what}: converted");
            assert!(stderr(&o).contains("error:"), "{f} {what}: {}", stderr(&o));
            assert!(!out.exists(), "{f} {what}: left an output");
            let o = safeuav(&["inspect", path.to_str().unwrap()]);
            assert!(o.status.code().is_some(), "{f} {what}: inspect crashed");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn inspect_reports_the_net_and_readiness() {
    let o = safeuav(&["inspect", "--json", &fixture("reference_legacy.pkl")]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["format"], "pytorch legacy");
    assert_eq!(v["net"]["arch"], "small");
    assert_eq!(v["net"]["out_channels"], 3);
    assert_eq!(v["ready"], false);
    assert!(v["status"].as_str().unwrap().contains("safeuav convert"));
    let dir = scratch("inspect");
    let out = dir.join("m.safetensors");
    assert!(safeuav(&["convert", &fixture("reference_zip.pkl"), "-o", out.to_str().unwrap()]).status.success());
    let o = safeuav(&["inspect", out.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("ready to run") && text.contains("safeuav.arch = small") && text.contains("down1.weight"), "{text}");
    std::fs::remove_dir_all(&dir).unwrap();
}
