//! Fail safe II from the command line: the findings of the adversarial pass over `land`, `eval`,
//! `bench`, `tune` and the tuning cache, one test each, each of which failed before its fix
//! (`tools/probes/failsafe.py` gives the probe | before | after table).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_safeuav"))
        .args(args)
        .env("SAFEUAV_TUNING_CACHE", "/nonexistent/tuning.json")
        .output()
        .expect("run safeuav")
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Failed cleanly: non-zero exit, no panic, not killed, the message contains `want`.
fn refused(o: &Output, want: &str) {
    assert!(!err(o).contains("panicked"), "{}", err(o));
    assert!(o.status.code().is_some_and(|c| c != 0 && c != 101), "{:?}: {}", o.status, err(o));
    assert!(err(o).contains(want), "expected '{want}' in: {}", err(o));
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}{}", stdout(o), err(o));
}

fn scratch(name: &str) -> PathBuf {
    crate::common::scratch("failsafe2", name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn seeded(dir: &Path, task: &str) -> PathBuf {
    let p = dir.join(format!("small-{task}.safetensors"));
    ok(&run(&["seeded-model", "--arch", "small", "--task", task, "-o", s(&p)]));
    p
}

/// A small synth dataset (2 frames of 48x64).
fn dataset(dir: &Path) -> PathBuf {
    let d = dir.join("data");
    ok(&run(&["synth", "--out", s(&d), "--count", "2", "--size", "48x64", "--split", "test", "--seed", "5"]));
    d
}

fn bytes_of(paths: &[&Path]) -> Vec<Vec<u8>> {
    paths.iter().map(|p| std::fs::read(p).unwrap()).collect()
}

/// Finding 4: eval --json, bench --json, land --json and tune --cache never replace an input.
#[test]
fn no_command_overwrites_its_inputs() {
    let d = scratch("inputs");
    let hvo = seeded(&d, "hvo");
    let data = dataset(&d);
    let rgb = data.join("rgb/test_000000.png");
    let cam = data.join("camera/test_000000.json");
    let before = bytes_of(&[&hvo, &rgb, &cam, &data.join("dataset.json")]);
    for target in
        [data.join("dataset.json"), rgb.clone(), data.join("hvo/test_000001.png"), data.join("depth/test_000000.npy"), hvo.clone()]
    {
        let o = run(&["eval", "--model", s(&hvo), "--data", s(&data), "--backend", "cpu", "--json", s(&target)]);
        refused(&o, "would overwrite the input");
    }
    refused(
        &run(&["bench", "--model", s(&hvo), "--backend", "cpu", "--iters", "1", "--size", "16x16", "--json", s(&hvo)]),
        "would overwrite the input",
    );
    let o = run(&[
        "land",
        "--model",
        s(&hvo),
        "--camera",
        s(&data.join("camera")),
        "--backend",
        "cpu",
        "--size",
        "48x64",
        "--json",
        s(&cam),
        s(&rgb),
    ]);
    refused(&o, "would overwrite the input");
    refused(&run(&["tune", "--model", s(&hvo), "--cache", s(&hvo), "--size", "16x16"]), "would overwrite the input");
    assert_eq!(before, bytes_of(&[&hvo, &rgb, &cam, &data.join("dataset.json")]), "an input changed");
    let _ = std::fs::remove_dir_all(&d);
}

/// Finding 13 and the low ones on outputs: every output path is checked before any work, and
/// an output is never a device, a link or in a missing folder.
#[test]
fn outputs_are_checked_first() {
    let d = scratch("outputs");
    let hvo = seeded(&d, "hvo");
    let data = dataset(&d);
    let rgb = data.join("rgb/test_000000.png");
    refused(
        &run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "48x64", "--json", "/dev/full", s(&rgb)]),
        "a character device",
    );
    let missing = d.join("no/such/folder/eval.json");
    refused(&run(&["eval", "--model", s(&hvo), "--data", s(&data), "--backend", "cpu", "--json", s(&missing)]), "cannot be used");
    #[cfg(unix)]
    {
        let outside = d.join("outside.json");
        std::fs::write(&outside, b"keep").unwrap();
        let link = d.join("link.json");
        std::os::unix::fs::symlink(&outside, &link).unwrap();
        refused(&run(&["eval", "--model", s(&hvo), "--data", s(&data), "--backend", "cpu", "--json", s(&link)]), "symbolic link");
        assert_eq!(std::fs::read(&outside).unwrap(), b"keep");
    }
    // --out naming a file.
    let file = d.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    refused(&run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "48x64", "--out", s(&file), s(&rgb)]), "expected a folder");
    // A --json colliding with an overlay is named as such.
    let out = d.join("out");
    let o = run(&[
        "land",
        "--model",
        s(&hvo),
        "--backend",
        "cpu",
        "--size",
        "48x64",
        "--out",
        s(&out),
        "--json",
        s(&out.join("test_000000.land.png")),
        s(&rgb),
    ]);
    refused(&o, "the --json file and the overlay of");
    let _ = std::fs::remove_dir_all(&d);
}

