//! Per-frame extraction: safe mask, distance transforms, candidate scores, greedy non-maximum
//! suppression with an exact metric check of each pick. Every buffer is made by [`Lander::new`];
//! a frame allocates nothing, and its time is bounded by O(pixels x tries) whatever the map.

use super::diagnosis::Diagnosis;
use super::edt::{Edt, Envelope};
use super::geometry::{cross, depth_scale_to_pose, dot, flat_ground_depth, inverse, norm, sub, V3};
use super::{Camera, FrameStatus, LandingParams, Site, Sites};
use crate::threads::{RowPool, RowSlice};
use crate::{Error, Result};
use std::sync::{Mutex, MutexGuard};

/// Side of the blocks whose best candidate is kept (so each pick scans blocks, not pixels).
const BLOCK: usize = 16;
/// Largest window (pixels from the centre) scanned for a site's metric clearance.
const WINDOW: usize = 96;
/// Largest map side.
pub const MAX_SIDE: usize = 4096;
/// Most pixels sampled over a site's disc for its statistics and plane.
const DISC_SAMPLES: usize = 1024;
/// Pixels either side used for a depth normal.
const NORMAL_STEP: usize = 2;
/// Side of the cells a site's confidence multiplies over, pixels (see `Lander::disc`).
pub const CONFIDENCE_CELL_PX: usize = 4;
/// Most cells a disc is cut into: a disc sampled at most DISC_SAMPLES times has fewer.
const MAX_CELLS: usize = 2048;
/// Beyond this distance along its ray a pixel's flat ground is too far to judge (a pose's
/// horizon), metres: never safe, whatever the net says.
pub const MAX_GROUND_RANGE_M: f32 = 2000.0;

/// Most threads [`Lander::new`] takes: a 240x320 frame's rows are too little work for more.
pub const DEFAULT_MAX_THREADS: usize = 4;

/// Finds landing sites on maps of one size; made once, run every frame.
pub struct Lander {
    height: usize,
    width: usize,
    params: LandingParams,
    /// P(H) per pixel: this frame's, or fused over frames by the tracker.
    p_h: Vec<f32>,
    /// This frame's own P(H) (the same as `p_h` for a single frame): what a site's confidence is
    /// computed from, since the fusion's clamped log-odds saturate at a constant.
    p_now: Vec<f32>,
    /// Whether this frame's own evidence rules each pixel out, and why ([`cause`]): fusion may
    /// vouch for a pixel only where the current frame does too.
    evidence: Vec<u8>,
    is_v: Vec<bool>,
    safe: Vec<bool>,
    /// Whether a site may be centred on the pixel: its ground is fine enough (`Lander::coarse`).
    fine: Vec<bool>,
    /// Depth along the optical axis per pixel (NaN: unknown).
    z: Vec<f32>,
    /// Scratch of `depth_scale_to_pose`, one value per pixel.
    ratios: Vec<f32>,
    /// The ray through each column's and each row's pixel centres: x / z and y / z.
    ray_u: Vec<f32>,
    ray_v: Vec<f32>,
    clear: Vec<f32>,
    /// Rows of `clear` computed this frame (candidates use even rows; others on demand).
    clear_row: Vec<bool>,
    /// Distance to V on the half-resolution grid (a cell is V when any of its 2x2 pixels is), in cells.
    dist_v_half: Vec<f32>,
    /// Prefix sums of P(H), `(height + 1) x (width + 1)`.
    integral: Vec<f64>,
    score: Vec<f32>,
    block_best: Vec<(f32, u32)>,
    edt: Edt,
    edt_half: Edt,
    /// Threads for the transforms and the scores (made once; a frame only hands them rows).
    pool: RowPool,
    /// Row-pass scratch, one per pool thread (each locked by its own thread only: never waits).
    envelopes: Vec<Mutex<Envelope>>,
    out: Sites,
}

/// What [`Lander::fill_maps`] runs for each row: `(y, fused P(H) row, this frame's P(H) row,
/// evidence row, V-mask row)`.
pub(crate) type RowFill<'a> = dyn Fn(usize, &mut [f32], &mut [f32], &mut [u8], &mut [bool]) + Sync + 'a;

/// Why a frame's own evidence rules a pixel out; [`cause::OK`] when it does not.
pub(crate) mod cause {
    /// This frame says nothing against the pixel.
    pub const OK: u8 = 0;
    /// Its probabilities are not finite: nothing is known.
    pub const UNKNOWN: u8 = 1;
    /// Its P(H) in this frame is below the threshold.
    pub const LOW_P_H: u8 = 2;
    /// Its class in this frame (argmax) is not H: a pixel the net calls V or O is never safe,
    /// whatever the threshold (a `min_p_h` below 0.5 must not make a V pixel landable).
    pub const NOT_H: u8 = 3;
    /// A no-land map rules it out (this frame's, or the fusion of the frames before).
    pub const NO_LAND: u8 = 4;
}

/// Largest distance of a pixel's three probabilities' sum from 1 (f16 storage of a softmax, and
/// a caller's own rounding, stay far inside it; logits and unnormalised scores do not).
pub const PROB_SUM_TOLERANCE: f32 = 0.01;

/// Refuses what is not a probability map: a finite value outside \[0, 1\] or a pixel whose three
/// finite values do not sum to 1 within [`PROB_SUM_TOLERANCE`] (logits, scores, two maps added).
/// A pixel with a non-finite value is allowed: it is unknown, and never safe.
pub(crate) fn check_probabilities(probs: &[f32], width: usize) -> Result<()> {
    // One branch-free pass; the pixel is found only when something is wrong.
    let bad = |p: &[f32]| {
        let finite = p[0].is_finite() & p[1].is_finite() & p[2].is_finite();
        let in_range = (p[0] >= 0.0) & (p[0] <= 1.0) & (p[1] >= 0.0) & (p[1] <= 1.0) & (p[2] >= 0.0) & (p[2] <= 1.0);
        finite & !(in_range & ((p[0] + p[1] + p[2] - 1.0).abs() <= PROB_SUM_TOLERANCE))
    };
    if !probs.chunks_exact(3).fold(false, |any, p| any | bad(p)) {
        return Ok(());
    }
    let i = probs.chunks_exact(3).position(bad).unwrap_or(0);
    let p = &probs[i * 3..i * 3 + 3];
    Err(Error::InvalidArgument(format!(
        "landing: expected probabilities (each in [0, 1], a pixel's H, V, O summing to 1 within {PROB_SUM_TOLERANCE}), found [{}, {}, {}] at pixel ({}, {}): \
         logits or scores? Run the engine with softmax (EngineConfig::softmax, suav_lander_run_rgb8 in C)",
        p[0],
        p[1],
        p[2],
        i % width.max(1),
        i / width.max(1)
    )))
}

/// What one frame gives the lander.
#[derive(Clone, Copy, Debug)]
pub struct Maps<'a> {
    /// Softmax probabilities `[H, W, 3]` (H, V, O).
    pub probs: &'a [f32],
    /// Depth along the optical axis `[H, W]`, metres.
    pub depth: Option<&'a [f32]>,
    /// P(no-land) `[H, W]` in \[0, 1\] (water, a road, a user's forbidden area...).
    pub no_land: Option<&'a [f32]>,
}

