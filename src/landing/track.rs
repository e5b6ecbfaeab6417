//! Fusion over a sequence: per-pixel log-odds of P(H) (decayed, clamped, warped by the caller's
//! ego-motion, reset when the view changes), and site tracks with a confirmation count and
//! hysteresis. All buffers are made by [`LandingTracker::new`].

use super::extract::{cause, evidence_of, landable, with_no_land, Lander, Maps};
use super::geometry::{apply, ground_homography, inverse, M3};
use super::{Camera, FrameStatus, LandingParams, Sites};
use crate::threads::RowSlice;
use crate::{Error, Result};

/// Signature grid for detecting a change of view.
const SIG_H: usize = 24;
const SIG_W: usize = 32;
/// Most tracks kept.
const MAX_TRACKS: usize = 64;

/// How the fusion behaves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerParams {
    /// Factor on the accumulated log-odds per frame, in \[0, 1) (default 0.7): evidence older than a few
    /// frames fades (at 0.7 a steady P(H) of p fuses to logit(p) / 0.3).
    pub decay: f32,
    /// Clamp of the accumulated log-odds (default 4, i.e. P in 0.018..0.982), so a change shows within frames.
    pub max_log_odds: f32,
    /// Mean absolute change of the frame's 24x32 signature (luminance / 255 with RGB, else P(H))
    /// above which, without ego-motion, the view is taken as new: fusion and tracks reset (default 0.06;
    /// measured on synth frames: another scene 0.08-0.12, the same scene shifted 3 px 0.016, 10 px 0.045).
    pub reset_change: f32,
    /// Consecutive frames a site must be found in before it is confirmed (default 3).
    pub confirm_frames: u32,
    /// Frames a track may go unseen before it is dropped (default 1); it is dropped at once when the fused
    /// P(H) at its centre falls below the safe threshold.
    pub drop_misses: u32,
    /// Association gate: a site continues a track whose centre is within max(gate, track radius)
    /// pixels and whose radius is within a factor 2 (default 12).
    pub gate_px: f32,
    /// Hysteresis: the confirmed first choice stays first unless another confirmed site scores
    /// this fraction higher (default 0.15).
    pub switch_margin: f32,
}

impl Default for TrackerParams {
    fn default() -> Self {
        TrackerParams {
            decay: 0.7,
            max_log_odds: 4.0,
            reset_change: 0.06,
            confirm_frames: 3,
            drop_misses: 1,
            gate_px: 12.0,
            switch_margin: 0.15,
        }
    }
}

impl TrackerParams {
    fn check(&self) -> Result<()> {
        let ok = (0.0..1.0).contains(&self.decay)
            && self.max_log_odds.is_finite()
            && self.max_log_odds > 0.0
            && self.reset_change.is_finite()
            && self.reset_change >= 0.0
            && self.confirm_frames >= 1
            && self.gate_px.is_finite()
            && self.gate_px > 0.0
            && self.switch_margin.is_finite()
            && self.switch_margin >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "tracker parameters: expected decay in [0, 1), max_log_odds > 0, reset_change >= 0, confirm_frames >= 1, gate_px > 0, \
                 switch_margin >= 0, found {self:?}"
            )))
        }
    }
}

/// How the camera moved since the previous frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Motion {
    /// Unknown: the view is assumed still (hover, slow descent) unless the frames say otherwise.
    Unknown,
    /// A homography from the previous frame's continuous pixel coordinates to this frame's.
    Homography([[f64; 3]; 3]),
    /// From both frames' poses ([`super::Pose::position_m`] needed), for points on flat ground.
    Poses,
}

#[derive(Clone, Copy, Debug, Default)]
struct Track {
    id: u32,
    x: f32,
    y: f32,
    radius_px: f32,
    hits: u32,
    misses: u32,
    confirmed: bool,
    seen: bool,
    score: f32,
    /// Mean confidence over the current streak of frames.
    confidence: f32,
}

