//! Issue 9's findings that the command line reaches, one test each: outputs that never clobber,
//! special files, bounded memory on hostile files, truncated images, conversions that keep what
//! they cannot parse as errors, temporary files, full disks and the minor findings. Each test
//! failed before its fix (tools/probes/failsafe.py gives the before/after table).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_safeuav"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("run safeuav")
}

/// Runs under an address-space limit, as a flight computer's memory would be: a command that
/// tried to hold a hostile file would fail to allocate (before: abort, or out of memory).
fn run_limited(args: &[&str], bytes: u64) -> Output {
    use std::os::unix::process::CommandExt;
    let mut c = bin();
    c.args(args);
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(move || {
            let lim = libc::rlimit { rlim_cur: bytes, rlim_max: bytes };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.output().expect("run safeuav")
}

fn err(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn no_panic(o: &Output) {
    assert!(!err(o).contains("panicked"), "{}", err(o));
    assert_ne!(o.status.code(), Some(101), "{}", err(o));
    assert!(o.status.code().is_some(), "killed by a signal: {:?} {}", o.status, err(o));
}

fn scratch(name: &str) -> PathBuf {
    crate::common::scratch("failsafe", name)
}

fn frame(name: &str) -> PathBuf {
    PathBuf::from(format!("{}/examples/frames/{name}", env!("CARGO_MANIFEST_DIR")))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn seeded(dir: &Path, task: &str, cin: usize) -> PathBuf {
    let p = dir.join(format!("small-{task}-{cin}.safetensors"));
    let o = run(&["seeded-model", "--arch", "small", "--task", task, "--in-channels", &cin.to_string(), "-o", s(&p)]);
    assert!(o.status.success(), "{}", err(&o));
    p
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).map(|d| d.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect()).unwrap_or_default();
    v.sort();
    v
}

/// A model file holding the net plus one tensor the net does not have, whose data is a hole of
/// `extra` bytes (a sparse file: no disk is used).
fn with_extra_tensor(model: &Path, out: &Path, extra: u64) {
    let bytes = std::fs::read(model).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data_len = (bytes.len() - 8 - n) as u64;
    header["junk"] = serde_json::json!({"dtype": "F32", "shape": [extra / 4], "data_offsets": [data_len, data_len + extra]});
    let mut h = serde_json::to_vec(&header).unwrap();
    h.resize(h.len().div_ceil(8) * 8, b' ');
    let mut file = std::fs::File::create(out).unwrap();
    use std::io::Write;
    file.write_all(&(h.len() as u64).to_le_bytes()).unwrap();
    file.write_all(&h).unwrap();
    file.write_all(&bytes[8 + n..]).unwrap();
    file.set_len(8 + h.len() as u64 + data_len + extra).unwrap();
}

/// Finding 2: an output that is an input, or two outputs that are one file, are refused before
/// anything is written (before: the user's a.hvo.png was replaced; a.stage1.npy written twice).
#[test]
fn outputs_never_overwrite_inputs_or_each_other() {
    let d = scratch("clobber");
    let model = seeded(&d, "hvo", 3);
    let ow = d.join("ow");
    std::fs::create_dir_all(&ow).unwrap();
    std::fs::copy(frame("village.png"), ow.join("a.png")).unwrap();
    std::fs::copy(frame("village.png"), ow.join("a.hvo.png")).unwrap();
    let before = std::fs::read(ow.join("a.hvo.png")).unwrap();
    let o = run(&["infer", "--model", s(&model), "--backend", "cpu", "--out", s(&ow), s(&ow.join("a.png")), s(&ow.join("a.hvo.png"))]);
    no_panic(&o);
    assert!(!o.status.success() && err(&o).contains("would overwrite the input"), "{}", err(&o));
    assert_eq!(std::fs::read(ow.join("a.hvo.png")).unwrap(), before);
    assert_eq!(files(&ow), ["a.hvo.png", "a.png"]);
    // The same through another spelling of the folder.
    let spelled = format!("{}/./", ow.display());
    let o = run(&["infer", "--model", s(&model), "--backend", "cpu", "--out", &spelled, s(&ow.join("a.png")), s(&ow.join("a.hvo.png"))]);
    assert!(!o.status.success() && err(&o).contains("would overwrite the input"), "{}", err(&o));

    let depth = seeded(&d, "depth", 3);
    let rgbd = seeded(&d, "hvo", 4);
    let s2 = d.join("s2");
    std::fs::create_dir_all(&s2).unwrap();
    std::fs::copy(frame("village.png"), s2.join("a.png")).unwrap();
    std::fs::create_dir_all(s2.join("sub")).unwrap();
    std::fs::copy(frame("farm.jpg"), s2.join("sub/a.jpg")).unwrap();
    let out = d.join("s2out");
    let o = run(&[
        "infer",
        "--model",
        s(&depth),
        "--stage2",
        s(&rgbd),
        "--backend",
        "cpu",
        "--raw",
        "--out",
        s(&out),
        s(&s2.join("a.png")),
        s(&s2.join("sub/a.jpg")),
    ]);
    assert!(!o.status.success() && err(&o).contains("would both write") && err(&o).contains("a.stage1.depth.png"), "{}", err(&o));
    assert!(!out.exists(), "the out folder was made for a refused run");
    // The model file is an input too.
    let o = run(&["infer", "--model", s(&model), "--backend", "cpu", "--raw", "--out", s(&d), s(&d.join("small-hvo-3.npy"))]);
    assert!(!o.status.success(), "{}", err(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 3: a FIFO or a device node is never replaced by a regular file.
#[test]
fn special_files_are_never_replaced() {
    use std::os::unix::fs::FileTypeExt;
    let d = scratch("special");
    let fifo = d.join("fifo");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let o = run(&["seeded-model", "--arch", "small", "--task", "hvo", "-o", s(&fifo)]);
    no_panic(&o);
    assert!(!o.status.success() && err(&o).contains("a FIFO, not a regular file"), "{}", err(&o));
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    // A character device like /dev/null, made here (as root, CI) so that the real one is never at risk.
    let null = d.join("null");
    let cn = std::ffi::CString::new(s(&null)).unwrap();
    // SAFETY: a valid path; mknod only creates the node.
    if unsafe { libc::mknod(cn.as_ptr(), libc::S_IFCHR | 0o666, libc::makedev(1, 3)) } == 0 {
        let model = seeded(&d, "hvo", 3);
        for args in [
            vec!["bench", "--arch", "small", "--backend", "cpu", "--size", "16x24", "--iters", "1", "--json", s(&null)],
            vec!["convert", s(&model), "-o", s(&null)],
            vec!["seeded-model", "--arch", "small", "--task", "hvo", "-o", s(&null)],
        ] {
            let o = run(&args);
            no_panic(&o);
            assert!(!o.status.success() && err(&o).contains("a character device, not a regular file"), "{args:?}: {}", err(&o));
            assert!(std::fs::symlink_metadata(&null).unwrap().file_type().is_char_device(), "{args:?} replaced the device");
        }
    } else {
        common::skipped("the device-node case: mknod needs root");
    }
    // As models: never read from a FIFO (it would block) or a device (it would never end).
    for model in [s(&fifo), "/dev/zero"] {
        let o = run_limited(&["infer", "--model", model, "--out", s(&d.join("x")), s(&frame("village.png"))], 1 << 30);
        no_panic(&o);
        assert!(!o.status.success() && err(&o).contains("not a regular file"), "{model}: {}", err(&o));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 4: memory is bounded by the net, not by the file: a model with a 3 GiB tensor the net
/// lacks, a 2 MB checkpoint with an unused 1e9-element stride-0 tensor, and a CPU engine too large
/// for the machine are clean errors (or successes) under a 1-2 GiB address-space limit.
#[test]
fn hostile_files_and_sizes_are_refused_within_bounded_memory() {
    let d = scratch("memory");
    let model = seeded(&d, "hvo", 3);
    let extra = d.join("extra.safetensors");
    with_extra_tensor(&model, &extra, 3 << 30);
    for args in [
        vec!["inspect", s(&extra)],
        vec!["infer", "--model", s(&extra), "--backend", "cpu", "--out", s(&d.join("o")), s(&frame("village.png"))],
    ] {
        let o = run_limited(&args, 1 << 30);
        no_panic(&o);
        if args[0] == "inspect" {
            assert!(o.status.success(), "{}", err(&o));
            assert!(String::from_utf8_lossy(&o.stdout).contains("unexpected tensor 'junk'"), "{}", String::from_utf8_lossy(&o.stdout));
        } else {
            assert!(!o.status.success() && err(&o).contains("unexpected tensor 'junk'"), "{}", err(&o));
        }
    }
    let hostile = format!("{}/tests/fixtures/hostile/stride0.pth", env!("CARGO_MANIFEST_DIR"));
    let o = run_limited(&["inspect", &hostile], 1 << 30);
    no_panic(&o);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("scratch_buffer"), "{}", err(&o));
    let converted = d.join("converted.safetensors");
    let o = run_limited(&["convert", &hostile, "-o", s(&converted)], 1 << 30);
    assert!(o.status.success(), "{}", err(&o));
    let o = run_limited(&["bench", "--arch", "large", "--backend", "cpu", "--size", "4096x4096", "--iters", "1"], 2 << 30);
    no_panic(&o);
    assert!(!o.status.success() && err(&o).contains("the CPU engine for large 3->1 at 4096x4096, batch 1 needs"), "{}", err(&o));
    let o = bin()
        .args(["bench", "--arch", "small", "--backend", "cpu", "--size", "240x320", "--iters", "1"])
        .env("SAFEUAV_MEMORY_LIMIT", "8M")
        .output()
        .unwrap();
    assert!(!o.status.success() && err(&o).contains("more than SAFEUAV_MEMORY_LIMIT (8.0 MiB)"), "{}", err(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 5: a truncated JPEG is an error (before: rc 0, bottom half grey), and a bad frame among
/// several is found before any output is written (before: the earlier frames' outputs existed).
#[test]
fn truncated_images_fail_before_anything_is_written() {
    let d = scratch("truncated");
    let model = seeded(&d, "hvo", 3);
    let jpg = std::fs::read(frame("farm.jpg")).unwrap();
    let tj = d.join("cut.jpg");
    std::fs::write(&tj, &jpg[..jpg.len() / 2]).unwrap();
    let png = std::fs::read(frame("village.png")).unwrap();
    let tp = d.join("cut.png");
    std::fs::write(&tp, &png[..png.len() / 2]).unwrap();
    // A JPEG the image fuzzer found that makes the decoder (zune-jpeg 0.5.15) panic: before, rc 101.
    let crash = std::fs::read(format!("{}/fuzz/regressions/image/zune-jpeg-idct-panic", env!("CARGO_MANIFEST_DIR"))).unwrap();
    let tc = d.join("crash.jpg");
    std::fs::write(&tc, &crash[1..]).unwrap();
    for bad in [&tj, &tp, &tc] {
        let out = d.join("out");
        let o = run(&["infer", "--model", s(&model), "--backend", "cpu", "--out", s(&out), s(&frame("village.png")), s(bad)]);
        no_panic(&o);
        assert!(!o.status.success() && err(&o).contains(s(bad)), "{}", err(&o));
        assert!(!out.exists(), "outputs were written before the bad frame was found: {:?}", files(&out));
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 6: convert keeps the metadata it cannot parse as an error naming the key (before: every
/// key silently reset), an option may replace it, and f16 is validated after narrowing.
#[test]
fn convert_keeps_metadata_and_validates_after_narrowing() {
    let d = scratch("convert");
    let model = seeded(&d, "hvo", 3);
    let mut m = safeuav::Model::load(&model).unwrap();
    m.meta.color_order = safeuav::model::ColorOrder::Bgr;
    m.meta.normalize = safeuav::model::Normalize::MinMaxFrame;
    let mut map = m.meta.to_map();
    map.insert("safeuav.inputs".into(), "rgb,bogus".into());
    let bytes = {
        let data: Vec<(String, Vec<usize>, Vec<u8>)> =
            m.tensors.iter().map(|(n, t)| (n.clone(), t.shape.clone(), t.values.iter().flat_map(|v| v.to_le_bytes()).collect())).collect();
        let views: Vec<_> = data
            .iter()
            .map(|(n, sh, b)| (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, sh.clone(), b).unwrap()))
            .collect();
        safetensors::serialize(views, Some(map.into_iter().collect())).unwrap()
    };
    let bad = d.join("badmeta.safetensors");
    std::fs::write(&bad, bytes).unwrap();
    let out = d.join("out.safetensors");
    let o = run(&["convert", s(&bad), "-o", s(&out)]);
    no_panic(&o);
    assert!(!o.status.success() && err(&o).contains("safeuav.inputs") && err(&o).contains("rgb,bogus"), "{}", err(&o));
    assert!(!out.exists());
    let o = run(&["convert", s(&bad), "--inputs", "rgb", "-o", s(&out)]);
    assert!(o.status.success(), "{}", err(&o));
    let kept = safeuav::Model::load(&out).unwrap().meta;
    assert_eq!((kept.color_order, kept.normalize), (safeuav::model::ColorOrder::Bgr, safeuav::model::Normalize::MinMaxFrame));

    m.tensors.get_mut("down2.weight").unwrap().values[3] = 1e5;
    let big = d.join("big.safetensors");
    safeuav::Model::new(m.meta.clone(), m.tensors.clone()).unwrap().save(&big, safeuav::model::DType::F32).unwrap();
    let half = d.join("half.safetensors");
    let o = run(&["convert", s(&big), "--dtype", "f16", "-o", s(&half)]);
    no_panic(&o);
    assert!(!o.status.success() && err(&o).contains("down2.weight") && err(&o).contains("f16"), "{}", err(&o));
    assert!(!half.exists());
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 8: temporary names fit any legal output name, and a killed run's temporaries are swept.
#[test]
fn temporary_files_fit_and_are_swept() {
    let d = scratch("temps");
    let long = d.join(format!("{}.safetensors", "m".repeat(236)));
    let o = run(&["seeded-model", "--arch", "small", "--task", "hvo", "-o", s(&long)]);
    assert!(o.status.success(), "{}", err(&o));
    let mut child = Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    let stale = d.join(format!(".suav-{dead}-0.tmp"));
    std::fs::write(&stale, b"left by a killed run").unwrap();
    let o = run(&["seeded-model", "--arch", "small", "--task", "hvo", "-o", s(&d.join("m.safetensors"))]);
    assert!(o.status.success(), "{}", err(&o));
    assert!(!stale.exists(), "a dead run's temporary was left: {:?}", files(&d));
    assert!(files(&d).iter().all(|f| !f.starts_with('.')), "{:?}", files(&d));
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 9: every command with stdout, then stderr, on a full disk: an error, never a panic.
#[test]
fn every_command_on_a_full_disk_fails_cleanly() {
    let d = scratch("full");
    let model = seeded(&d, "hvo", 3);
    let commands: Vec<Vec<String>> = [
        vec!["plan", "--arch", "small"],
        vec!["plan", "--arch", "small", "--json"],
        vec!["inspect", s(&model)],
        vec!["inspect", s(&model), "--json"],
        vec!["seeded-model", "--arch", "small", "--task", "hvo", "-o", s(&d.join("m2.safetensors"))],
        vec!["convert", s(&model), "-o", s(&d.join("m3.safetensors"))],
        vec!["infer", "--model", s(&model), "--backend", "cpu", "--size", "16x24", "--out", s(&d.join("o")), s(&frame("village.png"))],
        vec!["bench", "--arch", "small", "--backend", "cpu", "--size", "16x24", "--iters", "1"],
        vec!["--help"],
        vec!["plan", "--no-such-flag"],
    ]
    .iter()
    .map(|v| v.iter().map(|s| s.to_string()).collect())
    .collect();
    for args in &commands {
        for stream in ["stdout", "stderr"] {
            let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
            let mut c = bin();
            c.args(args).stdin(Stdio::null());
            if stream == "stdout" {
                c.stdout(full).stderr(Stdio::piped());
            } else {
                c.stderr(full).stdout(Stdio::piped());
            }
            let o = c.output().unwrap();
            no_panic(&o);
            let prints = matches!(args[0].as_str(), "plan" | "inspect" | "seeded-model" | "convert" | "bench" | "--help");
            if stream == "stdout" && prints {
                assert!(!o.status.success(), "{args:?} > /dev/full succeeded");
                if args[0] != "--help" && args[1] != "--no-such-flag" {
                    assert!(err(&o).contains("No space left on device"), "{args:?}: {}", err(&o));
                }
            }
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// Finding 10, the minor ones.
#[test]
fn minor_findings() {
    let d = scratch("minor");
    let model = seeded(&d, "hvo", 3);
    // A named adapter that does not exist is an error, also with auto (before: silently the CPU).
    let o = run(&[
        "infer",
        "--model",
        s(&model),
        "--adapter",
        "nonsense",
        "--size",
        "16x24",
        "--out",
        s(&d.join("a")),
        s(&frame("village.png")),
    ]);
    no_panic(&o);
    // A build without the gpu feature has no adapters to match.
    let why = if cfg!(feature = "gpu") { "no adapter matches 'nonsense'" } else { "without the `gpu` feature" };
    assert!(!o.status.success() && err(&o).contains(why), "{}", err(&o));
    // --depth-scale on an HVO model is refused (before: ignored), negative or not.
    for scale in ["--depth-scale=-5", "--depth-scale=2"] {
        let o = run(&["convert", s(&model), scale, "-o", s(&d.join("ds.safetensors"))]);
        assert!(!o.status.success() && err(&o).contains("depth models"), "{}", err(&o));
    }
    // --arch contradicting --model is refused (before: ran the model's net under the other name).
    let o = run(&["bench", "--arch", "large", "--model", s(&model), "--backend", "cpu", "--size", "16x24", "--iters", "1"]);
    assert!(!o.status.success() && err(&o).contains("--arch large contradicts"), "{}", err(&o));
    // An empty SAFEUAV_TILES means unset, as an empty SAFEUAV_ADAPTER does.
    let o = bin()
        .args(["bench", "--arch", "small", "--backend", "auto", "--size", "16x24", "--iters", "1"])
        .env("SAFEUAV_TILES", "")
        .env("SAFEUAV_ADAPTER", "")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", err(&o));
    // A grey (Cin 1) model runs on RGB frames (before: an error, and an empty out folder).
    let gray = seeded(&d, "hvo", 1);
    let out = d.join("gray");
    let o = run(&["infer", "--model", s(&gray), "--backend", "cpu", "--out", s(&out), s(&frame("village.png"))]);
    assert!(o.status.success(), "{}", err(&o));
    assert_eq!(files(&out), ["village.hvo.png", "village.overlay.png"]);
    // A model that RGB frames cannot feed leaves no folder behind.
    let rgbd = seeded(&d, "hvo", 4);
    let out = d.join("rgbd");
    let o = run(&["infer", "--model", s(&rgbd), "--backend", "cpu", "--out", s(&out), s(&frame("village.png"))]);
    assert!(!o.status.success() && !out.exists(), "{}", err(&o));
    std::fs::remove_dir_all(&d).unwrap();
}
