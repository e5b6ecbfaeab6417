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
//!
//! With `unsafe_classes` (semantic codes of world v2's `semantic/`, e.g. water), a pixel of those
//! classes counts as not H in all of the above, although HVO calls it H (water is level), and the
//! report says how often the first site's disc reached one.
//!
//! Confidence: every site's confidence against whether it was truly safe, in deciles (the share
//! truly safe should be at least the decile's mean confidence).

use super::{Camera, Lander, LandingParams, Models, Pipeline, PipelineConfig, Site};
use crate::eval::{dataset, read_class_png, read_depth, read_labels, read_rgb};
use crate::{EngineConfig, Error, Result};
use serde::Serialize;
use std::path::Path;

/// What `eval --landing` reports.
#[derive(Clone, Debug, Serialize)]
pub struct LandingReport {
    /// Required clearance radius, metres.
    pub radius_m: f32,
    /// The flat-ground margin of the sites measured without depth.
    pub flat_ground_margin: f32,
    /// The least confidence of a site offered.
    pub min_confidence: f32,
    /// The least radius in pixels of the vehicle's disc where a site stood.
    pub min_disc_px: f32,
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
    /// Semantic codes counted unsafe (empty: HVO alone decides).
    pub unsafe_classes: Vec<u8>,
    /// Frames whose first site's disc reaches a pixel of those classes (water...).
    pub top_reaches_unsafe_class: usize,
    /// Whether a hazard model's no-land map was used.
    pub hazard_model: bool,
    /// Frames a model's guard refused (no site: out of its domain).
    pub out_of_domain: usize,
    /// Those frames by the model that refused them.
    pub refused_by: Refusals,
    /// Every site's confidence against the truth, by decile: `(mean confidence, share truly safe, sites)`.
    pub confidence_deciles: Vec<(f64, f64, usize)>,
    /// Per frame: what was found and what was true.
    pub per_frame: Vec<FrameResult>,
    /// The engines' build warnings (a corrupt or stale tuning cache, ...).
    pub warnings: Vec<String>,
}

/// Frames refused as out of the domain, by the model whose guard refused them (the first in the
/// order HVO, depth, hazard when several did: they add up to `out_of_domain`).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Refusals {
    /// By the HVO model's guard.
    pub hvo: usize,
    /// By the depth model's and not the HVO model's (it may refuse frames the HVO model takes).
    pub depth: usize,
    /// By the hazard model's.
    pub hazard: usize,
}

