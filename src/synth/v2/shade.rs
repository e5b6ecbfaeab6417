//! Rays through a v2 scene: the nearest surface (terrain, far plane or object) or the sky, and
//! the light a camera sees from it — sun with soft shadows from the objects and from the clouds,
//! sky light, wavy reflective water with sun glint, glossy glass and paint, then haze.

use super::layout::{At, Ground};
use super::materials;
use super::math::{add, dot, mix, mul, norm, scale, smooth, sub, V3};
use super::noise::{fbm, h01, value};
use super::scene::Scene;
use super::semantic as sem;

/// What a ray met.
#[derive(Clone, Copy, Debug)]
pub enum What {
    /// The ground, with what it is made of.
    Ground(At),
    /// Part `i` of the scene's objects.
    Part(u32),
    /// Nothing: sky.
    Sky,
}

/// A ray's nearest surface.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter (depth along the optical axis for camera rays).
    pub t: f64,
    /// The point.
    pub p: V3,
    /// Exact geometric unit normal (labels).
    pub n: V3,
    /// What it is.
    pub what: What,
}

/// `At::kind` of forest floor standing in for a distant canopy.
pub const FAR_CANOPY: u8 = 99;

/// Farthest a ray looks.
pub const FAR: f64 = 60_000.0;

/// The nearest surface along `o + t d`.
pub fn cast(scene: &Scene, o: V3, d: V3) -> Hit {
    let tg = scene.terrain.trace(o, d, FAR);
    let limit = tg.unwrap_or(FAR);
    if let Some(h) = scene.objects.trace(o, d, 1e-6, limit) {
        let p = add(o, scale(d, h.t));
        return Hit { t: h.t, p, n: h.normal, what: What::Part(h.part) };
    }
    match tg {
        Some(t) => {
            let p = add(o, scale(d, t));
            let mut at = scene.layout.ground(p[0], p[1]);
            // Water lies level (the paper's rule: water is H).
            let n = if at.g == Ground::Water { [0.0, 0.0, 1.0] } else { scene.terrain.normal(p[0], p[1]) };
            // Forest beyond the objects' range is drawn as canopy texture on the ground: it is
            // vegetation, and (so it never reads as landable) its label normal is a canopy's.
            if at.g == Ground::ForestFloor && (p[0] - o[0]).hypot(p[1] - o[1]) > super::scene::OBJECT_RANGE - 60.0 {
                at.kind = FAR_CANOPY;
            }
            Hit { t, p, n, what: What::Ground(at) }
        }
        None => Hit { t: f64::INFINITY, p: o, n: [0.0; 3], what: What::Sky },
    }
}

/// The semantic class of a hit.
pub fn semantic(scene: &Scene, hit: &Hit) -> u8 {
    match hit.what {
        What::Sky => sem::SKY,
        What::Ground(at) if at.kind == FAR_CANOPY => sem::VEGETATION,
        What::Ground(at) => at.g.semantic(),
        What::Part(i) => {
            let part = &scene.objects.parts[i as usize];
            materials::part(&scene.pal, part, hit.p, hit.n, 1.0).1
        }
    }
}

/// The normal the labels use: a crown's is its surface bent by foliage clumps a few tens of
/// centimetres across (so by the labelling rule a tree is O, irregular, not H at its top).
pub fn label_normal(scene: &Scene, hit: &Hit) -> V3 {
    if let What::Ground(at) = hit.what {
        if at.kind == FAR_CANOPY {
            return foliage_normal(0xCA40, hit.p, hit.n);
        }
    }
    if let What::Part(i) = hit.what {
        let part = &scene.objects.parts[i as usize];
        if part.mat == super::objects::Mat::Foliage {
            // A conifer's cone is steep, but its surface is branches: tilt its normal halfway up
            // before bending, as a spheroid crown's is on average.
            let n = if matches!(part.shape, super::shapes::Shape::Cone { .. }) { norm(add(hit.n, [0.0, 0.0, 1.0])) } else { hit.n };
            return foliage_normal(part.seed, hit.p, n);
        }
    }
    hit.n
}

