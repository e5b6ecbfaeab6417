//! Landing sites against ground truth: painted discs on flat ground seen by a tilted camera (their
//! radius in metres is known exactly), synth frames with their true classes and depth, the tracker's
//! confirmation, dropping and ego-motion, and random maps.

use safeuav::landing::geometry::{dot, norm, plane_depth, sub};
use safeuav::landing::{Camera, FrameStatus, Intrinsics, Lander, LandingParams, LandingTracker, Motion, Pose, TrackerParams};

const H: usize = 240;
const W: usize = 320;
const K: Intrinsics = Intrinsics { fx: 300.0, fy: 300.0, cx: 160.0, cy: 120.0 };

fn pose(east: f32, tilt: f32) -> Pose {
    Pose { altitude_m: 50.0, tilt_deg: tilt, heading_deg: 90.0, roll_deg: 0.0, position_m: Some([east, 0.0, 50.0]) }
}

/// Where pixel (x, y)'s ray meets the ground z = 0, in world metres.
fn ground(p: &Pose, x: usize, y: usize) -> Option<[f64; 3]> {
    let z = plane_depth(&K, p.up(), p.altitude_m as f64, x as f64, y as f64)?;
    let r = p.rotation();
    let ray = K.ray(x as f64, y as f64);
    let cam = [ray[0] * z, ray[1] * z, z];
    let c = p.position_m.unwrap();
    Some([0, 1, 2].map(|k| c[k] as f64 + r[0][k] * cam[0] + r[1][k] * cam[1] + r[2][k] * cam[2]))
}

/// Probabilities of a scene whose only H area is the ground discs (centre, radius in metres).
fn painted(p: &Pose, discs: &[([f64; 2], f64)]) -> (Vec<f32>, Vec<f32>) {
    let mut probs = vec![0.0; H * W * 3];
    let mut depth = vec![f32::NAN; H * W];
    for y in 0..H {
        for x in 0..W {
            let i = y * W + x;
            let g = ground(p, x, y);
            let inside = g.is_some_and(|g| discs.iter().any(|(c, r)| (g[0] - c[0]).hypot(g[1] - c[1]) <= *r));
            probs[i * 3..i * 3 + 3].copy_from_slice(if inside { &[0.999, 0.0005, 0.0005] } else { &[0.1, 0.1, 0.8] });
            depth[i] = plane_depth(&K, p.up(), p.altitude_m as f64, x as f64, y as f64).map_or(f32::NAN, |z| z as f32);
        }
    }
    (probs, depth)
}

fn site_ground(p: &Pose, s: &safeuav::landing::Site) -> [f64; 3] {
    ground(p, s.x as usize, s.y as usize).unwrap()
}

#[test]
fn a_painted_disc_is_found_with_its_radius_in_metres() {
    for (tilt, radius) in [(40.0, 5.0), (0.0, 4.0), (55.0, 6.0), (30.0, 2.5)] {
        let p = pose(0.0, tilt);
        let centre = ground(&p, 170, 130).unwrap();
        let (probs, depth) = painted(&p, &[([centre[0], centre[1]], radius)]);
        let with_pose = Camera { intrinsics: Some(K), pose: Some(p) };
        let with_depth = Camera { intrinsics: Some(K), pose: None };
        let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
        for (what, camera, d) in [("pose", with_pose, None), ("depth", with_depth, Some(&depth[..]))] {
            let sites = lander.extract(&probs, d, &camera).unwrap().clone();
            assert_eq!(sites.status, FrameStatus::Candidate, "tilt {tilt} {what}");
            let s = sites.sites[0];
            let g = site_ground(&p, &s);
            let off = (g[0] - centre[0]).hypot(g[1] - centre[1]);
            let r = s.radius_m.unwrap() as f64;
            assert!(off < 0.15 * radius, "tilt {tilt} {what}: site {off:.2} m from the disc's centre");
            // The clearance of the site's own point is radius - offset: within 10 % of it.
            assert!((r - (radius - off)).abs() <= 0.1 * radius, "tilt {tilt} {what}: radius {r:.2} m, true {:.2} m", radius - off);
            assert!(s.confidence > 0.5 && s.confidence <= 1.0 && s.mean_p_h > 0.9);
            if what == "depth" {
                assert!(s.slope_deg.unwrap() < 1.0 && s.roughness_m.unwrap() < 0.05, "{s:?}");
            }
            // Bearings and position agree with the pixel and the depth.
            let pos = s.position_m.unwrap();
            assert!((s.angle_x.unwrap() - (pos[0] / pos[2]).atan()).abs() < 1e-4);
            assert!((s.angle_y.unwrap() - (pos[1] / pos[2]).atan()).abs() < 1e-4);
            assert!((s.distance_m.unwrap() - (pos[0].powi(2) + pos[1].powi(2) + pos[2].powi(2)).sqrt()).abs() < 1e-2);
        }
    }
}

