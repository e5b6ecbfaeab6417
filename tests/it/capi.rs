//! The C ABI: the header matches the exported functions, every bad argument is a status with a
//! message, and the C example (built here with `cc` against the static library) prints what the
//! Rust API computes.

use safeuav::capi::landing::{suav_frame_status, suav_motion};
use safeuav::capi::*;
use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Model};
use std::ffi::{CStr, CString};
use std::path::PathBuf;

use crate::common;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn last_error() -> String {
    unsafe { CStr::from_ptr(suav_last_error()) }.to_string_lossy().into_owned()
}

#[test]
fn header_declares_exactly_the_exported_functions_and_values() {
    let header = std::fs::read_to_string(root().join("include/safeuav.h")).unwrap();
    let source = ["src/capi/mod.rs", "src/capi/landing.rs", "src/capi/tuning.rs", "src/capi/mavlink.rs", "src/capi/pipeline.rs"]
        .map(|f| std::fs::read_to_string(root().join(f)).unwrap())
        .join("\n");
    let exported: Vec<&str> =
        source.lines().filter_map(|l| l.split("extern \"C\" fn ").nth(1)).map(|rest| rest.split('(').next().unwrap().trim()).collect();
    assert!(exported.len() >= 15, "{exported:?}");
    for f in &exported {
        // ` name(`, or `*name(` for a function returning a pointer.
        assert!(header.contains(&format!(" {f}(")) || header.contains(&format!("*{f}(")), "include/safeuav.h does not declare {f}");
    }
    let declared: Vec<&str> = header
        .lines()
        // Code only: what precedes a comment on its line.
        .map(|l| l.split("/*").next().unwrap())
        .filter(|l| !l.trim_start().starts_with('*') && l.contains("suav_") && l.contains('('))
        .filter_map(|l| l.split('(').next()?.split_whitespace().last())
        .map(|n| n.trim_start_matches('*'))
        .collect();
    for f in &declared {
        assert!(exported.contains(f), "the header declares {f}, which src/capi/ does not export");
    }
    // Enum values as the header spells them.
    let values = [
        ("SUAV_OK", suav_status::SUAV_OK as i32),
        ("SUAV_ERR_INVALID_ARGUMENT", suav_status::SUAV_ERR_INVALID_ARGUMENT as i32),
        ("SUAV_ERR_IO", suav_status::SUAV_ERR_IO as i32),
        ("SUAV_ERR_MODEL", suav_status::SUAV_ERR_MODEL as i32),
        ("SUAV_ERR_NO_DEVICE", suav_status::SUAV_ERR_NO_DEVICE as i32),
        ("SUAV_ERR_DEVICE_LOST", suav_status::SUAV_ERR_DEVICE_LOST as i32),
        ("SUAV_ERR_INTERNAL", suav_status::SUAV_ERR_INTERNAL as i32),
        ("SUAV_ERR_NON_FINITE", suav_status::SUAV_ERR_NON_FINITE as i32),
        ("SUAV_ERR_TOO_LARGE", suav_status::SUAV_ERR_TOO_LARGE as i32),
        ("SUAV_BACKEND_AUTO", suav_backend::SUAV_BACKEND_AUTO as i32),
        ("SUAV_BACKEND_GPU", suav_backend::SUAV_BACKEND_GPU as i32),
        ("SUAV_BACKEND_CPU", suav_backend::SUAV_BACKEND_CPU as i32),
        ("SUAV_BACKEND_REFERENCE", suav_backend::SUAV_BACKEND_REFERENCE as i32),
        ("SUAV_PRECISION_F32", suav_precision::SUAV_PRECISION_F32 as i32),
        ("SUAV_PRECISION_F16", suav_precision::SUAV_PRECISION_F16 as i32),
        ("SUAV_MOTION_UNKNOWN", suav_motion::SUAV_MOTION_UNKNOWN as i32),
        ("SUAV_MOTION_HOMOGRAPHY", suav_motion::SUAV_MOTION_HOMOGRAPHY as i32),
        ("SUAV_MOTION_POSES", suav_motion::SUAV_MOTION_POSES as i32),
        ("SUAV_NO_SITE", suav_frame_status::SUAV_NO_SITE as i32),
        ("SUAV_CANDIDATE", suav_frame_status::SUAV_CANDIDATE as i32),
        ("SUAV_CONFIRMED", suav_frame_status::SUAV_CONFIRMED as i32),
        ("SUAV_OUT_OF_DOMAIN", suav_frame_status::SUAV_OUT_OF_DOMAIN as i32),
        ("SUAV_REASON_LOW_P_H", 4),
        ("SUAV_REASON_OVERFLOW", 12),
        ("SUAV_REASON_LOW_CONFIDENCE", 13),
        ("SUAV_REASON_COARSE", 14),
        ("SUAV_TUNING_CACHED", tuning::suav_tuning_mode::SUAV_TUNING_CACHED as i32),
        ("SUAV_TUNING_OFF", tuning::suav_tuning_mode::SUAV_TUNING_OFF as i32),
        ("SUAV_TUNING_TUNE", tuning::suav_tuning_mode::SUAV_TUNING_TUNE as i32),
        ("SUAV_AUTOPILOT_PX4", mavlink::suav_autopilot::SUAV_AUTOPILOT_PX4 as i32),
        ("SUAV_AUTOPILOT_ARDUPILOT", mavlink::suav_autopilot::SUAV_AUTOPILOT_ARDUPILOT as i32),
        ("SUAV_TARGET_NOT_BELOW", mavlink::suav_target_refusal::SUAV_TARGET_NOT_BELOW as i32),
        ("SUAV_TARGET_ABSURD", mavlink::suav_target_refusal::SUAV_TARGET_ABSURD as i32),
    ];
    for (name, v) in values {
        assert!(header.contains(&format!("{name} = {v}")), "header: {name} should be {v}");
    }
    let fields = ["uint32_t height, width, batch;", "suav_backend backend;", "suav_precision precision;", "} suav_config;"];
    let at: Vec<usize> = fields.iter().map(|f| header.find(f).unwrap_or_else(|| panic!("header lacks {f}"))).collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "suav_config fields out of order");
    // The landing parameters' first and last fields, in the Rust struct's order (repr(C)).
    let fields = [
        "typedef struct suav_landing_params {\n    uint32_t struct_size;",
        "float radius_m;",
        "float max_pixel_slope_deg;",
        "float max_no_land;",
        "float min_confidence;",
        "float min_disc_px;",
        "} suav_landing_params;",
    ];
    let at: Vec<usize> = fields.iter().map(|f| header.find(f).unwrap_or_else(|| panic!("header lacks {f}"))).collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "suav_landing_params fields out of order");
    assert_eq!(std::mem::size_of::<safeuav::capi::landing::suav_landing_params>(), 15 * 4, "suav_landing_params: 15 fields of 4 bytes");
}

