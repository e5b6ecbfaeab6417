//! The landing pipeline: one frame in, a landing decision out. The HVO model (with its calibrated
//! softmax and out-of-domain guard), optionally a depth model (metres, slope, roughness) and a
//! hazard model (no-land areas: water, roads, people), a user's no-land mask, and the lander or
//! the tracker over them. `safeuav land`, `eval --landing` and the C ABI's one-call path run it;
//! video and MAVLink outputs take its steps.
//!
//! Every buffer is made by [`Pipeline::new`]; a frame allocates nothing of ours.

use super::{Camera, Lander, LandingParams, LandingTracker, Maps, Motion, Sites, TrackerParams};
use crate::guard::Domain;
use crate::model::{Model, Task};
use crate::{Engine, EngineConfig, Error, Input, Output, Result};

/// How to build a [`Pipeline`].
#[derive(Clone, Debug, Default)]
pub struct PipelineConfig {
    /// Size, backend, precision of the engines (softmax is set per model).
    pub engine: EngineConfig,
    /// How sites are found.
    pub landing: LandingParams,
    /// How they are fused over frames.
    pub tracker: TrackerParams,
}

/// The models a pipeline runs.
#[derive(Clone, Copy)]
pub struct Models<'a> {
    /// RGB -> HVO.
    pub hvo: &'a Model,
    /// RGB -> depth.
    pub depth: Option<&'a Model>,
    /// RGB -> hazard classes (other, water, avoid).
    pub hazard: Option<&'a Model>,
}

/// One of a pipeline's models.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The HVO model.
    Hvo,
    /// The depth model.
    Depth,
    /// The hazard (no-land) model.
    Hazard,
}

impl Role {
    /// The model's name in messages ("HVO", "depth", "hazard": "the depth model's guard").
    pub fn name(self) -> &'static str {
        match self {
            Role::Hvo => "HVO",
            Role::Depth => "depth",
            Role::Hazard => "hazard",
        }
    }
}

/// What one frame gave.
#[derive(Clone, Copy, Debug)]
pub struct Step<'a> {
    /// The sites and the frame's status (out-of-domain frames have none).
    pub sites: &'a Sites,
    /// The out-of-domain verdict: the refusing model's when a guarded model refuses the frame,
    /// else the first guarded model's, in the order HVO, depth, hazard (None when no model
    /// carries a calibrated guard).
    pub domain: Option<Domain>,
    /// The model whose guard refused the frame, the first in the order HVO, depth, hazard when
    /// several did (None when none did). Each guard knows only the
    /// world its model was trained on: the shipped depth model knows world v1 alone, so it
    /// refuses frames the HVO model takes.
    pub refused_by: Option<Role>,
    /// Milliseconds in the nets (all of them).
    pub infer_ms: f64,
    /// Milliseconds finding and tracking sites.
    pub extract_ms: f64,
}

/// The landing pipeline (see the module docs).
pub struct Pipeline {
    hvo: Engine,
    depth: Option<(Engine, f32)>,
    hazard: Option<Engine>,
    lander: Lander,
    tracker: LandingTracker,
    size: (usize, usize),
    probs: Vec<f32>,
    depth_m: Vec<f32>,
    hazard_probs: Vec<f32>,
    /// P(no-land): the hazard model's (1 - P(other)) and the user's mask, whichever is higher.
    no_land: Vec<f32>,
    mask: Option<Vec<f32>>,
}

fn expect(m: &Model, task: Task, what: &str) -> Result<()> {
    if m.meta.task != task || !crate::frame::takes_rgb8(&m.meta) {
        return Err(Error::InvalidArgument(format!(
            "{what}: expected a {} model on RGB frames, found a {} model on '{}'",
            task.name(),
            m.meta.task.name(),
            m.meta.inputs_string()
        )));
    }
    Ok(())
}

impl Pipeline {
    /// Builds the engines (on one backend) and the lander and tracker at the engines' size.
    pub fn new(models: Models<'_>, config: &PipelineConfig) -> Result<Pipeline> {
        expect(models.hvo, Task::Hvo, "the HVO model")?;
        if let Some(d) = models.depth {
            expect(d, Task::Depth, "the depth model")?;
        }
        if let Some(z) = models.hazard {
            expect(z, Task::Hazard, "the hazard model")?;
        }
        let c = &config.engine;
        let (h, w) = (c.height, c.width);
        let one = EngineConfig { batch: 1, ..c.clone() };
        let hvo = Engine::new(models.hvo, &EngineConfig { softmax: true, ..one.clone() })?;
        let depth = models
            .depth
            .map(|m| -> Result<(Engine, f32)> {
                Ok((Engine::new(m, &EngineConfig { softmax: false, ..one.clone() })?, m.meta.depth_scale.unwrap_or(1.0)))
            })
            .transpose()?;
        let hazard = models.hazard.map(|m| Engine::new(m, &EngineConfig { softmax: true, ..one.clone() })).transpose()?;
        let n = h * w;
        let buf = |len: usize, what: &str| crate::alloc::zeroed(len, what);
        Ok(Pipeline {
            lander: Lander::new(h, w, config.landing)?,
            tracker: LandingTracker::new(h, w, config.landing, config.tracker)?,
            size: (h, w),
            probs: buf(n * 3, "the pipeline's probabilities")?,
            depth_m: buf(if depth.is_some() { n } else { 0 }, "the pipeline's depth")?,
            hazard_probs: buf(if hazard.is_some() { n * 3 } else { 0 }, "the pipeline's hazard probabilities")?,
            no_land: buf(if hazard.is_some() { n } else { 0 }, "the pipeline's no-land map")?,
            mask: None,
            hvo,
            depth,
            hazard,
        })
    }