impl Maps<'_> {
    /// Lengths and probability rules (depth is checked with the camera).
    pub(crate) fn check(&self, h: usize, w: usize) -> Result<()> {
        let n = h * w;
        if self.probs.len() != n * 3 {
            return Err(Error::InvalidArgument(format!(
                "landing: expected {} probabilities ({h}x{w}x3), found {}",
                n * 3,
                self.probs.len()
            )));
        }
        check_probabilities(self.probs, w)?;
        if let Some(nl) = self.no_land {
            if nl.len() != n {
                return Err(Error::InvalidArgument(format!("landing: expected a {h}x{w} no-land map ({n} values), found {}", nl.len())));
            }
            if let Some(i) = nl.iter().position(|v| v.is_finite() && !(0.0..=1.0).contains(v)) {
                return Err(Error::InvalidArgument(format!(
                    "landing: expected no-land probabilities in [0, 1], found {} at pixel ({}, {})",
                    nl[i],
                    i % w,
                    i / w
                )));
            }
        }
        Ok(())
    }
}

/// This frame's evidence with its no-land value: a pixel over the threshold is ruled out and
/// counts as an obstacle (distance to V); a non-finite value is unknown.
#[inline]
pub(crate) fn with_no_land(ev: u8, is_v: bool, nl: f32, max: f32) -> (u8, bool) {
    if !nl.is_finite() {
        return (if ev == cause::OK { cause::UNKNOWN } else { ev }, is_v);
    }
    if nl > max {
        return (if ev == cause::OK { cause::NO_LAND } else { ev }, true);
    }
    (ev, is_v)
}