#[test]
fn every_site_is_truly_safe_and_too_small_areas_give_none() {
    let p = pose(0.0, 45.0);
    let c = |x, y| {
        let g = ground(&p, x, y).unwrap();
        [g[0], g[1]]
    };
    let discs = [(c(60, 150), 1.2), (c(200, 100), 3.0), (c(250, 200), 2.0), (c(120, 60), 1.45)];
    let (probs, _) = painted(&p, &discs);
    let camera = Camera { intrinsics: Some(K), pose: Some(p) };
    let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
    let sites = lander.extract(&probs, None, &camera).unwrap().clone();
    assert!(!sites.sites.is_empty());
    for s in &sites.sites {
        // Brute force: every pixel whose ground point is within 1.5 m of the site's is in a disc.
        let g = site_ground(&p, s);
        for y in 0..H {
            for x in 0..W {
                let q = ground(&p, x, y).unwrap();
                if (q[0] - g[0]).hypot(q[1] - g[1]) < 1.5 {
                    assert!(probs[(y * W + x) * 3] > 0.5, "site {s:?}: pixel ({x}, {y}) within 1.5 m is not H");
                }
            }
        }
        // Only the two discs wider than 1.5 m can hold a site.
        assert!(discs[1..3].iter().any(|(d, r)| (g[0] - d[0]).hypot(g[1] - d[1]) < r - 1.4), "{s:?} is in a small disc");
    }
    // Discs all narrower than the radius: no site.
    let (small, _) = painted(&p, &[(c(60, 150), 1.2), (c(120, 60), 1.4)]);
    let none = lander.extract(&small, None, &camera).unwrap();
    assert_eq!(none.status, FrameStatus::NoSite);
    assert!(none.sites.is_empty());
    // Nothing H, or a poisoned map: no site.
    for v in [[0.0, 0.0, 1.0], [f32::NAN; 3]] {
        let probs: Vec<f32> = (0..H * W).flat_map(|_| v).collect();
        assert_eq!(lander.extract(&probs, None, &camera).unwrap().status, FrameStatus::NoSite);
    }
    // All zero is not a probability map at all: refused.
    assert!(lander.extract(&vec![0.0; H * W * 3], None, &camera).is_err());
    // NaN in the middle of the large disc: its clearance is cut at the NaN pixel.
    let mut holed = probs.clone();
    let i = 100 * W + 200;
    holed[i * 3] = f32::NAN;
    for s in &lander.extract(&holed, None, &camera).unwrap().sites {
        assert!((s.x - 200.5).hypot(s.y - 100.5) >= s.radius_px - 0.01, "{s:?} covers the NaN pixel");
    }
}

#[test]
fn pixel_mode_without_a_camera() {
    // A 30 px square of H in O: the site is at its centre with radius 15 - 0.5 px.
    let mut probs = vec![0.0; H * W * 3];
    for y in 0..H {
        for x in 0..W {
            let inside = (100..131).contains(&x) && (50..81).contains(&y);
            probs[(y * W + x) * 3..(y * W + x) * 3 + 3].copy_from_slice(if inside { &[0.9, 0.05, 0.05] } else { &[0.05, 0.9, 0.05] });
        }
    }
    let mut lander = Lander::new(H, W, LandingParams::default()).unwrap();
    let sites = lander.extract(&probs, None, &Camera::default()).unwrap();
    let s = sites.sites[0];
    assert_eq!((s.x, s.y), (115.5, 65.5));
    assert!((s.radius_px - 15.5).abs() < 1e-4, "{s:?}");
    assert!(s.radius_m.is_none() && s.angle_x.is_none() && s.position_m.is_none());
    assert!((s.dist_v_px - 16.0).abs() < 1e-4);
}

