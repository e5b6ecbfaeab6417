//! The synthetic aerial world (`safeuav synth`): determinism, the camera and depth against plain
//! geometry, labels on real scenes, the dataset layout and the CLI's errors.

use safeuav::synth::{frame_seed, render, render_with, Camera, Split, World, H, O, V};
use std::process::Command;

#[test]
fn a_seed_makes_one_frame_and_seeds_differ() {
    let a = render(frame_seed(3, Split::Train, 5), 48, 64);
    let b = render(frame_seed(3, Split::Train, 5), 48, 64);
    assert!(a.rgb == b.rgb && a.hvo == b.hvo && a.depth.iter().zip(&b.depth).all(|(x, y)| x.to_bits() == y.to_bits()));
    let c = render(frame_seed(3, Split::Train, 6), 48, 64);
    assert!(a.rgb != c.rgb);
    // Splits never share a scene seed for the same index and dataset seed.
    let seeds: std::collections::HashSet<u64> =
        [Split::Train, Split::Val, Split::Test].iter().flat_map(|&s| (0..1000).map(move |i| frame_seed(3, s, i))).collect();
    assert_eq!(seeds.len(), 3000);
}

/// On level ground, the ray through image row v (in focal units) meets the ground at depth
/// altitude / (cos tilt + v sin tilt) along the optical axis, whatever the column and heading.
#[test]
fn depth_on_level_ground_is_the_pinhole_geometry_and_all_h() {
    let world = World::flat(11);
    for (altitude, tilt, heading) in [(30.0, 35.0, 0.0), (60.0, 45.0, 123.0), (90.0, 55.0, 300.0)] {
        let (h, w) = (40, 56);
        let cam = Camera::new(&world, (h, w), altitude, tilt, heading, 62.0);
        let f = render_with(&world, &cam, h, w, 1);
        let t = f64::to_radians(tilt);
        for y in 0..h {
            let v = (y as f64 + 0.5 - cam.cy) / cam.fy;
            let want = altitude / (t.cos() + v * t.sin());
            for x in 0..w {
                let got = f.depth[y * w + x] as f64;
                assert!((got - want).abs() <= 1e-4 * want, "({y}, {x}) at tilt {tilt}: depth {got}, geometry {want}");
            }
        }
        assert!(f.hvo.iter().all(|&c| c == H), "level ground is H");
    }
}

/// Real scenes: every class in most frames, depth positive and finite, labels in range, and the
/// camera where it said it was.
#[test]
fn scenes_hold_every_class_and_finite_depth() {
    let frames = 6;
    let mut with = [0usize; 3];
    for i in 0..frames {
        let f = render(frame_seed(1, Split::Test, i), 96, 128);
        assert!(f.depth.iter().all(|d| d.is_finite() && *d > 0.0), "frame {i}: a pixel without a surface");
        assert!(f.hvo.iter().all(|&c| c <= O));
        for c in [H, V, O] {
            let share = f.hvo.iter().filter(|&&k| k == c).count() as f64 / f.hvo.len() as f64;
            with[c as usize] += usize::from(share >= 0.005);
        }
        assert!((30.0..=90.0).contains(&f.camera.altitude) && (35.0..=55.0).contains(&f.camera.tilt_deg));
    }
    assert!(with.iter().all(|&n| n >= frames as usize - 1), "frames with each class (H, V, O): {with:?} of {frames}");
}

fn safeuav(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_safeuav")).args(args).output().unwrap()
}