    /// A no-land mask in map pixels (`[H, W]`, values in \[0, 1\]: 1 forbidden), or None. It
    /// joins the hazard model's map (the higher wins) every frame from now on.
    pub fn set_no_land_mask(&mut self, mask: Option<Vec<f32>>) -> Result<()> {
        let (h, w) = self.size;
        if let Some(m) = &mask {
            if m.len() != h * w || m.iter().any(|v| !(0.0..=1.0).contains(v)) {
                return Err(Error::InvalidArgument(format!("no-land mask: expected {h}x{w} values in [0, 1], found {} values", m.len())));
            }
            if self.no_land.is_empty() {
                self.no_land = crate::alloc::zeroed(h * w, "the pipeline's no-land map")?;
            }
        }
        self.mask = mask;
        Ok(())
    }

    /// New landing parameters for the next frames (`top` cannot change).
    pub fn set_landing_params(&mut self, params: LandingParams) -> Result<()> {
        self.lander.set_params(params)?;
        self.tracker.set_landing_params(params)
    }

    /// The parameters sites are found with.
    pub fn landing_params(&self) -> &LandingParams {
        self.lander.params()
    }

    /// `(height, width)` of the maps.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// What the HVO engine runs on.
    pub fn device(&self) -> &str {
        self.hvo.device()
    }

    /// The engines' build warnings.
    pub fn warnings(&self) -> Vec<String> {
        let mut w = self.hvo.warnings().to_vec();
        w.extend(self.depth.iter().flat_map(|(e, _)| e.warnings().iter().cloned()));
        w.extend(self.hazard.iter().flat_map(|e| e.warnings().iter().cloned()));
        w
    }

    /// Whether the HVO model carries a calibrated out-of-domain guard.
    pub fn guarded(&self) -> bool {
        self.hvo.has_guard()
    }

    /// The last frame's HVO probabilities `[H, W, 3]`.
    pub fn probs(&self) -> &[f32] {
        &self.probs
    }

    /// The last frame's depth in metres (with a depth model).
    pub fn depth_m(&self) -> Option<&[f32]> {
        self.depth.as_ref().map(|_| &self.depth_m[..])
    }

    /// The last frame's P(no-land) (with a hazard model or a mask).
    pub fn no_land(&self) -> Option<&[f32]> {
        self.has_no_land().then_some(&self.no_land[..])
    }

    /// Whether a no-land map is made (a hazard model, a mask or both).
    fn has_no_land(&self) -> bool {
        self.hazard.is_some() || self.mask.is_some()
    }

    /// The tracker (counts, fused map).
    pub fn tracker(&self) -> &LandingTracker {
        &self.tracker
    }

    /// Forgets the tracks and the fused maps: the frames that come next do not continue the ones
    /// before (a video stream that stalled and came back).
    pub fn reset(&mut self) {
        self.tracker.reset();
    }

    /// Runs the nets on one RGB8 frame (`H` rows of `W * 3` bytes); the domain verdict and the
    /// model that gave it.
    fn infer(&mut self, rgb: &[u8]) -> Result<Verdict> {
        let w = self.size.1;
        let input = || Input::Rgb8 { data: rgb, row_stride: w * 3 };
        self.hvo.infer(input(), Output::F32(&mut self.probs))?;
        let mut domain = Verdict::of(Role::Hvo, &self.hvo);
        if let Some((e, scale)) = &mut self.depth {
            e.infer(input(), Output::F32(&mut self.depth_m))?;
            let s = *scale;
            self.depth_m.iter_mut().for_each(|d| *d *= s);
            domain = domain.worse(Verdict::of(Role::Depth, e));
        }
        if let Some(e) = &mut self.hazard {
            e.infer(input(), Output::F32(&mut self.hazard_probs))?;
            for (nl, p) in self.no_land.iter_mut().zip(self.hazard_probs.chunks_exact(3)) {
                // Not finite stays NaN: unknown, never safe.
                *nl = (1.0 - p[0]).clamp(0.0, 1.0);
                if !p[0].is_finite() {
                    *nl = f32::NAN;
                }
            }
            domain = domain.worse(Verdict::of(Role::Hazard, e));
        } else if self.mask.is_some() {
            self.no_land.fill(0.0);
        }
        if let Some(m) = &self.mask {
            for (nl, &v) in self.no_land.iter_mut().zip(m) {
                *nl = if nl.is_nan() { f32::NAN } else { nl.max(v) };
            }
        }
        Ok(domain)
    }