#[test]
fn synth_frames_top_site_is_in_true_h_with_true_clearance() {
    let mut checked = 0;
    for seed in 0..6u64 {
        let f = safeuav::synth::render(seed * 7919 + 11, 96, 128);
        let k = Intrinsics { fx: f.camera.fx as f32, fy: f.camera.fy as f32, cx: f.camera.cx as f32, cy: f.camera.cy as f32 };
        let camera = Camera {
            intrinsics: Some(k),
            pose: Some(Pose {
                altitude_m: f.camera.altitude as f32,
                tilt_deg: f.camera.tilt_deg as f32,
                heading_deg: 0.0,
                roll_deg: 0.0,
                position_m: None,
            }),
        };
        let probs: Vec<f32> = f.hvo.iter().flat_map(|&c| [0, 1, 2].map(|k| if k == c { 0.9 } else { 0.05 })).collect();
        let mut lander = Lander::new(96, 128, LandingParams::default()).unwrap();
        for (what, depth) in [("pose", None), ("depth", Some(&f.depth[..]))] {
            let sites = lander.extract(&probs, depth, &camera).unwrap();
            let Some(s) = sites.sites.first() else { continue };
            let (x, y) = (s.x as usize, s.y as usize);
            assert_eq!(f.hvo[y * 128 + x], 0, "seed {seed} {what}: top site {s:?} not in H");
            // True clearance: every pixel whose 3-D point (true depth) is within 1.5 m is H.
            let point = |x: usize, y: usize| {
                let z = f.depth[y * 128 + x] as f64;
                let r = k.ray(x as f64, y as f64);
                [r[0] * z, r[1] * z, z]
            };
            let c = point(x, y);
            for yy in 0..96 {
                for xx in 0..128 {
                    let d = f.depth[yy * 128 + xx];
                    if d.is_finite() && norm(sub(point(xx, yy), c)) < 1.5 {
                        assert_eq!(f.hvo[yy * 128 + xx], 0, "seed {seed} {what}: ({xx}, {yy}) within 1.5 m of {s:?}");
                    }
                }
            }
            checked += 1;
        }
    }
    assert!(checked >= 8, "only {checked} frames had a site");
}

#[test]
fn tracker_confirms_after_n_frames_and_drops_an_area_that_turns_unsafe() {
    let p = pose(0.0, 40.0);
    let centre = ground(&p, 160, 120).unwrap();
    let (probs, _) = painted(&p, &[([centre[0], centre[1]], 5.0)]);
    let camera = Camera { intrinsics: Some(K), pose: Some(p) };
    let mut t = LandingTracker::new(H, W, LandingParams::default(), TrackerParams::default()).unwrap();
    let mut ids = vec![];
    for frame in 0..5 {
        let s = t.update(&probs, None, &camera, Motion::Unknown, None).unwrap();
        let want = if frame < 2 { FrameStatus::Candidate } else { FrameStatus::Confirmed };
        assert_eq!(s.status, want, "frame {frame}");
        assert_eq!(s.sites[0].frames, frame + 1);
        ids.push(s.sites[0].track.unwrap());
    }
    assert!(ids.iter().all(|&i| i == ids[0]));
    // The disc turns to O; the rest of the view is unchanged (no reset): the site is gone within a frame or two.
    let (gone, _) = painted(&p, &[]);
    let mut statuses = vec![];
    for _ in 0..3 {
        statuses.push(t.update(&gone, None, &camera, Motion::Unknown, None).unwrap().status);
    }
    assert_eq!(t.counts().1, 1, "the change of a small area must not read as a new view");
    assert_eq!(statuses[1..], [FrameStatus::NoSite, FrameStatus::NoSite], "{statuses:?}");
    // A flickering frame (one bad map) does not break a confirmed site for more than the frame's
    // own evidence: a site seen again needs N consecutive frames to confirm again.
    let mut again = vec![];
    for _ in 0..4 {
        again.push(t.update(&probs, None, &camera, Motion::Unknown, None).unwrap().status);
    }
    assert_eq!(again.last(), Some(&FrameStatus::Confirmed));
    assert_ne!(again[0], FrameStatus::Confirmed);
}

