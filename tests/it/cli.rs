//! The `safeuav` binary end to end: outputs, exit codes and messages for bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common;

fn safeuav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_safeuav")).args(args).output().expect("run safeuav")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A fresh scratch folder per test.
fn scratch(name: &str) -> PathBuf {
    crate::common::scratch("cli", name)
}

fn frame(name: &str) -> String {
    format!("{}/examples/frames/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn seeded(dir: &Path, arch: &str, task: &str) -> String {
    let path = dir.join(format!("{arch}-{task}.safetensors")).display().to_string();
    let o = safeuav(&["seeded-model", "--arch", arch, "--task", task, "-o", &path]);
    assert!(o.status.success(), "{}", stderr(&o));
    path
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<_> =
        std::fs::read_dir(dir).map(|d| d.map(|e| e.unwrap().file_name().into_string().unwrap()).collect()).unwrap_or_default();
    v.sort();
    v
}

#[test]
fn plan_prints_table_and_json() {
    let o = safeuav(&["plan", "--arch", "large"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    assert!(text.contains("23894977 parameters") && text.contains("63.84 GMAC"), "{text}");
    let o = safeuav(&["plan", "--arch", "small", "--in-channels", "4", "--out-channels", "3", "--size", "16x24", "--batch", "2", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["layers"].as_array().unwrap().len(), 19);
    assert_eq!(v["layers"][0]["name"], "down1");
    assert_eq!(v["layers"][0]["params"], 4 * 16 * 9 + 16);
    let total: u64 = v["layers"].as_array().unwrap().iter().map(|l| l["macs"].as_u64().unwrap()).sum();
    assert_eq!(v["macs"].as_u64().unwrap(), total);
    assert!(v["params"].as_u64().is_some() && v["layers"][6]["op"] == "conv3x3");
}

#[test]
fn plan_rejects_bad_sizes_and_channels() {
    for (args, msg) in [
        (vec!["--size", "100x320"], "height must be a positive multiple of 8, found 100"),
        (vec!["--in-channels", "9"], "in_channels must be in 1..=8, found 9"),
        (vec!["--size", "240"], "size must be HxW"),
    ] {
        let mut all = vec!["plan", "--arch", "small"];
        all.extend(args);
        let o = safeuav(&all);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(msg), "{}", stderr(&o));
    }
}

#[test]
fn infer_writes_pictures_and_raw_output() {
    let dir = scratch("infer");
    let model = seeded(&dir, "small", "hvo");
    let out = dir.join("out");
    let o = safeuav(&[
        "infer",
        "--model",
        &model,
        "--backend",
        "cpu",
        "--raw",
        "--out",
        out.to_str().unwrap(),
        &frame("village.png"),
        &frame("farm.jpg"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("farm.jpg: 480x640 resized to 240x320"), "{}", stderr(&o));
    assert!(stderr(&o).contains("2 frame(s)"), "{}", stderr(&o));
    assert_eq!(files(&out), ["farm.hvo.png", "farm.npy", "farm.overlay.png", "village.hvo.png", "village.npy", "village.overlay.png"]);
    let img = image::open(out.join("village.hvo.png")).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (320, 240));
    let npy = std::fs::read(out.join("village.npy")).unwrap();
    let header = String::from_utf8_lossy(&npy[..128]);
    assert!(header.contains("'shape': (240, 320, 3") && header.contains("<f4"), "{header}");
    let header_len = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    assert_eq!(npy.len(), 10 + header_len + 240 * 320 * 3 * 4);

    let depth = seeded(&dir, "small", "depth");
    let o = safeuav(&["infer", "--model", &depth, "--size", "64x96", "--out", out.to_str().unwrap(), &frame("village.png")]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("resized to 64x96"));
    assert_eq!(image::open(out.join("village.depth.png")).unwrap().to_rgb8().dimensions(), (96, 64));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn infer_fails_cleanly_on_bad_models_and_images() {
    let dir = scratch("bad");
    let out = dir.join("out");
    let out_s = out.to_str().unwrap();
    let model = seeded(&dir, "small", "hvo");

    let truncated = dir.join("truncated.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 3]).unwrap();
    let not_image = dir.join("notes.png");
    std::fs::write(&not_image, "this is text").unwrap();

    let village = frame("village.png");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--model", truncated.to_str().unwrap(), &village], "not a valid safetensors file"),
        (vec!["--model", "/no/such/model.safetensors", &village], "No such file"),
        (vec!["--model", &model, not_image.to_str().unwrap()], "notes.png"),
        (vec!["--model", &model, &village, "/no/such.png"], "/no/such.png"),
        (vec!["--model", &model, "--size", "250x320", &village], "height must be a positive multiple of 8, found 250"),
        (vec!["--model", &model, "--backend", "cpu", "--precision", "f16", &village], "is for the GPU backend"),
        (vec!["--model", &model, "--backend", "tpu", &village], "backend must be auto, gpu, cpu or reference"),
    ];
    for (args, msg) in cases {
        let mut all = vec!["infer", "--out", out_s];
        all.extend(&args);
        let o = safeuav(&all);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(stderr(&o).contains(msg), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
        assert!(files(&out).is_empty(), "{args:?} left {:?}", files(&out));
    }

    let rgbd = dir.join("rgbd.safetensors");
    let o = safeuav(&["seeded-model", "--arch", "small", "--task", "hvo", "--in-channels", "4", "-o", rgbd.to_str().unwrap()]);
    assert!(o.status.success());
    let o = safeuav(&["infer", "--out", out_s, "--model", rgbd.to_str().unwrap(), &frame("village.png")]);
    assert!(!o.status.success() && stderr(&o).contains("takes inputs 'rgb,depth'"), "{}", stderr(&o));
    assert!(files(&out).is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn infer_on_the_gpu_and_the_fast_cpu_draws_the_reference_pictures() {
    let dir = scratch("gpu");
    for (task, picture) in [("hvo", "hvo"), ("depth", "depth")] {
        let model = seeded(&dir, "small", task);
        let mut pictures = Vec::new();
        for backend in ["reference", "cpu", "gpu"] {
            let out = dir.join(backend);
            let o = safeuav(&["infer", "--model", &model, "--backend", backend, "--out", out.to_str().unwrap(), &frame("village.png")]);
            if backend == "gpu"
                && !o.status.success()
                && stderr(&o).contains("no GPU device")
                && std::env::var("SAFEUAV_REQUIRE_GPU").as_deref() != Ok("1")
            {
                common::skipped(format_args!("{}", stderr(&o)));
                return;
            }
            assert!(o.status.success(), "{backend}: {}", stderr(&o));
            let on = match backend {
                "reference" => "on cpu reference",
                "cpu" => "on cpu fast",
                _ => "on gpu ",
            };
            assert!(stderr(&o).contains(on), "{}", stderr(&o));
            pictures.push(image::open(out.join(format!("village.{picture}.png"))).unwrap().to_rgb8().into_raw());
        }
        for (other, backend) in pictures[1..].iter().zip(["cpu", "gpu"]) {
            let close = pictures[0]
                .chunks(3)
                .zip(other.chunks(3))
                .filter(|(a, b)| a.iter().zip(b.iter()).all(|(x, y)| x.abs_diff(*y) <= 1))
                .count();
            let all = pictures[0].len() / 3;
            assert!(close as f64 >= 0.999 * all as f64, "{task} on {backend}: {close} of {all} pixels agree with the reference");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn infer_runs_two_stages() {
    let dir = scratch("stage2");
    let depth = seeded(&dir, "small", "depth");
    let rgbd = dir.join("rgbd-hvo.safetensors");
    let o = safeuav(&["seeded-model", "--arch", "small", "--task", "hvo", "--in-channels", "4", "-o", rgbd.to_str().unwrap()]);
    assert!(o.status.success());
    let out = dir.join("out");
    let o = safeuav(&[
        "infer",
        "--backend",
        "cpu",
        "--model",
        &depth,
        "--stage2",
        rgbd.to_str().unwrap(),
        "--raw",
        "--out",
        out.to_str().unwrap(),
        &frame("village.png"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        files(&out),
        ["village.hvo.png", "village.npy", "village.overlay.png", "village.stage1.depth.png", "village.stage1.depth_m.npy"]
    );
    // An RGB-only second stage cannot take the depth.
    let hvo = seeded(&dir, "small", "hvo");
    let o = safeuav(&["infer", "--model", &depth, "--stage2", &hvo, "--out", dir.join("bad").to_str().unwrap(), &frame("village.png")]);
    assert!(!o.status.success() && stderr(&o).contains("second stage must take RGB plus"), "{}", stderr(&o));
    assert!(files(&dir.join("bad")).is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A binary built without the `video` feature refuses `--video` saying so, before loading anything
/// (exit status 2, no panic); with the feature, tests/video.rs runs it.
#[cfg(not(feature = "video"))]
#[test]
fn video_without_the_feature_is_a_clear_error() {
    for cmd in ["land", "infer"] {
        let o = safeuav(&[cmd, "--model", "weights/small-hvo.safetensors", "--video", "udp://127.0.0.1:5600"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {err}");
        assert!(
            err.contains("built without video support") && err.contains("--features video") && !err.contains("panicked"),
            "{cmd}: {err}"
        );
    }
}