fn seeded_file(name: &str, task: Task) -> (PathBuf, Model) {
    let model = Model::seeded(ModelMeta::new(Arch::Small, task, 3), 21, DType::F32).unwrap();
    let path = std::env::temp_dir().join(format!("safeuav-capi-{}-{name}.safetensors", std::process::id()));
    model.save(&path, DType::F32).unwrap();
    (path, model)
}

#[test]
fn bad_arguments_are_statuses_with_messages() {
    let (path, _) = seeded_file("args", Task::Hvo);
    let cpath = CString::new(path.to_str().unwrap()).unwrap();
    let config = suav_config { height: 16, width: 24, batch: 1, backend: 2, precision: 0 };
    let mut e: *mut suav_engine = std::ptr::null_mut();
    unsafe {
        assert_eq!(suav_engine_create(std::ptr::null(), &config, &mut e), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(last_error().contains("model_path is null"));
        assert_eq!(suav_engine_create(cpath.as_ptr(), std::ptr::null(), &mut e), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        let bad = suav_config { backend: 7, ..config };
        assert_eq!(suav_engine_create(cpath.as_ptr(), &bad, &mut e), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(last_error().contains("backend must be 0 (auto), 1 (gpu), 2 (cpu) or 3 (reference), found 7"), "{}", last_error());
        let bad = suav_config { height: 17, ..config };
        assert_eq!(suav_engine_create(cpath.as_ptr(), &bad, &mut e), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(last_error().contains("height must be a positive multiple of 8, found 17"));
        let missing = CString::new("/no/such/model.safetensors").unwrap();
        assert_eq!(suav_engine_create(missing.as_ptr(), &config, &mut e), suav_status::SUAV_ERR_IO);
        let junk = b"not a model";
        assert_eq!(suav_engine_create_from_memory(junk.as_ptr(), junk.len(), &config, &mut e), suav_status::SUAV_ERR_MODEL);
        assert!(last_error().contains("not a valid safetensors file"));
        assert!(e.is_null());

        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(suav_engine_create_from_memory(bytes.as_ptr(), bytes.len(), &config, &mut e), suav_status::SUAV_OK);
        assert_eq!(last_error(), "");
        let (mut h, mut w, mut c) = (0, 0, 0);
        assert_eq!(suav_engine_output_shape(e, &mut h, &mut w, &mut c), suav_status::SUAV_OK);
        assert_eq!((h, w, c), (16, 24, 3));
        let rgb = vec![100u8; 16 * 24 * 3];
        let mut out = vec![0.0f32; 16 * 24 * 3];
        assert_eq!(suav_engine_run_rgb8(e, rgb.as_ptr(), 24 * 3, out.as_mut_ptr(), 5), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(last_error().contains("expected 1152 f32 elements, found 5"), "{}", last_error());
        assert_eq!(suav_engine_run_rgb8(e, rgb.as_ptr(), 10, out.as_mut_ptr(), out.len()), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert_eq!(suav_engine_run_rgb8(e, std::ptr::null(), 72, out.as_mut_ptr(), out.len()), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert_eq!(suav_engine_run_f32(e, std::ptr::null(), 0, out.as_mut_ptr(), out.len()), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert_eq!(
            suav_engine_run_f32(std::ptr::null_mut(), std::ptr::null(), 0, out.as_mut_ptr(), out.len()),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        let input = vec![0.5f32; 16 * 24 * 3];
        assert_eq!(
            suav_engine_run_f32(e, input.as_ptr(), input.len() - 1, out.as_mut_ptr(), out.len()),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        assert_eq!(suav_engine_run_f32(e, input.as_ptr(), input.len(), out.as_mut_ptr(), out.len()), suav_status::SUAV_OK);
        let mut classes = vec![0u8; 16 * 24];
        assert_eq!(suav_engine_run_rgb8_classes(e, rgb.as_ptr(), 72, classes.as_mut_ptr(), classes.len()), suav_status::SUAV_OK);
        assert_eq!(suav_engine_output_shape(e, std::ptr::null_mut(), &mut w, &mut c), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        suav_engine_destroy(e);
        suav_engine_destroy(std::ptr::null_mut());
    }
    std::fs::remove_file(path).unwrap();
}

/// Misuse that used to crash: an overflowing row stride (segfault), NaN input (plausible output),
/// destroying twice (glibc abort), a destroyed handle, lengths beyond the address space.
#[test]
fn misuse_is_a_status_never_a_crash() {
    let (path, _) = seeded_file("misuse", Task::Hvo);
    let cpath = CString::new(path.to_str().unwrap()).unwrap();
    let config = suav_config { height: 16, width: 24, batch: 1, backend: 2, precision: 0 };
    let mut e: *mut suav_engine = std::ptr::null_mut();
    unsafe {
        assert_eq!(suav_engine_create(cpath.as_ptr(), &config, &mut e), suav_status::SUAV_OK);
        let rgb = vec![100u8; 16 * 24 * 3];
        let mut out = vec![0.0f32; 16 * 24 * 3];
        for stride in [1usize << 58, usize::MAX / 4, usize::MAX] {
            assert_eq!(suav_engine_run_rgb8(e, rgb.as_ptr(), stride, out.as_mut_ptr(), out.len()), suav_status::SUAV_ERR_INVALID_ARGUMENT);
            assert!(last_error().contains("overflows"), "{}", last_error());
        }
        let mut classes = vec![0u8; 16 * 24];
        assert_eq!(
            suav_engine_run_rgb8_classes(e, rgb.as_ptr(), 72, classes.as_mut_ptr(), usize::MAX),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        assert!(last_error().contains("class map") || last_error().contains("classes"), "{}", last_error());
        assert_eq!(
            suav_engine_run_f32(e, rgb.as_ptr().cast(), usize::MAX / 2, out.as_mut_ptr(), out.len()),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        let mut input = vec![0.5f32; 16 * 24 * 3];
        input[7] = f32::NAN;
        assert_eq!(suav_engine_run_f32(e, input.as_ptr(), input.len(), out.as_mut_ptr(), out.len()), suav_status::SUAV_ERR_NON_FINITE);
        assert!(last_error().contains("non-finite") && last_error().contains("element 7"), "{}", last_error());
        assert!(out.iter().all(|v| v.is_nan()), "a faulty run left numbers in the output");
        suav_engine_destroy(e);
        // The handle is gone: using or destroying it again is a status or a no-op, not UB.
        assert_eq!(suav_engine_run_rgb8(e, rgb.as_ptr(), 72, out.as_mut_ptr(), out.len()), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(last_error().contains("not a live engine"), "{}", last_error());
        suav_engine_destroy(e);
        let bogus = 0x1000 as *mut suav_engine;
        suav_engine_destroy(bogus);
        let (mut h, mut w, mut c) = (0, 0, 0);
        assert_eq!(suav_engine_output_shape(bogus, &mut h, &mut w, &mut c), suav_status::SUAV_ERR_INVALID_ARGUMENT);
    }
    std::fs::remove_file(path).unwrap();
}

/// The frame the C example draws.
fn example_frame(h: usize, w: usize) -> Vec<u8> {
    let mut rgb = vec![0u8; h * w * 3];
    for y in 0..h {
        for x in 0..w {
            let square = y > h / 4 && y < h / 2 && x > w / 4 && x < w / 2;
            let p = &mut rgb[(y * w + x) * 3..][..3];
            p.copy_from_slice(&[(x * 255 / w) as u8, (y * 255 / h) as u8, if square { 250 } else { 40 }]);
        }
    }
    rgb
}

/// Builds `examples/c/{source}` against the static library (this profile's if `cargo build` made
/// one, else the release one, which .ci/run builds before the tests); None (skipped, outside CI)
/// without the library or `cc`.
fn build_c_example(source: &str, exe_name: &str) -> Option<PathBuf> {
    let profile_dir = std::env::current_exe().unwrap().parent().unwrap().parent().unwrap().to_path_buf();
    let lib = [profile_dir.join("libsafeuav.a"), root().join("target/release/libsafeuav.a")]
        .into_iter()
        .find(|p| p.exists())
        .unwrap_or_else(|| profile_dir.join("libsafeuav.a"));
    if !lib.exists() || std::process::Command::new("cc").arg("--version").output().is_err() {
        assert!(std::env::var("CI").is_err(), "CI must build the C example: no {} or no cc", lib.display());
        common::skipped(format_args!("no static library at {} or no cc", lib.display()));
        return None;
    }
    let exe = profile_dir.join(exe_name);
    let status = std::process::Command::new("cc")
        .args(["-O2", "-Wall", "-Werror", "-I"])
        .arg(root().join("include"))
        .arg(root().join("examples/c").join(source))
        .arg(&lib)
        .args(["-lm", "-ldl", "-lpthread", "-o"])
        .arg(&exe)
        .status()
        .unwrap();
    assert!(status.success(), "cc failed");
    Some(exe)
}

#[test]
fn the_c_example_prints_what_the_rust_api_computes() {
    let Some(exe) = build_c_example("main.c", "suav_example_test") else { return };
    let (path, model) = seeded_file("example", Task::Hvo);
    let out = std::process::Command::new(&exe).arg(&path).args(["cpu", "32", "48"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));

    let config = EngineConfig { height: 32, width: 48, backend: Backend::Cpu, ..Default::default() };
    let mut engine = Engine::new(&model, &config).unwrap();
    let mut logits = vec![0.0; 32 * 48 * 3];
    engine.run_rgb8(&example_frame(32, 48), 48 * 3, &mut logits).unwrap();
    for ch in 0..3 {
        let v: Vec<f64> = logits.iter().skip(ch).step_by(3).map(|&x| x as f64).collect();
        let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let line = format!("channel {ch}: min {lo:.6e} max {hi:.6e} mean {mean:.6e}");
        assert!(c_format_matches(&text, ch, lo, hi, mean), "C printed:\n{text}\nRust: {line}");
    }
    let mut count = [0usize; 3];
    safeuav::frame::classes(&logits, 3).for_each(|k| count[k as usize] += 1);
    assert!(text.contains(&format!("classes: H {} V {} O {}", count[0], count[1], count[2])), "{text}");
    assert!(text.contains("wrong length -> status 1: invalid argument"), "{text}");
    assert!(text.contains("device: cpu fast ("), "{text}");
    std::fs::remove_file(path).unwrap();
}

/// C's `%.6e` writes a two-digit exponent with a sign (`1.234560e-01`); parse the C line and compare.
fn c_format_matches(text: &str, ch: usize, lo: f64, hi: f64, mean: f64) -> bool {
    let Some(line) = text.lines().find(|l| l.starts_with(&format!("channel {ch}:"))) else { return false };
    let nums: Vec<f64> = line.split_whitespace().filter_map(|t| t.parse().ok()).collect();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1e-30);
    nums.len() == 3 && close(nums[0], lo) && close(nums[1], hi) && close(nums[2], mean)
}

#[test]
fn the_c_landing_example_prints_what_the_rust_api_computes() {
    use safeuav::landing::{Camera, Intrinsics, Lander, LandingParams, LandingTracker, Motion, TrackerParams};
    let Some(exe) = build_c_example("land.c", "suav_land_test") else { return };
    let out = std::process::Command::new(&exe).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    // The same map through the Rust API.
    let (h, w) = (64, 96);
    let mut probs = vec![0.0f32; h * w * 3];
    for y in 0..h {
        for x in 0..w {
            let inside = (30..61).contains(&x) && (10..41).contains(&y);
            probs[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(if inside { &[0.98, 0.01, 0.01] } else { &[0.05, 0.9, 0.05] });
        }
    }
    let cam = Camera { intrinsics: Some(Intrinsics { fx: 200.0, fy: 200.0, cx: 48.0, cy: 32.0 }), pose: None };
    let mut lander = Lander::new(h, w, LandingParams::default()).unwrap();
    let s = lander.extract(&probs, None, &cam).unwrap().sites[0];
    let line = format!(
        "painted: status 1, 1 site(s); first at ({:.1}, {:.1}) radius {:.2} px, dist_v {:.2} px, angle_x {:.6}",
        s.x,
        s.y,
        s.radius_px,
        s.dist_v_px,
        s.angle_x.unwrap()
    );
    assert!(text.contains(&line), "C printed:\n{text}\nRust: {line}");
    let mut t = LandingTracker::new(h, w, LandingParams::default(), TrackerParams::default()).unwrap();
    for _ in 0..3 {
        t.update(&probs, None, &cam, Motion::Unknown, None).unwrap();
    }
    assert!(text.contains("after 3 frames: status 2, 1 site(s)"), "{text}");
    assert!(text.contains("wrong length -> status 1, 0 site(s), status 0"), "{text}");
    let all_o: Vec<f32> = (0..h * w).flat_map(|_| [0.1, 0.1, 0.8]).collect();
    let why = lander.extract(&all_o, None, &cam).unwrap().diagnosis.describe();
    assert!(text.contains(&format!("all O: status 0, 0 site(s), reason 4: {why}")), "C printed:\n{text}\nRust: {why}");
    let unsure: Vec<f32> = probs.chunks_exact(3).flat_map(|p| if p[0] > 0.5 { [0.6, 0.3, 0.1] } else { [p[0], p[1], p[2]] }).collect();
    let why = lander.extract(&unsure, None, &cam).unwrap().diagnosis.describe();
    assert!(why.starts_with("low-confidence: "), "{why}");
    assert!(text.contains(&format!("unsure: status 0, 0 site(s), reason 13: {why}")), "C printed:\n{text}\nRust: {why}");
    let far = Camera {
        pose: Some(safeuav::landing::Pose { altitude_m: 600.0, tilt_deg: 0.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None }),
        ..cam
    };
    let why = lander.extract(&probs, None, &far).unwrap().diagnosis.describe();
    assert!(why.starts_with("coarse: "), "{why}");
    assert!(text.contains(&format!("far: status 0, 0 site(s), reason 14: {why}")), "C printed:\n{text}\nRust: {why}");
    assert!(text.contains("logits -> status 1, 0 site(s)"), "{text}");
    // suav_landing_target against landing::mavlink::landing_target on the same confirmed site.
    use safeuav::landing::mavlink::{landing_target, Autopilot, Mount, VehicleState};
    use safeuav::landing::Pose;
    let posed = Camera { pose: Some(Pose { altitude_m: 30.0, tilt_deg: 0.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None }), ..cam };
    let mut t = LandingTracker::new(h, w, LandingParams::default(), TrackerParams::default()).unwrap();
    for _ in 0..2 {
        t.update(&probs, None, &posed, Motion::Unknown, None).unwrap();
    }
    let s = t.update(&probs, None, &posed, Motion::Unknown, None).unwrap().sites[0];
    let state = VehicleState {
        time_usec: 123456789,
        attitude_rad: Some([0.0, 0.0, std::f32::consts::FRAC_PI_2]),
        position_ned_m: Some([10.0, -5.0, -30.0]),
        height_m: Some(30.0),
    };
    for (ap, name) in [(Autopilot::Px4, "px4"), (Autopilot::ArduPilot, "ardupilot")] {
        let f = landing_target(&s, &state, &Mount::NADIR, ap).unwrap();
        let line = format!(
            "landing target {name}: time {} frame {} valid {} type {} num {} x {:.4} y {:.4} z {:.4} angle_x {:.6} angle_y {:.6} distance {:.4} size {:.6}",
            f.time_usec, f.frame, f.position_valid, f.target_type, f.target_num, f.x, f.y, f.z, f.angle_x, f.angle_y, f.distance, f.size_x
        );
        assert!(text.contains(&line), "C printed:\n{text}\nRust: {line}");
    }
    assert!(
        text.contains("no local position -> status 1, refusal 4, frame 0: invalid argument: no landing target for px4: no local position"),
        "{text}"
    );
}

/// The landing calls' misuse found by the adversarial pass: each is a status with a message, and
/// reports no site.
#[test]
fn landing_misuse_is_refused() {
    use safeuav::capi::landing::*;
    let (h, w) = (24u32, 32u32);
    let n = (h * w) as usize;
    let mut l = std::ptr::null_mut();
    // Parameters of another size (a program built against another safeuav.h, or one that did not
    // start from the defaults): refused, naming the field, before any other field is read.
    let mut params = std::mem::MaybeUninit::uninit();
    unsafe { suav_landing_params_default(params.as_mut_ptr()) };
    let mut params = unsafe { params.assume_init() };
    assert_eq!(params.struct_size as usize, std::mem::size_of::<suav_landing_params>());
    unsafe { assert_eq!(suav_lander_create(h, w, &params, &mut l), suav_status::SUAV_OK) };
    unsafe { suav_lander_destroy(l) };
    for size in [0, 56, 1.5f32.to_bits()] {
        params.struct_size = size;
        l = std::ptr::null_mut();
        unsafe { assert_eq!(suav_lander_create(h, w, &params, &mut l), suav_status::SUAV_ERR_INVALID_ARGUMENT) };
        assert!(l.is_null(), "a refused create returned a handle");
        let e = last_error();
        assert!(e.contains(&format!("struct_size {size}, expected 60")), "{e}");
    }
    unsafe { assert_eq!(suav_lander_create(h, w, std::ptr::null(), &mut l), suav_status::SUAV_OK) };
    let probs: Vec<f32> = (0..n).flat_map(|_| [0.9, 0.05, 0.05]).collect();
    let cam = suav_camera {
        fx: 40.0,
        fy: 40.0,
        cx: 16.0,
        cy: 12.0,
        altitude_m: f32::NAN,
        tilt_deg: 0.0,
        heading_deg: 0.0,
        position_m: [f32::NAN; 3],
        roll_deg: 0.0,
    };
    let mut sites = [suav_site::default(); 4];
    let (mut count, mut status) = (9usize, suav_frame_status::SUAV_CONFIRMED);
    let update =
        |motion: u32, cam: &suav_camera, cap: usize, count: &mut usize, status: &mut suav_frame_status, sites: &mut [suav_site]| unsafe {
            suav_lander_update(
                l,
                probs.as_ptr(),
                probs.len(),
                std::ptr::null(),
                0,
                std::ptr::null(),
                0,
                cam,
                motion,
                std::ptr::null(),
                sites.as_mut_ptr(),
                cap,
                count,
                status,
            )
        };
    assert_eq!(update(0, &cam, 4, &mut count, &mut status, &mut sites), suav_status::SUAV_OK);
    assert!(count > 0);
    for motion in [3u32, 7, u32::MAX, 255] {
        assert_eq!(update(motion, &cam, 4, &mut count, &mut status, &mut sites), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(last_error().contains("motion must be 0"), "{}", last_error());
        assert_eq!((count, status), (0, suav_frame_status::SUAV_NO_SITE));
    }
    // A status about a site the caller cannot receive.
    assert_eq!(update(0, &cam, 0, &mut count, &mut status, &mut sites), suav_status::SUAV_ERR_INVALID_ARGUMENT);
    assert!(last_error().contains("at least 1 suav_site"), "{}", last_error());
    assert_eq!((count, status), (0, suav_frame_status::SUAV_NO_SITE));
    // Half-given or non-finite cameras are refused, not dropped.
    for bad in [
        suav_camera { fy: f32::NAN, ..cam },
        suav_camera { fy: -1.0, ..cam },
        suav_camera { cx: f32::NAN, ..cam },
        suav_camera { altitude_m: 30.0, tilt_deg: 20.0, position_m: [0.0, f32::INFINITY, 3.0], ..cam },
        suav_camera { altitude_m: 30.0, tilt_deg: 20.0, roll_deg: 190.0, ..cam },
    ] {
        assert_eq!(update(0, &bad, 4, &mut count, &mut status, &mut sites), suav_status::SUAV_ERR_INVALID_ARGUMENT, "{bad:?}");
        assert!(last_error().contains("camera"), "{}", last_error());
    }
    let none = suav_camera { fx: f32::NAN, fy: f32::NAN, cx: f32::NAN, cy: f32::NAN, ..cam };
    assert_eq!(update(0, &none, 4, &mut count, &mut status, &mut sites), suav_status::SUAV_OK);
    // softmax with an absurd length is refused before the buffer is looked at.
    let mut one = [0.0f32; 3];
    unsafe {
        assert_eq!(suav_softmax(one.as_mut_ptr(), usize::MAX - 2, 3), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert_eq!(suav_softmax(one.as_mut_ptr(), 3, 0), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert_eq!(suav_softmax(one.as_mut_ptr(), 3, 3), suav_status::SUAV_OK);
    }
    // Logits: refused with the call to make.
    let logits: Vec<f32> = (0..n).flat_map(|_| [5.0, 9.0, 9.0]).collect();
    let s = unsafe {
        suav_lander_extract(
            l,
            logits.as_ptr(),
            logits.len(),
            std::ptr::null(),
            0,
            std::ptr::null(),
            0,
            &cam,
            sites.as_mut_ptr(),
            4,
            &mut count,
            &mut status,
        )
    };
    assert_eq!(s, suav_status::SUAV_ERR_INVALID_ARGUMENT);
    assert!(last_error().contains("suav_lander_run_rgb8"), "{}", last_error());
    unsafe { suav_lander_destroy(l) };
}

/// Two threads on one lander: every call either runs or is refused as "in use"; none crashes.
#[test]
fn a_lander_used_from_two_threads_refuses_instead_of_racing() {
    use safeuav::capi::landing::*;
    let (h, w) = (120u32, 160u32);
    let n = (h * w) as usize;
    let mut l = std::ptr::null_mut();
    unsafe { assert_eq!(suav_lander_create(h, w, std::ptr::null(), &mut l), suav_status::SUAV_OK) };
    let addr = l as usize;
    let refused = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for t in 0..2 {
            let refused = &refused;
            s.spawn(move || {
                let l = addr as *mut suav_lander;
                let probs: Vec<f32> = (0..n).flat_map(|i| if (i + t) % 7 == 0 { [0.1, 0.8, 0.1] } else { [0.9, 0.05, 0.05] }).collect();
                let mut sites = [suav_site::default(); 5];
                let (mut count, mut status) = (0usize, suav_frame_status::SUAV_NO_SITE);
                for _ in 0..40 {
                    let st = unsafe {
                        suav_lander_update(
                            l,
                            probs.as_ptr(),
                            probs.len(),
                            std::ptr::null(),
                            0,
                            std::ptr::null(),
                            0,
                            std::ptr::null(),
                            0,
                            std::ptr::null(),
                            sites.as_mut_ptr(),
                            5,
                            &mut count,
                            &mut status,
                        )
                    };
                    if st != suav_status::SUAV_OK {
                        assert_eq!(st, suav_status::SUAV_ERR_INVALID_ARGUMENT);
                        assert!(last_error().contains("in use by another call"), "{}", last_error());
                        refused.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                }
            });
        }
    });
    eprintln!("{} of 80 calls refused as concurrent", refused.load(std::sync::atomic::Ordering::Relaxed));
    unsafe { suav_lander_destroy(l) };
}

/// `suav_pipeline_run_rgb8` with no camera, motion or homography, into `sites`.
///
/// # Safety
/// As `suav_pipeline_run_rgb8`: `p` a pipeline (or a pointer the call must refuse), `rgb` rows of
/// `stride` bytes.
unsafe fn run_plain(
    p: *mut safeuav::capi::pipeline::suav_pipeline,
    rgb: *const u8,
    stride: usize,
    sites: &mut [safeuav::capi::landing::suav_site],
    n: &mut usize,
    status: &mut suav_frame_status,
) -> suav_status {
    safeuav::capi::pipeline::suav_pipeline_run_rgb8(
        p,
        rgb,
        stride,
        std::ptr::null(),
        0,
        std::ptr::null(),
        sites.as_mut_ptr(),
        sites.len(),
        n,
        status,
    )
}

/// The C pipeline is the Rust `landing::Pipeline`: the shipped HVO and hazard models on a synth
/// frame give the same sites in C as in Rust (a row stride with padding changes nothing); a flat
/// grey frame is SUAV_OUT_OF_DOMAIN with no site; a mask over the whole frame leaves none; misuse
/// is a status with a message.
#[test]
fn the_c_pipeline_is_the_rust_pipeline() {
    use safeuav::capi::landing::suav_site;
    use safeuav::capi::pipeline::*;
    use safeuav::landing::{Camera, Models, Motion, Pipeline, PipelineConfig};
    let (h, w) = (240, 320);
    let hvo = root().join("weights/small-hvo.safetensors");
    let hazard = root().join("weights/small-hazard.safetensors");
    let frame = safeuav::synth::Generator::V2.render(safeuav::synth::frame_seed(5, safeuav::synth::Split::Test, 3), (h, w));
    let models = (Model::load(&hvo).unwrap(), Model::load(&hazard).unwrap());
    let config =
        PipelineConfig { engine: EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() }, ..Default::default() };
    let mut rust = Pipeline::new(Models { hvo: &models.0, depth: None, hazard: Some(&models.1) }, &config).unwrap();
    let c_config = suav_config { height: h as u32, width: w as u32, batch: 1, backend: 2, precision: 0 };
    let (hp, zp) = (CString::new(hvo.to_str().unwrap()).unwrap(), CString::new(hazard.to_str().unwrap()).unwrap());
    let mut p = std::ptr::null_mut();
    assert_eq!(
        unsafe { suav_pipeline_create(hp.as_ptr(), std::ptr::null(), zp.as_ptr(), &c_config, std::ptr::null(), &mut p) },
        suav_status::SUAV_OK,
        "{}",
        last_error()
    );
    // The frame with 8 padding bytes a row.
    let stride = w * 3 + 8;
    let mut padded = vec![7u8; h * stride];
    for y in 0..h {
        padded[y * stride..y * stride + w * 3].copy_from_slice(&frame.rgb[y * w * 3..(y + 1) * w * 3]);
    }
    let mut sites = vec![unsafe { std::mem::zeroed::<suav_site>() }; 8];
    let (mut n, mut status) = (0usize, suav_frame_status::SUAV_NO_SITE);
    for _ in 0..3 {
        let r = unsafe { run_plain(p, padded.as_ptr(), stride, &mut sites, &mut n, &mut status) };
        assert_eq!(r, suav_status::SUAV_OK, "{}", last_error());
        let step = rust.run(&frame.rgb, &Camera::default(), Motion::Unknown).unwrap();
        assert_eq!(n, step.sites.sites.len().min(8));
        for (c, s) in sites[..n].iter().zip(&step.sites.sites) {
            assert!(
                c.x == s.x && c.y == s.y && c.confidence == s.confidence,
                "C ({}, {}) {} against Rust ({}, {}) {}",
                c.x,
                c.y,
                c.confidence,
                s.x,
                s.y,
                s.confidence
            );
        }
    }
    assert!(n > 0 && status != suav_frame_status::SUAV_OUT_OF_DOMAIN, "the frame should hold sites: {n}, {status:?}");
    let (mut score, mut threshold, mut inside) = (0f32, 0f32, 0i32);
    assert_eq!(unsafe { suav_pipeline_domain(p, &mut score, &mut threshold, &mut inside) }, suav_status::SUAV_OK);
    assert!(score.is_finite() && threshold > 0.0);
    // A flat grey frame: out of the domain, no site.
    let grey = vec![128u8; h * w * 3];
    let r = unsafe { run_plain(p, grey.as_ptr(), w * 3, &mut sites, &mut n, &mut status) };
    assert_eq!((r, status, n), (suav_status::SUAV_OK, suav_frame_status::SUAV_OUT_OF_DOMAIN, 0));
    assert_eq!(unsafe { suav_pipeline_domain(p, &mut score, &mut threshold, &mut inside) }, suav_status::SUAV_OK);
    assert_eq!(inside, 0);
    // Everything forbidden: no site; a mask of the wrong size is refused; NULL clears it.
    let all = vec![1.0f32; h * w];
    assert_eq!(unsafe { suav_pipeline_set_no_land_mask(p, all.as_ptr(), all.len()) }, suav_status::SUAV_OK);
    let r = unsafe { run_plain(p, frame.rgb.as_ptr(), w * 3, &mut sites, &mut n, &mut status) };
    assert_eq!((r, n), (suav_status::SUAV_OK, 0));
    assert_eq!(unsafe { suav_pipeline_set_no_land_mask(p, all.as_ptr(), 5) }, suav_status::SUAV_ERR_INVALID_ARGUMENT);
    assert_eq!(unsafe { suav_pipeline_set_no_land_mask(p, std::ptr::null(), 0) }, suav_status::SUAV_OK);
    // Misuse.
    let r = unsafe { run_plain(p, frame.rgb.as_ptr(), w * 3 - 1, &mut sites, &mut n, &mut status) };
    assert_eq!(r, suav_status::SUAV_ERR_INVALID_ARGUMENT);
    assert!(last_error().contains("row_stride_bytes"), "{}", last_error());
    let r = unsafe { run_plain(p, frame.rgb.as_ptr(), usize::MAX / 3, &mut sites, &mut n, &mut status) };
    assert_eq!(r, suav_status::SUAV_ERR_INVALID_ARGUMENT);
    assert!(last_error().contains("overflows"), "{}", last_error());
    unsafe { suav_pipeline_destroy(p) };
    let r = unsafe { run_plain(p, frame.rgb.as_ptr(), w * 3, &mut sites, &mut n, &mut status) };
    assert_eq!(r, suav_status::SUAV_ERR_INVALID_ARGUMENT);
    assert!(last_error().contains("not a live pipeline"), "{}", last_error());
    let mut q = std::ptr::null_mut();
    assert_eq!(
        unsafe { suav_pipeline_create(std::ptr::null(), std::ptr::null(), std::ptr::null(), &c_config, std::ptr::null(), &mut q) },
        suav_status::SUAV_ERR_INVALID_ARGUMENT
    );
    let two = suav_config { batch: 2, ..c_config };
    assert_eq!(
        unsafe { suav_pipeline_create(hp.as_ptr(), std::ptr::null(), std::ptr::null(), &two, std::ptr::null(), &mut q) },
        suav_status::SUAV_ERR_INVALID_ARGUMENT
    );
    assert!(last_error().contains("batch 1") && q.is_null(), "{}", last_error());
}
