//! The landing layer's fail-safe rules, each a case that gave a wrong "safe" before: a site is held
//! by the current frame's own evidence (not only by the fusion), a pixel the net does not call H is
//! never safe, what is not a probability map is refused, "no site" says why, and camera files say
//! what they mean. A property test runs random maps and sequences through both the lander and the
//! tracker and checks every site against the frame it was reported on.

use safeuav::landing::{Camera, FrameStatus, Intrinsics, Lander, LandingParams, LandingTracker, Motion, Pose, Reason, Site, TrackerParams};

const H: usize = 96;
const W: usize = 128;

/// Probabilities of every pixel `(H, V, O)`, with `f(x, y)` choosing them.
fn map(f: impl Fn(usize, usize) -> [f32; 3]) -> Vec<f32> {
    (0..H * W).flat_map(|i| f(i % W, i / W)).collect()
}

const CLEAR: [f32; 3] = [0.9, 0.05, 0.05];
/// A pixel the net is sure is H: a wide disc of it stays over the confidence floor.
const SURE: [f32; 3] = [0.98, 0.01, 0.01];
/// A 100-pixel focal length centred on the map.
const K: Intrinsics = Intrinsics { fx: 100.0, fy: 100.0, cx: W as f32 / 2.0, cy: H as f32 / 2.0 };
const OBSTACLE: [f32; 3] = [0.10, 0.85, 0.05];

/// Every pixel whose centre lies within the site's clearance, checked against this frame's own
/// probabilities: argmax H and P(H) at least `min_p_h`.
fn assert_held_by(s: &Site, probs: &[f32], (h, w): (usize, usize), min_p_h: f32, what: &str) {
    let r = s.radius_px + 0.5 - 1e-3;
    for y in 0..h {
        for x in 0..w {
            if (x as f32 + 0.5 - s.x).hypot(y as f32 + 0.5 - s.y) < r {
                let p = &probs[(y * w + x) * 3..][..3];
                assert!(
                    p[0] >= min_p_h && p[0] > p[1] && p[0] > p[2],
                    "{what}: site at ({}, {}) r {} px holds pixel ({x}, {y}) = {p:?} of the frame it was reported on",
                    s.x,
                    s.y,
                    s.radius_px
                );
            }
        }
    }
}

#[test]
fn an_obstacle_appearing_in_a_confirmed_site_rules_it_out_at_once() {
    let mut t = LandingTracker::new(H, W, LandingParams::default(), TrackerParams::default()).unwrap();
    let clear = map(|_, _| CLEAR);
    let mut first = None;
    for frame in 0..6 {
        let s = t.update(&clear, None, &Camera::default(), Motion::Unknown, None).unwrap();
        if frame >= 2 {
            assert_eq!(s.status, FrameStatus::Confirmed, "frame {frame}");
        }
        first = Some(s.sites[0]);
    }
    let site = first.unwrap();
    let (cx, cy) = (site.x as usize, site.y as usize);
    // A 6x6 obstacle at the confirmed site's centre: six frames of H fused before it.
    let blocked = map(|x, y| if x.abs_diff(cx) < 3 && y.abs_diff(cy) < 3 { OBSTACLE } else { CLEAR });
    let s = t.update(&blocked, None, &Camera::default(), Motion::Unknown, None).unwrap().clone();
    for site in &s.sites {
        assert_held_by(site, &blocked, (H, W), 0.5, "tracker");
        assert!(site.dist_v_px >= site.radius_px, "{site:?}");
    }
    // Whatever is first now is not the old site (its disc holds the obstacle).
    if let Some(f) = s.sites.first() {
        assert!((f.x - site.x).hypot(f.y - site.y) > 3.0, "the old site survived: {f:?}");
    }
}