fn bend(seed: u32, p: V3, size: f64) -> V3 {
    let q = scale(p, 1.0 / size);
    [value(seed ^ 1, q[0], q[2]) - 0.5, value(seed ^ 2, q[1], q[2]) - 0.5, value(seed ^ 3, q[0], q[1]) - 0.5]
}

fn foliage_normal(seed: u32, p: V3, n: V3) -> V3 {
    norm(add(n, scale(bend(seed, p, 0.3), 2.6)))
}

/// The normal foliage is lit with: clumps about a metre across and leaves a few decimetres.
fn foliage_shading_normal(seed: u32, p: V3, n: V3, fp: f64) -> V3 {
    let fine = super::noise::vis(0.3, fp);
    norm(add(n, add(scale(bend(seed ^ 0x55, p, 1.1), 2.2), scale(bend(seed, p, 0.3), 1.4 * fine))))
}

/// Radiance seen along unit `dir` from `eye` at `hit`; `px` seeds the per-pixel jitter, `pix`
/// is the pixel's angular size (radians).
pub fn shade(scene: &Scene, eye: V3, dir: V3, hit: &Hit, px: u32, pix: f64) -> V3 {
    let light = &scene.light;
    if let What::Sky = hit.what {
        return light.sky(eye, dir);
    }
    let dist = (sub(hit.p, eye)).iter().map(|v| v * v).sum::<f64>().sqrt();
    let cos_i = dot(dir, hit.n).abs().max(0.2);
    let fp = dist * pix / cos_i;
    let p = hit.p;
    let (albedo, mut ns, fin, water) = match hit.what {
        What::Ground(at) => {
            let (c, _, f) = materials::ground(&scene.pal, scene.tex, &at, p[0], p[1], fp);
            (c, hit.n, f, (at.g == Ground::Water).then_some(at))
        }
        What::Part(i) => {
            let part = &scene.objects.parts[i as usize];
            let (c, _, f) = materials::part(&scene.pal, part, p, hit.n, fp);
            let ns = if part.mat == super::objects::Mat::Foliage { foliage_shading_normal(part.seed, p, hit.n, fp) } else { hit.n };
            (c, ns, f, None)
        }
        What::Sky => unreachable!(),
    };
    if dot(ns, dir) > 0.0 {
        ns = hit.n;
    }
    let colour = if let Some(at) = water {
        water_colour(scene, eye, dir, p, &at, fp, px)
    } else {
        let sun = sun_light(scene, p, hit.n, ns, px);
        let open = occlusion(scene, p, hit.n, px);
        let sky = scale(light.sky_rgb, (0.55 + 0.45 * ns[2]) * fin.ao * open);
        let mut c = mul(albedo, add(sun, sky));
        if fin.gloss > 0.0 {
            let r = sub(dir, scale(ns, 2.0 * dot(dir, ns)));
            let f = fin.gloss * (0.04 + 0.96 * (1.0 - dot(scale(dir, -1.0), ns).max(0.0)).powi(5)).max(0.45);
            // Upward reflections show the sky, downward ones the street and buildings (a dim,
            // sunlit grey-green).
            let env = if r[2] > 0.0 {
                light.sky(p, r)
            } else {
                mul([0.22, 0.22, 0.2], add(scale(light.sun_rgb, light.sun[2].max(0.0)), light.sky_rgb))
            };
            c = mix(c, env, f.min(0.9));
        }
        c
    };
    let (air, keep) = light.haze(dir, dist);
    mix(air, colour, keep)
}

/// How open the sky is above a point (ambient occlusion): a short ray into the hemisphere around
/// the normal, jittered per pixel; blocked within 6 m, it halves the sky light.
fn occlusion(scene: &Scene, p: V3, n: V3, px: u32) -> f64 {
    let o = add(p, scale(n, 0.03));
    let t1 = super::shapes::tangent(n);
    let t2 = super::math::cross(n, t1);
    let mut open = 1.0;
    for k in 0..1u32 {
        // A cosine-weighted direction.
        let (u1, u2) = (h01(px, 5 + k as i32, 6), h01(px, 7, 8 + k as i32));
        let (r, a) = (u1.sqrt(), u2 * std::f64::consts::TAU);
        let d = add(scale(n, (1.0 - u1).sqrt()), add(scale(t1, r * a.cos()), scale(t2, r * a.sin())));
        if scene.objects.occluded(o, d, 1e-4, 6.0) {
            open -= 0.5;
        }
    }
    open
}

