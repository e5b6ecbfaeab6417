//! Knowing when it does not know (issue 25): the out-of-domain guard fitted by calibration refuses
//! pictures that are not aerial views and accepts synth frames (its threshold from the model's
//! metadata, not from the test); a model without a guard runs unguarded and says so; guard
//! metadata that is wrong is refused on load with the key named; probabilities are calibrated
//! and the same on every backend; the landing layer gives no site out of the domain, none above
//! the horizon, and a confidence that one bad cell lowers.

use safeuav::landing::{Camera, FrameStatus, Intrinsics, Lander, LandingParams, LandingTracker, Motion, Pose, Reason, TrackerParams};
use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Backend, Engine, EngineConfig, Input, Model, Output};
use std::path::PathBuf;

use crate::common;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn seeded() -> Model {
    Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 5, DType::F32).unwrap()
}

/// Pictures that are not aerial views, made here: noise, a checkerboard, flat grey, stripes.
fn not_aerial((h, w): (usize, usize)) -> Vec<Vec<u8>> {
    let mut s = 12345u64;
    let mut rnd = move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 56) as u8
    };
    let noise: Vec<u8> = (0..h * w * 3).map(|_| rnd()).collect();
    let checker: Vec<u8> =
        (0..h * w).flat_map(|i| if ((i % w) / 16 + (i / w) / 16) % 2 == 0 { [230, 30, 30] } else { [40, 220, 90] }).collect();
    let grey = vec![128u8; h * w * 3];
    let stripes: Vec<u8> = (0..h * w).flat_map(|i| if (i % w) / 6 % 2 == 0 { [20, 20, 200] } else { [250, 250, 250] }).collect();
    vec![noise, checker, grey, stripes]
}