/// Fuses frames of one size into confirmed landing sites.
pub struct LandingTracker {
    lander: Lander,
    params: TrackerParams,
    log_odds: Vec<f32>,
    /// Fused log-odds of no-land, and whether a no-land map has come since the last reset.
    no_land_odds: Vec<f32>,
    no_land_seen: bool,
    warped: Vec<f32>,
    sig: Vec<f32>,
    prev_sig: Vec<f32>,
    tracks: Vec<Track>,
    next_id: u32,
    chosen: Option<u32>,
    prev_camera: Option<Camera>,
    frames: u64,
    resets: u64,
    out: Sites,
}

impl LandingTracker {
    /// A tracker for `height x width` maps.
    pub fn new(height: usize, width: usize, landing: LandingParams, params: TrackerParams) -> Result<LandingTracker> {
        params.check()?;
        let lander = Lander::new(height, width, landing)?;
        let n = height * width;
        Ok(LandingTracker {
            lander,
            params,
            log_odds: crate::alloc::filled(n, 0.0, "landing tracker log-odds")?,
            no_land_odds: crate::alloc::filled(n, 0.0, "landing tracker no-land log-odds")?,
            no_land_seen: false,
            warped: crate::alloc::filled(n, 0.0, "landing tracker warped map")?,
            sig: vec![0.0; SIG_H * SIG_W],
            prev_sig: vec![0.0; SIG_H * SIG_W],
            tracks: Vec::with_capacity(MAX_TRACKS),
            next_id: 0,
            chosen: None,
            prev_camera: None,
            frames: 0,
            resets: 0,
            out: Sites::with_capacity(landing.top),
        })
    }

    /// The landing parameters.
    pub fn landing_params(&self) -> &LandingParams {
        self.lander.params()
    }

    /// New landing parameters for the next frames ([`Lander::set_params`]).
    pub fn set_landing_params(&mut self, params: LandingParams) -> Result<()> {
        self.lander.set_params(params)
    }

    /// Frames seen, and how many of them reset the fusion (the first included).
    pub fn counts(&self) -> (u64, u64) {
        (self.frames, self.resets)
    }

    /// The fused P(H) map, `[H, W]`.
    pub fn fused(&self) -> &[f32] {
        self.lander.p_h()
    }

    /// A frame outside the model's domain (the engine's guard refused it): it cannot be judged,
    /// so it has no site, the tracks end (none is kept or confirmed through it) and the fusion
    /// starts afresh after it.
    pub fn out_of_domain(&mut self) -> &Sites {
        self.reset();
        self.frames += 1;
        self.resets += 1;
        self.out.sites.clear();
        self.out.status = FrameStatus::OutOfDomain;
        let (h, w) = self.lander.size();
        self.out.diagnosis = super::Diagnosis { pixels: (h * w) as u32, out_of_domain: (h * w) as u32, ..Default::default() };
        &self.out
    }

    /// Forgets everything (a new sequence).
    pub fn reset(&mut self) {
        self.log_odds.fill(0.0);
        self.no_land_odds.fill(0.0);
        self.no_land_seen = false;
        self.tracks.clear();
        self.chosen = None;
        self.prev_camera = None;
    }

    /// One frame: softmax probabilities `[H, W, 3]`, optional depth (metres), the camera, how it
    /// moved, and optionally the RGB8 frame `[H, W, 3]` (for detecting a change of view).
    pub fn update(&mut self, probs: &[f32], depth: Option<&[f32]>, camera: &Camera, motion: Motion, rgb: Option<&[u8]>) -> Result<&Sites> {
        self.update_with(&Maps { probs, depth, no_land: None }, camera, motion, rgb)
    }

    /// One frame with its out-of-domain verdict: refused (`in_domain` false), no site and every
    /// track ended ([`LandingTracker::out_of_domain`]); else [`LandingTracker::update_with`]. What
    /// the landing pipeline and C's `suav_lander_run_rgb8` do with a frame.
    pub fn step(
        &mut self,
        domain: Option<crate::guard::Domain>,
        maps: &Maps<'_>,
        camera: &Camera,
        motion: Motion,
        rgb: Option<&[u8]>,
    ) -> Result<&Sites> {
        if domain.is_some_and(|d| !d.in_domain) {
            return Ok(self.out_of_domain());
        }
        self.update_with(maps, camera, motion, rgb)
    }

