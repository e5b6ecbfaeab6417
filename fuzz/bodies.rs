//! The bodies of the fuzz targets, shared by `fuzz/fuzz_targets/*.rs` (libFuzzer, nightly) and by
//! `tests/it/fuzz_corpus.rs` (stable, in CI), which replays every committed seed, corpus entry and
//! regression through them. Each body panics (which libFuzzer reports) only on a bug of the engine.
#![allow(dead_code)]

use safeuav::capi::landing::*;
use safeuav::capi::*;
use safeuav::model::{convert, find_net, read_checkpoint_bytes, ColorOrder, ConvertOptions, DType, ModelMeta, Normalize, Task};
use safeuav::{Arch, Model};
use std::sync::OnceLock;

/// The safetensors model loader on arbitrary bytes: an error value or a valid model, never a
/// panic, an abort or an allocation beyond the net (libFuzzer's -malloc_limit_mb catches those).
pub fn model_loader(data: &[u8]) {
    if let Ok(model) = safeuav::Model::from_bytes(data, "fuzz") {
        // A model that loads must save and load back to itself.
        let bytes = model.to_bytes(safeuav::model::DType::F32).expect("a loaded model serialises");
        let back = safeuav::Model::from_bytes(&bytes, "fuzz").expect("a saved model loads");
        assert_eq!(back.tensors, model.tensors);
    }
}

/// The checkpoint importer (safetensors, PyTorch zip and legacy pickles) and the conversion that
/// follows it, on arbitrary bytes: errors, never panics or unbounded allocation.
pub fn checkpoint(data: &[u8]) {
    let Ok(ck) = read_checkpoint_bytes(data, "fuzz") else { return };
    let _elements: usize = ck.tensors.values().fold(0usize, |n, t| n.saturating_add(t.elements()));
    if find_net(&ck, None).is_ok() {
        let _ = convert(&ck, "fuzz", &ConvertOptions { depth_scale: Some(1.0), ..Default::default() });
    }
}

/// Image decoding (PNG, JPEG) and the normalisation that feeds the net, on arbitrary bytes: a
/// decoded frame is resized to the net and normalised into finite values in [0, 1].
pub fn image(data: &[u8]) {
    let Some((&mode, bytes)) = data.split_first() else { return };
    let Ok((rgb, h, w)) = safeuav::images::decode(bytes) else { return };
    let frame = safeuav::images::fit(rgb, h, w, 16, 24).expect("a decoded image fits its own size");
    let cin = if mode & 4 != 0 { 1 } else { 3 };
    let mut meta = ModelMeta::new(Arch::Small, Task::Hvo, cin);
    meta.color_order = if mode & 1 != 0 { ColorOrder::Bgr } else { ColorOrder::Rgb };
    meta.normalize = if mode & 2 != 0 { Normalize::MinMaxFrame } else { Normalize::Div255 };
    let mut input = vec![f32::NAN; 16 * 24 * cin];
    safeuav::frame::normalize_rgb8(&meta, &frame.rgb, 16, 24, 24 * 3, cin, &mut input);
    // Luma weights sum to 1 up to one rounding.
    assert!(input.iter().all(|v| (0.0..=1.0 + 1e-6).contains(v)), "normalised values outside [0, 1]");
}

/// A small model file, made once (Small HVO; engines are built at 8x8 so each is cheap).
fn model_bytes() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 1, DType::F32).unwrap().to_bytes(DType::F32).unwrap())
}

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        let Some((&b, rest)) = self.0.split_first() else { return 0 };
        self.0 = rest;
        b
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
    fn usize(&mut self) -> usize {
        // Mostly small values, sometimes any 64-bit value (overflow paths).
        let tag = self.u8();
        let v = u64::from_le_bytes(std::array::from_fn(|_| self.u8()));
        (if tag & 3 == 0 { v } else { v % 4096 }) as usize
    }
}

/// One engine kept across executions (8x8, batch 1, CPU): building one per execution would make the
/// fuzzer test little else.
struct Shared(*mut suav_engine);
// SAFETY: libFuzzer runs the target on one thread.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

fn shared() -> *mut suav_engine {
    static ENGINE: OnceLock<Shared> = OnceLock::new();
    ENGINE
        .get_or_init(|| {
            let bytes = model_bytes();
            let config = suav_config { height: 8, width: 8, batch: 1, backend: 2, precision: 0 };
            let mut e = std::ptr::null_mut();
            assert_eq!(unsafe { suav_engine_create_from_memory(bytes.as_ptr(), bytes.len(), &config, &mut e) }, suav_status::SUAV_OK);
            Shared(e)
        })
        .0
}