/// P(landable) of a no-land value: `1 - P(no-land)`, 0 when it is not finite (nothing known).
#[inline]
pub(crate) fn landable(nl: f32) -> f32 {
    if nl.is_finite() {
        1.0 - nl.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// This frame's evidence at one pixel of probabilities `p` (H, V, O): `(cause, is V)`.
#[inline]
pub(crate) fn evidence_of(p: &[f32], min_p_h: f32) -> (u8, bool) {
    if !(p[0].is_finite() & p[1].is_finite() & p[2].is_finite()) {
        return (cause::UNKNOWN, false);
    }
    let is_v = (p[1] > p[0]) & (p[1] > p[2]);
    let c = if p[0] < min_p_h {
        cause::LOW_P_H
    } else if !((p[0] > p[1]) & (p[0] > p[2])) {
        cause::NOT_H
    } else {
        cause::OK
    };
    (c, is_v)
}

/// Locks a mutex that is never contended (one per thread or per job); a poisoned one (a panic
/// elsewhere) is still usable, its data being rewritten every frame.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Per-frame geometry.
#[derive(Clone, Copy)]
struct Frame {
    metric: bool,
    /// The clearance a site needs, metres: the radius, plus the flat-ground margin without depth.
    required_m: f32,
    depth: bool,
    up: Option<V3>,
    /// Up from the pose (not estimated from depth), and the pose's altitude: the horizon.
    pose_up: Option<V3>,
    altitude: Option<f32>,
    k: Option<super::Intrinsics>,
    /// The factor the depth was multiplied by to agree with the pose (at most 1), when judged.
    depth_scale: Option<f32>,
}

impl Lander {
    /// A lander for `height x width` maps, on up to [`DEFAULT_MAX_THREADS`] threads (as many as
    /// the machine has).
    pub fn new(height: usize, width: usize, params: LandingParams) -> Result<Lander> {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(DEFAULT_MAX_THREADS);
        Lander::with_threads(height, width, params, threads)
    }

    /// A lander on `threads` threads in all, the caller's included (1: all on the caller's). The
    /// sites do not depend on the thread count.
    pub fn with_threads(height: usize, width: usize, params: LandingParams, threads: usize) -> Result<Lander> {
        params.check()?;
        if threads == 0 || threads > 64 {
            return Err(Error::InvalidArgument(format!("landing: expected 1..=64 threads, found {threads}")));
        }
        if height == 0 || width == 0 || height > MAX_SIDE || width > MAX_SIDE {
            return Err(Error::InvalidArgument(format!("landing map: expected 1..={MAX_SIDE} rows and columns, found {height}x{width}")));
        }
        let n = height * width;
        let blocks = height.div_ceil(BLOCK) * width.div_ceil(BLOCK);
        // Fallible allocation: a size the allocator refuses is an error, not an abort.
        let buf = |len: usize, what: &str| crate::alloc::filled(len, 0.0f32, &format!("landing map {height}x{width}: {what}"));
        let flags = |len: usize, what: &str| crate::alloc::filled(len, false, &format!("landing map {height}x{width}: {what}"));
        Ok(Lander {
            height,
            width,
            params,
            p_h: buf(n, "P(H)")?,
            p_now: buf(n, "P(H) of the frame")?,
            evidence: crate::alloc::filled(n, cause::UNKNOWN, &format!("landing map {height}x{width}: evidence"))?,
            is_v: flags(n, "V mask")?,
            safe: flags(n, "safe mask")?,
            fine: flags(n, "fine-ground mask")?,
            z: crate::alloc::filled(n, f32::NAN, "landing depth")?,
            ratios: buf(n, "depth-to-pose ratios")?,
            ray_u: buf(width, "rays")?,
            ray_v: buf(height, "rays")?,
            clear: buf(n, "clearance")?,
            clear_row: flags(height, "clearance rows")?,
            dist_v_half: buf(height.div_ceil(2) * width.div_ceil(2), "distance to V")?,
            integral: crate::alloc::filled((height + 1) * (width + 1), 0.0f64, "P(H) prefix sums")?,
            score: crate::alloc::filled(n, f32::NEG_INFINITY, "candidate scores")?,
            block_best: crate::alloc::filled(blocks, (f32::NEG_INFINITY, 0), "block maxima")?,
            edt: Edt::new(height, width)?,
            edt_half: Edt::new(height.div_ceil(2), width.div_ceil(2))?,
            pool: RowPool::new(threads),
            envelopes: (0..threads).map(|_| Envelope::new(width).map(Mutex::new)).collect::<Result<_>>()?,
            out: Sites::with_capacity(params.top),
        })
    }

    /// Threads in all, the caller's included.
    pub fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// The parameters.
    pub fn params(&self) -> &LandingParams {
        &self.params
    }

    /// New parameters for the next frames (e.g. `min_radius_px` counted in the pixels of a frame
    /// that was resized); `top` cannot change (the sites' buffer was made for it).
    pub fn set_params(&mut self, params: LandingParams) -> Result<()> {
        params.check()?;
        if params.top != self.params.top {
            return Err(Error::InvalidArgument(format!(
                "landing: top cannot change after the lander is made ({} -> {})",
                self.params.top, params.top
            )));
        }
        self.params = params;
        Ok(())
    }

    /// `(height, width)`.
    pub fn size(&self) -> (usize, usize) {
        (self.height, self.width)
    }

    /// Sites from softmax probabilities `[H, W, 3]` (H, V, O), an optional depth map `[H, W]` in
    /// metres along the optical axis, and the camera. A pixel whose probabilities are not finite
    /// is unsafe (so a poisoned engine output gives no site); values that are not probabilities
    /// (logits: outside \[0, 1\], or not summing to 1) are an error. A pixel is safe only when its
    /// class is H and its P(H) is at least `min_p_h`.
    pub fn extract(&mut self, probs: &[f32], depth: Option<&[f32]>, camera: &Camera) -> Result<&Sites> {
        self.extract_with(&Maps { probs, depth, no_land: None }, camera)
    }

    /// [`Lander::extract`] with every map a frame may have: also a no-land probability per pixel
    /// (from a hazard model, or a caller's own semantic net or mask): a pixel whose P(no-land)
    /// exceeds [`LandingParams::max_no_land`] is unsafe exactly as a V pixel is (clearance is
    /// measured to it and a site never holds it); a non-finite one is unknown, never safe.
    pub fn extract_with(&mut self, maps: &Maps<'_>, camera: &Camera) -> Result<&Sites> {
        maps.check(self.height, self.width)?;
        let (min_p, max_nl) = (self.params.min_p_h, self.params.max_no_land);
        let n = self.height * self.width;
        for i in 0..n {
            let p = &maps.probs[i * 3..i * 3 + 3];
            let (mut ev, mut v) = evidence_of(p, min_p);
            if let Some(nl) = maps.no_land {
                (ev, v) = with_no_land(ev, v, nl[i], max_nl);
            }
            (self.evidence[i], self.is_v[i]) = (ev, v);
            self.p_h[i] = if ev == cause::UNKNOWN { 0.0 } else { p[0] };
            // What the confidence multiplies: P(H and landable) = P(H) (1 - P(no-land)).
            self.p_now[i] = self.p_h[i] * maps.no_land.map_or(1.0, |nl| landable(nl[i]));
        }
        self.run(maps.depth, camera)
    }

    /// A frame outside the model's domain (the engine's guard refused it): no site, status
    /// [`FrameStatus::OutOfDomain`], and the diagnosis says so.
    pub fn out_of_domain(&mut self) -> &Sites {
        self.out.sites.clear();
        self.out.status = FrameStatus::OutOfDomain;
        let n = (self.height * self.width) as u32;
        self.out.diagnosis = Diagnosis { pixels: n, out_of_domain: n, ..Default::default() };
        &self.out
    }

    /// The P(H) map the last sites were found on.
    pub(crate) fn p_h(&self) -> &[f32] {
        &self.p_h
    }

    /// Whether pixel (x, y) was safe in the last frame's mask (false outside the map).
    pub(crate) fn safe_at(&self, x: f32, y: f32) -> bool {
        let ok = x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height;
        ok && self.safe[y as usize * self.width + x as usize]
    }

    /// Fills the P(H) map, this frame's evidence and the V mask row by row over the lander's
    /// threads: `fill(y, p_h, evidence, is_v)` for each row `y` (what the tracker fuses; then
    /// [`Lander::run`]).
    pub(crate) fn fill_maps(&mut self, fill: &RowFill<'_>) {
        let w = self.width;
        let (mut p_h, mut now, mut ev, mut is_v) = (
            std::mem::take(&mut self.p_h),
            std::mem::take(&mut self.p_now),
            std::mem::take(&mut self.evidence),
            std::mem::take(&mut self.is_v),
        );
        {
            let rows = (RowSlice::new(&mut p_h), RowSlice::new(&mut now), RowSlice::new(&mut ev), RowSlice::new(&mut is_v));
            // SAFETY: row y's job alone touches row y.
            self.pool.for_each_row(self.height, &|y| unsafe {
                fill(y, rows.0.range(y * w, w), rows.1.range(y * w, w), rows.2.range(y * w, w), rows.3.range(y * w, w))
            });
        }
        (self.p_h, self.p_now, self.evidence, self.is_v) = (p_h, now, ev, is_v);
    }

    pub(crate) fn run(&mut self, depth: Option<&[f32]>, camera: &Camera) -> Result<&Sites> {
        camera.check()?;
        let (h, w) = (self.height, self.width);
        if let Some(d) = depth {
            if d.len() != h * w {
                return Err(Error::InvalidArgument(format!("landing: expected a {h}x{w} depth map ({} values), found {}", h * w, d.len())));
            }
            if camera.intrinsics.is_none() {
                return Err(Error::InvalidArgument("landing: a depth map needs the camera intrinsics (fx, fy, cx, cy)".into()));
            }
        }
        let frame = self.geometry(depth, camera);
        self.out.diagnosis = Diagnosis {
            pixels: (h * w) as u32,
            metric: frame.metric,
            required: if frame.metric { frame.required_m } else { self.params.radius_px },
            min_confidence: self.params.min_confidence,
            min_disc_px: self.params.min_disc_px,
            depth_scale: frame.depth_scale,
            ..Default::default()
        };
        self.mask(&frame);
        self.coarse(&frame);
        self.transforms();
        self.scores(&frame);
        self.pick(&frame);
        Ok(&self.out)
    }

    /// The column passes of the clearance transform (distance to unsafe) and of the half-resolution
    /// distance to V, the latter's rows, and the P(H) prefix sums: two jobs, one per thread when
    /// there are two. The clearance's rows run with the scores ([`Lander::scores`]).
    fn transforms(&mut self) {
        // The outputs are moved out for the jobs (an empty Vec allocates nothing) so that the
        // inputs can be shared; each job locks its own mutex, so none ever waits.
        let mut edt = std::mem::take(&mut self.edt);
        let mut half = (std::mem::take(&mut self.edt_half), std::mem::take(&mut self.dist_v_half), std::mem::take(&mut self.integral));
        {
            let me = &*self;
            let (h, w, hw) = (me.height, me.width, me.width.div_ceil(2));
            // Distance to V only ranks candidates (a site's own is measured exactly): half
            // resolution, a cell being V when any of its 2x2 pixels is.
            let v_cell = |c: usize| {
                let (y, x) = (c / hw * 2, c % hw * 2);
                let is_v = &me.is_v;
                is_v[y * w + x]
                    || (x + 1 < w && is_v[y * w + x + 1])
                    || (y + 1 < h && (is_v[(y + 1) * w + x] || (x + 1 < w && is_v[(y + 1) * w + x + 1])))
            };
            let (first, second) = (Mutex::new(&mut edt), Mutex::new(&mut half));
            me.pool.for_each_row(2, &|job| {
                if job == 0 {
                    lock(&first).columns(|i| !me.safe[i]);
                } else {
                    let (e, dist_v, integral) = &mut **lock(&second);
                    e.run(v_cell, dist_v);
                    me.integrate(integral);
                }
            });
        }
        self.edt = edt;
        (self.edt_half, self.dist_v_half, self.integral) = half;
        self.clear_row.iter_mut().enumerate().for_each(|(r, done)| *done = r % 2 == 0);
    }

    /// Depth per pixel and the up direction.
    fn geometry(&mut self, depth: Option<&[f32]>, camera: &Camera) -> Frame {
        let (h, w) = (self.height, self.width);
        let k = camera.intrinsics;
        if let Some(k) = k {
            for (x, u) in self.ray_u.iter_mut().enumerate() {
                *u = ((x as f64 + 0.5 - k.cx as f64) / k.fx as f64) as f32;
            }
            for (y, v) in self.ray_v.iter_mut().enumerate() {
                *v = ((y as f64 + 0.5 - k.cy as f64) / k.fy as f64) as f32;
            }
        }
        let pose_up = camera.pose.map(|p| p.up());
        match (depth, k, camera.pose) {
            (Some(d), _, _) => {
                for (z, &v) in self.z.iter_mut().zip(d) {
                    *z = if v.is_finite() && v > 0.0 { v } else { f32::NAN };
                }
            }
            (None, Some(_), Some(p)) => {
                // Flat ground `altitude` below: z = altitude / (-up . ray), linear in the ray.
                let up = p.up().map(|c| c as f32);
                for y in 0..h {
                    let base = up[1] * self.ray_v[y] + up[2];
                    for x in 0..w {
                        let down = -(up[0] * self.ray_u[x] + base);
                        self.z[y * w + x] = if down > 1e-6 { p.altitude_m / down } else { f32::NAN };
                    }
                }
            }
            _ => self.z.fill(f32::NAN),
        }
        // A depth model that sees one frame often cannot tell 40 m from 120 m (on world v2 test
        // the shipped one reads 1.5x long at 15-50 m and 0.56x short above 200 m, in the median:
        // docs/BENCHMARKS.md, "Depth and RGB + depth on world v2"), and overstated depth
        // overstates every clearance in metres. With a
        // pose, depth is scaled down to the flat ground below the camera where, over this frame's
        // candidate pixels (H by its own evidence), it runs longer in the median; never up, since
        // flat ground itself overstates metres wherever the ground rises towards the camera.
        let depth_scale = match (depth, k, camera.pose) {
            (Some(_), Some(_), Some(p)) => {
                // Over too few candidate pixels, over every pixel with a depth (V and O ones are
                // nearer than flat ground: they pull the factor up, towards no change).
                let evidence = &self.evidence;
                let (z, u, v, ratios) = (&self.z, &self.ray_u, &self.ray_v, &mut self.ratios);
                let s = depth_scale_to_pose(z, |i| evidence[i] == cause::OK, u, v, p.up(), p.altitude_m, MAX_GROUND_RANGE_M, ratios)
                    .or_else(|| depth_scale_to_pose(z, |_| true, u, v, p.up(), p.altitude_m, MAX_GROUND_RANGE_M, ratios))
                    .map(|s| s.min(1.0));
                if let Some(s) = s.filter(|&s| s < 1.0) {
                    self.z.iter_mut().for_each(|z| *z *= s);
                }
                s
            }
            _ => None,
        };
        let metric = k.is_some() && (depth.is_some() || camera.pose.is_some());
        // Without depth the metres come from flat ground below the pose, which overstates them
        // wherever the ground rises towards the camera: a site must clear the margin too.
        let required_m = self.params.radius_m * if depth.is_some() { 1.0 } else { 1.0 + self.params.flat_ground_margin };
        let mut frame = Frame {
            metric,
            required_m,
            depth: depth.is_some(),
            up: pose_up,
            pose_up,
            altitude: camera.pose.map(|p| p.altitude_m),
            k,
            depth_scale,
        };
        if frame.depth && frame.up.is_none() {
            frame.up = self.estimate_up(&frame);
        }
        frame
    }

    fn point(&self, frame: &Frame, x: usize, y: usize) -> Option<V3> {
        let z = self.z[y * self.width + x];
        frame.k?;
        (z.is_finite()).then(|| [(self.ray_u[x] * z) as f64, (self.ray_v[y] * z) as f64, z as f64])
    }

    /// A pixel's point in f32 (for the per-pixel slope test).
    fn point32(&self, x: usize, y: usize) -> [f32; 3] {
        let z = self.z[y * self.width + x];
        [self.ray_u[x] * z, self.ray_v[y] * z, z]
    }

    /// The depth surface's normal at a pixel, facing the camera.
    fn normal(&self, frame: &Frame, x: usize, y: usize) -> Option<V3> {
        let s = NORMAL_STEP;
        if x < s || y < s || x + s >= self.width || y + s >= self.height {
            return None;
        }
        let dx = sub(self.point(frame, x + s, y)?, self.point(frame, x - s, y)?);
        let dy = sub(self.point(frame, x, y + s)?, self.point(frame, x, y - s)?);
        let n = cross(dx, dy);
        let l = norm(n);
        (l > 0.0).then(|| {
            let n = [n[0] / l, n[1] / l, n[2] / l];
            // A surface seen from the camera faces it: against the ray, which has z > 0.
            if n[2] > 0.0 {
                [-n[0], -n[1], -n[2]]
            } else {
                n
            }
        })
    }

    /// Without a pose, up is the mean depth normal of the likely-horizontal pixels (H is horizontal
    /// by definition), sampled on a grid.
    fn estimate_up(&self, frame: &Frame) -> Option<V3> {
        let mut sum = [0.0; 3];
        let step = ((self.height * self.width) as f64 / 4096.0).sqrt().max(1.0) as usize;
        for y in (0..self.height).step_by(step) {
            for x in (0..self.width).step_by(step) {
                if self.p_h[y * self.width + x] >= self.params.min_p_h {
                    if let Some(n) = self.normal(frame, x, y) {
                        sum = [sum[0] + n[0], sum[1] + n[1], sum[2] + n[2]];
                    }
                }
            }
        }
        let l = norm(sum);
        (l > 0.0).then(|| [sum[0] / l, sum[1] / l, sum[2] / l])
    }

    /// The safe mask: this frame's evidence allows the pixel and its (fused) P(H) is high enough;
    /// with depth, also not too steep. Counts what ruled each pixel out into the diagnosis.
    fn mask(&mut self, frame: &Frame) {
        let min_p = self.params.min_p_h;
        let mut counts = [0u32; 5];
        let mut low_fused = 0u32;
        for ((safe, &p), &ev) in self.safe.iter_mut().zip(&self.p_h).zip(&self.evidence) {
            let fused_ok = p >= min_p;
            *safe = (ev == cause::OK) & fused_ok;
            counts[(ev as usize).min(4)] += 1;
            low_fused += u32::from((ev == cause::OK) & !fused_ok);
        }
        let d = &mut self.out.diagnosis;
        (d.unknown, d.low_p_h, d.not_h, d.no_land) = (
            counts[cause::UNKNOWN as usize],
            counts[cause::LOW_P_H as usize] + low_fused,
            counts[cause::NOT_H as usize],
            counts[cause::NO_LAND as usize],
        );
        d.safe = counts[cause::OK as usize] - low_fused;
        // With a pose: the horizon. A pixel whose ray does not meet the ground below the camera,
        // or meets it beyond MAX_GROUND_RANGE_M, is never safe (the sky, or ground too far to
        // judge), whatever the net says.
        if let (Some(up), Some(_), Some(alt)) = (frame.pose_up, frame.k, frame.altitude) {
            let up = up.map(|c| c as f32);
            let mut ruled = 0u32;
            let (w, h) = (self.width, self.height);
            for y in 0..h {
                let v = self.ray_v[y];
                for x in 0..w {
                    let i = y * w + x;
                    if !self.safe[i] {
                        continue;
                    }
                    if flat_ground_depth(up, alt, self.ray_u[x], v, MAX_GROUND_RANGE_M).is_none() {
                        self.safe[i] = false;
                        ruled += 1;
                    }
                }
            }
            let d = &mut self.out.diagnosis;
            (d.horizon, d.safe) = (ruled, d.safe - ruled);
        }
        if !frame.depth {
            return;
        }
        // With depth: the surface normal within max_slope of up; unknown depth or no up is unsafe.
        let Some(up) = frame.up.map(|u| u.map(|c| c as f32)) else {
            self.safe.fill(false);
            let d = &mut self.out.diagnosis;
            (d.steep, d.safe) = (d.safe, 0);
            return;
        };
        let w = self.width;
        let mut safe = std::mem::take(&mut self.safe);
        {
            let (me, rows) = (&*self, RowSlice::new(&mut safe));
            // SAFETY: row y's job alone touches row y.
            me.pool.for_each_row(me.height, &|y| me.slope_row(up, y, unsafe { rows.range(y * w, w) }));
        }
        self.safe = safe;
        let left = self.safe.iter().filter(|&&s| s).count() as u32;
        let d = &mut self.out.diagnosis;
        (d.steep, d.safe) = (d.safe - left, left);
    }

    /// With metres, no site is centred on a pixel whose ground is so far or oblique that the
    /// vehicle's own disc (`radius_m`) spans fewer than `min_disc_px` of its pixels, along their
    /// longer side on the ground: one pixel of the maps there averages more ground than the
    /// vehicle needs, so they cannot show that it fits. Such a pixel stays safe for the clearance
    /// of a site beside it (ruling it unsafe, as the horizon does, cut the clearance of right
    /// sites on the fine ground next to it: measured in docs/BENCHMARKS.md, "coarse ground").
    fn coarse(&mut self, frame: &Frame) {
        // Metres (which need the intrinsics) and a limit, or every safe pixel may hold a site.
        let Some(k) = frame.k.filter(|_| frame.metric && self.params.min_disc_px > 0.0) else {
            self.fine.fill(true);
            return;
        };
        // Fine when the pixel's ground size m x stretch (as `scale` gives it: m = z / fx, stretch
        // = min(|ray| / |up . ray|, 5)) is at most radius_m / min_disc_px; compared squared, in
        // f32, without a square root per pixel (this runs on every safe pixel of every frame).
        let w = self.width;
        let most = self.params.radius_m / self.params.min_disc_px;
        let up = frame.up.map(|u| u.map(|c| c as f32));
        let mut coarse = 0u32;
        for i in 0..self.safe.len() {
            let fine = self.safe[i] && {
                let m = self.z[i] / k.fx;
                let (u, v) = (self.ray_u[i % w], self.ray_v[i / w]);
                // NaN (no depth there: no evidence) fails every comparison.
                let capped = 5.0 * m <= most;
                match up {
                    Some(up) => {
                        let along = up[0] * u + up[1] * v + up[2];
                        capped || m * m * (u * u + v * v + 1.0) <= most * most * along * along
                    }
                    None => capped,
                }
            };
            self.fine[i] = fine;
            // A pixel without depth is unknown, not coarse.
            coarse += u32::from(self.safe[i] & !fine & self.z[i].is_finite());
        }
        self.out.diagnosis.coarse = coarse;
    }

    /// Marks unsafe the pixels of row `y` whose depth normal (the cross product of central
    /// differences, NORMAL_STEP pixels either side) is steeper than max_slope from `up`, or unknown.
    /// Compared squared, unnormalised: (up . n)^2 >= cos^2 |n|^2 with up . n > 0 (n facing the camera).
    fn slope_row(&self, up: [f32; 3], y: usize, safe: &mut [bool]) {
        let (h, w) = (self.height, self.width);
        let cos2 = ((self.params.max_pixel_slope_deg as f64).to_radians().cos().powi(2)) as f32;
        let s = NORMAL_STEP;
        for (x, safe) in safe.iter_mut().enumerate() {
            if !*safe {
                continue;
            }
            // Its own depth too: the normal below comes from neighbours two pixels away, which a
            // hole in the depth map up to three pixels wide leaves with depth.
            if x < s || y < s || x + s >= w || y + s >= h || !self.z[y * w + x].is_finite() {
                *safe = false;
                continue;
            }
            let (a, b, c, d) = (self.point32(x + s, y), self.point32(x - s, y), self.point32(x, y + s), self.point32(x, y - s));
            let dx = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
            let dy = [c[0] - d[0], c[1] - d[1], c[2] - d[2]];
            let mut n = [dx[1] * dy[2] - dx[2] * dy[1], dx[2] * dy[0] - dx[0] * dy[2], dx[0] * dy[1] - dx[1] * dy[0]];
            if n[2] > 0.0 {
                n = [-n[0], -n[1], -n[2]];
            }
            let along = up[0] * n[0] + up[1] * n[1] + up[2] * n[2];
            let n2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
            // NaN (unknown depth) fails the comparison: unsafe.
            *safe = along > 0.0 && along * along >= cos2 * n2;
        }
    }

    /// Prefix sums of P(H) into `integral`, `(height + 1) x (width + 1)`.
    fn integrate(&self, integral: &mut [f64]) {
        let (h, w) = (self.height, self.width);
        let iw = w + 1;
        for y in 0..h {
            let mut row = 0.0f64;
            for x in 0..w {
                row += self.p_h[y * w + x] as f64;
                integral[(y + 1) * iw + x + 1] = integral[y * iw + x + 1] + row;
            }
        }
    }

    /// Mean P(H) over the square of half-side `r` around (x, y), clipped to the frame.
    fn box_mean(&self, x: usize, y: usize, r: usize) -> f32 {
        let iw = self.width + 1;
        let (x0, y0) = (x.saturating_sub(r), y.saturating_sub(r));
        let (x1, y1) = ((x + r + 1).min(self.width), (y + r + 1).min(self.height));
        let s = self.integral[y1 * iw + x1] - self.integral[y0 * iw + x1] - self.integral[y1 * iw + x0] + self.integral[y0 * iw + x0];
        (s / ((x1 - x0) * (y1 - y0)) as f64) as f32
    }

    /// Metres per pixel across the image at a pixel (z / fx), and the largest stretch along it
    /// (1 / cos of the ray's incidence on the ground, at most 5; 5 without an up direction).
    fn scale(&self, frame: &Frame, x: usize, y: usize) -> Option<(f32, f32)> {
        let k = frame.k.filter(|_| frame.metric)?;
        let z = self.z[y * self.width + x];
        if !z.is_finite() {
            return None;
        }
        let stretch = match frame.up {
            Some(up) => {
                let r = [self.ray_u[x] as f64, self.ray_v[y] as f64, 1.0];
                (norm(r) / dot(up, r).abs().max(1e-9)).min(5.0) as f32
            }
            None => 5.0,
        };
        Some((z / k.fx, stretch))
    }

    /// The clearance's even rows (the transform's second pass) and the candidates' scores on
    /// them, row by row over the pool; then each block's best candidate.
    fn scores(&mut self, frame: &Frame) {
        let (h, w) = (self.height, self.width);
        let (mut clear, mut score) = (std::mem::take(&mut self.clear), std::mem::take(&mut self.score));
        {
            let me = &*self;
            let (clear_rows, score_rows) = (RowSlice::new(&mut clear), RowSlice::new(&mut score));
            me.pool.for_each_row_on(h.div_ceil(2), &|thread, j| {
                let y = 2 * j;
                // SAFETY: job j alone touches rows 2j and 2j + 1 of `clear` and `score`.
                let (c, s) = unsafe { (clear_rows.range(y * w, w), score_rows.range(y * w, ((h - y).min(2)) * w)) };
                me.edt.row_with(y, &mut lock(&me.envelopes[thread]), c);
                c.iter_mut().for_each(|v| *v = (*v - 0.5).max(0.0));
                // Odd rows hold no candidates.
                s[w..].fill(f32::NEG_INFINITY);
                me.score_row(frame, y, c, &mut s[..w]);
            });
        }
        (self.clear, self.score) = (clear, score);
        let bw = w.div_ceil(BLOCK);
        for b in 0..self.block_best.len() {
            self.block_best[b] = self.block_max(b % bw, b / bw);
        }
    }

    /// Scores of row `y`'s candidates into `score` from its clearance `clear`.
    fn score_row(&self, frame: &Frame, y: usize, clear: &[f32], score: &mut [f32]) {
        let (h, w) = (self.height, self.width);
        let p = self.params;
        let half_diag = ((h * h + w * w) as f32).sqrt() / 2.0;
        let dy = y as f32 + 0.5 - h as f32 / 2.0;
        score.fill(f32::NEG_INFINITY);
        // Candidates on every other row and column: a quarter of the work, centres within a pixel
        // of the best; each pick is then measured exactly at full resolution.
        for x in (0..w).step_by(2) {
            let c = clear[x];
            if !(self.safe[y * w + x] & self.fine[y * w + x]) {
                continue;
            }
            // (clearance, distance to V, required) in one unit; candidates by the optimistic bound.
            let (clear, dv, need) = if frame.metric {
                let Some((m, stretch)) = self.scale(frame, x, y) else { continue };
                if c * m * stretch * 1.25 < frame.required_m || c < p.min_radius_px {
                    continue;
                }
                (c * m, self.dist_v_est(x, y) * m, frame.required_m)
            } else {
                if c < p.radius_px {
                    continue;
                }
                (c, self.dist_v_est(x, y), p.radius_px)
            };
            let conf = self.box_mean(x, y, (c / std::f32::consts::SQRT_2).clamp(1.0, 32.0) as usize);
            let dx = x as f32 + 0.5 - w as f32 / 2.0;
            let centre = (dx * dx + dy * dy).sqrt() / half_diag;
            score[x] = score_of(&p, clear / need, conf, dv / need, centre);
        }
    }

    /// A lower bound on the distance in pixels from (x, y) to V, from the half-resolution map.
    fn dist_v_est(&self, x: usize, y: usize) -> f32 {
        (2.0 * self.dist_v_half[(y / 2) * self.width.div_ceil(2) + x / 2] - 1.5).max(0.0)
    }

    fn block_max(&self, bx: usize, by: usize) -> (f32, u32) {
        let mut best = (f32::NEG_INFINITY, 0u32);
        // Candidates are on even rows and columns only (BLOCK is even).
        for y in (by * BLOCK..((by + 1) * BLOCK).min(self.height)).step_by(2) {
            for x in (bx * BLOCK..((bx + 1) * BLOCK).min(self.width)).step_by(2) {
                let s = self.score[y * self.width + x];
                if s > best.0 {
                    best = (s, (y * self.width + x) as u32);
                }
            }
        }
        best
    }

    /// Removes candidates within `r` pixels of (x, y).
    fn suppress(&mut self, x: usize, y: usize, r: f32) {
        let (h, w) = (self.height, self.width);
        let ri = r.ceil().min(MAX_SIDE as f32) as usize;
        let (x0, x1, y0, y1) = (x.saturating_sub(ri), (x + ri + 1).min(w), y.saturating_sub(ri), (y + ri + 1).min(h));
        let r2 = r * r;
        for yy in y0..y1 {
            for xx in x0..x1 {
                let (dx, dy) = (xx as f32 - x as f32, yy as f32 - y as f32);
                if dx * dx + dy * dy <= r2 {
                    self.score[yy * w + xx] = f32::NEG_INFINITY;
                }
            }
        }
        self.score[y * w + x] = f32::NEG_INFINITY;
        let bw = w.div_ceil(BLOCK);
        for by in y0 / BLOCK..=(y1 - 1) / BLOCK {
            for bx in x0 / BLOCK..=(x1 - 1) / BLOCK {
                self.block_best[by * bw + bx] = self.block_max(bx, by);
            }
        }
    }

    /// Computes row `r` of the clearance if this frame has not yet.
    fn clear_row_needed(&mut self, r: usize) {
        if !self.clear_row[r] {
            self.edt.row(r, &mut self.clear);
            let w = self.width;
            self.clear[r * w..(r + 1) * w].iter_mut().for_each(|v| *v = (*v - 0.5).max(0.0));
            self.clear_row[r] = true;
        }
    }

    fn pick(&mut self, frame: &Frame) {
        self.out.sites.clear();
        let tries = 4 * self.params.top + 16;
        for _ in 0..tries {
            if self.out.sites.len() == self.params.top {
                break;
            }
            let (s, i) = self.block_best.iter().copied().fold((f32::NEG_INFINITY, 0), |a, b| if b.0 > a.0 { b } else { a });
            if s == f32::NEG_INFINITY {
                break;
            }
            let (mut x, mut y) = (i as usize % self.width, i as usize / self.width);
            // Candidates lie on the even grid: take the clearest pixel of the 3x3 around the pick.
            let (x0, y0) = (x, y);
            for yy in y0.saturating_sub(1)..(y0 + 2).min(self.height) {
                self.clear_row_needed(yy);
            }
            for yy in y0.saturating_sub(1)..(y0 + 2).min(self.height) {
                for xx in x0.saturating_sub(1)..(x0 + 2).min(self.width) {
                    let j = yy * self.width + xx;
                    if self.safe[j] && self.fine[j] && self.clear[j] > self.clear[y * self.width + x] {
                        (x, y) = (xx, yy);
                    }
                }
            }
            let i = (y * self.width + x) as u32;
            self.out.diagnosis.measured += 1;
            match self.measure(frame, x, y) {
                Ok((site, disc_px)) => {
                    self.out.sites.push(site);
                    self.suppress(x, y, self.clear[i as usize].max(disc_px));
                }
                Err(why) => {
                    let d = &mut self.out.diagnosis;
                    *match why {
                        Reject::SmallM => &mut d.small_m,
                        Reject::SmallPx => &mut d.small_px,
                        Reject::DiscSlope => &mut d.disc_slope,
                        Reject::DiscRough => &mut d.disc_rough,
                        Reject::Overflow => &mut d.overflow,
                        Reject::LowConfidence(c) => {
                            d.best_refused_confidence = Some(d.best_refused_confidence.map_or(c, |b| b.max(c)));
                            &mut d.low_confidence
                        }
                    } += 1;
                    self.suppress(x, y, (self.clear[i as usize] * 0.5).max(2.0))
                }
            }
        }
        if self.out.sites.len() < self.params.top {
            self.widest(frame);
        }
        self.out.sites.sort_unstable_by(|a, b| b.score.total_cmp(&a.score));
        for (r, s) in self.out.sites.iter_mut().enumerate() {
            s.rank = r as u32;
            s.frames = 1;
        }
        self.out.status = if self.out.sites.is_empty() { FrameStatus::NoSite } else { FrameStatus::Candidate };
    }

    /// The widest safe area of the candidate rows, in pixels and (when metric) metres, for the
    /// diagnosis of a frame with fewer sites than asked: one pass over the even rows, only then.
    fn widest(&mut self, frame: &Frame) {
        let (h, w) = (self.height, self.width);
        let (mut best_px, mut best_m) = (0.0f32, None::<f32>);
        let mut wide_coarse = 0u32;
        for y in (0..h).step_by(2) {
            for x in 0..w {
                let i = y * w + x;
                if !self.safe[i] {
                    continue;
                }
                if !self.fine[i] {
                    // Wide enough to have been a candidate (score_row's bound) but for the
                    // coarse rule: what that rule cost. Not a "widest safe area" a site could use.
                    let c = self.clear[i];
                    let wide = self
                        .scale(frame, x, y)
                        .is_some_and(|(m, stretch)| c * m * stretch * 1.25 >= frame.required_m && c >= self.params.min_radius_px);
                    wide_coarse += u32::from(wide);
                    continue;
                }
                best_px = best_px.max(self.clear[i]);
                if let Some((m, _)) = self.scale(frame, x, y) {
                    let metres = self.clear[i] * m;
                    if metres.is_finite() {
                        best_m = Some(best_m.map_or(metres, |b| b.max(metres)));
                    }
                }
            }
        }
        self.out.diagnosis.best_clearance_px = best_px;
        self.out.diagnosis.best_clearance_m = best_m;
        self.out.diagnosis.coarse_candidates = wide_coarse;
    }

    /// The exact site at (x, y), or why it fails the checks; with its disc's radius in pixels.
    fn measure(&self, frame: &Frame, x: usize, y: usize) -> std::result::Result<(Site, f32), Reject> {
        let (h, w) = (self.height, self.width);
        let p = self.params;
        let i = y * w + x;
        let clear_px = self.clear[i];
        let mut site =
            Site { x: x as f32 + 0.5, y: y as f32 + 0.5, radius_px: clear_px, dist_v_px: self.dist_v_est(x, y), ..Default::default() };
        if let Some(k) = frame.k {
            site.angle_x = Some(((site.x - k.cx) / k.fx).atan());
            site.angle_y = Some(((site.y - k.cy) / k.fy).atan());
        }
        let metric = if frame.metric {
            Some((self.scale(frame, x, y).ok_or(Reject::Overflow)?, self.point(frame, x, y).ok_or(Reject::Overflow)?))
        } else {
            None
        };
        let stretch = metric.map_or(1.0, |((_, s), _)| s);
        // Scan a window for the nearest V pixel (pixels) and, when metric, the nearest unsafe and V
        // pixels' 3-D points.
        let reach = |px: f32| ((px * stretch * 1.25).ceil() as usize + 2).min(WINDOW);
        let (wr, wv) = (if metric.is_some() { reach(clear_px) } else { 0 }, reach(site.dist_v_px + 2.0));
        let wmax = wr.max(wv);
        let (mut r2, mut v2, mut v_px2) = (f64::INFINITY, f64::INFINITY, usize::MAX);
        for yy in y.saturating_sub(wmax)..(y + wmax + 1).min(h) {
            for xx in x.saturating_sub(wmax)..(x + wmax + 1).min(w) {
                let j = yy * w + xx;
                let edge = xx == 0 || yy == 0 || xx + 1 == w || yy + 1 == h;
                let unsafe_ = !self.safe[j] || edge;
                if !unsafe_ && !self.is_v[j] {
                    continue;
                }
                if self.is_v[j] {
                    v_px2 = v_px2.min(xx.abs_diff(x).pow(2) + yy.abs_diff(y).pow(2));
                }
                let Some(((m, _), c)) = metric else { continue };
                // An unsafe pixel without a 3-D point (sky, no depth) is as near as its image distance.
                let d2 = match self.point(frame, xx, yy) {
                    Some(q) => {
                        let d = sub(q, c);
                        dot(d, d)
                    }
                    None => {
                        let (dx, dy) = ((xx as f64 - x as f64) * m as f64, (yy as f64 - y as f64) * m as f64);
                        dx * dx + dy * dy
                    }
                };
                if unsafe_ {
                    r2 = r2.min(d2);
                }
                if self.is_v[j] {
                    v2 = v2.min(d2);
                }
            }
        }
        if v_px2 != usize::MAX {
            // Exact when within the window's half-side; beyond it, V outside could be nearer.
            site.dist_v_px = (v_px2 as f32).sqrt().min(wv as f32).max(site.dist_v_px);
        }
        let (need, disc_px) = if let Some(((m, _), c)) = metric {
            site.distance_m = Some(norm(c) as f32);
            site.position_m = Some([c[0] as f32, c[1] as f32, c[2] as f32]);
            // Beyond the window an unsafe pixel is at least `win` pixels away, each at least the
            // smallest metres per pixel in the window (that of its nearest depth, sampled on its rim).
            let m_min = |win: usize| {
                let (x0, x1, y0, y1) = (x.saturating_sub(win), (x + win).min(w - 1), y.saturating_sub(win), (y + win).min(h - 1));
                [(x0, y0), (x, y0), (x1, y0), (x0, y), (x1, y), (x0, y1), (x, y1), (x1, y1)]
                    .iter()
                    .filter_map(|&(a, b)| self.scale(frame, a, b).map(|s| s.0))
                    .fold(m, f32::min)
            };
            let bound = |win: usize| (win as f64 * m_min(win) as f64).powi(2);
            let radius_m = r2.min(bound(wr)).sqrt() as f32;
            site.radius_m = Some(radius_m);
            site.dist_v_m = Some(v2.min(bound(wv)).sqrt().max(0.0) as f32);
            // Metres that overflowed (absurd depths or intrinsics) say nothing: not a site.
            let finite = [radius_m, site.dist_v_m.unwrap_or(0.0), site.distance_m.unwrap_or(0.0)].iter().all(|v| v.is_finite())
                && site.position_m.is_some_and(|q| q.iter().all(|v| v.is_finite()));
            if !finite {
                return Err(Reject::Overflow);
            }
            if radius_m < frame.required_m {
                return Err(Reject::SmallM);
            }
            if clear_px < p.min_radius_px {
                return Err(Reject::SmallPx);
            }
            (radius_m / frame.required_m, (frame.required_m / m).min(clear_px).max(1.0))
        } else {
            if clear_px < p.radius_px {
                return Err(Reject::SmallPx);
            }
            (clear_px / p.radius_px, p.radius_px)
        };
        self.disc(frame, x, y, disc_px, &mut site)?;
        // Written so that a confidence that is not a number is refused too.
        if !(site.confidence >= p.min_confidence) {
            return Err(Reject::LowConfidence(site.confidence));
        }
        let dv = match (site.dist_v_m, frame.metric) {
            (Some(v), true) => v / frame.required_m,
            _ => site.dist_v_px / p.radius_px,
        };
        let half_diag = ((h * h + w * w) as f32).sqrt() / 2.0;
        let centre = (site.x - w as f32 / 2.0).hypot(site.y - h as f32 / 2.0) / half_diag;
        site.score = score_of(&p, need, site.confidence, dv, centre);
        Ok((site, disc_px))
    }

    /// Mean and least P(H) over the disc, and with depth its fitted plane's slope and roughness;
    /// an error when the plane is too steep or rough (or cannot be fitted).
    fn disc(&self, frame: &Frame, x: usize, y: usize, r: f32, site: &mut Site) -> std::result::Result<(), Reject> {
        let (h, w) = (self.height, self.width);
        let ri = r.ceil() as usize;
        let area = std::f32::consts::PI * r * r;
        let step = ((area / DISC_SAMPLES as f32).sqrt().ceil() as usize).max(1);
        let (mut sum, mut least, mut count) = (0.0f64, 1.0f32, 0usize);
        // The confidence's cells: squares of CONFIDENCE_CELL_PX (or the sampling step) pixels
        // from the disc's corner, each holding the least P(H) of this frame sampled in it.
        let side = CONFIDENCE_CELL_PX.max(step);
        let across = (2 * ri + 1).div_ceil(side);
        let mut cells = [f32::INFINITY; MAX_CELLS];
        let (cx0, cy0) = (x as isize - ri as isize, y as isize - ri as isize);
        // Plane fit in a frame with `up` as height: normal equations of height = a e1 + b e2 + c.
        let axes = frame.up.filter(|_| frame.depth).map(|up| {
            let e1 = cross(up, [0.0, 1.0, 0.0]);
            let e1 = if norm(e1) > 1e-6 { e1 } else { cross(up, [1.0, 0.0, 0.0]) };
            let l = norm(e1);
            let e1 = [e1[0] / l, e1[1] / l, e1[2] / l];
            (up, e1, cross(up, e1))
        });
        let mut ata = [[0.0f64; 3]; 3];
        let mut atb = [0.0f64; 3];
        let mut pts = 0usize;
        let mut bb = 0.0f64;
        let origin = self.point(frame, x, y);
        for yy in (y.saturating_sub(ri)..(y + ri + 1).min(h)).step_by(step) {
            for xx in (x.saturating_sub(ri)..(x + ri + 1).min(w)).step_by(step) {
                let (dx, dy) = (xx as f32 - x as f32, yy as f32 - y as f32);
                if dx * dx + dy * dy > r * r {
                    continue;
                }
                let ph = self.p_h[yy * w + xx];
                sum += ph as f64;
                least = least.min(ph);
                count += 1;
                let cell = ((yy as isize - cy0) as usize / side) * across + (xx as isize - cx0) as usize / side;
                if let Some(c) = cells.get_mut(cell) {
                    *c = c.min(self.p_now[yy * w + xx]);
                }
                if let (Some((up, e1, e2)), Some(o), Some(q)) = (axes, origin, self.point(frame, xx, yy)) {
                    let d = sub(q, o);
                    let row = [dot(d, e1), dot(d, e2), 1.0];
                    let hgt = dot(d, up);
                    for a in 0..3 {
                        for b in 0..3 {
                            ata[a][b] += row[a] * row[b];
                        }
                        atb[a] += row[a] * hgt;
                    }
                    bb += hgt * hgt;
                    pts += 1;
                }
            }
        }
        site.mean_p_h = if count > 0 { (sum / count as f64) as f32 } else { self.p_h[y * w + x] };
        site.min_p_h = if count > 0 { least } else { self.p_h[y * w + x] };
        // P(every pixel of the disc is truly H, and landable where a no-land map is given), from
        // this frame's calibrated probabilities: the
        // cells are taken as independent and each as safe as its least pixel (pixels closer than
        // a cell are too correlated for a product over pixels, which would be far too low).
        let product = cells.iter().filter(|c| c.is_finite()).fold(1.0f64, |p, &c| p * c.clamp(0.0, 1.0) as f64);
        site.confidence = if count > 0 { product as f32 } else { self.p_now[y * w + x] };
        if axes.is_some() {
            let sol = (pts >= 6).then(|| inverse(&ata)).flatten().map(|inv| [dot(inv[0], atb), dot(inv[1], atb), dot(inv[2], atb)]);
            let [a, b, c] = sol.ok_or(Reject::DiscSlope)?;
            // Residual sum of squares = b'b - x'A'b for the least-squares solution.
            let rss = (bb - (a * atb[0] + b * atb[1] + c * atb[2])).max(0.0);
            let slope = a.hypot(b).atan().to_degrees() as f32;
            let rough = (rss / pts as f64).sqrt() as f32;
            site.slope_deg = Some(slope);
            site.roughness_m = Some(rough);
            if slope > self.params.max_slope_deg {
                return Err(Reject::DiscSlope);
            }
            if rough > self.params.max_roughness_m {
                return Err(Reject::DiscRough);
            }
        }
        Ok(())
    }
}

/// Why a candidate was refused.
#[derive(Clone, Copy, Debug)]
enum Reject {
    SmallM,
    SmallPx,
    DiscSlope,
    DiscRough,
    Overflow,
    /// Its confidence, below `min_confidence`.
    LowConfidence(f32),
}

/// The documented score: each term in [0, 1], weighted.
fn score_of(p: &LandingParams, clear_ratio: f32, confidence: f32, dist_v_ratio: f32, centre: f32) -> f32 {
    let [wc, wp, wv, wm] = p.weights;
    wc * clear_ratio.clamp(0.0, 3.0) / 3.0
        + wp * confidence
        + wv * (dist_v_ratio / 3.0).clamp(0.0, 1.0)
        + wm * (1.0 - centre).clamp(0.0, 1.0)
}
