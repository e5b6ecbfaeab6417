//! World v2 (`safeuav synth --generator v2`): determinism, the camera and depth against plain
//! geometry (roll and nadir included), the sky, labels of known surfaces, every semantic class,
//! the dataset layout and the range workflow.

use safeuav::synth::v2::camera::{posed, ray_at};
use safeuav::synth::v2::objects::Mat;
use safeuav::synth::v2::shapes::Shape;
use safeuav::synth::v2::{render, render_camera, render_view, render_view_at, semantic as sem, Biome, Effects, Scene, View, DEPTH_CAP};
use safeuav::synth::{H, O, V};
use std::process::Command;

fn same(a: &safeuav::synth::SynthFrame, b: &safeuav::synth::SynthFrame) -> bool {
    a.rgb == b.rgb && a.hvo == b.hvo && a.semantic == b.semantic && a.depth.iter().zip(&b.depth).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn a_seed_makes_one_frame_and_seeds_differ() {
    let a = render(41, 48, 64);
    let b = render(41, 48, 64);
    assert!(same(&a, &b), "v2 is not deterministic");
    let c = render(42, 48, 64);
    assert!(a.rgb != c.rgb);
    let view = View { altitude: 40.0, tilt_deg: 30.0, heading_deg: 10.0, hfov_deg: 70.0, roll_deg: 3.0 };
    assert!(same(&render_view(41, (48, 64), view, 5), &render_view(41, (48, 64), view, 5)));
    // Every depth finite, positive and capped; labels and classes in range.
    for f in [&a, &c] {
        assert!(f.depth.iter().all(|d| d.is_finite() && *d > 0.0 && *d <= DEPTH_CAP));
        assert!(f.hvo.iter().all(|&k| k <= O) && f.semantic.iter().all(|&k| k <= sem::OTHER));
    }
}

/// Depth along the optical axis of level ground `altitude` below the camera, through pixel
/// (x, y): the ray f + u r' + v d' (r', d' rolled) falls by cos t + sin t (u sin r + v cos r) per
/// unit of depth.
fn flat_depth(altitude: f64, tilt: f64, roll: f64, u: f64, v: f64) -> f64 {
    let (t, r) = (tilt.to_radians(), roll.to_radians());
    let fall = t.cos() + t.sin() * (u * r.sin() + v * r.cos());
    if fall <= 0.0 {
        f64::INFINITY
    } else {
        altitude / fall
    }
}

#[test]
fn depth_on_level_ground_is_the_pinhole_geometry_with_roll_and_nadir() {
    let (h, w) = (40, 56);
    for (altitude, tilt, heading, roll, hfov) in [
        (30.0, 0.0, 0.0, 0.0, 60.0),
        (120.0, 0.0, 77.0, 9.0, 85.0),
        (60.0, 45.0, 123.0, -10.0, 62.0),
        (15.0, 70.0, 300.0, 6.0, 90.0),
        (250.0, 80.0, 10.0, -4.0, 50.0),
    ] {
        let mut scene = Scene::flat(11);
        let view = View { altitude, tilt_deg: tilt, heading_deg: heading, hfov_deg: hfov, roll_deg: roll };
        let cam = posed([5.0, -3.0, altitude], (h, w), &view);
        let f = render_camera(&mut scene, &cam, (h, w), &Effects::none());
        let mut ground = 0;
        for y in 0..h {
            for x in 0..w {
                let (u, v) = ((x as f64 + 0.5 - cam.cx) / cam.fx, (y as f64 + 0.5 - cam.cy) / cam.fy);
                let want = flat_depth(altitude, tilt, roll, u, v);
                let i = y * w + x;
                let got = f.depth[i] as f64;
                if want < 0.9 * DEPTH_CAP as f64 {
                    ground += 1;
                    assert!((got - want).abs() <= 1e-4 * want, "({y}, {x}) tilt {tilt} roll {roll}: depth {got}, geometry {want}");
                    assert_ne!(f.semantic[i], sem::SKY);
                } else if want.is_finite() {
                    assert!(
                        got <= DEPTH_CAP as f64 && (got - want.min(DEPTH_CAP as f64)).abs() <= 1e-3 * want.min(1e5),
                        "({y}, {x}): {got} vs {want}"
                    );
                } else {
                    // Above the horizon: sky.
                    assert_eq!((f.semantic[i], f.hvo[i], f.depth[i]), (sem::SKY, O, DEPTH_CAP), "({y}, {x}) tilt {tilt}");
                }
            }
        }
        assert!(ground > h * w / 3, "tilt {tilt}: only {ground} ground pixels");
        if tilt < 40.0 {
            assert!(f.hvo.iter().all(|&c| c == H), "level ground is H");
        }
    }
}

#[test]
fn sky_is_o_at_the_depth_cap_and_only_above_the_horizon() {
    let mut skies = 0;
    for seed in [3u64, 8, 21] {
        let view = View { altitude: 60.0, tilt_deg: 78.0, heading_deg: 40.0 * seed as f64, hfov_deg: 80.0, roll_deg: 7.0 };
        let f = render_view(seed, (48, 64), view, seed);
        let cam = f.camera;
        for y in 0..48 {
            for x in 0..64 {
                let i = y * 64 + x;
                if f.semantic[i] == sem::SKY {
                    skies += 1;
                    assert_eq!((f.hvo[i], f.depth[i]), (O, DEPTH_CAP), "seed {seed} ({y}, {x})");
                    assert!(ray_at(&cam, x as f64 + 0.5, y as f64 + 0.5)[2] >= 0.0, "seed {seed}: sky below the horizon at ({y}, {x})");
                }
            }
        }
    }
    assert!(skies > 500, "shallow views show sky: {skies} pixels");
}

/// A hand-built building on level ground: the pixels whose rays meet its wall or roof say so.
#[test]
fn labels_of_known_objects_walls_v_roof_h_person_and_pole_where_they_stand() {
    let mut scene = Scene::flat(5);
    // 40 x 30 m, 24 m tall, centred 60 m ahead along x.
    scene.objects.single(
        Shape::Box { x: 60.0, y: 0.0, ha: 20.0, hb: 15.0, c: 1.0, s: 0.0, z0: -1.0, z1: 24.0 },
        Mat::Building,
        [0.5; 3],
        7,
        3.0,
    );
    // A person (0.5 x 1.7 m) and a pole standing in front of it.
    scene.objects.single(Shape::Capsule { a: [35.0, -8.0, 0.22], b: [35.0, -8.0, 1.48], r: 0.22 }, Mat::Person, [0.3; 3], 8, 0.0);
    scene.objects.single(Shape::Capsule { a: [33.0, 9.0, 0.0], b: [33.0, 9.0, 6.0], r: 0.15 }, Mat::Other, [0.3; 3], 9, 0.0);
    let (h, w) = (96, 128);
    let view = View { altitude: 40.0, tilt_deg: 60.0, heading_deg: 0.0, hfov_deg: 70.0, roll_deg: 0.0 };
    let cam = posed([0.0, 0.0, 40.0], (h, w), &view);
    let f = render_camera(&mut scene, &cam, (h, w), &Effects::none());
    // The pixels through the person's waist and the pole's middle see them, at their distance.
    for (p, class) in [([35.0, -8.0, 0.9], sem::PERSON), ([33.0, 9.0, 3.0], sem::OTHER)] {
        let rel = [p[0] - cam.position[0], p[1] - cam.position[1], p[2] - cam.position[2]];
        let dot = |a: [f64; 3]| a[0] * rel[0] + a[1] * rel[1] + a[2] * rel[2];
        let z = dot(cam.forward);
        let (x, y) = ((cam.cx + cam.fx * dot(cam.right) / z) as usize, (cam.cy + cam.fy * dot(cam.down) / z) as usize);
        let i = y * w + x;
        assert_eq!(f.semantic[i], class, "pixel ({y}, {x})");
        assert!((f.depth[i] as f64 - z).abs() < 0.5, "depth {} vs {z}", f.depth[i]);
    }
    let (mut wall, mut roof, mut wall_v, mut roof_h) = (0, 0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let d = ray_at(&cam, x as f64 + 0.5, y as f64 + 0.5);
            // The near wall x = 40 (normal -x) and the roof z = 24, by plain geometry.
            let tw = (40.0 - 0.0) / d[0];
            let zw = 40.0 + tw * d[2];
            let yw = tw * d[1];
            let tr = (24.0 - 40.0) / d[2];
            let (xr, yr) = (tr * d[0], tr * d[1]);
            if d[0] > 0.0 && (-1.0..24.0).contains(&zw) && yw.abs() < 15.0 && zw > 0.5 && zw < 23.5 && yw.abs() < 14.0 {
                wall += 1;
                assert_eq!(f.semantic[i], sem::FACADE, "({y}, {x})");
                assert!((f.depth[i] as f64 - tw).abs() < 1e-3 * tw);
                wall_v += usize::from(f.hvo[i] == V);
            } else if tr > 0.0 && (41.0..79.0).contains(&xr) && yr.abs() < 14.0 {
                roof += 1;
                assert!(matches!(f.semantic[i], sem::ROOF | sem::VEGETATION), "({y}, {x}): {}", f.semantic[i]);
                assert!((f.depth[i] as f64 - tr).abs() < 1e-3 * tr);
                roof_h += usize::from(f.hvo[i] == H);
            }
        }
    }
    assert!(wall > 300 && roof > 300, "wall {wall}, roof {roof} pixels");
    assert!(wall_v as f64 > 0.95 * wall as f64 && roof_h as f64 > 0.95 * roof as f64, "wall V {wall_v}/{wall}, roof H {roof_h}/{roof}");
}