#[test]
fn ego_motion_keeps_a_site_fixed_on_the_ground() {
    let centre = ground(&pose(0.0, 40.0), 160, 40).unwrap();
    let disc = [([centre[0], centre[1]], 5.0)];
    for (motion, confirms) in [(Motion::Poses, true), (Motion::Unknown, false)] {
        let mut t = LandingTracker::new(H, W, LandingParams::default(), TrackerParams::default()).unwrap();
        let mut last = None;
        for frame in 0..5 {
            // 8 m further along the heading (+y) each frame: the disc moves ~30 px down the image,
            // beyond the association gate unless the tracker warps by the motion.
            let p = Pose { position_m: Some([0.0, frame as f32 * 8.0, 50.0]), ..pose(0.0, 40.0) };
            let (probs, _) = painted(&p, &disc);
            let camera = Camera { intrinsics: Some(K), pose: Some(p) };
            let s = t.update(&probs, None, &camera, motion, None).unwrap();
            let g = site_ground(&p, &s.sites[0]);
            assert!((g[0] - centre[0]).hypot(g[1] - centre[1]) < 1.0, "frame {frame}: site left the disc");
            last = Some(s.status);
        }
        assert_eq!(last == Some(FrameStatus::Confirmed), confirms, "{motion:?}");
    }
    // A homography that cannot be inverted resets instead of warping.
    let mut t = LandingTracker::new(H, W, LandingParams::default(), TrackerParams::default()).unwrap();
    let (probs, _) = painted(&pose(0.0, 40.0), &disc);
    let camera = Camera { intrinsics: Some(K), pose: Some(pose(0.0, 40.0)) };
    t.update(&probs, None, &camera, Motion::Unknown, None).unwrap();
    t.update(&probs, None, &camera, Motion::Homography([[0.0; 3]; 3]), None).unwrap();
    assert_eq!(t.counts(), (2, 2));
}