/// A confirmed site whose frame stops vouching for it enough (P(H) 0.6 everywhere: wide and H,
/// but not likely enough to be safe) is dropped at once with the reason, not kept by its track;
/// and the track confirms again only from frames that are sure again.
#[test]
fn a_confirmed_site_is_dropped_when_its_frame_is_unsure() {
    let mut t = LandingTracker::new(H, W, LandingParams::default(), TrackerParams::default()).unwrap();
    let sure = map(|_, _| SURE);
    let unsure = map(|_, _| [0.6, 0.2, 0.2]);
    for frame in 0..4 {
        let s = t.update(&sure, None, &Camera::default(), Motion::Unknown, None).unwrap();
        assert_eq!(s.status, if frame >= 2 { FrameStatus::Confirmed } else { FrameStatus::Candidate }, "frame {frame}");
    }
    for frame in 0..3 {
        let s = t.update(&unsure, None, &Camera::default(), Motion::Unknown, None).unwrap();
        assert!(s.sites.is_empty(), "unsure frame {frame}: {:?}", s.sites);
        assert_eq!(s.reason(), Some(Reason::LowConfidence), "unsure frame {frame}: {}", s.diagnosis.describe());
    }
    let s = t.update(&sure, None, &Camera::default(), Motion::Unknown, None).unwrap();
    assert_eq!(s.status, FrameStatus::Candidate, "confirmed again without the frames to confirm it");
}

#[test]
fn a_pixel_not_called_h_is_never_safe_whatever_min_p_h() {
    // Every pixel V by argmax, with P(H) 0.45: above a lowered threshold, still never landable.
    let all_v = map(|_, _| [0.45, 0.55, 0.0]);
    for min_p_h in [0.0, 0.3, 0.45] {
        let params = LandingParams { min_p_h, ..Default::default() };
        let mut lander = Lander::new(H, W, params).unwrap();
        let s = lander.extract(&all_v, None, &Camera::default()).unwrap();
        assert!(s.sites.is_empty(), "min_p_h {min_p_h}: {:?}", s.sites);
        assert_eq!(s.reason(), Some(Reason::NotH), "{}", s.diagnosis.describe());
        let mut t = LandingTracker::new(H, W, params, TrackerParams::default()).unwrap();
        for _ in 0..4 {
            assert!(t.update(&all_v, None, &Camera::default(), Motion::Unknown, None).unwrap().sites.is_empty());
        }
    }
    // Ties are not H either.
    let tied = map(|_, _| [0.5, 0.5, 0.0]);
    let mut lander = Lander::new(H, W, LandingParams { min_p_h: 0.4, ..Default::default() }).unwrap();
    assert!(lander.extract(&tied, None, &Camera::default()).unwrap().sites.is_empty());
}

#[test]
fn what_is_not_a_probability_map_is_refused() {
    let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
    let mut t = LandingTracker::new(H, W, LandingParams::default(), TrackerParams::default()).unwrap();
    // Logits of an all-V frame, rows summing to 2, a negative value, one bad pixel among good ones.
    let logits = map(|_, _| [5.0, 9.0, 9.0]);
    let doubled = map(|_, _| [1.0, 0.5, 0.5]);
    let negative = map(|_, _| [1.1, -0.05, -0.05]);
    let one_bad = map(|x, y| if (x, y) == (7, 3) { [0.9, 0.9, 0.9] } else { CLEAR });
    for (what, probs) in [("logits", &logits), ("sum 2", &doubled), ("negative", &negative), ("one pixel", &one_bad)] {
        let e = lander.extract(probs, None, &Camera::default()).unwrap_err().to_string();
        assert!(e.contains("expected probabilities") && e.contains("softmax"), "{what}: {e}");
        assert!(t.update(probs, None, &Camera::default(), Motion::Unknown, None).is_err(), "{what}");
    }
    assert!(lander.extract(&one_bad, None, &Camera::default()).unwrap_err().to_string().contains("pixel (7, 3)"));
    // A refused frame changes nothing: the tracker's first accepted frame is still its first.
    assert_eq!(t.counts(), (0, 0));
    // Non-finite pixels are unknown, not an error: a poisoned engine output gives no site.
    let poisoned = map(|_, _| [f32::NAN; 3]);
    let s = lander.extract(&poisoned, None, &Camera::default()).unwrap();
    assert!(s.sites.is_empty());
    assert_eq!(s.reason(), Some(Reason::Unknown));
    // Rounding within the documented tolerance is a probability map.
    let rounded = map(|_, _| [0.9, 0.05, 0.054]);
    assert!(!lander.extract(&rounded, None, &Camera::default()).unwrap().sites.is_empty());
}