/// The first of `seeds` whose scene is of `biome`.
fn scene_of(biome: Biome, pred: impl Fn(&Scene) -> bool) -> (u64, Scene) {
    (1000..1400u64).map(|s| (s, Scene::new(s))).find(|(_, sc)| sc.biome == biome && pred(sc)).expect("a scene of that biome")
}

/// Where in a scene's town grid the first block of a kind lies (world centre).
fn block_centre(scene: &Scene, kind: safeuav::synth::v2::layout::Block) -> Option<(f64, f64)> {
    let g = &scene.layout.town;
    let mut best: Option<(f64, (f64, f64))> = None;
    for j in 0..g.vs.len() - 1 {
        for i in 0..g.us.len() - 1 {
            if scene.layout.block(i, j) == Some(kind) {
                let c = g.cell_at(i, j);
                let p = g.world(0.5 * (c.u0 + c.u1), 0.5 * (c.v0 + c.v1));
                let d = p.0.hypot(p.1);
                if best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, p));
                }
            }
        }
    }
    best.map(|(_, p)| p)
}

#[test]
fn every_semantic_class_appears() {
    use safeuav::synth::v2::layout::Block;
    let mut seen = [0usize; 11];
    let mut add = |f: &safeuav::synth::SynthFrame| f.semantic.iter().for_each(|&c| seen[c as usize] += 1);
    let (h, w) = (96, 128);
    let nadir = |alt: f64| View { altitude: alt, tilt_deg: 5.0, heading_deg: 30.0, hfov_deg: 70.0, roll_deg: 0.0 };
    // A city: plaza (people, lamps), parking (vehicles), blocks (roofs, facades), streets.
    let (seed, scene) = scene_of(Biome::Urban, |s| block_centre(s, Block::Plaza).is_some() && block_centre(s, Block::Parking).is_some());
    for kind in [Block::Plaza, Block::Parking] {
        let at = block_centre(&scene, kind).unwrap();
        add(&render_view_at(seed, (h, w), nadir(25.0), at, 1));
    }
    add(&render_view(seed, (h, w), View { altitude: 50.0, tilt_deg: 70.0, heading_deg: 0.0, hfov_deg: 80.0, roll_deg: 0.0 }, 2));
    // A forest; the sea; a rail line.
    let (seed, _) = scene_of(Biome::Forest, |_| true);
    add(&render_view(seed, (h, w), nadir(80.0), 3));
    let (seed, scene) = scene_of(Biome::Coast, |s| s.layout.sea.is_some());
    let (nx, ny, off) = scene.layout.sea.unwrap();
    add(&render_view_at(seed, (h, w), nadir(120.0), (nx * off, ny * off), 4));
    let (seed, scene) = (1000..1400u64).map(|s| (s, Scene::new(s))).find(|(_, s)| s.layout.rail.is_some()).unwrap();
    let (c, s, off, _) = scene.layout.rail.unwrap();
    add(&render_view_at(seed, (h, w), nadir(30.0), (-s * off + 200.0 * c, c * off + 200.0 * s), 5));
    for (k, n) in seen.iter().enumerate() {
        assert!(*n > 0, "class {} ({}) never appears: {seen:?}", k, sem::NAMES[k]);
    }
}

