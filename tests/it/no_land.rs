//! No-land evidence (issue 27): a no-land map rules pixels out as V pixels are, in one frame and
//! fused over frames; a user's mask from the command line moves a site off it; mask files that
//! are not masks are refused.

use safeuav::landing::{Camera, Lander, LandingParams, LandingTracker, Maps, Motion, Reason, TrackerParams};
use std::path::{Path, PathBuf};
use std::process::Command;

const H: usize = 96;
const W: usize = 128;

/// A lawn (every pixel H) with a pond: a disc of radius 20 px at (64, 48).
fn pond(x: usize, y: usize) -> bool {
    (x as f32 + 0.5 - 64.0).hypot(y as f32 + 0.5 - 48.0) < 20.0
}

fn lawn() -> Vec<f32> {
    (0..H * W).flat_map(|_| [0.92, 0.04, 0.04]).collect()
}

fn no_land(p_pond: f32) -> Vec<f32> {
    (0..H * W).map(|i| if pond(i % W, i / W) { p_pond } else { 0.05 }).collect()
}

#[test]
fn a_pond_in_a_lawn_holds_no_site() {
    let params = LandingParams { radius_px: 6.0, top: 8, ..Default::default() };
    let mut lander = Lander::new(H, W, params).unwrap();
    let probs = lawn();
    // Without the map, water is H: the best site sits on the pond (its centre is the most central).
    let plain = lander.extract(&probs, None, &Camera::default()).unwrap().clone();
    assert!(plain.sites.iter().any(|s| pond(s.x as usize, s.y as usize)), "{:?}", plain.sites);
    let map = no_land(0.9);
    let s = lander.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&map) }, &Camera::default()).unwrap().clone();
    assert!(!s.sites.is_empty());
    for site in &s.sites {
        // No pixel of the pond within the site's clearance.
        let nearest = (site.x - 64.0).hypot(site.y - 48.0) - 20.0;
        assert!(nearest >= site.radius_px - 0.5, "site {site:?} reaches the pond");
        assert!(site.dist_v_px <= nearest + 1.5, "the pond counts as an obstacle: {site:?}");
    }
    // All water: no site, and the reason says so.
    let all: Vec<f32> = vec![0.9; H * W];
    let s = lander.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&all) }, &Camera::default()).unwrap();
    assert_eq!(s.reason(), Some(Reason::NoLand), "{}", s.diagnosis.describe());
    // Not probabilities, or of another size: refused.
    for bad in [vec![1.5; H * W], vec![0.1; H * W - 1]] {
        assert!(lander.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&bad) }, &Camera::default()).is_err());
    }
    // Unknown (NaN) no-land is never safe.
    let unknown = vec![f32::NAN; H * W];
    let s = lander.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&unknown) }, &Camera::default()).unwrap();
    assert!(s.sites.is_empty());
}

/// A site's confidence is P(every pixel of its disc is H and landable): a no-land map under the
/// threshold everywhere (0.3: "maybe water") lowers it, one frame or fused, never raises it; a map
/// of 0 leaves it as without a map.
#[test]
fn doubt_about_no_land_lowers_a_sites_confidence() {
    // The confidence itself is measured here, so no floor: the default (0.1) is checked at the end.
    let params = LandingParams { radius_px: 6.0, top: 1, min_confidence: 0.0, ..Default::default() };
    let probs = lawn();
    let mut lander = Lander::new(H, W, params.clone()).unwrap();
    let first = |s: &safeuav::landing::Sites| s.sites.first().map(|s| (s.x, s.y, s.confidence)).unwrap();
    let plain = first(lander.extract(&probs, None, &Camera::default()).unwrap());
    let zero = vec![0.0; H * W];
    let none = first(lander.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&zero) }, &Camera::default()).unwrap());
    assert_eq!(plain, none);
    let doubt = vec![0.3; H * W];
    let low = first(lander.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&doubt) }, &Camera::default()).unwrap());
    assert!(low.2 < plain.2 * 0.7 + 1e-6, "confidence {} with P(no-land) 0.3 against {} without", low.2, plain.2);
    let mut t = LandingTracker::new(H, W, params, TrackerParams::default()).unwrap();
    let mut last = 1.0;
    for _ in 0..4 {
        let s =
            t.update_with(&Maps { probs: &probs, depth: None, no_land: Some(&doubt) }, &Camera::default(), Motion::Unknown, None).unwrap();
        last = s.sites[0].confidence;
    }
    assert!(last < plain.2 * 0.7 + 1e-6, "fused confidence {last} against {} without doubt", plain.2);
    // At the default floor a site that doubt lowers under it is not offered, and the reason says so.
    let mut floored = Lander::new(H, W, LandingParams { min_confidence: safeuav::landing::MIN_CONFIDENCE, ..params }).unwrap();
    let s = floored.extract_with(&Maps { probs: &probs, depth: None, no_land: Some(&doubt) }, &Camera::default()).unwrap();
    if low.2 < safeuav::landing::MIN_CONFIDENCE {
        assert_eq!(s.reason(), Some(Reason::LowConfidence), "{}", s.diagnosis.describe());
    } else {
        assert!(s.sites.iter().all(|x| x.confidence >= safeuav::landing::MIN_CONFIDENCE));
    }
}