/// The C ABI's argument checks: configs, strides, lengths, null pointers, NaN inputs, destroyed
/// and double-destroyed handles, driven by the fuzzer. The harness keeps the C contract (every
/// buffer really holds what it claims), so anything the sanitizer or an assertion reports is the
/// engine's fault.
pub fn capi(data: &[u8]) {
    let bytes = model_bytes();
    let mut b = Bytes(data);
    // Building an engine and running the net cost thousands of times what the argument checks this
    // target is for do (reading the model under coverage instrumentation takes a second): configs
    // are fuzzed up to the point where the model would be read, and calls go to one engine kept
    // across executions with every argument the engine accepts skipped (the runs themselves are
    // the tests' business: tests/it/capi.rs, tests/it/faults.rs).
    // A config: sizes from the fuzzer (the engine refuses what it cannot plan), backends limited to
    // the CPU or an invalid value (a GPU per execution would be too slow to fuzz).
    let backend = match b.u8() % 4 {
        // Bit 2 set: 4 or more, never a backend (0..=3).
        3 => b.u32() | 4,
        _ => 2,
    };
    let config = suav_config {
        height: if b.u8() & 1 == 0 { 8 } else { b.u32() % 5000 },
        width: if b.u8() & 1 == 0 { 8 } else { b.u32() % 5000 },
        batch: 1 + (b.u8() % 3) as u32,
        backend,
        precision: (b.u8() % 3) as u32,
    };
    let mut created: *mut suav_engine = std::ptr::null_mut();
    let sizes_ok = |v: u32| v > 0 && v.is_multiple_of(8) && v <= 4096;
    // Configs refused before the model is read are cheap: every one is tried. The others would
    // read the model; tests/it/capi.rs covers them.
    let refused_early = backend != 2 || config.precision > 1 || !sizes_ok(config.height) || !sizes_ok(config.width);
    if refused_early {
        let status = unsafe { suav_engine_create_from_memory(bytes.as_ptr(), bytes.len(), &config, &mut created) };
        assert_ne!(status, suav_status::SUAV_OK, "{config:?}");
        assert!(created.is_null());
    }
    let e = shared();
    let (mut h, mut w, mut c) = (0u32, 0u32, 0u32);
    assert_eq!(unsafe { suav_engine_output_shape(e, &mut h, &mut w, &mut c) }, suav_status::SUAV_OK);
    let (h, w, c, n) = (h as usize, w as usize, c as usize, 1);
    for _ in 0..4 {
        match b.u8() % 6 {
            0 | 1 => {
                // RGB8 with a fuzzed stride and output length; the buffers hold what is claimed.
                let stride = b.usize();
                let out_len = if b.u8() & 1 == 0 { n * h * w * c } else { b.usize() };
                let span = stride.checked_mul(n * h - 1).and_then(|s| s.checked_add(w * 3));
                let rgb_len = match span {
                    Some(s) if stride >= w * 3 && s <= 1 << 16 => s,
                    // Accepted spans too large to allocate here: skipped (the buffer must hold them).
                    Some(s) if stride >= w * 3 && s <= 1 << 40 => continue,
                    // Refused before the buffer is looked at: a short one will do.
                    _ => 1,
                };
                if rgb_len > 1 && out_len == n * h * w * c {
                    continue; // accepted: it would run the net
                }
                let rgb = vec![b.u8(); rgb_len];
                let mut out = vec![0.0f32; if out_len == n * h * w * c { out_len } else { 0 }];
                // A wrong length is refused before the output is touched: a dangling pointer will do.
                let ptr = if out.is_empty() { std::ptr::NonNull::dangling().as_ptr() } else { out.as_mut_ptr() };
                let s = unsafe { suav_engine_run_rgb8(e, rgb.as_ptr(), stride, ptr, out_len) };
                assert_eq!(s, suav_status::SUAV_ERR_INVALID_ARGUMENT, "stride {stride}, out_len {out_len}");
            }
            2 => {
                // A class map of the wrong length: refused before anything runs.
                let rgb = vec![0u8; n * h * w * 3];
                let mut classes = vec![0u8; b.usize() % (2 * n * h * w + 1)];
                if classes.len() != n * h * w {
                    let s = unsafe { suav_engine_run_rgb8_classes(e, rgb.as_ptr(), w * 3, classes.as_mut_ptr(), classes.len()) };
                    assert_eq!(s, suav_status::SUAV_ERR_INVALID_ARGUMENT);
                }
            }
            3 => {
                // f32 input with a NaN or an infinity somewhere: refused before the run, output poisoned.
                let mut input = vec![0.5f32; n * h * w * 3];
                let at = b.usize() % input.len();
                input[at] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][b.u8() as usize % 3];
                let mut out = vec![0.0f32; n * h * w * c];
                let s = unsafe { suav_engine_run_f32(e, input.as_ptr(), input.len(), out.as_mut_ptr(), out.len()) };
                assert_eq!(s, suav_status::SUAV_ERR_NON_FINITE);
                assert!(out.iter().all(|v| v.is_nan()));
            }
            4 => {
                let s = unsafe { suav_engine_run_f32(e, std::ptr::null(), b.usize(), std::ptr::null_mut(), b.usize()) };
                assert_eq!(s, suav_status::SUAV_ERR_INVALID_ARGUMENT);
            }
            _ => {
                // A pointer that is not a live engine: refused, and destroying it is a no-op.
                let bogus = (b.usize() | 1) as *mut suav_engine;
                let mut out = vec![0.0f32; 4];
                let s = unsafe { suav_engine_run_f32(bogus, out.as_ptr(), 4, out.as_mut_ptr(), 4) };
                assert_eq!(s, suav_status::SUAV_ERR_INVALID_ARGUMENT);
                unsafe { suav_engine_destroy(bogus) };
            }
        }
    }
}