    /// [`LandingTracker::update`] with every map a frame may have ([`Maps`]): a no-land map is
    /// fused over frames as P(H) is (a pixel is unsafe when this frame's or the fused P(no-land)
    /// exceeds the threshold: the current frame rules out at once, and a frame that misses the
    /// water does not make it landable).
    pub fn update_with(&mut self, maps: &Maps<'_>, camera: &Camera, motion: Motion, rgb: Option<&[u8]>) -> Result<&Sites> {
        let (h, w) = self.lander.size();
        let n = h * w;
        let (probs, depth) = (maps.probs, maps.depth);
        if let Some(rgb) = rgb {
            if rgb.len() != n * 3 {
                return Err(Error::InvalidArgument(format!(
                    "landing: expected a {h}x{w} RGB8 frame ({} bytes), found {}",
                    n * 3,
                    rgb.len()
                )));
            }
        }
        camera.check()?;
        // Refused before anything changes: a bad frame leaves the fusion as it was.
        maps.check(h, w)?;
        self.signature(probs, rgb, h, w);
        let homography = match motion {
            Motion::Unknown => None,
            Motion::Homography(m) => Some(Some(m)),
            Motion::Poses => Some(match (self.prev_camera, camera.intrinsics, camera.pose) {
                (Some(Camera { intrinsics: Some(ka), pose: Some(pa) }), Some(kb), Some(pb)) => ground_homography(&ka, &pa, &kb, &pb),
                _ => None,
            }),
        };
        let first = self.prev_camera.is_none() && self.frames == 0;
        let reset = match homography {
            None => first || self.change() > self.params.reset_change,
            // Motion given but not usable (first frame, no positions, singular): start afresh.
            Some(None) => true,
            Some(Some(m)) => !self.warp(&m, h, w),
        };
        if reset {
            self.log_odds.fill(0.0);
            self.no_land_odds.fill(0.0);
            self.no_land_seen = false;
            self.tracks.clear();
            self.chosen = None;
            self.resets += 1;
        }
        std::mem::swap(&mut self.sig, &mut self.prev_sig);
        self.prev_camera = Some(*camera);
        self.frames += 1;
        // Fuse, and hand the fused P(H) with this frame's own evidence and V mask to the lander:
        // fusion vouches for a pixel only where this frame does too, so an obstacle that appears
        // rules its pixels out at once, however long they were H before.
        let (decay, max) = (self.params.decay, self.params.max_log_odds);
        let (min_p, max_nl) = (self.lander.params().min_p_h, self.lander.params().max_no_land);
        let (mut log_odds, mut nl_odds) = (std::mem::take(&mut self.log_odds), std::mem::take(&mut self.no_land_odds));
        {
            let (rows, nl_rows) = (RowSlice::new(&mut log_odds), RowSlice::new(&mut nl_odds));
            let no_land = maps.no_land;
            self.no_land_seen |= no_land.is_some();
            let seen = self.no_land_seen;
            self.lander.fill_maps(&|y, p_h, now, ev, is_v| {
                // SAFETY: row y's job alone touches row y.
                let (l_row, nl_row) = unsafe { (rows.range(y * w, w), nl_rows.range(y * w, w)) };
                let pixels = probs[y * w * 3..(y + 1) * w * 3].chunks_exact(3).zip(l_row).zip(p_h).zip(now).zip(ev).zip(is_v);
                for (x, (((((p, l), ph), n), e), v)) in pixels.enumerate() {
                    (*e, *v) = evidence_of(p, min_p);
                    *n = if *e != cause::UNKNOWN { p[0] } else { 0.0 };
                    // A non-finite frame pixel is evidence of nothing safe: it pulls towards unsafe.
                    let q = if *e != cause::UNKNOWN { p[0].clamp(0.02, 0.98) } else { 0.02 };
                    *l = (decay * *l + (q / (1.0 - q)).ln()).clamp(-max, max);
                    *ph = 1.0 / (1.0 + (-*l).exp());
                    // No-land: this frame's value, and the fusion of the frames so far.
                    let nl = &mut nl_row[x];
                    let now_nl = no_land.map(|m| m[y * w + x]);
                    *nl = match now_nl {
                        Some(v) if v.is_finite() => {
                            (decay * *nl + (v.clamp(0.02, 0.98) / (1.0 - v.clamp(0.02, 0.98))).ln()).clamp(-max, max)
                        }
                        // Unknown pulls towards no-land; no map this frame leaves only the decay.
                        Some(_) => (decay * *nl + (0.98f32 / 0.02).ln()).clamp(-max, max),
                        None => decay * *nl,
                    };
                    // Ruled out by this frame's value or by the fusion's (once any no-land map
                    // has come since the last reset: before, its even odds are no evidence).
                    let fused_nl = if seen { 1.0 / (1.0 + (-*nl).exp()) } else { 0.0 };
                    let value = match now_nl {
                        Some(c) if !c.is_finite() => f32::NAN,
                        Some(c) => c.max(fused_nl),
                        None => fused_nl,
                    };
                    (*e, *v) = with_no_land(*e, *v, value, max_nl);
                    // The confidence's P(H and landable): this frame's no-land value, as the
                    // single-frame lander takes it (the fusion rules out; it does not vouch).
                    if let Some(c) = now_nl {
                        *n *= landable(c);
                    }
                }
            });
        }
        (self.log_odds, self.no_land_odds) = (log_odds, nl_odds);
        let sites = self.lander.run(depth, camera)?;
        self.out.sites.clear();
        self.out.sites.extend_from_slice(&sites.sites);
        self.out.diagnosis = sites.diagnosis;
        self.associate();
        Ok(&self.out)
    }

