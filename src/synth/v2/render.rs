//! Rendering a v2 frame: exact labels per pixel centre (depth along the optical axis capped at
//! [`DEPTH_CAP`], HVO from exact normals, semantic class), the RGB image traced at the effects'
//! render scale, resized, and developed by the camera effects.

use super::camera::{posed, ray_at, View};
use super::effects::{develop, resize, Effects};
use super::math::{norm, V3};
use super::noise::hash;
use super::scene::Scene;
use super::shade::{cast, label_normal, semantic, shade, What};
use super::{semantic as sem, DEPTH_CAP};
use crate::synth::trace::Camera;
use crate::synth::SynthFrame;

/// Renders `scene` through exactly `camera` (objects built for it) with `effects`.
pub fn render_camera(scene: &mut Scene, camera: &Camera, (h, w): (usize, usize), effects: &Effects) -> SynthFrame {
    scene.populate(camera, (h, w));
    let scene: &Scene = scene;
    let n = h * w;
    let mut depth = vec![0f32; n];
    let mut theta = vec![f32::NAN; n];
    let mut semantic_map = vec![sem::SKY; n];
    let same = effects.scale == 1.0;
    let mut lin = vec![0f32; if same { n * 3 } else { 0 }];
    let eye = camera.position;
    let salt = effects.seed as u32;
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let d = ray_at(camera, x as f64 + 0.5, y as f64 + 0.5);
            let hit = cast(scene, eye, d);
            if let What::Sky = hit.what {
                depth[i] = DEPTH_CAP;
            } else {
                depth[i] = (hit.t as f32).min(DEPTH_CAP);
                let nl = label_normal(scene, &hit);
                theta[i] = nl[2].clamp(-1.0, 1.0).acos().to_degrees() as f32;
            }
            semantic_map[i] = semantic(scene, &hit);
            if same {
                let c = shade(scene, eye, norm(d), &hit, hash(salt, x as i32, y as i32), 1.0 / camera.fx);
                lin[i * 3..i * 3 + 3].copy_from_slice(&c.map(|v| v as f32));
            }
        }
    }
    if !same {
        let (h2, w2) = (((h as f64 * effects.scale).round() as usize).max(8), ((w as f64 * effects.scale).round() as usize).max(8));
        let mut img = vec![0f32; h2 * w2 * 3];
        let (sy, sx) = (h as f64 / h2 as f64, w as f64 / w2 as f64);
        let pix = sx / camera.fx;
        for y in 0..h2 {
            for x in 0..w2 {
                let d = ray_at(camera, (x as f64 + 0.5) * sx, (y as f64 + 0.5) * sy);
                let hit = cast(scene, eye, d);
                let c = shade(scene, eye, norm(d), &hit, hash(salt, x as i32, y as i32), pix);
                let i = y * w2 + x;
                img[i * 3..i * 3 + 3].copy_from_slice(&c.map(|v| v as f32));
            }
        }
        lin = resize(&img, (h2, w2), (h, w));
    }
    let rgb = develop(lin, (h, w), effects);
    let mut hvo = crate::synth::labels::hvo(&theta, h, w);
    // The sky has no surface: O whatever its neighbourhood's majority (never landable).
    for (c, &s) in hvo.iter_mut().zip(&semantic_map) {
        if s == sem::SKY {
            *c = crate::synth::O;
        }
    }
    SynthFrame { height: h, width: w, rgb, depth, hvo, semantic: semantic_map, camera: *camera }
}

/// The camera of a drawn view: as [`place`], then raised where needed so it flies at least
/// [`CLEARANCE`] metres above every object within 30 m (or a third of its altitude) around it.
pub fn place_clear(scene: &mut Scene, view: &View, at: (f64, f64), size: (usize, usize)) -> Camera {
    let cam = place(scene, view, at, size);
    let p = cam.position;
    let r = (view.altitude / 3.0).max(30.0);
    match scene.objects.top_near(p[0], p[1], r) {
        Some(top) if p[2] < top + CLEARANCE => {
            let ground = scene.terrain.height(p[0], p[1]);
            let mut v = *view;
            v.altitude = top + CLEARANCE - ground;
            let cam = posed([p[0], p[1], top + CLEARANCE], size, &v);
            scene.populate(&cam, size);
            cam
        }
        _ => cam,
    }
}

/// Least height of a drawn view's camera above the objects around it, metres.
pub const CLEARANCE: f64 = 12.0;

/// The camera of `view` over ground point (x, y) of `scene`, moved to the nearest free spot (a
/// spiral search, then upwards) if it would sit inside or within half a metre of an object;
/// builds the scene's objects for it.
pub fn place(scene: &mut Scene, view: &View, (x, y): (f64, f64), size: (usize, usize)) -> Camera {
    let mut tries = 0;
    let mut at = (x, y);
    loop {
        let ground = scene.terrain.height(at.0, at.1);
        let pos: V3 = [at.0, at.1, ground + view.altitude];
        let cam = posed(pos, size, view);
        scene.populate(&cam, size);
        if !scene.objects.blocked(pos, 0.5) {
            return cam;
        }
        tries += 1;
        if tries > 24 {
            // Give up moving sideways: go above everything here.
            let top = scene.objects.top.max(ground) + 3.0;
            let mut v = *view;
            v.altitude = top - ground + view.altitude.min(20.0);
            let cam = posed([at.0, at.1, ground + v.altitude], size, &v);
            scene.populate(&cam, size);
            return cam;
        }
        let r = 6.0 * tries as f64;
        let a = tries as f64 * 2.39996;
        at = (x + r * a.cos(), y + r * a.sin());
    }
}