/// A float from the fuzzer: mostly probabilities, sometimes a value a broken caller would pass.
fn float(b: &mut Bytes) -> f32 {
    match b.u8() {
        0..=199 => b.u8() as f32 / 255.0,
        200..=239 => {
            [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, 0.0, 1.0, 1e30, -1e30, f32::MIN_POSITIVE, 2.0][b.u8() as usize % 10]
        }
        _ => f32::from_bits(b.u32()),
    }
}

/// The landing C ABI (`suav_lander_*`, `suav_softmax`) on fuzzed maps, depths, cameras, motions,
/// parameters and lengths: every call returns a status; a successful one reports at most `top`
/// (and at most `cap`) sites whose values are in range, and a failed one reports no site.
pub fn landing(data: &[u8]) {
    let mut b = Bytes(data);
    let (h, w) = match b.u8() % 8 {
        0 => (b.u32() % 5000, b.u32() % 5000), // mostly refused (or large: skipped below)
        _ => (1 + b.u8() as u32 % 40, 1 + b.u8() as u32 % 40),
    };
    if h as u64 * w as u64 > 64 * 64 && h <= 4096 && w <= 4096 {
        return; // accepted and too slow to fuzz; tests/it/landing.rs runs full frames
    }
    let mut params = std::mem::MaybeUninit::uninit();
    unsafe { suav_landing_params_default(params.as_mut_ptr()) };
    let mut params = unsafe { params.assume_init() };
    if b.u8() & 1 == 1 {
        params.radius_m = float(&mut b) * 5.0;
        params.radius_px = float(&mut b) * 10.0;
        params.top = b.u8() as u32 % 70;
        params.min_p_h = float(&mut b);
        params.max_slope_deg = float(&mut b) * 90.0;
        params.max_roughness_m = float(&mut b);
        params.confirm_frames = b.u8() as u32 % 6;
        params.decay = float(&mut b);
        params.min_confidence = float(&mut b);
        params.min_disc_px = float(&mut b) * 16.0;
    }
    let mut l = std::ptr::null_mut();
    let with_params = b.u8() & 1 == 1;
    let s = unsafe { suav_lander_create(h, w, if with_params { &params } else { std::ptr::null() }, &mut l) };
    if s != suav_status::SUAV_OK {
        assert!(l.is_null(), "a refused create returned a handle");
        return;
    }
    let top = if with_params { params.top as usize } else { 5 };
    let n = (h * w) as usize;
    for _ in 0..4 {
        let probs_len = if b.u8() % 8 == 0 { b.usize() % (4 * n * 3 + 1) } else { n * 3 };
        let mut probs: Vec<f32> = (0..probs_len).map(|_| float(&mut b)).collect();
        if b.u8() & 1 == 0 && probs_len % 3 == 0 {
            let _ = unsafe { suav_softmax(probs.as_mut_ptr(), probs.len(), 3) };
        }
        let depth: Option<Vec<f32>> = match b.u8() % 4 {
            0 => Some((0..n).map(|_| 1.0 + float(&mut b) * 100.0).collect()),
            1 => Some((0..b.usize() % (2 * n + 1)).map(|_| float(&mut b) * 50.0).collect()),
            _ => None,
        };
        let camera = (b.u8() & 1 == 1).then(|| suav_camera {
            fx: float(&mut b) * 100.0,
            fy: float(&mut b) * 100.0,
            cx: float(&mut b) * w as f32,
            cy: float(&mut b) * h as f32,
            altitude_m: float(&mut b) * 100.0,
            tilt_deg: float(&mut b) * 100.0,
            heading_deg: float(&mut b) * 360.0,
            position_m: [float(&mut b), float(&mut b), float(&mut b) * 100.0],
            roll_deg: float(&mut b) * 20.0,
        });
        let homography: Vec<f64> = (0..9).map(|_| float(&mut b) as f64).collect();
        let cap = b.u8() as usize % 10;
        let mut sites = vec![suav_site::default(); cap];
        let (mut count, mut status) = (usize::MAX, suav_frame_status::SUAV_CONFIRMED);
        let (dp, dl) = depth.as_ref().map_or((std::ptr::null(), 0), |d| (d.as_ptr(), d.len()));
        // A no-land map sometimes: in range, out of range, wrong length, or NaN pixels.
        let no_land: Option<Vec<f32>> = match b.u8() % 4 {
            0 => Some((0..n).map(|_| float(&mut b)).collect()),
            1 => Some((0..b.usize() % (2 * n + 1)).map(|_| float(&mut b) * 2.0 - 0.5).collect()),
            _ => None,
        };
        let (np, nlen) = no_land.as_ref().map_or((std::ptr::null(), 0), |d| (d.as_ptr(), d.len()));
        let cam = camera.as_ref().map_or(std::ptr::null(), |c| c as *const suav_camera);
        let sp = if cap == 0 { std::ptr::null_mut() } else { sites.as_mut_ptr() };
        let s = match b.u8() % 4 {
            0 => unsafe { suav_lander_extract(l, probs.as_ptr(), probs.len(), dp, dl, np, nlen, cam, sp, cap, &mut count, &mut status) },
            k => {
                // Mostly the three motions, sometimes any integer (refused, never undefined).
                let motion = if b.u8() % 8 == 0 { b.u32() } else { k as u32 - 1 };
                unsafe {
                    suav_lander_update(
                        l,
                        probs.as_ptr(),
                        probs.len(),
                        dp,
                        dl,
                        np,
                        nlen,
                        cam,
                        motion,
                        homography.as_ptr(),
                        sp,
                        cap,
                        &mut count,
                        &mut status,
                    )
                }
            }
        };
        if s != suav_status::SUAV_OK {
            assert_eq!((count, status), (0, suav_frame_status::SUAV_NO_SITE), "a failed call ({s:?}) must report no site");
            continue;
        }
        assert!(count <= cap && count <= top, "{count} sites, cap {cap}, top {top}");
        assert!(count == 0 || status != suav_frame_status::SUAV_NO_SITE, "{count} sites with status 'no site'");
        let min_p = if with_params { params.min_p_h } else { 0.5 };
        for s in &sites[..count] {
            assert!(s.x >= 0.0 && s.y >= 0.0 && s.x <= w as f32 && s.y <= h as f32, "{s:?}");
            assert!((0.0..=1.0).contains(&s.confidence) && s.score.is_finite() && s.radius_px.is_finite(), "{s:?}");
            assert!(!s.radius_m.is_infinite() && !s.distance_m.is_infinite(), "{s:?}");
            // The current frame's own map vouches for every pixel within the site's clearance,
            // whatever the fusion says: argmax H and P(H) at least the threshold.
            let r = s.radius_px + 0.5 - 1e-3;
            for y in 0..h as usize {
                for x in 0..w as usize {
                    if (x as f32 + 0.5 - s.x).hypot(y as f32 + 0.5 - s.y) < r {
                        let p = &probs[(y * w as usize + x) * 3..][..3];
                        let nl_ok = no_land.as_ref().filter(|m| m.len() == n).is_none_or(|m| m[y * w as usize + x] <= 0.5);
                        let ok = p[0] >= min_p && p[0] > p[1] && p[0] > p[2] && nl_ok;
                        assert!(ok, "site {s:?} holds pixel ({x}, {y}) = {p:?} of this frame");
                    }
                }
            }
        }
    }
    unsafe { suav_lander_destroy(l) };
    unsafe { suav_lander_destroy(l) }; // a second destroy is a no-op
}