    /// The last frame's maps beside the lander and the tracker, borrowed apart (so that these can
    /// take the maps mutably borrowed themselves).
    fn parts(&mut self) -> (Maps<'_>, &mut Lander, &mut LandingTracker) {
        let (depth, no_land) = (self.depth.is_some(), self.has_no_land());
        let maps = Maps { probs: &self.probs, depth: depth.then_some(&self.depth_m[..]), no_land: no_land.then_some(&self.no_land[..]) };
        (maps, &mut self.lander, &mut self.tracker)
    }

    /// One frame of a sequence: the nets, then the tracker (or, out of the domain, no site and
    /// the tracks ended).
    pub fn run(&mut self, rgb: &[u8], camera: &Camera, motion: Motion) -> Result<Step<'_>> {
        let start = std::time::Instant::now();
        let (domain, refused_by) = self.infer(rgb)?.split();
        let infer_ms = start.elapsed().as_secs_f64() * 1e3;
        let start = std::time::Instant::now();
        let (maps, _, tracker) = self.parts();
        let sites = tracker.step(domain, &maps, camera, motion, Some(rgb))?;
        Ok(Step { sites, domain, refused_by, infer_ms, extract_ms: start.elapsed().as_secs_f64() * 1e3 })
    }

    /// One frame alone (no fusion): the nets, then the lander.
    pub fn extract(&mut self, rgb: &[u8], camera: &Camera) -> Result<Step<'_>> {
        let start = std::time::Instant::now();
        let (domain, refused_by) = self.infer(rgb)?.split();
        let infer_ms = start.elapsed().as_secs_f64() * 1e3;
        let start = std::time::Instant::now();
        let (maps, lander, _) = self.parts();
        let sites = if domain.is_some_and(|d| !d.in_domain) { lander.out_of_domain() } else { lander.extract_with(&maps, camera)? };
        Ok(Step { sites, domain, refused_by, infer_ms, extract_ms: start.elapsed().as_secs_f64() * 1e3 })
    }
}

/// A model's out-of-domain verdict on the frame (None: the model has no calibrated guard).
#[derive(Clone, Copy)]
struct Verdict(Option<(Role, Domain)>);

impl Verdict {
    fn of(role: Role, e: &Engine) -> Verdict {
        Verdict(e.domain().map(|d| (role, d[0])))
    }

    /// The verdict that refuses, of two: the first guarded one, unless only the later one
    /// refuses (so of two refusals the earlier model, in the order HVO, depth, hazard, is named).
    fn worse(self, b: Verdict) -> Verdict {
        match (self.0, b.0) {
            (Some((_, a)), Some((_, d))) if a.in_domain && !d.in_domain => b,
            (None, _) => b,
            _ => self,
        }
    }

    /// The verdict, and the model that refused (None when the frame is in every guarded model's domain).
    fn split(self) -> (Option<Domain>, Option<Role>) {
        (self.0.map(|(_, d)| d), self.0.and_then(|(r, d)| (!d.in_domain).then_some(r)))
    }
}

impl Pipeline {
    /// The maps of the last frame, as the lander took them.
    pub fn last_maps(&self) -> Maps<'_> {
        Maps { probs: &self.probs, depth: self.depth_m(), no_land: self.no_land() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn domain(in_domain: bool) -> Domain {
        Domain { score: 1.0, threshold: 2.0, in_domain, featureless: false, colourless: false, outlier: None, outlier_threshold: None }
    }

    /// Every pair of verdicts (in, out, no guard): a refusal wins over an acceptance and over no
    /// guard, the earlier of two refusals is named, an acceptance is named by nobody.
    #[test]
    fn the_refusing_verdict_wins_and_names_its_model() {
        let v = |r: Role, d: Option<bool>| Verdict(d.map(|i| (r, domain(i))));
        let cases = [None, Some(true), Some(false)];
        for a in cases {
            for b in cases {
                let (d, by) = v(Role::Hvo, a).worse(v(Role::Depth, b)).split();
                let want = match (a, b) {
                    (Some(false), _) => Some(Role::Hvo),
                    (_, Some(false)) => Some(Role::Depth),
                    _ => None,
                };
                assert_eq!(by, want, "{a:?} then {b:?}");
                let in_domain = if a.is_none() && b.is_none() { None } else { Some(want.is_none()) };
                assert_eq!(d.map(|d| d.in_domain), in_domain, "{a:?} then {b:?}");
            }
        }
        // Three models: the hazard model's refusal after two acceptances.
        let (_, by) = v(Role::Hvo, Some(true)).worse(v(Role::Depth, Some(true))).worse(v(Role::Hazard, Some(false))).split();
        assert_eq!(by, Some(Role::Hazard));
    }
}