#[test]
fn random_maps_never_panic_and_stay_bounded() {
    let mut state = 99u64;
    let mut rnd = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    for case in 0..40 {
        let (h, w) = (1 + (rnd() * 70.0) as usize, 1 + (rnd() * 90.0) as usize);
        let params = LandingParams {
            top: 1 + (rnd() * 8.0) as usize,
            radius_m: 0.2 + rnd() * 3.0,
            radius_px: 1.0 + rnd() * 10.0,
            ..Default::default()
        };
        let mut lander = Lander::new(h, w, params).unwrap();
        let mut tracker = LandingTracker::new(h, w, params, TrackerParams::default()).unwrap();
        for _ in 0..3 {
            let blob = rnd();
            // Random probabilities (each pixel's three normalised), with unknown pixels.
            let probs: Vec<f32> = (0..h * w)
                .flat_map(|_| match rnd() {
                    v if v < 0.01 => [f32::NAN; 3],
                    v if v < 0.02 => [f32::INFINITY, 0.0, 0.0],
                    _ => {
                        let p = [rnd() * blob + 1e-3, rnd() + 1e-3, rnd() + 1e-3];
                        let sum = p[0] + p[1] + p[2];
                        p.map(|v| v / sum)
                    }
                })
                .collect();
            let depth: Vec<f32> = (0..h * w).map(|_| if rnd() < 0.05 { f32::NAN } else { 10.0 + rnd() * 3.0 }).collect();
            let camera = match case % 3 {
                0 => Camera::default(),
                1 => Camera { intrinsics: Some(Intrinsics { fx: 50.0, fy: 50.0, cx: w as f32 / 2.0, cy: h as f32 / 2.0 }), pose: None },
                _ => Camera {
                    intrinsics: Some(Intrinsics { fx: 50.0, fy: 60.0, cx: 3.0, cy: 4.0 }),
                    pose: Some(Pose {
                        altitude_m: 5.0 + rnd() * 50.0,
                        tilt_deg: rnd() * 89.0,
                        heading_deg: 0.0,
                        roll_deg: 0.0,
                        position_m: None,
                    }),
                },
            };
            let depth = (case % 3 != 0 && case % 2 == 0).then_some(&depth[..]);
            for sites in [
                lander.extract(&probs, depth, &camera).unwrap().clone(),
                tracker.update(&probs, depth, &camera, Motion::Unknown, None).unwrap().clone(),
            ] {
                assert!(sites.sites.len() <= params.top);
                for s in &sites.sites {
                    assert!(s.x >= 0.0 && s.y >= 0.0 && s.x <= w as f32 && s.y <= h as f32, "{s:?}");
                    assert!((0.0..=1.0).contains(&s.confidence) && s.score.is_finite() && s.radius_px.is_finite(), "{s:?}");
                    assert!(s.radius_m.is_none_or(|r| r.is_finite() && r >= params.radius_m));
                }
            }
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let mut lander = Lander::new(4, 5, LandingParams::default()).unwrap();
    let probs: Vec<f32> = (0..20).flat_map(|_| [0.5, 0.25, 0.25]).collect();
    assert!(lander.extract(&probs, None, &Camera::default()).is_ok());
    assert!(lander.extract(&probs[1..], None, &Camera::default()).is_err());
    assert!(lander.extract(&probs, Some(&[1.0; 20]), &Camera::default()).is_err(), "depth without intrinsics");
    assert!(lander.extract(&probs, Some(&[1.0; 19]), &Camera { intrinsics: Some(K), pose: None }).is_err());
    let bad = Camera { intrinsics: Some(Intrinsics { fx: -1.0, ..K }), pose: None };
    assert!(lander.extract(&probs, None, &bad).is_err());
    // Positive and finite but absurd: rays and metres would overflow into an 'infinitely large'
    // site (what the landing fuzz target found).
    for k in [Intrinsics { fx: 1e-30, ..K }, Intrinsics { fy: 1e30, ..K }, Intrinsics { cx: 1e20, ..K }] {
        let e = lander.extract(&probs, None, &Camera { intrinsics: Some(k), pose: None }).unwrap_err().to_string();
        assert!(e.contains("expected fx, fy in"), "{e}");
    }
    let high = Camera {
        intrinsics: Some(K),
        pose: Some(Pose { altitude_m: 1e30, tilt_deg: 10.0, heading_deg: 0.0, roll_deg: 0.0, position_m: None }),
    };
    assert!(lander.extract(&probs, None, &high).unwrap_err().to_string().contains("altitude in"));
    // Depths near f32::MAX: whatever is found, no metre is infinite.
    let huge = vec![3e38f32; 20];
    let safe_probs: Vec<f32> = (0..20).flat_map(|_| [0.98, 0.01, 0.01]).collect();
    let sites = lander.extract(&safe_probs, Some(&huge), &Camera { intrinsics: Some(K), pose: None }).unwrap();
    assert!(sites.sites.iter().all(|s| s.radius_m.is_none_or(f32::is_finite) && s.distance_m.is_none_or(f32::is_finite)), "{sites:?}");
    assert!(Lander::new(0, 5, LandingParams::default()).is_err());
    assert!(Lander::new(4, 5, LandingParams { top: 0, ..Default::default() }).is_err());
    assert!(Lander::new(4, 5, LandingParams { radius_m: f32::NAN, ..Default::default() }).is_err());
    assert!(Camera::from_json("{\"fx\": 1}").is_err());
    assert!(Camera::from_json("{\"fx\": 300, \"fy\": 300, \"cx\": 1, \"cy\": 2, \"altitude\": -3, \"tilt_deg\": 10}").is_err());
    let c =
        Camera::from_json("{\"fx\": 300, \"fy\": 301, \"cx\": 1, \"cy\": 2, \"altitude\": 30, \"tilt_deg\": 10, \"position\": [1, 2, 3]}")
            .unwrap();
    assert_eq!(c.pose.unwrap().position_m, Some([1.0, 2.0, 3.0]));
    let _ = dot([0.0; 3], [0.0; 3]);
}

#[test]
fn the_sites_do_not_depend_on_the_thread_count() {
    // Rows are shared out dynamically, so a race or a row computed twice would show as a
    // difference between runs on 1, 2 and 3 threads (with and without depth, odd sizes too).
    for (seed, (h, w)) in [(5u64, (240, 320)), (6, (121, 157)), (7, (96, 128))] {
        let f = safeuav::synth::render(seed, h, w);
        let probs: Vec<f32> = f
            .hvo
            .iter()
            .enumerate()
            .flat_map(|(i, &k)| {
                let soft = 0.6 + 0.3 * ((i * 7919 % 101) as f32 / 100.0);
                [0, 1, 2].map(|j| if j == k { soft } else { (1.0 - soft) / 2.0 })
            })
            .collect();
        let k = Intrinsics { fx: f.camera.fx as f32, fy: f.camera.fy as f32, cx: f.camera.cx as f32, cy: f.camera.cy as f32 };
        let pose = Pose {
            altitude_m: f.camera.altitude as f32,
            tilt_deg: f.camera.tilt_deg as f32,
            heading_deg: 0.0,
            roll_deg: 0.0,
            position_m: None,
        };
        for (camera, depth) in [
            (Camera { intrinsics: Some(k), pose: Some(pose) }, None),
            (Camera { intrinsics: Some(k), pose: None }, Some(&f.depth[..])),
            (Camera::default(), None),
        ] {
            let runs: Vec<_> = [1, 2, 3]
                .map(|t| {
                    let mut lander = Lander::with_threads(h, w, LandingParams::default(), t).unwrap();
                    assert_eq!(lander.threads(), t);
                    let first = lander.extract(&probs, depth, &camera).unwrap().clone();
                    let again = lander.extract(&probs, depth, &camera).unwrap().clone();
                    assert_eq!(first.sites, again.sites, "seed {seed}, {t} threads: a second run differs");
                    first
                })
                .into();
            assert!(!runs[0].sites.is_empty() || camera.intrinsics.is_none(), "seed {seed}: expected sites");
            for r in &runs[1..] {
                assert_eq!(r.status, runs[0].status);
                assert_eq!(r.sites, runs[0].sites, "seed {seed} {h}x{w}: sites differ between thread counts");
            }
        }
    }
    assert!(Lander::with_threads(10, 10, LandingParams::default(), 0).is_err());
}

#[test]
fn the_flat_ground_margin_applies_without_depth_only() {
    // A 4 m disc: enough for 3.5 m over trusted flat ground or with depth, not for 3.5 m x 1.5.
    let p = pose(0.0, 40.0);
    let centre = ground(&p, 160, 130).unwrap();
    let (probs, depth) = painted(&p, &[([centre[0], centre[1]], 4.0)]);
    let with_pose = Camera { intrinsics: Some(K), pose: Some(p) };
    let with_depth = Camera { intrinsics: Some(K), pose: None };
    let count = |margin: f32, d: Option<&[f32]>, camera: &Camera| {
        let params = LandingParams { radius_m: 3.5, flat_ground_margin: margin, ..Default::default() };
        Lander::new(H, W, params).unwrap().extract(&probs, d, camera).unwrap().sites.len()
    };
    assert!(count(0.0, None, &with_pose) > 0, "trusted flat ground: the disc is a site");
    assert_eq!(count(0.5, None, &with_pose), 0, "a 4 m disc cannot clear 3.5 m x 1.5");
    assert!(count(0.5, Some(&depth), &with_depth) > 0, "with depth the margin does not apply");
    assert!(Lander::new(H, W, LandingParams { flat_ground_margin: -0.1, ..Default::default() }).is_err());
    assert!(Lander::new(H, W, LandingParams { flat_ground_margin: f32::NAN, ..Default::default() }).is_err());
}

#[test]
fn a_disc_of_a_few_pixels_is_no_site_however_many_metres() {
    // Far down the view a 0.7 m disc is about two pixels across its radius: enough metres for a
    // 0.4 m clearance, too few pixels for the HVO map to be evidence of it.
    let p = pose(0.0, 40.0);
    let centre = ground(&p, 160, 130).unwrap();
    let (probs, depth) = painted(&p, &[([centre[0], centre[1]], 0.7)]);
    let with_pose = Camera { intrinsics: Some(K), pose: Some(p) };
    let with_depth = Camera { intrinsics: Some(K), pose: None };
    for (what, camera, d) in [("pose", with_pose, None), ("depth", with_depth, Some(&depth[..]))] {
        let sites = |min_radius_px: f32| {
            // min_disc_px off: this case is the clearance's pixels alone (the 0.4 m vehicle's own
            // disc is about one pixel here, which min_disc_px refuses too).
            let params = LandingParams { radius_m: 0.4, flat_ground_margin: 0.0, min_radius_px, min_disc_px: 0.0, ..Default::default() };
            Lander::new(H, W, params).unwrap().extract(&probs, d, &camera).unwrap().sites.clone()
        };
        let trusting = sites(0.0);
        assert!(!trusting.is_empty(), "{what}: metres alone make it a site");
        assert!(trusting.iter().all(|s| s.radius_px < 3.0 && s.radius_m.unwrap() >= 0.4), "{what}: {trusting:?}");
        assert!(sites(LandingParams::default().min_radius_px).is_empty(), "{what}: a disc under 3 pixels is a site");
    }
    // The same metres over more pixels (a 2 m disc) are a site with the default min_radius_px
    // (min_disc_px off as above: a 0.4 m vehicle's disc is about one pixel on this ground).
    let (probs, _) = painted(&p, &[([centre[0], centre[1]], 2.0)]);
    let params = LandingParams { radius_m: 0.4, flat_ground_margin: 0.0, min_disc_px: 0.0, ..Default::default() };
    assert!(!Lander::new(H, W, params).unwrap().extract(&probs, None, &with_pose).unwrap().sites.is_empty());
    assert!(Lander::new(H, W, LandingParams { min_radius_px: -1.0, ..Default::default() }).is_err());
    assert!(Lander::new(H, W, LandingParams { min_radius_px: f32::NAN, ..Default::default() }).is_err());
}

#[test]
fn with_a_pose_depth_is_brought_down_to_flat_ground_never_up() {
    // A depth model that reads the ground twice as far overstates every clearance twice over; the
    // pose's flat ground brings it back. One that reads it half as far is left as it is (short
    // metres are the safe error). A 10 m disc holds enough candidate pixels to judge on; a 4 m one
    // is judged on every pixel with a depth.
    let p = pose(0.0, 40.0);
    let centre = ground(&p, 160, 130).unwrap();
    for radius in [10.0, 4.0] {
        let (probs, depth) = painted(&p, &[([centre[0], centre[1]], radius)]);
        let scaled = |f: f32| depth.iter().map(|d| d * f).collect::<Vec<f32>>();
        let run = |d: &[f32], pose: Option<Pose>| {
            let camera = Camera { intrinsics: Some(K), pose };
            let sites = Lander::new(H, W, LandingParams::default()).unwrap().extract(&probs, Some(d), &camera).unwrap().clone();
            (sites.sites[0].radius_m.unwrap(), sites.diagnosis.depth_scale)
        };
        let (truth, s) = run(&depth, Some(p));
        assert!(s.is_some_and(|s| (s - 1.0).abs() < 1e-3), "{radius} m, true depth: factor {s:?}");
        let (long, unanchored) = run(&scaled(2.0), None);
        assert!(unanchored.is_none() && (long / truth - 2.0).abs() < 0.05, "{radius} m: without a pose {long} m against {truth} m");
        let (anchored, s) = run(&scaled(2.0), Some(p));
        assert!(s.is_some_and(|s| (s - 0.5).abs() < 1e-3), "{radius} m, depth x 2: factor {s:?}");
        assert!((anchored / truth - 1.0).abs() < 0.02, "{radius} m, depth x 2 with a pose: {anchored} m against {truth} m");
        let (short, s) = run(&scaled(0.5), Some(p));
        assert_eq!(s, Some(1.0), "{radius} m: depth x 0.5 is never scaled up");
        // Half the metres per pixel (the best site moves a little, so not exactly half): not
        // brought up to the truth.
        assert!(short < 0.75 * truth, "{radius} m, depth x 0.5: {short} m against {truth} m");
    }
}