    fn signature(&mut self, probs: &[f32], rgb: Option<&[u8]>, h: usize, w: usize) {
        self.sig.fill(0.0);
        let (gh, gw) = (SIG_H.min(h), SIG_W.min(w));
        for y in 0..h {
            let row = &mut self.sig[(y * gh / h) * SIG_W..][..gw];
            // Cell cx = floor(x gw / w), stepped instead of divided per pixel: it moves on when
            // x reaches ceil((cx + 1) w / gw).
            let (mut cx, mut next) = (0, w.div_ceil(gw));
            for x in 0..w {
                while x >= next {
                    cx += 1;
                    next = ((cx + 1) * w).div_ceil(gw);
                }
                let i = y * w + x;
                row[cx] += match rgb {
                    Some(rgb) => (0.299 * rgb[3 * i] as f32 + 0.587 * rgb[3 * i + 1] as f32 + 0.114 * rgb[3 * i + 2] as f32) / 255.0,
                    None if probs[3 * i].is_finite() => probs[3 * i],
                    None => 0.0,
                };
            }
        }
        for cy in 0..gh {
            let rows = (cy + 1) * h / gh - cy * h / gh;
            for cx in 0..gw {
                let cols = (cx + 1) * w / gw - cx * w / gw;
                self.sig[cy * SIG_W + cx] /= (rows * cols).max(1) as f32;
            }
        }
    }

    fn change(&self) -> f32 {
        let (gh, gw) = (SIG_H.min(self.lander.size().0), SIG_W.min(self.lander.size().1));
        let mut sum = 0.0;
        for cy in 0..gh {
            for cx in 0..gw {
                sum += (self.sig[cy * SIG_W + cx] - self.prev_sig[cy * SIG_W + cx]).abs();
            }
        }
        sum / (gh * gw) as f32
    }

    /// Warps the accumulated log-odds and the tracks by `m` (previous -> this frame); false when
    /// `m` cannot be inverted.
    fn warp(&mut self, m: &M3, h: usize, w: usize) -> bool {
        let Some(inv) = inverse(m) else { return false };
        if m.iter().flatten().any(|v| !v.is_finite()) {
            return false;
        }
        for map in [&mut self.log_odds, &mut self.no_land_odds] {
            for y in 0..h {
                for x in 0..w {
                    let s = apply(&inv, [x as f64 + 0.5, y as f64 + 0.5, 1.0]);
                    let (sx, sy) = (s[0] / s[2], s[1] / s[2]);
                    // Nearest sample; what came into view is unknown (log-odds 0).
                    self.warped[y * w + x] = if s[2] > 0.0 && sx >= 0.0 && sy >= 0.0 && sx < w as f64 && sy < h as f64 {
                        map[sy as usize * w + sx as usize]
                    } else {
                        0.0
                    };
                }
            }
            std::mem::swap(map, &mut self.warped);
        }
        self.tracks.retain_mut(|t| {
            let p = apply(m, [t.x as f64, t.y as f64, 1.0]);
            if p[2] <= 0.0 {
                return false;
            }
            t.x = (p[0] / p[2]) as f32;
            t.y = (p[1] / p[2]) as f32;
            t.x.is_finite() && t.y.is_finite() && t.x >= 0.0 && t.y >= 0.0 && t.x < w as f32 && t.y < h as f32
        });
        true
    }

