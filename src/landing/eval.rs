//! Landing sites against a dataset's ground truth (`safeuav eval --landing`): per frame, the HVO
//! model's sites (camera pose from `camera/NAME.json`; depth from a depth model when one is given,
//! else the flat-ground depth of the pose), checked with the true classes and depth.
//!
//! Truly safe: the site's pixel is truly H, and every pixel whose true 3-D point lies within the
//! radius of the site's true 3-D point is truly H (brute force over the frame). A frame has a safe
//! area when some truly-H pixel's clearance in the true-H distance transform, at that pixel's
//! metres per pixel across the image (a lower bound of its metric clearance), covers the radius;
//! failing that, when the lander run on the true classes and true depth finds a site that passes
//! the brute-force check, or when the model's own first site passes it (a witness).

use super::{Camera, Lander, LandingParams, Site};
use crate::eval::{dataset, read_depth, read_labels, read_rgb};
use crate::{Engine, EngineConfig, Error, Model, Output, Result};
use serde::Serialize;
use std::path::Path;

/// What `eval --landing` reports.
#[derive(Clone, Debug, Serialize)]
pub struct LandingReport {
    /// Required clearance radius, metres.
    pub radius_m: f32,
    /// The flat-ground margin of the sites measured without depth.
    pub flat_ground_margin: f32,
    /// Whether the sites were measured on a depth model's depth.
    pub depth_model: bool,
    /// Frames evaluated.
    pub frames: usize,
    /// Frames with a truly safe area of that radius.
    pub with_area: usize,
    /// Of those, frames whose first site is truly safe.
    pub top_safe: usize,
    /// Of those, frames with no site at all.
    pub missed: usize,
    /// Frames without such an area.
    pub without_area: usize,
    /// Of those, frames with no site (the right answer).
    pub none_when_none: usize,
    /// Every site of every frame that is truly safe, and all sites.
    pub all_sites_safe: usize,
    /// All sites.
    pub all_sites: usize,
    /// Extraction milliseconds per frame: median and largest.
    pub extract_ms_median: f64,
    /// Largest.
    pub extract_ms_max: f64,
    /// Per frame: what was found and what was true.
    pub per_frame: Vec<FrameResult>,
    /// The engines' build warnings (a corrupt or stale tuning cache, ...).
    pub warnings: Vec<String>,
}

/// One frame of [`LandingReport`].
#[derive(Clone, Debug, Serialize)]
pub struct FrameResult {
    /// The frame's name in the dataset.
    pub frame: String,
    /// Whether it truly holds a safe area of the radius.
    pub has_area: bool,
    /// The first site: centre (pixels), radius (metres when known), and whether it is truly safe.
    pub top: Option<SiteCheck>,
    /// Every site, best first (the first is `top`), each checked the same way.
    pub sites: Vec<SiteCheck>,
}

/// A site of a frame in [`FrameResult`], against the truth.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SiteCheck {
    /// Centre, pixels.
    pub x: f32,
    /// Centre, pixels.
    pub y: f32,
    /// Clearance the lander measured, metres.
    pub radius_m: Option<f32>,
    /// Clearance the lander measured, pixels.
    pub radius_px: f32,
    /// The lander's confidence.
    pub confidence: f32,
    /// Least P(H) over the disc.
    pub min_p_h: f32,
    /// Distance from the camera the lander measured, metres.
    pub distance_m: Option<f32>,
    /// The true clearance, metres: from the site's true 3-D point to the nearest truly not-H
    /// point (0 when the site's own pixel is not H or has no depth; None when the frame holds
    /// no such point). Beside `radius_m` it says how far off an unsafe site's measure was.
    pub true_clearance_m: Option<f32>,
    /// Truly safe (see the module's doc): the true clearance covers the radius.
    pub truly_safe: bool,
}

/// Points of a frame from its true depth (None where the depth is not finite).
fn point(depth: &[f32], k: &super::Intrinsics, w: usize, x: usize, y: usize) -> Option<[f64; 3]> {
    let z = depth[y * w + x];
    (z.is_finite() && z > 0.0).then(|| {
        let r = k.ray(x as f64, y as f64);
        [r[0] * z as f64, r[1] * z as f64, z as f64]
    })
}