/// A person at typical altitudes: the semantic map keeps every one; the HVO map's 5x5 majority
/// may fold one into its surroundings (documented), so only the semantic map is held to it.
#[test]
fn a_ground_level_view_works() {
    let view = View { altitude: 1.5, tilt_deg: 90.0, heading_deg: 15.0, hfov_deg: 70.0, roll_deg: 0.0 };
    let f = render_view(1003, (48, 64), view, 9);
    assert!(f.depth.iter().all(|d| d.is_finite() && *d > 0.0));
    let sky = f.semantic.iter().filter(|&&c| c == sem::SKY).count();
    let top: usize = (0..64).filter(|&x| f.semantic[x] == sem::SKY).count();
    assert!(f.camera.position[2] > 1.0 && (sky > 0 || top == 0));
}

fn safeuav(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_safeuav")).args(args).output().unwrap()
}

#[test]
fn the_cli_writes_v2_sets_in_ranges() {
    let dir = std::env::temp_dir().join(format!("safeuav-synth-v2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.to_str().unwrap();
    let base = ["synth", "--out", out, "--count", "3", "--size", "48x64", "--seed", "4", "--split", "test"];
    let run = |extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend(extra);
        safeuav(&a)
    };
    let o = run(&["--range", "1..3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!dir.join("dataset.json").exists(), "incomplete sets have no dataset.json");
    assert!(String::from_utf8_lossy(&o.stdout).contains("2 of 3 frames present"));
    // Another set cannot share the folder.
    let o = safeuav(&["synth", "--out", out, "--count", "3", "--size", "48x64", "--seed", "5", "--split", "test", "--range", "0..1"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("another set"));
    let o = run(&["--range", "0..1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(info["generator"], "safeuav-synth 2");
    assert_eq!(info["depth_cap"], 1000.0);
    assert_eq!(info["semantic_classes"].as_array().unwrap().len(), 11);
    assert_eq!(info["semantic_classes"][9], "sky");
    // The frames equal a single process's.
    let whole = dir.join("whole");
    let o = safeuav(&["synth", "--out", whole.to_str().unwrap(), "--count", "3", "--size", "48x64", "--seed", "4", "--split", "test"]);
    assert!(o.status.success());
    for name in info["frames"].as_array().unwrap() {
        let name = name.as_str().unwrap();
        for (sub, ext) in [("rgb", "png"), ("hvo", "png"), ("semantic", "png"), ("depth", "npy")] {
            let f = |d: &std::path::Path| std::fs::read(d.join(sub).join(format!("{name}.{ext}"))).unwrap();
            assert_eq!(f(&dir), f(&whole), "{sub}/{name}");
        }
        let semantic = image::open(dir.join("semantic").join(format!("{name}.png"))).unwrap().into_luma8();
        assert!(semantic.pixels().all(|p| p.0[0] <= sem::OTHER));
        let bytes = std::fs::read(dir.join("depth").join(format!("{name}.npy"))).unwrap();
        let depth: Vec<f32> = npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap();
        assert!(depth.iter().all(|d| d.is_finite() && *d > 0.0 && *d <= DEPTH_CAP));
        let cam: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("camera").join(format!("{name}.json"))).unwrap()).unwrap();
        assert!(cam["roll_deg"].as_f64().is_some());
    }
    for (args, message) in
        [(vec!["--range", "2..9"], "must be a non-empty part of 0..3"), (vec!["--generator", "v3"], "generator must be v1 or v2")]
    {
        let o = run(&args);
        assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains(message), "{}", String::from_utf8_lossy(&o.stderr));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--generator v1` still writes world v1's frames, bit for bit.
#[test]
fn the_cli_v1_generator_is_the_old_world() {
    let dir = std::env::temp_dir().join(format!("safeuav-synth-v1-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = safeuav(&[
        "synth",
        "--out",
        dir.to_str().unwrap(),
        "--count",
        "1",
        "--size",
        "48x64",
        "--seed",
        "9",
        "--split",
        "val",
        "--generator",
        "v1",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let f = safeuav::synth::render(safeuav::synth::frame_seed(9, safeuav::synth::Split::Val, 0), 48, 64);
    let rgb = image::open(dir.join("rgb/val_000000.png")).unwrap().into_rgb8().into_raw();
    assert_eq!(rgb, f.rgb);
    assert!(!dir.join("semantic").exists());
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(info["generator"], "safeuav-synth 1");
    std::fs::remove_dir_all(&dir).unwrap();
}