#[test]
fn the_cli_writes_the_dataset_layout_and_refuses_bad_arguments() {
    let dir = std::env::temp_dir().join(format!("safeuav-synth-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.to_str().unwrap();
    let o = safeuav(&["synth", "--out", out, "--count", "3", "--size", "48x64", "--seed", "9", "--split", "val"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(info["count"], 3);
    assert_eq!(info["split"], "val");
    assert_eq!((info["height"].as_u64(), info["width"].as_u64()), (Some(48), Some(64)));
    for name in info["frames"].as_array().unwrap() {
        let name = name.as_str().unwrap();
        let rgb = image::open(dir.join("rgb").join(format!("{name}.png"))).unwrap();
        assert_eq!((rgb.width(), rgb.height(), rgb.color()), (64, 48, image::ColorType::Rgb8));
        let hvo = image::open(dir.join("hvo").join(format!("{name}.png"))).unwrap().into_luma8();
        assert!(hvo.pixels().all(|p| p.0[0] <= 2));
        let bytes = std::fs::read(dir.join("depth").join(format!("{name}.npy"))).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), &[48, 64]);
        let cam: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("camera").join(format!("{name}.json"))).unwrap()).unwrap();
        assert!(cam["fx"].as_f64().unwrap() > 0.0 && cam["altitude"].as_f64().is_some());
    }
    // The same arguments give the same bytes.
    let again = dir.join("again");
    let o = safeuav(&["synth", "--out", again.to_str().unwrap(), "--count", "3", "--size", "48x64", "--seed", "9", "--split", "val"]);
    assert!(o.status.success());
    let first = info["frames"][2].as_str().unwrap();
    let read = |d: &std::path::Path| std::fs::read(d.join("rgb").join(format!("{first}.png"))).unwrap();
    assert_eq!(read(&dir), read(&again));

    for (args, message) in [
        (vec!["--count", "0"], "count must be in 1..=1000000, found 0"),
        (vec!["--count", "1000000000000"], "count must be in 1..=1000000"),
        (vec!["--count", "1", "--size", "50x64"], "height must be a multiple of 8"),
        (vec!["--count", "1", "--split", "holdout"], "split must be train, val or test"),
    ] {
        let mut all = vec!["synth", "--out", out];
        all.extend(args);
        let o = safeuav(&all);
        assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(message), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let o = safeuav(&["synth", "--out", file.to_str().unwrap(), "--count", "1"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("is not a folder"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// FNV-1a over a frame's RGB, depth bits and HVO labels.
fn frame_hash(f: &safeuav::synth::SynthFrame) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |b: u8| {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    f.rgb.iter().for_each(|&b| eat(b));
    f.depth.iter().flat_map(|d| d.to_bits().to_le_bytes()).for_each(&mut eat);
    f.hvo.iter().for_each(|&b| eat(b));
    h
}

/// World v1 stays bit-exact: these hashes were computed from the v1 generator before world v2
/// was written.
#[test]
fn v1_frames_are_unchanged() {
    let got: Vec<u64> = [(frame_seed(9, Split::Val, 2), 48, 64), (frame_seed(0, Split::Train, 0), 96, 128), (77, 64, 80)]
        .iter()
        .map(|&(s, h, w)| frame_hash(&render(s, h, w)))
        .collect();
    assert_eq!(got, [0xc3ba_592d_c613_fb16, 0x8e0d_118b_4119_6f6c, 0x98bf_2a82_4b41_7e06], "v1 hashes now {got:x?}");
}

/// Two ranges of one set started at the same moment on a new folder both write their frames and
/// the set ends complete (the second once found the first's subfolders before its manifest and
/// refused the folder as another set's: 2 of 7 sets made with two processes were left half-written).
#[test]
fn ranges_started_together_on_a_new_folder_both_go_on() {
    use safeuav::synth::{write_set, Generator, SetSpec};
    let spec = SetSpec { generator: Generator::V1, seed: 9, split: Split::Val, count: 4, height: 16, width: 16 };
    let root = std::env::temp_dir().join(format!("safeuav-synth-together-{}", std::process::id()));
    for attempt in 0..12 {
        let dir = root.join(attempt.to_string());
        let _ = std::fs::remove_dir_all(&dir);
        let start = std::sync::Barrier::new(2);
        let results: Vec<_> = std::thread::scope(|s| {
            let workers: Vec<_> = [0..2, 2..4]
                .into_iter()
                .map(|range| {
                    let (dir, spec, start) = (&dir, &spec, &start);
                    s.spawn(move || {
                        start.wait();
                        write_set(dir, spec, Some(range), &|| {})
                    })
                })
                .collect();
            workers.into_iter().map(|w| w.join().unwrap()).collect()
        });
        for r in &results {
            assert!(r.is_ok(), "attempt {attempt}: {:?}", r.as_ref().err().map(|e| e.to_string()));
        }
        assert!(dir.join("dataset.json").is_file(), "attempt {attempt}: the set is not complete");
    }
    let _ = std::fs::remove_dir_all(&root);
}