/// Finding 10: a bad third frame (or camera) fails the run before any output exists; JSON lines
/// are written per frame.
#[test]
fn land_checks_every_frame_before_writing_and_streams_json() {
    let d = scratch("land");
    let hvo = seeded(&d, "hvo");
    let data = dataset(&d);
    let (a, b) = (data.join("rgb/test_000000.png"), data.join("rgb/test_000001.png"));
    let bad = d.join("zz_bad.png");
    std::fs::write(&bad, &std::fs::read(&a).unwrap()[..200]).unwrap();
    let (out, json) = (d.join("out"), d.join("land.jsonl"));
    let o = run(&[
        "land",
        "--model",
        s(&hvo),
        "--backend",
        "cpu",
        "--size",
        "48x64",
        "--out",
        s(&out),
        "--json",
        s(&json),
        s(&a),
        s(&b),
        s(&bad),
    ]);
    refused(&o, "zz_bad.png");
    assert!(!out.exists() && !json.exists(), "outputs written before the bad frame was found");
    // A camera folder missing the third frame's camera: the same.
    let cams = d.join("cams");
    std::fs::create_dir_all(&cams).unwrap();
    std::fs::copy(data.join("camera/test_000000.json"), cams.join("test_000000.json")).unwrap();
    let o =
        run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "48x64", "--camera", s(&cams), "--json", s(&json), s(&a), s(&b)]);
    refused(&o, "test_000001.json");
    assert!(!json.exists());
    // Good frames: one JSON line each, with the reason of a frame without a site.
    let o = run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "48x64", "--json", s(&json), s(&a), s(&b)]);
    ok(&o);
    let text = std::fs::read_to_string(&json).unwrap();
    assert_eq!(text.lines().count(), 2, "{text}");
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["sites"].as_array().unwrap().is_empty(), !v["reason"].is_null(), "{line}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Finding 3: resizing is said, upscaling beyond 2x is refused.
#[test]
fn land_says_when_it_resizes_and_refuses_to_invent_pixels() {
    let d = scratch("resize");
    let hvo = seeded(&d, "hvo");
    let data = dataset(&d);
    let rgb = data.join("rgb/test_000000.png");
    // 48x64 frames at 240x320: 5x upscaled.
    refused(&run(&["land", "--model", s(&hvo), "--backend", "cpu", s(&rgb)]), "more than 2x smaller");
    let o = run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "96x128", s(&rgb)]);
    ok(&o);
    assert!(err(&o).contains("48x64 upscaled to 96x128"), "{}", err(&o));
    let o = run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "24x32", s(&rgb)]);
    ok(&o);
    assert!(err(&o).contains("48x64 downscaled to 24x32"), "{}", err(&o));
    let _ = std::fs::remove_dir_all(&d);
}