#[test]
fn fused_no_land_holds_when_one_frame_misses_the_water() {
    let params = LandingParams { radius_px: 6.0, top: 8, ..Default::default() };
    let mut t = LandingTracker::new(H, W, params, TrackerParams::default()).unwrap();
    let probs = lawn();
    let water = no_land(0.9);
    for _ in 0..4 {
        t.update_with(&Maps { probs: &probs, depth: None, no_land: Some(&water) }, &Camera::default(), Motion::Unknown, None).unwrap();
    }
    // Sun glint: this frame's hazard net misses the pond (0.3); the fusion still rules it out.
    let glint = no_land(0.3);
    let s = t.update_with(&Maps { probs: &probs, depth: None, no_land: Some(&glint) }, &Camera::default(), Motion::Unknown, None).unwrap();
    for site in &s.sites {
        assert!((site.x - 64.0).hypot(site.y - 48.0) - 20.0 >= site.radius_px - 0.5, "site {site:?} on the pond after one missed frame");
    }
    // A frame that newly sees water rules it out at once.
    let mut t = LandingTracker::new(H, W, params, TrackerParams::default()).unwrap();
    let none = no_land(0.05);
    for _ in 0..5 {
        t.update_with(&Maps { probs: &probs, depth: None, no_land: Some(&none) }, &Camera::default(), Motion::Unknown, None).unwrap();
    }
    let s = t.update_with(&Maps { probs: &probs, depth: None, no_land: Some(&water) }, &Camera::default(), Motion::Unknown, None).unwrap();
    for site in &s.sites {
        assert!((site.x - 64.0).hypot(site.y - 48.0) - 20.0 >= site.radius_px - 0.5, "site {site:?} kept on new water");
    }
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_safeuav")).args(args).output().expect("run safeuav")
}

fn scratch(name: &str) -> PathBuf {
    crate::common::scratch("noland", name)
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The first site of `land --json`'s first line.
fn first_site(json: &Path) -> Option<(f64, f64, f64)> {
    let text = std::fs::read_to_string(json).unwrap();
    let v: serde_json::Value = serde_json::from_str(text.lines().next()?).unwrap();
    let s = v["sites"].get(0)?;
    Some((s["x"].as_f64()?, s["y"].as_f64()?, s["radius_px"].as_f64()?))
}

#[test]
fn a_user_mask_over_the_best_site_moves_it_off() {
    let d = scratch("mask");
    let model = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("weights/small-hvo.safetensors");
    let frame = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/frames/aerial_0.png");
    let json = d.join("a.jsonl");
    let o = run(&["land", "--model", s(&model), "--backend", "cpu", "--json", s(&json), s(&frame)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (x, y, r) = first_site(&json).expect("a site on the example frame");
    // Forbid a disc of the site's clearance around it, in the frame's pixels (the frame is 240x320).
    let mask = image::GrayImage::from_fn(320, 240, |px, py| {
        image::Luma([u8::from((px as f64 + 0.5 - x).hypot(py as f64 + 0.5 - y) <= r + 1.0) * 255])
    });
    let mask_path = d.join("mask.png");
    mask.save(&mask_path).unwrap();
    let o = run(&["land", "--model", s(&model), "--backend", "cpu", "--no-land-mask", s(&mask_path), "--json", s(&json), s(&frame)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    if let Some((x2, y2, r2)) = first_site(&json) {
        let gap = (x2 - x).hypot(y2 - y);
        assert!(gap >= r + 1.0 + r2 - 1.0, "the site stayed in the forbidden area: ({x2}, {y2}) r {r2}, forbidden ({x}, {y}) r {r}");
    }
    // Masks that are not masks.
    let rgb = d.join("rgb.png");
    image::RgbImage::new(320, 240).save(&rgb).unwrap();
    let small = d.join("small.png");
    image::GrayImage::new(100, 50).save(&small).unwrap();
    let junk = d.join("junk.png");
    std::fs::write(&junk, b"not a png at all").unwrap();
    for (mask, want) in
        [(&rgb, "8-bit single-channel"), (&small, "50x100"), (&junk, "another format"), (&d.join("missing.png"), "No such file")]
    {
        let o = run(&["land", "--model", s(&model), "--backend", "cpu", "--no-land-mask", s(mask), s(&frame)]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(want) && !err.contains("panicked"), "{}: {err}", mask.display());
    }
    let _ = std::fs::remove_dir_all(&d);
}