impl Refusals {
    /// Counts one frame refused by `role`'s guard.
    pub fn add(&mut self, role: super::Role) {
        match role {
            super::Role::Hvo => self.hvo += 1,
            super::Role::Depth => self.depth += 1,
            super::Role::Hazard => self.hazard += 1,
        }
    }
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
    /// Whether the first site's disc reaches a pixel of the unsafe classes (None without
    /// `unsafe_classes` or without a site): the frames behind `top_reaches_unsafe_class`.
    pub top_reaches_unsafe_class: Option<bool>,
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

/// Evaluates the sites of the HVO model (with the depth and hazard models when given) on the
/// dataset in `dir`; `unsafe_classes` are semantic codes counted unsafe; `progress` after each frame.
pub fn evaluate(
    models: Models<'_>,
    dir: &Path,
    config: &EngineConfig,
    params: LandingParams,
    unsafe_classes: &[u8],
    progress: &dyn Fn(),
) -> Result<LandingReport> {
    let (frames, (h, w)) = dataset(dir)?;
    let semantic = crate::eval::has_semantic(dir)?;
    if !unsafe_classes.is_empty() && !semantic {
        return Err(Error::InvalidArgument(format!("{}: unsafe classes need semantic labels (world v2's semantic/)", dir.display())));
    }
    let config =
        PipelineConfig { engine: EngineConfig { height: h, width: w, batch: 1, ..config.clone() }, landing: params, ..Default::default() };
    let mut pipeline = Pipeline::new(models, &config)?;
    // On the true classes every pixel is evidence: no least pixel clearance or disc for the witness, and
    // its confidences are 0 or 1 (no floor to pass).
    let mut truth_lander = Lander::new(h, w, LandingParams { min_radius_px: 0.0, min_confidence: 0.0, min_disc_px: 0.0, ..params })?;
    let mut edt = super::edt::Edt::new(h, w)?;
    let mut clear = vec![0.0f32; h * w];
    let mut truth_probs = vec![0.0f32; h * w * 3];
    let mut times = Vec::with_capacity(frames.len());
    let mut confidences = Vec::new();
    let mut r = LandingReport {
        radius_m: params.radius_m,
        flat_ground_margin: params.flat_ground_margin,
        min_confidence: params.min_confidence,
        min_disc_px: params.min_disc_px,
        depth_model: models.depth.is_some(),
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
        unsafe_classes: unsafe_classes.to_vec(),
        top_reaches_unsafe_class: 0,
        hazard_model: models.hazard.is_some(),
        out_of_domain: 0,
        refused_by: Refusals::default(),
        confidence_deciles: Vec::new(),
        per_frame: Vec::with_capacity(frames.len()),
        warnings: pipeline.warnings(),
    };
    for name in &frames {
        let rgb = read_rgb(&dir.join("rgb").join(format!("{name}.png")), (h, w))?;
        let mut hvo = read_labels(&dir.join("hvo").join(format!("{name}.png")), (h, w))?;
        let depth = read_depth(&dir.join("depth").join(format!("{name}.npy")), (h, w))?;
        let cam_path = dir.join("camera").join(format!("{name}.json"));
        let camera = Camera::read(&cam_path)?;
        let Some(k) = camera.intrinsics else {
            return Err(Error::InvalidArgument(format!("{}: expected intrinsics fx, fy, cx, cy", cam_path.display())));
        };
        // The unsafe classes, alone (for how often a site reaches them) and folded into the truth.
        let forbidden: Option<Vec<u8>> = if unsafe_classes.is_empty() {
            None
        } else {
            let sem = read_class_png(&dir.join("semantic").join(format!("{name}.png")), (h, w), 254)?;
            Some(sem.iter().map(|c| u8::from(unsafe_classes.contains(c))).collect())
        };
        if let Some(f) = &forbidden {
            hvo.iter_mut().zip(f).filter(|(_, &f)| f == 1).for_each(|(c, _)| *c = crate::synth::V);
        }
        let step = pipeline.extract(&rgb, &camera)?;
        times.push(step.extract_ms);
        r.out_of_domain += usize::from(step.sites.status == super::FrameStatus::OutOfDomain);
        if let Some(role) = step.refused_by {
            r.refused_by.add(role);
        }
        let checked: Vec<SiteCheck> = step.sites.sites.iter().map(|s| check(s, &hvo, &depth, &k, (h, w), params.radius_m)).collect();
        let reaches = match (&forbidden, step.sites.sites.first()) {
            (Some(f), Some(first)) => Some(true_clearance(first, f, &depth, &k, (h, w)).is_some_and(|c| c < params.radius_m as f64)),
            _ => None,
        };
        r.top_reaches_unsafe_class += usize::from(reaches == Some(true));
        confidences.extend(step.sites.sites.iter().zip(&checked).map(|(s, c)| (s.confidence, c.truly_safe)));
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
        r.per_frame.push(FrameResult {
            frame: name.clone(),
            has_area: has,
            top: checked.first().copied(),
            sites: checked,
            top_reaches_unsafe_class: reaches,
        });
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
    r.confidence_deciles = deciles(&confidences);
    Ok(r)
}

/// `(mean confidence, share truly safe, sites)` per confidence decile that holds a site.
pub fn deciles(sites: &[(f32, bool)]) -> Vec<(f64, f64, usize)> {
    let mut bins = [(0f64, 0usize, 0usize); 10];
    for &(c, safe) in sites {
        let b = ((c.clamp(0.0, 1.0) * 10.0) as usize).min(9);
        bins[b].0 += c as f64;
        bins[b].1 += usize::from(safe);
        bins[b].2 += 1;
    }
    bins.iter().filter(|b| b.2 > 0).map(|&(sum, safe, n)| (sum / n as f64, safe as f64 / n as f64, n)).collect()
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