/// A site's true clearance (see [`SiteCheck::true_clearance_m`]): brute force over the frame.
/// Unknown truth is never safe: a not-H pixel whose true depth is unknown (not finite, or not
/// positive) counts at its image distance, at the site's metres per pixel, as the lander itself
/// treats pixels without a 3-D point.
fn true_clearance(s: &Site, hvo: &[u8], depth: &[f32], k: &super::Intrinsics, (h, w): (usize, usize)) -> Option<f64> {
    let (x, y) = ((s.x as usize).min(w - 1), (s.y as usize).min(h - 1));
    if hvo[y * w + x] != 0 {
        return Some(0.0);
    }
    let Some(c) = point(depth, k, w, x, y) else { return Some(0.0) };
    let per_px = c[2] / k.fx as f64;
    let mut nearest2 = f64::INFINITY;
    for yy in 0..h {
        for xx in 0..w {
            if hvo[yy * w + xx] == 0 {
                continue;
            }
            let d2 = match point(depth, k, w, xx, yy) {
                Some(q) => {
                    let d = [q[0] - c[0], q[1] - c[1], q[2] - c[2]];
                    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
                }
                None => ((xx as f64 - x as f64).powi(2) + (yy as f64 - y as f64).powi(2)) * per_px * per_px,
            };
            nearest2 = nearest2.min(d2);
        }
    }
    nearest2.is_finite().then(|| nearest2.sqrt())
}

/// A site against the truth: truly safe when its true clearance covers `radius`.
fn check(s: &Site, hvo: &[u8], depth: &[f32], k: &super::Intrinsics, hw: (usize, usize), radius: f32) -> SiteCheck {
    let clearance = true_clearance(s, hvo, depth, k, hw);
    SiteCheck {
        x: s.x,
        y: s.y,
        radius_m: s.radius_m,
        radius_px: s.radius_px,
        confidence: s.confidence,
        min_p_h: s.min_p_h,
        distance_m: s.distance_m,
        true_clearance_m: clearance.map(|c| c as f32),
        truly_safe: clearance.is_none_or(|c| c >= radius as f64),
    }
}