/// Finding 11: camera files that are not cameras are refused, naming the problem.
#[test]
fn land_refuses_cameras_that_are_not_cameras() {
    let d = scratch("cameras");
    let hvo = seeded(&d, "hvo");
    let data = dataset(&d);
    let rgb = data.join("rgb/test_000000.png");
    for (text, want) in [
        ("[1, 2, 3]", "found an array"),
        ("42", "found a number"),
        ("null", "found null"),
        ("{}", "found no fx"),
        (r#"{"fx": 1, "fy": 1, "cx": 1, "cy": 1, "roll": 3}"#, "unknown key 'roll'"),
    ] {
        let cam = d.join("cam.json");
        std::fs::write(&cam, text).unwrap();
        refused(&run(&["land", "--model", s(&hvo), "--backend", "cpu", "--size", "48x64", "--camera", s(&cam), s(&rgb)]), want);
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// Findings 6, 7 and 12: labels, depths and descriptions that would give meaningless figures are
/// refused with the file named.
#[test]
fn eval_refuses_data_it_cannot_measure_against() {
    let d = scratch("evaldata");
    let hvo = seeded(&d, "hvo");
    let depth_model = seeded(&d, "depth");
    let data = dataset(&d);
    let label = data.join("hvo/test_000000.png");
    let good = std::fs::read(&label).unwrap();
    let eval = |m: &Path| run(&["eval", "--model", s(m), "--data", s(&data), "--backend", "cpu"]);
    ok(&eval(&hvo));
    // 16-bit labels (read as gray they were all H), colour-coded labels, JPEG bytes named .png.
    let img = image::load_from_memory(&good).unwrap().into_luma8();
    let wide = image::ImageBuffer::<image::Luma<u16>, _>::from_fn(img.width(), img.height(), |x, y| {
        image::Luma([img.get_pixel(x, y)[0] as u16 * 257])
    });
    wide.save(&label).unwrap();
    refused(&eval(&hvo), "expected an 8-bit single-channel");
    image::RgbImage::from_pixel(img.width(), img.height(), image::Rgb([255, 0, 0])).save(&label).unwrap();
    refused(&eval(&hvo), "expected an 8-bit single-channel");
    image::GrayImage::from_pixel(img.width(), img.height(), image::Luma([128])).save(&label).unwrap();
    refused(&eval(&hvo), "is 128: expected class numbers");
    image::GrayImage::from_pixel(img.width(), img.height(), image::Luma([0])).save_with_format(&label, image::ImageFormat::Jpeg).unwrap();
    refused(&eval(&hvo), "found another format");
    // Every label 255: nothing labelled.
    for name in ["test_000000", "test_000001"] {
        image::GrayImage::from_pixel(img.width(), img.height(), image::Luma([255])).save(data.join(format!("hvo/{name}.png"))).unwrap();
    }
    refused(&eval(&hvo), "no frame has a labelled pixel");
    // Depth: all NaN, and Fortran order.
    let npy = data.join("depth/test_000000.npy");
    let write_npy = |fortran: bool, v: f32| {
        let mut bytes = Vec::new();
        {
            use npyz::WriterBuilder;
            let mut w = npyz::WriteOptions::<f32>::new()
                .default_dtype()
                .shape(&[48, 64])
                .order(if fortran { npyz::Order::Fortran } else { npyz::Order::C })
                .writer(&mut bytes)
                .begin_nd()
                .unwrap();
            w.extend(std::iter::repeat_n(v, 48 * 64)).unwrap();
            w.finish().unwrap();
        }
        std::fs::write(&npy, bytes).unwrap();
    };
    write_npy(false, f32::NAN);
    refused(&eval(&depth_model), "no pixel has a finite positive depth");
    write_npy(true, 10.0);
    refused(&eval(&depth_model), "Fortran");
    // A frame of another size is a wrong file, not one to resize.
    let rgb = data.join("rgb/test_000001.png");
    image::RgbImage::from_pixel(32, 32, image::Rgb([90, 90, 90])).save(&rgb).unwrap();
    write_npy(false, 10.0);
    refused(&eval(&depth_model), "a 32x32 frame in a 48x64 dataset");
    // dataset.json: an absurd size (before: a 70 TB allocation and an abort), a count that disagrees.
    let desc = data.join("dataset.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&desc).unwrap()).unwrap();
    v["height"] = serde_json::json!(1u64 << 40);
    std::fs::write(&desc, v.to_string()).unwrap();
    refused(&eval(&hvo), "'height' a multiple of 8");
    refused(&run(&["eval", "--landing", "--model", s(&hvo), "--data", s(&data), "--backend", "cpu"]), "'height' a multiple of 8");
    v["height"] = serde_json::json!(48);
    v["count"] = serde_json::json!(5);
    std::fs::write(&desc, v.to_string()).unwrap();
    refused(&eval(&hvo), "'count' to agree with the 2 frames");
    let _ = std::fs::remove_dir_all(&d);
}

/// Finding 8 and the silently ignored options: refused with a message, never a panic.
#[test]
fn options_that_cannot_apply_are_refused() {
    let d = scratch("options");
    let hvo = seeded(&d, "hvo");
    let data = dataset(&d);
    refused(&run(&["tune", "--arch", "small", "--budget", "1e300", "--cache", s(&d.join("t.json"))]), "--budget: expected seconds in");
    refused(&run(&["eval", "--model", s(&hvo), "--data", s(&data), "--radius-m", "3"]), "--radius-m is for --landing");
    refused(
        &run(&["eval", "--model", s(&hvo), "--data", s(&data), "--backend", "cpu", "--adapter", "0"]),
        "--adapter is for the GPU backend",
    );
    refused(
        &run(&["bench", "--arch", "small", "--backend", "reference", "--kernel", "register-px8co8-w16n16"]),
        "--kernel is for the GPU backend",
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Finding 17: a depth model's raw output is in metres and named so; the picture carries its range.
#[test]
fn depth_outputs_are_metres_and_say_so() {
    let d = scratch("depth");
    let model = seeded(&d, "depth");
    let data = dataset(&d);
    let out = d.join("out");
    let o = run(&[
        "infer",
        "--model",
        s(&model),
        "--backend",
        "cpu",
        "--size",
        "48x64",
        "--raw",
        "--out",
        s(&out),
        s(&data.join("rgb/test_000000.png")),
    ]);
    ok(&o);
    let npy = std::fs::read(out.join("test_000000.depth_m.npy")).unwrap();
    let f = npyz::NpyFile::new(&npy[..]).unwrap();
    assert_eq!(f.shape(), [48, 64, 1]);
    let metres = f.into_vec::<f32>().unwrap();
    // Seeded weights give any sign: whatever is not a positive depth is NaN and was said.
    assert!(metres.iter().all(|v| v.is_nan() || *v > 0.0));
    if metres.iter().any(|v| v.is_nan()) {
        assert!(err(&o).contains("negative, zero or not finite"), "{}", err(&o));
    }
    assert!(out.join("test_000000.depth.png").exists());
    let _ = std::fs::remove_dir_all(&d);
}

/// A low finding: `synth` into a folder of another dataset left its stale frames beside the new
/// ones; such a folder is refused, and the same set's own command may be rerun.
#[test]
fn synth_refuses_a_folder_of_another_set() {
    let d = scratch("synth");
    let data = dataset(&d);
    let o = run(&["synth", "--out", s(&data), "--count", "1", "--size", "48x64", "--split", "test", "--seed", "6"]);
    refused(&o, "does not hold this set");
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), b"mine").unwrap();
    refused(&run(&["synth", "--out", s(&other), "--count", "1", "--size", "48x64"]), "is not empty");
    // The same set again: allowed (after a crash, or to check it).
    ok(&run(&["synth", "--out", s(&data), "--count", "2", "--size", "48x64", "--split", "test", "--seed", "5"]));
    let _ = std::fs::remove_dir_all(&d);
}