#[test]
fn a_model_without_a_guard_runs_unguarded_and_says_so() {
    let config = EngineConfig { height: 48, width: 64, backend: Backend::Cpu, ..Default::default() };
    let mut e = Engine::new(&seeded(), &config).unwrap();
    let mut out = vec![0.0; 48 * 64 * 3];
    e.run_rgb8(&vec![100; 48 * 64 * 3], 64 * 3, &mut out).unwrap();
    assert!(!e.has_guard() && e.domain().is_none() && e.features().is_none());
    let dir = std::env::temp_dir().join(format!("safeuav-guard-none-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.safetensors");
    seeded().save(&path, DType::F32).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_safeuav"))
        .args(["infer", "--model", path.to_str().unwrap(), "--backend", "cpu", "--size", "48x64", "--out"])
        .arg(dir.join("out"))
        .arg(root().join("examples/frames/aerial_0.png"))
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("has no out-of-domain guard"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Rewrites metadata keys of a model file (the header is JSON: safetensors' own layout).
fn with_metadata(bytes: &[u8], set: &[(&str, Option<&str>)]) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    for (k, v) in set {
        match v {
            Some(v) => header["__metadata__"][*k] = serde_json::json!(v),
            None => {
                header["__metadata__"].as_object_mut().unwrap().remove(*k);
            }
        }
    }
    let mut h = serde_json::to_vec(&header).unwrap();
    h.resize(h.len().div_ceil(8) * 8, b' ');
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out.extend(&bytes[8 + n..]);
    out
}

#[test]
fn guard_metadata_that_is_wrong_is_refused_on_load_naming_the_key() {
    // A guard fitted on made-up features of the right dimension.
    let dim = safeuav::guard::arch_dim(Arch::Small);
    let fit: Vec<Vec<f32>> = (0..40).map(|i| (0..dim).map(|j| ((i * 7 + j * 3) % 11) as f32 * 0.1 + j as f32 * 0.01).collect()).collect();
    let mut g = safeuav::guard::Guard::fit(&fit, &fit[..10], 0.5, 0.01, "{}".into()).unwrap();
    g.outlier = Some(safeuav::guard::Outlier { weights: vec![0.25; dim], bias: -3.0, threshold: 1.5 });
    let mut m = seeded();
    m.meta.guard = Some(g);
    m.meta.temperature = Some(1.3);
    let bytes = m.to_bytes(DType::F32).unwrap();
    let back = Model::from_bytes(&bytes, "m").unwrap();
    assert_eq!(back.meta.guard, m.meta.guard);
    assert_eq!(back.meta.temperature, Some(1.3));
    // Saved again without its head (a recalibration without --outliers): no old head comes back.
    let mut plain = back.clone();
    plain.meta.guard.as_mut().unwrap().outlier = None;
    let again = Model::from_bytes(&plain.to_bytes(DType::F32).unwrap(), "m").unwrap();
    assert_eq!(again.meta.guard.as_ref().unwrap().outlier, None, "an old outlier head survived a re-save");
    let nan = safeuav::guard::encode(&vec![f32::NAN; dim]);
    let short = safeuav::guard::encode(&[1.0; 3]);
    for (set, key) in [
        (vec![("safeuav.guard.mean", Some(nan.as_str()))], "safeuav.guard.mean"),
        (vec![("safeuav.guard.mean", Some(short.as_str()))], "safeuav.guard.mean"),
        (vec![("safeuav.guard.dim", Some("7"))], "safeuav.guard.dim"),
        (vec![("safeuav.guard.threshold", Some("-1"))], "safeuav.guard.threshold"),
        (vec![("safeuav.guard.threshold", None)], "safeuav.guard.threshold"),
        (vec![("safeuav.guard.precision", Some("not base64!"))], "safeuav.guard.precision"),
        (vec![("safeuav.guard.version", Some("other-2"))], "safeuav.guard.version"),
        (vec![("safeuav.guard.outlier.weights", Some(nan.as_str()))], "safeuav.guard.outlier.weights"),
        (vec![("safeuav.guard.outlier.weights", Some(short.as_str()))], "safeuav.guard.outlier.weights"),
        (vec![("safeuav.guard.outlier.bias", None)], "safeuav.guard.outlier.bias"),
        (vec![("safeuav.guard.outlier.threshold", Some("inf"))], "safeuav.guard.outlier.threshold"),
        (vec![("safeuav.guard.mean", None), ("safeuav.guard.version", None)], "safeuav.guard.version"),
        // A head under the version of a guard without one (a build that knows no head would judge
        // by a distance threshold set looser for it), and that version without its head.
        (vec![("safeuav.guard.version", Some("pooled-mahalanobis-2"))], "safeuav.guard.version"),
        (
            vec![("safeuav.guard.outlier.weights", None), ("safeuav.guard.outlier.bias", None), ("safeuav.guard.outlier.threshold", None)],
            "safeuav.guard.outlier.weights",
        ),
        (vec![("safeuav.temperature", Some("0"))], "safeuav.temperature"),
        (vec![("safeuav.temperature", Some("NaN"))], "safeuav.temperature"),
    ] {
        let e = Model::from_bytes(&with_metadata(&bytes, &set), "m").unwrap_err().to_string();
        assert!(e.contains(key), "{set:?}: {e}");
    }
}

/// Calibration on synth frames (of a seeded net: whether its activations separate aerial views
/// from other pictures is the trained model's business, tested below on the shipped one): the
/// share refused on validation is what was asked, the temperature lowers the NLL, and the model it
/// writes carries the guard and gives calibrated probabilities.
#[test]
fn calibration_fits_a_temperature_and_a_guard_on_synth_splits() {
    let dir = std::env::temp_dir().join(format!("safeuav-guard-cal-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (h, w) = (96, 128);
    for (name, split, count) in [("fit", "train", 48), ("val", "val", 24), ("test", "test", 12)] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_safeuav"))
            .args(["synth", "--count", &count.to_string(), "--size", "96x128", "--split", split, "--seed", "3", "--out"])
            .arg(dir.join(name))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let model = seeded();
    let config = EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() };
    let fit = safeuav::calibrate::gather(&model, &dir.join("fit"), &config, usize::MAX, false, &|| {}).unwrap();
    let val = safeuav::calibrate::gather(&model, &dir.join("val"), &config, usize::MAX, true, &|| {}).unwrap();
    use safeuav::calibrate::{Objective, Sets};
    let by_nll = safeuav::calibrate::calibrate(
        &model,
        Sets { fit: &fit, val: &val, inliers: &[], outliers: &[] },
        0.05,
        Objective::Nll,
        serde_json::json!({}),
    )
    .unwrap();
    let (before, after) = by_nll.nll.unwrap();
    assert!(after <= before + 1e-9, "the NLL's temperature made the NLL worse: {before} -> {after}");
    // Pictures that are not aerial views, as an `ood.json` folder: the outlier head learns them.
    let ood = dir.join("ood");
    std::fs::create_dir_all(&ood).unwrap();
    let mut names = Vec::new();
    for (k, rgb) in not_aerial((h, w)).iter().enumerate() {
        let name = format!("picture_{k}.png");
        image::save_buffer(ood.join(&name), rgb, w as u32, h as u32, image::ColorType::Rgb8).unwrap();
        names.push(name);
    }
    std::fs::write(ood.join("ood.json"), serde_json::json!({"kinds": {"made": names}}).to_string()).unwrap();
    let (outliers, skipped) = safeuav::calibrate::gather_pictures(&model, &[ood], &config, (h, w), &|| {}).unwrap();
    // The grey card is left out of the fit: the featureless test refuses it whatever the head says.
    assert_eq!((outliers.len(), outliers[0].len(), skipped), (1, names.len() - 1, 1));
    let c = safeuav::calibrate::calibrate(
        &model,
        Sets { fit: &fit, val: &val, inliers: &[], outliers: &outliers },
        0.05,
        Objective::Ece,
        serde_json::json!({}),
    )
    .unwrap();
    assert!(c.refused <= 0.05 + 1e-9, "refused {} of the validation frames with the distance and the head together", c.refused);
    let g = c.model.meta.guard.as_ref().unwrap();
    let head = g.outlier.as_ref().expect("an outlier head, fitted against the pictures");
    let refused_by_head = outliers[0].iter().filter(|f| g.judge(f).outlier.unwrap() > head.threshold).count();
    assert!(
        refused_by_head + 1 >= outliers[0].len(),
        "the head refuses {refused_by_head} of the {} pictures it was fitted against",
        outliers[0].len()
    );
    let t = c.temperature.unwrap();
    assert!((0.05..=20.0).contains(&t));
    let (before, after) = c.ece.unwrap();
    assert!(after <= before + 1e-12, "the ECE's temperature made the ECE worse: {before} -> {after}");
    assert!(after <= by_nll.ece.unwrap().1 + 1e-12, "the ECE's temperature is worse on ECE than the NLL's");
    let path = dir.join("calibrated.safetensors");
    c.model.save(&path, DType::F32).unwrap();
    let calibrated = Model::load(&path).unwrap();
    let mut e = Engine::new(&calibrated, &EngineConfig { softmax: true, ..config }).unwrap();
    assert!(e.has_guard());
    let mut out = vec![0.0; h * w * 3];
    let (frames, _) = safeuav::eval::dataset(&dir.join("test")).unwrap();
    let mut accepted = 0;
    for name in &frames {
        let rgb = safeuav::eval::read_rgb(&dir.join("test/rgb").join(format!("{name}.png")), (h, w)).unwrap();
        e.run_rgb8(&rgb, w * 3, &mut out).unwrap();
        accepted += usize::from(e.domain().unwrap()[0].in_domain);
        // Calibrated probabilities: each pixel's row sums to 1.
        assert!(out.chunks_exact(3).all(|p| (p.iter().sum::<f32>() - 1.0).abs() < 1e-5));
    }
    assert!(accepted + 2 >= frames.len(), "only {accepted} of {} synth test frames accepted", frames.len());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The shipped HVO model is calibrated: its guard refuses pictures that are not aerial views and
/// accepts synth test frames it never saw.
#[test]
fn the_shipped_hvo_model_refuses_pictures_that_are_not_aerial() {
    let model = Model::load(root().join("weights/small-hvo.safetensors")).unwrap();
    assert!(model.meta.guard.is_some() && model.meta.temperature.is_some(), "weights/small-hvo.safetensors is not calibrated");
    assert!(
        model.meta.guard.as_ref().unwrap().outlier.is_some(),
        "weights/small-hvo.safetensors has no outlier head (calibrate --outliers)"
    );
    let (h, w) = (240, 320);
    let mut e = Engine::new(&model, &EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() }).unwrap();
    let mut out = vec![0.0; h * w * 3];
    // Both worlds it was trained on: a guard fitted on one alone refuses much of the other.
    use safeuav::synth::{frame_seed, Generator, Split};
    for generator in [Generator::V1, Generator::V2] {
        let mut accepted = 0;
        let n = 6;
        for i in 0..n {
            let f = generator.render(frame_seed(77, Split::Test, i), (h, w));
            e.run_rgb8(&f.rgb, w * 3, &mut out).unwrap();
            accepted += usize::from(e.domain().unwrap()[0].in_domain);
        }
        assert!(accepted + 1 >= n as usize, "{accepted} of {n} synth frames of {generator:?} accepted");
    }
    for (k, rgb) in not_aerial((h, w)).iter().enumerate() {
        if k == GREY {
            continue; // the_shipped_hvo_model_refuses_a_flat_grey_card, below
        }
        e.run_rgb8(rgb, w * 3, &mut out).unwrap();
        let d = e.domain().unwrap()[0];
        assert!(!d.in_domain, "non-aerial picture {k} accepted: score {} threshold {}", d.score, d.threshold);
    }
}

/// Index of the flat grey card in [`not_aerial`].
const GREY: usize = 2;

/// The flat grey card: the world-v2 model's Mahalanobis score accepts it (21.5 against 22.0: its
/// training frames include haze, fog and overcast scenes of little texture), so the guard also
/// refuses a frame whose grey level barely varies (`guard::MIN_CONTRAST`): grey, black, white, a
/// card with sensor noise of +-1 grey level. A frame of faint but real texture is not featureless.
#[test]
fn the_shipped_hvo_model_refuses_a_flat_grey_card() {
    let model = Model::load(root().join("weights/small-hvo.safetensors")).unwrap();
    let (h, w) = (240, 320);
    let mut e = Engine::new(&model, &EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() }).unwrap();
    let mut out = vec![0.0; h * w * 3];
    let noisy: Vec<u8> = (0..h * w * 3).map(|i| 128 + (i * 7 % 3) as u8).collect();
    let cards = [not_aerial((h, w))[GREY].clone(), vec![0; h * w * 3], vec![255; h * w * 3], noisy];
    for (k, card) in cards.iter().enumerate() {
        e.run_rgb8(card, w * 3, &mut out).unwrap();
        let d = e.domain().unwrap()[0];
        assert!(!d.in_domain && d.featureless, "flat card {k} accepted: {d:?}");
    }
    // Faint texture (a soft gradient of 8 grey levels and fine stripes of 4): judged by its score.
    let faint: Vec<u8> = (0..h * w).flat_map(|i| [120 + (i % w * 8 / w) as u8 + (i / w % 2 * 4) as u8; 3]).collect();
    e.run_rgb8(&faint, w * 3, &mut out).unwrap();
    assert!(!e.domain().unwrap()[0].featureless, "{:?}", safeuav::guard::contrast_rgb8(&faint, h, w, w * 3));
}

/// A colour model refuses a frame without colour (a monochrome camera, a greyscale picture: 10 of
/// the 28 real non-aerial pictures the distance and the head took), whether it comes as RGB8 or
/// as normalised f32, and judges the same scene in colour by its score; a frame with a little
/// colour is not colourless. Every shipped model has the test: all three are colour models.
#[test]
fn the_shipped_models_refuse_a_frame_without_colour() {
    use safeuav::synth::{frame_seed, Generator, Split};
    let (h, w) = (240, 320);
    for name in ["small-hvo", "small-hazard", "small-depth"] {
        let model = Model::load(root().join(format!("weights/{name}.safetensors"))).unwrap();
        let mut e = Engine::new(&model, &EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() }).unwrap();
        let mut out = vec![0.0; h * w * model.meta.out_channels];
        for (generator, i) in [(Generator::V1, 0), (Generator::V2, 1), (Generator::V2, 2)] {
            let rgb = generator.render(frame_seed(91, Split::Test, i), (h, w)).rgb;
            e.run_rgb8(&rgb, w * 3, &mut out).unwrap();
            let colour = e.domain().unwrap()[0];
            assert!(!colour.colourless, "{name}: a synth frame in colour read as colourless: {colour:?}");
            let grey: Vec<u8> = rgb.chunks_exact(3).flat_map(|p| [((p[0] as u32 + p[1] as u32 + p[2] as u32) / 3) as u8; 3]).collect();
            e.run_rgb8(&grey, w * 3, &mut out).unwrap();
            let d = e.domain().unwrap()[0];
            assert!(!d.in_domain && d.colourless && !d.featureless && d.ratio().is_infinite(), "{name}: grey frame: {d:?}");
            let x: Vec<f32> = grey.iter().map(|&v| v as f32 / 255.0).collect();
            e.infer(Input::F32(&x), Output::F32(&mut out)).unwrap();
            assert!(e.domain().unwrap()[0].colourless, "{name}: grey f32 frame: {:?}", e.domain().unwrap()[0]);
            // A tint of 2 levels in a pixel of two keeps it a colour frame (mean chroma 1).
            let tinted: Vec<u8> =
                grey.chunks_exact(3).enumerate().flat_map(|(k, p)| [p[0], p[1], p[2].saturating_add(2 * (k % 2) as u8)]).collect();
            e.run_rgb8(&tinted, w * 3, &mut out).unwrap();
            assert!(!e.domain().unwrap()[0].colourless, "{name}: tinted frame: {:?}", e.domain().unwrap()[0]);
        }
    }
}

/// The chroma measure: per pixel the largest channel less the smallest, averaged; the row
/// stride's padding is not read; f32 input in [0, 1] reads the same, a NaN stays NaN.
#[test]
fn chroma_is_the_mean_spread_of_the_channels() {
    use safeuav::guard::{chroma_f32, chroma_rgb8};
    let (h, w, stride) = (2, 2, 9);
    let mut rgb = vec![255u8; h * stride];
    for (k, px) in [[10u8, 10, 10], [10, 20, 30], [0, 255, 0], [7, 7, 9]].iter().enumerate() {
        rgb[k / w * stride + k % w * 3..][..3].copy_from_slice(px);
    }
    assert!((chroma_rgb8(&rgb, h, w, stride) - (0.0 + 20.0 + 255.0 + 2.0) / 4.0).abs() < 1e-4);
    let x: Vec<f32> = [[0.0, 0.0, 0.0, 5.0], [0.0, 1.0, 0.5, -5.0]].concat();
    assert!((chroma_f32(&x, 4) - 127.5).abs() < 1e-3, "depth channel left out");
    assert!(chroma_f32(&[0.1, f32::NAN, 0.1], 3).is_nan());
}

/// The contrast measure itself: 0 for a flat frame, the grey level's standard deviation otherwise,
/// over the frame's own rows (a row stride with padding bytes that differ changes nothing).
#[test]
fn contrast_is_the_grey_levels_spread() {
    use safeuav::guard::{contrast_f32, contrast_rgb8};
    let (h, w, stride) = (4, 4, 16);
    let mut rgb = vec![200u8; h * stride];
    for y in 0..h {
        for x in 0..w {
            let v = if (x + y) % 2 == 0 { 100 } else { 110 };
            rgb[y * stride + x * 3..][..3].copy_from_slice(&[v; 3]);
        }
    }
    assert!((contrast_rgb8(&rgb, h, w, stride) - 5.0).abs() < 1e-4);
    assert_eq!(contrast_rgb8(&vec![77; h * w * 3], h, w, w * 3), 0.0);
    let x: Vec<f32> = (0..h * w).flat_map(|i| if i % 2 == 0 { [0.0, 0.0, 0.0, 9.0] } else { [1.0, 1.0, 1.0, -9.0] }).collect();
    assert!((contrast_f32(&x, 4, 3) - 127.5).abs() < 1e-3, "depth channel left out");
}

/// The GPU's pooled sums and softmax against the CPU's: the same features (f32 sums against f64)
/// and the same calibrated probabilities, within rounding.
#[test]
fn gpu_and_cpu_agree_on_probabilities_and_features() {
    let mut model = seeded();
    model.meta.temperature = Some(1.7);
    let (h, w) = (48, 64);
    let cfg = |backend| EngineConfig { height: h, width: w, backend, softmax: true, features: true, ..Default::default() };
    let mut cpu = Engine::new(&model, &cfg(Backend::Reference)).unwrap();
    let mut gpu = match Engine::new(&model, &cfg(Backend::Gpu)) {
        Ok(e) => e,
        Err(e) if std::env::var_os("SAFEUAV_REQUIRE_GPU").is_none() => {
            common::skipped(format_args!("no GPU adapter ({e})"));
            return;
        }
        Err(e) => panic!("SAFEUAV_REQUIRE_GPU is set and no GPU engine: {e}"),
    };
    let rgb: Vec<u8> = (0..h * w * 3).map(|i| (i * 37 % 251) as u8).collect();
    let (mut a, mut b) = (vec![0.0; h * w * 3], vec![0.0; h * w * 3]);
    cpu.infer(Input::Rgb8 { data: &rgb, row_stride: w * 3 }, Output::F32(&mut a)).unwrap();
    gpu.infer(Input::Rgb8 { data: &rgb, row_stride: w * 3 }, Output::F32(&mut b)).unwrap();
    for (p, q) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
        assert!((p.iter().sum::<f32>() - 1.0).abs() < 1e-5 && (q.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        assert!(p.iter().zip(q).all(|(x, y)| (x - y).abs() < 1e-4), "{p:?} {q:?}");
    }
    let (fa, fb) = (cpu.features().unwrap(), gpu.features().unwrap());
    assert_eq!(fa.len(), safeuav::guard::arch_dim(Arch::Small));
    for (i, (x, y)) in fa.iter().zip(fb).enumerate() {
        assert!((x - y).abs() <= 1e-3 * x.abs().max(y.abs()).max(1e-3), "feature {i}: cpu {x}, gpu {y}");
    }
}

#[test]
fn an_out_of_domain_frame_ends_a_confirmed_site() {
    let (h, w) = (48, 64);
    let mut t = LandingTracker::new(h, w, LandingParams { radius_px: 5.0, ..Default::default() }, TrackerParams::default()).unwrap();
    let probs: Vec<f32> = (0..h * w).flat_map(|_| [0.9, 0.05, 0.05]).collect();
    for _ in 0..4 {
        t.update(&probs, None, &Camera::default(), Motion::Unknown, None).unwrap();
    }
    assert_eq!(t.update(&probs, None, &Camera::default(), Motion::Unknown, None).unwrap().status, FrameStatus::Confirmed);
    let s = t.out_of_domain();
    assert_eq!((s.status, s.sites.len(), s.reason()), (FrameStatus::OutOfDomain, 0, Some(Reason::OutOfDomain)));
    // The next in-domain frame starts a new streak: nothing was kept through the refused frame.
    let s = t.update(&probs, None, &Camera::default(), Motion::Unknown, None).unwrap();
    assert_eq!(s.status, FrameStatus::Candidate);
    assert_eq!(s.sites[0].frames, 1);
}

#[test]
fn above_the_horizon_nothing_is_safe() {
    // A camera tilted 80 degrees from nadir: the top of the frame is sky (or ground beyond range),
    // and the net calling every pixel H does not make it so.
    let (h, w) = (120, 160);
    let k = Intrinsics { fx: 120.0, fy: 120.0, cx: 80.0, cy: 60.0 };
    let pose = Pose { altitude_m: 30.0, tilt_deg: 80.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None };
    let probs: Vec<f32> = (0..h * w).flat_map(|_| [0.95, 0.03, 0.02]).collect();
    let mut lander = Lander::new(h, w, LandingParams { top: 10, ..Default::default() }).unwrap();
    let s = lander.extract(&probs, None, &Camera { intrinsics: Some(k), pose: Some(pose) }).unwrap();
    assert!(s.diagnosis.horizon > 0, "{:?}", s.diagnosis);
    for site in &s.sites {
        // Its whole clearance is below the horizon, within range.
        let top = (site.y - site.radius_px).max(0.0);
        let (u, v) = (((site.x - k.cx) / k.fx) as f64, ((top - k.cy) / k.fy) as f64);
        let up = pose.up();
        let d = -(up[0] * u + up[1] * v + up[2]);
        assert!(d > 0.0 && 30.0 / d * (1.0 + u * u + v * v).sqrt() <= 2000.0 * 1.01, "site {site:?} reaches above the horizon");
    }
}

#[test]
fn one_bad_cell_lowers_the_confidence_which_is_not_the_mean() {
    let (h, w) = (64, 64);
    let mut probs: Vec<f32> = (0..h * w).flat_map(|_| [0.99, 0.005, 0.005]).collect();
    let mut lander = Lander::new(h, w, LandingParams { radius_px: 12.0, ..Default::default() }).unwrap();
    let clean = lander.extract(&probs, None, &Camera::default()).unwrap().sites[0];
    // One pixel near the centre at P(H) 0.6 (still H): the mean barely moves, the confidence does.
    let (x, y) = (clean.x as usize + 2, clean.y as usize);
    probs[(y * w + x) * 3..][..3].copy_from_slice(&[0.6, 0.3, 0.1]);
    let dented = lander.extract(&probs, None, &Camera::default()).unwrap().sites[0];
    assert!(clean.confidence > 0.5 && clean.confidence <= 1.0, "{clean:?}");
    assert!(dented.confidence < 0.65 * clean.confidence, "one bad pixel: {} -> {}", clean.confidence, dented.confidence);
    assert!(dented.mean_p_h > 0.98, "{dented:?}");
}

/// The shipped depth model was trained on worlds v2 and v1: its guard, calibrated on both, takes
/// frames of either and refuses pictures that are not aerial views. In the landing pipeline a
/// depth model's refusal is the frame's verdict, named as the depth model's, though the HVO model
/// takes the frame (shown with its guard's threshold cut to nothing: it refuses every frame).
#[test]
fn the_shipped_depth_model_takes_its_worlds_and_its_refusal_decides_the_frame() {
    use safeuav::landing::{Models, Pipeline, PipelineConfig, Role};
    use safeuav::synth::{frame_seed, Generator, Split};
    let mut depth = Model::load(root().join("weights/small-depth.safetensors")).unwrap();
    assert!(depth.meta.guard.as_ref().is_some_and(|g| g.outlier.is_some()), "weights/small-depth.safetensors has no guard");
    let (h, w) = (240, 320);
    let config = EngineConfig { height: h, width: w, backend: Backend::Cpu, ..Default::default() };
    let mut e = Engine::new(&depth, &config).unwrap();
    let mut out = vec![0.0; h * w];
    let n = 6u64;
    let mut accepted = [0u64; 2];
    for (g, generator) in [Generator::V1, Generator::V2].into_iter().enumerate() {
        for i in 0..n {
            let f = generator.render(frame_seed(77, Split::Test, i), (h, w));
            e.run_rgb8(&f.rgb, w * 3, &mut out).unwrap();
            accepted[g] += u64::from(e.domain().unwrap()[0].in_domain);
        }
    }
    assert!(accepted.iter().all(|&a| a + 1 >= n), "world v1 / v2 frames accepted: {accepted:?} of {n} each");
    for (k, rgb) in not_aerial((h, w)).iter().enumerate() {
        e.run_rgb8(rgb, w * 3, &mut out).unwrap();
        assert!(!e.domain().unwrap()[0].in_domain, "non-aerial picture {k} accepted by the depth model's guard");
    }
    if let Some(g) = depth.meta.guard.as_mut() {
        g.threshold = 1e-6;
    }
    let hvo = Model::load(root().join("weights/small-hvo.safetensors")).unwrap();
    let pc = PipelineConfig { engine: config, ..Default::default() };
    let mut p = Pipeline::new(Models { hvo: &hvo, depth: Some(&depth), hazard: None }, &pc).unwrap();
    let camera = Camera { intrinsics: Some(Intrinsics { fx: 300.0, fy: 300.0, cx: 160.0, cy: 120.0 }), pose: None };
    let mut hvo_alone = Engine::new(&hvo, &EngineConfig { softmax: true, ..pc.engine.clone() }).unwrap();
    let mut probs = vec![0.0; h * w * 3];
    let mut refused = 0u64;
    for i in 0..n {
        let f = Generator::V2.render(frame_seed(77, Split::Test, i), (h, w));
        hvo_alone.run_rgb8(&f.rgb, w * 3, &mut probs).unwrap();
        let step = p.extract(&f.rgb, &camera).unwrap();
        if hvo_alone.domain().unwrap()[0].in_domain && step.refused_by == Some(Role::Depth) {
            assert!(step.sites.status == FrameStatus::OutOfDomain && step.sites.sites.is_empty());
            assert!(!step.domain.unwrap().in_domain);
            refused += 1;
        }
    }
    assert!(refused + 1 >= n, "the depth model's refusal decided only {refused} of {n} world v2 frames the HVO model takes");
}