/// Evaluates the sites of HVO `model` on the dataset in `dir`, with the depth of `depth_model`
/// when given; `progress` after each frame.
pub fn evaluate(
    model: &Model,
    depth_model: Option<&Model>,
    dir: &Path,
    config: &EngineConfig,
    params: LandingParams,
    progress: &dyn Fn(),
) -> Result<LandingReport> {
    let (frames, (h, w)) = dataset(dir)?;
    let config = EngineConfig { height: h, width: w, batch: 1, ..config.clone() };
    if model.meta.task != crate::model::Task::Hvo || !crate::frame::takes_rgb8(&model.meta) {
        return Err(Error::InvalidArgument(format!(
            "landing eval: expected an HVO model on RGB frames, found a {} model on '{}'",
            model.meta.task.name(),
            model.meta.inputs_string()
        )));
    }
    if let Some(d) = depth_model {
        if d.meta.task != crate::model::Task::Depth || !crate::frame::takes_rgb8(&d.meta) {
            return Err(Error::InvalidArgument(format!(
                "landing eval: expected a depth model on RGB frames, found a {} model on '{}'",
                d.meta.task.name(),
                d.meta.inputs_string()
            )));
        }
    }
    let mut engine = Engine::new(model, &EngineConfig { softmax: true, ..config.clone() })?;
    let mut depth_engine = depth_model.map(|m| Engine::new(m, &config)).transpose()?;
    let depth_scale = depth_model.and_then(|m| m.meta.depth_scale).unwrap_or(1.0);
    let mut predicted = vec![0.0f32; h * w];
    let mut lander = Lander::new(h, w, params)?;
    // On the true classes every pixel is evidence: no least pixel clearance for the witness.
    let mut truth_lander = Lander::new(h, w, LandingParams { min_radius_px: 0.0, ..params })?;
    let mut edt = super::edt::Edt::new(h, w)?;
    let mut clear = vec![0.0f32; h * w];
    let mut probs = vec![0.0f32; h * w * 3];
    let mut truth_probs = vec![0.0f32; h * w * 3];
    let mut times = Vec::with_capacity(frames.len());
    let mut r = LandingReport {
        radius_m: params.radius_m,
        flat_ground_margin: params.flat_ground_margin,
        depth_model: depth_model.is_some(),
        frames: frames.len(),
        with_area: 0,
        top_safe: 0,
        missed: 0,
        without_area: 0,
        none_when_none: 0,
        all_sites_safe: 0,
        all_sites: 0,
        extract_ms_median: 0.0,
        extract_ms_max: 0.0,
        per_frame: Vec::with_capacity(frames.len()),
        warnings: engine.warnings().iter().chain(depth_engine.iter().flat_map(|e| e.warnings())).cloned().collect(),
    };
    for name in &frames {
        let rgb = read_rgb(&dir.join("rgb").join(format!("{name}.png")), (h, w))?;
        let hvo = read_labels(&dir.join("hvo").join(format!("{name}.png")), (h, w))?;
        let depth = read_depth(&dir.join("depth").join(format!("{name}.npy")), (h, w))?;
        let cam_path = dir.join("camera").join(format!("{name}.json"));
        let camera = Camera::read(&cam_path)?;
        let Some(k) = camera.intrinsics else {
            return Err(Error::InvalidArgument(format!("{}: expected intrinsics fx, fy, cx, cy", cam_path.display())));
        };
        let input = || crate::Input::Rgb8 { data: &rgb, row_stride: w * 3 };
        engine.infer(input(), Output::F32(&mut probs))?;
        if let Some(e) = &mut depth_engine {
            e.infer(input(), Output::F32(&mut predicted))?;
            predicted.iter_mut().for_each(|d| *d *= depth_scale);
        }
        let start = std::time::Instant::now();
        let sites = lander.extract(&probs, depth_engine.as_ref().map(|_| &predicted[..]), &camera)?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
        let checked: Vec<SiteCheck> = sites.sites.iter().map(|s| check(s, &hvo, &depth, &k, (h, w), params.radius_m)).collect();
        let top = checked.first().map(|c| c.truly_safe);
        r.all_sites += checked.len();
        r.all_sites_safe += checked.iter().filter(|c| c.truly_safe).count();
        // Does the frame truly hold such an area?
        edt.run(|i| hvo[i] != 0, &mut clear);
        // A first site that passes the brute-force check is itself a witness of an area.
        let mut has = top == Some(true);
        has = has
            || (0..h * w).any(|i| {
                let z = depth[i];
                hvo[i] == 0 && z.is_finite() && (clear[i] - 0.5) * z / k.fx >= params.radius_m
            });
        if !has {
            for (i, &c) in hvo.iter().enumerate() {
                truth_probs[i * 3..i * 3 + 3].copy_from_slice(&[0, 1, 2].map(|j| if j == c { 1.0 } else { 0.0 }));
            }
            let truth = truth_lander.extract(&truth_probs, Some(&depth), &Camera { pose: None, ..camera })?;
            has = truth.sites.first().is_some_and(|s| check(s, &hvo, &depth, &k, (h, w), params.radius_m).truly_safe);
        }
        r.per_frame.push(FrameResult { frame: name.clone(), has_area: has, top: checked.first().copied(), sites: checked });
        if has {
            r.with_area += 1;
            match top {
                Some(true) => r.top_safe += 1,
                Some(false) => {}
                None => r.missed += 1,
            }
        } else {
            r.without_area += 1;
            if top.is_none() {
                r.none_when_none += 1;
            }
        }
        progress();
    }
    times.sort_by(f64::total_cmp);
    r.extract_ms_median = times.get(times.len() / 2).copied().unwrap_or(0.0);
    r.extract_ms_max = times.last().copied().unwrap_or(0.0);
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Finding 5: an obstacle whose true depth is unknown (NaN, 0, negative) is never far away: it
    /// counts at its image distance, so a site next to it is not truly safe.
    #[test]
    fn unknown_true_depth_is_never_safe() {
        let (h, w) = (20, 20);
        let k = super::super::Intrinsics { fx: 10.0, fy: 10.0, cx: 10.0, cy: 10.0 };
        let mut hvo = vec![0u8; h * w];
        let site = Site { x: 10.5, y: 10.5, ..Default::default() };
        for bad in [f32::NAN, 0.0, -5.0] {
            let mut depth = vec![20.0f32; h * w];
            // A V pixel two columns from the site, its depth unknown: 2 px at 20 m / 10 px = 4 m.
            hvo[10 * w + 12] = 1;
            depth[10 * w + 12] = bad;
            let c = true_clearance(&site, &hvo, &depth, &k, (h, w)).unwrap();
            assert!((c - 4.0).abs() < 1e-9, "depth {bad}: true clearance {c}");
            assert!(!check(&site, &hvo, &depth, &k, (h, w), 5.0).truly_safe);
            assert!(check(&site, &hvo, &depth, &k, (h, w), 3.0).truly_safe);
        }
    }
}