#[test]
fn no_site_says_why() {
    let pose = Pose { altitude_m: 40.0, tilt_deg: 30.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None };
    let metric = Camera { intrinsics: Some(K), pose: Some(pose) };
    let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
    let all_o = map(|_, _| [0.1, 0.1, 0.8]);
    let s = lander.extract(&all_o, None, &metric).unwrap();
    assert_eq!(s.reason(), Some(Reason::LowPH));
    assert!(s.diagnosis.describe().contains("P(H) too low 100 %"), "{}", s.diagnosis.describe());
    // A clear patch of 5x5 pixels at 40 m: about 2 m wide, too small for 1.5 m of clearance.
    let patch = map(|x, y| if x.abs_diff(64) < 3 && y.abs_diff(48) < 3 { CLEAR } else { [0.1, 0.1, 0.8] });
    let s = lander.extract(&patch, None, &metric).unwrap();
    assert!(s.sites.is_empty());
    assert_eq!(s.reason(), Some(Reason::ClearanceMetres), "{}", s.diagnosis.describe());
    let d = s.diagnosis;
    assert!(d.safe == 25 && d.best_clearance_m.is_some_and(|m| m > 0.0 && m < 1.65), "{d:?}");
    assert!(s.diagnosis.describe().contains("no area clears 1.65 m"), "{}", s.diagnosis.describe());
    // In pixels without a camera.
    let s = lander.extract(&patch, None, &Camera::default()).unwrap();
    assert_eq!(s.reason(), Some(Reason::ClearancePixels));
    // Sites: no reason; the JSON line carries it.
    let s = lander.extract(&map(|_, _| CLEAR), None, &metric).unwrap();
    assert_eq!(s.reason(), None);
    assert!(s.to_json()["reason"].is_null());
    let s = lander.extract(&all_o, None, &metric).unwrap();
    assert_eq!(s.to_json()["reason"], "low-p-h");
    // Wide areas that pass every check, but whose P(H) is only 0.6: each disc's cells multiply to
    // far under the floor (about 20 cells of 0.6), so no site is offered, and that says why. At
    // a floor of 0 the same areas are sites, every one under 0.1.
    let weak = map(|_, _| [0.6, 0.2, 0.2]);
    let s = lander.extract(&weak, None, &Camera::default()).unwrap();
    assert!(s.sites.is_empty());
    assert_eq!(s.reason(), Some(Reason::LowConfidence), "{}", s.diagnosis.describe());
    let d = s.diagnosis;
    assert!(d.low_confidence > 0 && d.best_refused_confidence.is_some_and(|c| c > 0.0 && c < 0.1), "{d:?}");
    assert!(d.describe().contains("under min_confidence 0.10"), "{}", d.describe());
    assert_eq!(s.to_json()["reason"], "low-confidence");
    let mut open = Lander::new(H, W, LandingParams { min_confidence: 0.0, ..Default::default() }).unwrap();
    let s = open.extract(&weak, None, &Camera::default()).unwrap();
    assert!(!s.sites.is_empty() && s.sites.iter().all(|x| x.confidence < 0.1), "{:?}", s.sites);
    // The floor is a probability.
    for bad in [-0.1, 1.5, f32::NAN] {
        assert!(Lander::new(H, W, LandingParams { min_confidence: bad, ..Default::default() }).is_err(), "{bad}");
    }
}