    fn associate(&mut self) {
        let p = self.params;
        for t in self.tracks.iter_mut() {
            t.seen = false;
        }
        // Greedy: sites in score order take their nearest free track in the gate.
        for s in self.out.sites.iter_mut() {
            let mut best: Option<(f32, usize)> = None;
            for (k, t) in self.tracks.iter().enumerate() {
                if t.seen {
                    continue;
                }
                let d = (t.x - s.x).hypot(t.y - s.y);
                let ratio = s.radius_px.max(1e-3) / t.radius_px.max(1e-3);
                if d <= p.gate_px.max(t.radius_px) && (0.5..=2.0).contains(&ratio) && best.is_none_or(|(bd, _)| d < bd) {
                    best = Some((d, k));
                }
            }
            let k = match best {
                Some((_, k)) => k,
                None if self.tracks.len() < MAX_TRACKS => {
                    self.tracks.push(Track { id: self.next_id, ..Default::default() });
                    self.next_id = self.next_id.wrapping_add(1);
                    self.tracks.len() - 1
                }
                None => continue,
            };
            let t = &mut self.tracks[k];
            t.x = s.x;
            t.y = s.y;
            t.radius_px = s.radius_px;
            t.hits += 1;
            t.misses = 0;
            t.seen = true;
            t.score = s.score;
            // The streak's mean confidence, never above this frame's: steady evidence holds it,
            // a bad frame lowers it at once, and it does not climb to a constant with the frames.
            t.confidence += (s.confidence - t.confidence) / t.hits as f32;
            s.confidence = s.confidence.min(t.confidence);
            t.confirmed |= t.hits >= p.confirm_frames;
            s.track = Some(t.id);
            s.frames = t.hits;
        }
        let lander = &self.lander;
        self.tracks.retain_mut(|t| {
            if t.seen {
                return true;
            }
            // Unseen: the streak ends (confirmation needs consecutive frames); an area that turned
            // unsafe, in the fusion or in this frame's own map, drops the track at once.
            t.misses += 1;
            t.hits = 0;
            t.confidence = 0.0;
            t.confirmed = false;
            t.misses <= p.drop_misses && lander.safe_at(t.x, t.y)
        });
        // Order: score, except that the confirmed first choice keeps its place unless beaten by margin.
        let confirmed =
            |id: Option<u32>, tracks: &[Track]| id.and_then(|id| tracks.iter().find(|t| t.id == id)).is_some_and(|t| t.confirmed);
        let sites = &mut self.out.sites;
        sites.sort_unstable_by(|a, b| {
            let (ca, cb) = (confirmed(a.track, &self.tracks), confirmed(b.track, &self.tracks));
            cb.cmp(&ca).then(b.score.total_cmp(&a.score))
        });
        if let Some(chosen) = self.chosen {
            if let Some(k) = sites.iter().position(|s| s.track == Some(chosen)) {
                let kept = sites[k];
                let beaten = sites[0].track != Some(chosen) && sites[0].score > kept.score * (1.0 + p.switch_margin);
                if confirmed(Some(chosen), &self.tracks) && !beaten {
                    sites[..=k].rotate_right(1);
                }
            }
        }
        for (r, s) in sites.iter_mut().enumerate() {
            s.rank = r as u32;
        }
        let first_confirmed = sites.first().is_some_and(|s| confirmed(s.track, &self.tracks));
        self.chosen = if first_confirmed { sites[0].track } else { None };
        self.out.status = match (sites.is_empty(), first_confirmed) {
            (true, _) => FrameStatus::NoSite,
            (false, true) => FrameStatus::Confirmed,
            (false, false) => FrameStatus::Candidate,
        };
    }
}