/// Direct sun at a point: the cosine term, soft shadows from the objects (the sun direction
/// jittered per pixel over the penumbra) and the clouds' shadow.
fn sun_light(scene: &Scene, p: V3, n: V3, ns: V3, px: u32) -> V3 {
    let light = &scene.light;
    let cos = dot(ns, light.sun);
    if cos <= 0.0 || light.sun[2] <= 0.0 {
        return [0.0; 3];
    }
    let mut s = light.cloud_shadow(p);
    if !light.overcast {
        let (j1, j2) = (h01(px, 1, 2) - 0.5, h01(px, 3, 4) - 0.5);
        let t1 = super::shapes::tangent(light.sun);
        let t2 = super::math::cross(light.sun, t1);
        let d = norm(add(light.sun, add(scale(t1, j1 * 2.0 * light.penumbra), scale(t2, j2 * 2.0 * light.penumbra))));
        let o = add(p, scale(n, 0.03));
        if scene.objects.occluded(o, d, 1e-4, f64::INFINITY) {
            s = 0.0;
        }
    }
    scale(light.sun_rgb, cos * s)
}

/// Water: a body colour (lighter near the shore), the sky reflected by a wavy surface with the
/// Fresnel term, the sun's glint, foam at the sea's edge.
fn water_colour(scene: &Scene, eye: V3, dir: V3, p: V3, at: &At, fp: f64, px: u32) -> V3 {
    let light = &scene.light;
    let sea = at.kind == 1;
    let s = scene.tex ^ 0xAA;
    let amp = if sea { 0.22 } else { 0.08 };
    let size = if sea { 6.0 } else { 2.0 };
    // Wave slopes from finite differences of a height noise, faded with distance.
    let fade = smooth(size * 3.0, size * 0.3, fp);
    let hgt = |x: f64, y: f64| fbm(s, x + 0.5 * y, y - 0.3 * x, size, 3);
    let e = size * 0.1;
    let (gx, gy) = ((hgt(p[0] + e, p[1]) - hgt(p[0] - e, p[1])) / (2.0 * e), (hgt(p[0], p[1] + e) - hgt(p[0], p[1] - e)) / (2.0 * e));
    let k = amp * fade * size;
    let ns = norm([-gx * k, -gy * k, 1.0]);
    let r = sub(dir, scale(ns, 2.0 * dot(dir, ns)));
    let r = if r[2] < 0.01 { norm([r[0], r[1], 0.01]) } else { r };
    let cosv = (-dot(dir, ns)).clamp(0.0, 1.0);
    let fresnel = 0.02 + 0.98 * (1.0 - cosv).powi(5);
    let shallow = (-at.e / if sea { 25.0 } else { 6.0 }).exp();
    let body_albedo = mix(scene.pal.water_deep, scene.pal.water_shallow, shallow);
    let body = mul(body_albedo, add(scale(light.sun_rgb, light.sun[2].max(0.0) * light.cloud_shadow(p)), light.sky_rgb));
    let sky = light.sky(p, r);
    let mut c = mix(body, sky, fresnel);
    if !light.overcast {
        // Glint: the sun in the wave facets, broadened where the facets are finer than a pixel.
        let rough = 0.02 + 0.08 * (1.0 - fade) + 0.03 * amp;
        let cs = dot(r, light.sun).clamp(-1.0, 1.0);
        let g = (-(1.0 - cs) / (rough * rough)).exp() * 4.0 / (1.0 + 40.0 * rough);
        c = add(c, scale(light.sun_rgb, g * fresnel.max(0.05) * 5.0 * light.cloud_shadow(p)));
    }
    if sea && at.e < 3.0 {
        let foam = smooth(3.0, 0.3, at.e) * smooth(0.4, 0.7, fbm(s ^ 3, p[0], p[1], 3.0, 3));
        c = mix(c, scale(add(light.sun_rgb, light.sky_rgb), 0.8), foam);
    }
    let _ = (eye, px);
    c
}