/// Clear ground seen straight down from two heights through a 100-pixel focal length: at 50 m a
/// pixel spans 0.5 m, so the vehicle's 1.5 m disc spans 3 pixels and the ground gets sites; at
/// 400 m a pixel spans 4 m (more off the centre), the disc is under half a pixel, and however
/// clear and wide the maps say the ground is, it is too coarse to judge: no site, reason coarse.
/// Tilted, only the far part of the view is coarse: sites stay in the near part.
#[test]
fn ground_too_coarse_for_the_vehicles_disc_gets_no_site() {
    let from = |altitude_m: f32| Camera {
        intrinsics: Some(K),
        pose: Some(Pose { altitude_m, tilt_deg: 0.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None }),
    };
    let sure = map(|_, _| SURE);
    let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
    let s = lander.extract(&sure, None, &from(50.0)).unwrap();
    assert!(!s.sites.is_empty(), "{}", s.diagnosis.describe());
    let s = lander.extract(&sure, None, &from(400.0)).unwrap();
    assert!(s.sites.is_empty(), "{:?}", s.sites);
    assert_eq!(s.reason(), Some(Reason::Coarse), "{}", s.diagnosis.describe());
    let d = s.diagnosis;
    assert!(d.coarse > 0 && d.coarse == d.safe && d.measured == 0, "every safe pixel is too coarse: {d:?}");
    assert!(d.describe().contains("too coarse to judge") && d.describe().contains("min_disc_px 1.50"), "{}", d.describe());
    assert_eq!(s.to_json()["reason"], "coarse");
    // Stripes two pixels wide at 400 m: coarse too, but no wider than min_radius_px would take
    // anywhere, so the coarse rule is not what cost a site, and the reason says clearance.
    let stripes = map(|x, _| if x % 6 < 2 { [0.98, 0.01, 0.01] } else { [0.1, 0.1, 0.8] });
    let s = lander.extract(&stripes, None, &from(400.0)).unwrap();
    assert!(s.sites.is_empty() && s.diagnosis.coarse > 0 && s.diagnosis.coarse_candidates == 0, "{:?}", s.diagnosis);
    assert_eq!(s.reason(), Some(Reason::ClearanceMetres), "{}", s.diagnosis.describe());
    // Tilted 60° from 60 m: the top rows look 100 m and more away, and their pixels are coarse;
    // the sites are centred on the fine ground below.
    let tilted = Camera {
        intrinsics: Some(K),
        pose: Some(Pose { altitude_m: 60.0, tilt_deg: 60.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None }),
    };
    let s = lander.extract(&sure, None, &tilted).unwrap();
    let d = s.diagnosis;
    assert!(d.coarse > 0 && d.safe > 0 && !s.sites.is_empty(), "{d:?}");
    assert!(s.sites.iter().all(|x| x.distance_m.is_some_and(|m| m < 150.0)), "{:?}", s.sites);
    // The limit moves with the vehicle: a 10 m disc spans 2.5 pixels at 400 m.
    let mut wide = Lander::new(H, W, LandingParams { radius_m: 10.0, ..Default::default() }).unwrap();
    assert!(!wide.extract(&sure, None, &from(400.0)).unwrap().sites.is_empty());
    // 0 trusts any pixel.
    let mut open = Lander::new(H, W, LandingParams { min_disc_px: 0.0, ..Default::default() }).unwrap();
    assert!(!open.extract(&sure, None, &from(400.0)).unwrap().sites.is_empty());
    // Without metres there is nothing to measure a pixel in: pixel mode is unchanged.
    assert!(!lander.extract(&sure, None, &Camera::default()).unwrap().sites.is_empty());
    for bad in [-0.5, 16.5, f32::NAN] {
        assert!(Lander::new(H, W, LandingParams { min_disc_px: bad, ..Default::default() }).is_err(), "{bad}");
    }
}

/// A pixel without depth is unknown ground: never safe, however clear the maps and the depth
/// around it (its normal comes from neighbours two pixels away, which have depth), and no site
/// holds it.
#[test]
fn a_pixel_without_depth_is_never_safe() {
    let camera = Camera { intrinsics: Some(K), pose: None };
    let sure = map(|_, _| SURE);
    let (hx, hy) = (64usize, 48usize);
    let mut depth = vec![20.0f32; H * W];
    depth[hy * W + hx] = f32::NAN;
    let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
    let s = lander.extract(&sure, Some(&depth), &camera).unwrap();
    assert!(!s.sites.is_empty(), "{}", s.diagnosis.describe());
    // Ruled out by depth: the 2-pixel border (no central differences), the four pixels whose
    // normals reach the hole, and the hole itself.
    let border = H * W - (H - 4) * (W - 4);
    assert_eq!(s.diagnosis.steep as usize, border + 4 + 1, "{:?}", s.diagnosis);
    for site in &s.sites {
        let d = (hx as f32 + 0.5 - site.x).hypot(hy as f32 + 0.5 - site.y);
        assert!(
            site.radius_px <= d + 0.5,
            "site at ({}, {}) r {} px holds the pixel without depth {d} px away",
            site.x,
            site.y,
            site.radius_px
        );
    }
}

#[test]
fn camera_files_say_what_they_mean() {
    let ok = r#"{"fx": 300, "fy": 300, "cx": 160, "cy": 120, "altitude": 50, "tilt_deg": 40, "heading_deg": 10, "roll_deg": 4,
                 "hfov_deg": 60, "position": [1, 2, 3]}"#;
    let c = Camera::from_json(ok).unwrap();
    assert_eq!(c.pose.unwrap().roll_deg, 4.0);
    for (text, want) in [
        ("[1, 2, 3]", "found an array"),
        ("42", "found a number"),
        ("null", "found null"),
        ("{}", "found no fx, fy, cx, cy"),
        (r#"{"fx": 300, "fy": 300, "cx": 160, "cy": 120, "tilt": 40}"#, "unknown key 'tilt'"),
        (r#"{"FX": 300}"#, "unknown key 'FX'"),
        (r#"{"fx": 300, "fy": 300, "cx": 160}"#, "found no cy"),
        (r#"{"fx": 300, "fy": 300, "cx": 160, "cy": 120, "heading_deg": 3}"#, "without a pose"),
        (r#"{"fx": 300, "fy": 300, "cx": 160, "cy": 120, "altitude": 50, "tilt_deg": 40, "roll_deg": 190}"#, "|roll| <= 180"),
        (r#"{"fx": 300, "fy": 300, "cx": 160, "cy": 120, "altitude": 50, "tilt_deg": 40, "position": [1, 2, 1e39]}"#, "'position'"),
    ] {
        let e = Camera::from_json(text).unwrap_err().to_string();
        assert!(e.contains(want), "{text}: {e}");
    }
}

/// Random maps and sequences (blobs of H, V and O at random probabilities, unknown pixels, views
/// that change and views that stay), through the lander and the tracker at random thresholds:
/// every site of every frame is held by that frame's own map.
#[test]
fn every_site_is_held_by_its_own_frame() {
    let mut state = 0x5EED_u64;
    let mut rnd = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let (h, w) = (40, 56);
    let mut sites_checked = 0;
    for case in 0..30 {
        let params = LandingParams {
            min_p_h: [0.2, 0.5, 0.7][case % 3],
            radius_px: 2.0 + rnd() * 5.0,
            top: 1 + (rnd() * 6.0) as usize,
            min_confidence: [0.0, 0.1, 0.3][(case / 3) % 3],
            ..Default::default()
        };
        let mut lander = Lander::new(h, w, params).unwrap();
        let mut tracker = LandingTracker::new(h, w, params, TrackerParams { confirm_frames: 2, ..Default::default() }).unwrap();
        // A base scene of blobs, changed a little (or a lot) each frame.
        let mut blobs: Vec<(f32, f32, f32, usize, f32)> =
            (0..6).map(|_| (rnd() * w as f32, rnd() * h as f32, 2.0 + rnd() * 12.0, (rnd() * 3.0) as usize, 0.4 + rnd() * 0.6)).collect();
        for frame in 0..8 {
            if rnd() < 0.5 {
                let b = (rnd() * 6.0) as usize;
                blobs[b] = (rnd() * w as f32, rnd() * h as f32, 1.0 + rnd() * 6.0, (rnd() * 3.0) as usize, 0.4 + rnd() * 0.6);
            }
            let probs: Vec<f32> = (0..h * w)
                .flat_map(|i| {
                    let (x, y) = ((i % w) as f32, (i / w) as f32);
                    if rnd() < 0.003 {
                        return [f32::NAN; 3];
                    }
                    // The last blob covering the pixel decides; uncovered ground is H at 0.8.
                    let mut p = [0.8, 0.1, 0.1];
                    for &(bx, by, r, class, conf) in &blobs {
                        if (x - bx).hypot(y - by) < r {
                            let rest = (1.0 - conf) / 2.0;
                            p = [rest; 3];
                            p[class] = conf;
                        }
                    }
                    p
                })
                .collect();
            let a = lander.extract(&probs, None, &Camera::default()).unwrap().clone();
            let b = tracker.update(&probs, None, &Camera::default(), Motion::Unknown, None).unwrap().clone();
            for (what, sites) in [("lander", &a), ("tracker", &b)] {
                for s in &sites.sites {
                    assert_held_by(s, &probs, (h, w), params.min_p_h, &format!("case {case} frame {frame} {what}"));
                    assert!(
                        s.confidence >= params.min_confidence,
                        "case {case} frame {frame} {what}: confidence {} under the floor",
                        s.confidence
                    );
                    sites_checked += 1;
                }
                assert_eq!(sites.sites.is_empty(), sites.reason().is_some());
            }
        }
    }
    assert!(sites_checked > 100, "only {sites_checked} sites: the property was barely exercised");
}
