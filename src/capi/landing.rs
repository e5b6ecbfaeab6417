//! The C ABI of landing sites (`suav_lander_*` in `include/safeuav.h`): a handle holding a
//! [`Lander`] (single frames) and a [`LandingTracker`] (sequences), checked like engine handles.
//! Unknown values cross as NaN, so a caller cannot mistake "not known" for a number.

use super::handles::Handles;
use super::{caller_slice, engine_mut, guard, null, rgb_frames, suav_engine, suav_status};
use crate::error::Error;
use crate::landing::{
    Camera, FrameStatus, Intrinsics, Lander, LandingParams, LandingTracker, Motion, Pose, Reason, Site, Sites, TrackerParams,
};

/// The landers `create` returned and `destroy` has not freed, and those a call is using (a second
/// call from another thread is refused instead of racing the first in the lander's buffers).
static LANDERS: Handles = Handles::new("lander");

/// A lander handle.
pub struct suav_lander {
    lander: Lander,
    tracker: LandingTracker,
    height: usize,
    width: usize,
    /// `suav_lander_run_rgb8`'s probabilities, made once.
    probs: Vec<f32>,
    /// What the last call found (its diagnosis, for `suav_lander_reason`).
    last: Sites,
}

/// Parameters (`suav_landing_params`); `suav_landing_params_default` fills the defaults.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct suav_landing_params {
    /// `sizeof(suav_landing_params)` of the header the caller was built with (the defaults set
    /// it): the struct has grown a field at a time, and a program built against an older header
    /// passes a shorter struct, whose missing fields this library would read past its end.
    pub struct_size: u32,
    /// Clearance radius the vehicle needs, metres.
    pub radius_m: f32,
    /// Clearance radius in pixels when nothing metric is known.
    pub radius_px: f32,
    /// Most sites per frame (1..=64).
    pub top: u32,
    /// Least P(H) of a safe pixel.
    pub min_p_h: f32,
    /// Steepest slope, degrees (depth only).
    pub max_slope_deg: f32,
    /// Largest roughness, metres (depth only).
    pub max_roughness_m: f32,
    /// Consecutive frames to confirm a site (tracker).
    pub confirm_frames: u32,
    /// Log-odds decay per frame in [0, 1) (tracker).
    pub decay: f32,
    /// Without depth, a site must clear radius_m x (1 + margin) over flat ground (0..=1).
    pub flat_ground_margin: f32,
    /// Least clearance in pixels of a site measured in metres (0..=64).
    pub min_radius_px: f32,
    /// Steepest local slope of a safe pixel, degrees (depth only).
    pub max_pixel_slope_deg: f32,
    /// Largest P(no-land) of a safe pixel.
    pub max_no_land: f32,
    /// Least confidence of a site (0..=1).
    pub min_confidence: f32,
    /// Least radius in pixels of the vehicle's disc where a site is centred (0..=16).
    pub min_disc_px: f32,
}

/// The camera of a frame (`suav_camera`): all four intrinsics NaN = unknown; NaN altitude = no
/// pose; all three position values NaN = no position. Anything else that is not a valid camera is
/// refused (a half-given camera is never silently dropped).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct suav_camera {
    /// Focal lengths and principal point, pixels of the map.
    pub fx: f32,
    /// See fx.
    pub fy: f32,
    /// See fx.
    pub cx: f32,
    /// See fx.
    pub cy: f32,
    /// Metres above the ground.
    pub altitude_m: f32,
    /// Degrees from straight down.
    pub tilt_deg: f32,
    /// Degrees, anticlockwise from the world's x axis.
    pub heading_deg: f32,
    /// World position (z up), metres.
    pub position_m: [f32; 3],
    /// Degrees of rotation about the optical axis (see `landing::Pose::roll_deg`); NaN reads as 0.
    pub roll_deg: f32,
}

/// One site (`suav_site`); NaN where unknown, `track` = `UINT32_MAX` without a track.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default)]
pub struct suav_site {
    /// Rank, 0 best.
    pub rank: u32,
    /// Track id, or u32::MAX.
    pub track: u32,
    /// Consecutive frames seen.
    pub frames: u32,
    /// Centre, pixels.
    pub x: f32,
    /// Centre, pixels.
    pub y: f32,
    /// Clearance, pixels.
    pub radius_px: f32,
    /// Clearance, metres.
    pub radius_m: f32,
    /// Confidence in [0, 1].
    pub confidence: f32,
    /// Mean P(H) over the disc.
    pub mean_p_h: f32,
    /// Least P(H) over the disc.
    pub min_p_h: f32,
    /// Distance to V, pixels.
    pub dist_v_px: f32,
    /// Distance to V, metres.
    pub dist_v_m: f32,
    /// Slope, degrees.
    pub slope_deg: f32,
    /// Roughness, metres.
    pub roughness_m: f32,
    /// MAVLink LANDING_TARGET angle_x, radians.
    pub angle_x: f32,
    /// MAVLink LANDING_TARGET angle_y, radians.
    pub angle_y: f32,
    /// Distance from the camera, metres.
    pub distance_m: f32,
    /// Camera-frame position (x right, y down, z forward), metres.
    pub position_m: [f32; 3],
    /// Ranking score.
    pub score: f32,
}

/// Ego-motion since the previous frame (`suav_motion`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_motion {
    /// Unknown (hover, slow descent).
    SUAV_MOTION_UNKNOWN = 0,
    /// The 3x3 homography passed (previous pixels to this frame's, row-major).
    SUAV_MOTION_HOMOGRAPHY = 1,
    /// From both frames' camera poses with positions.
    SUAV_MOTION_POSES = 2,
}

/// A frame's status (`suav_frame_status`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_frame_status {
    /// No site.
    SUAV_NO_SITE = 0,
    /// Sites, the first not confirmed.
    SUAV_CANDIDATE = 1,
    /// The first site confirmed over frames.
    SUAV_CONFIRMED = 2,
    /// The frame is outside the model's domain: no site, and the tracker keeps none through it.
    SUAV_OUT_OF_DOMAIN = 3,
}

/// This library's `sizeof(suav_landing_params)`.
const LANDING_PARAMS_SIZE: u32 = std::mem::size_of::<suav_landing_params>() as u32;

fn defaults() -> suav_landing_params {
    let (l, t) = (LandingParams::default(), TrackerParams::default());
    suav_landing_params {
        struct_size: LANDING_PARAMS_SIZE,
        radius_m: l.radius_m,
        radius_px: l.radius_px,
        top: l.top as u32,
        min_p_h: l.min_p_h,
        max_slope_deg: l.max_slope_deg,
        max_roughness_m: l.max_roughness_m,
        confirm_frames: t.confirm_frames,
        decay: t.decay,
        flat_ground_margin: l.flat_ground_margin,
        min_radius_px: l.min_radius_px,
        max_pixel_slope_deg: l.max_pixel_slope_deg,
        max_no_land: l.max_no_land,
        min_confidence: l.min_confidence,
        min_disc_px: l.min_disc_px,
    }
}

/// Fills `*p` with the defaults.
///
/// # Safety
/// `p` is null (ignored) or valid for writing.
#[no_mangle]
pub unsafe extern "C" fn suav_landing_params_default(p: *mut suav_landing_params) {
    if !p.is_null() {
        // SAFETY: non-null, valid by the caller's contract.
        unsafe { *p = defaults() };
    }
}

/// Builds a lander for `height x width` maps into `*out`; `params` null = defaults.
///
/// # Safety
/// `params` is null or valid; `out` is valid for writing.
#[no_mangle]
pub unsafe extern "C" fn suav_lander_create(
    height: u32,
    width: u32,
    params: *const suav_landing_params,
    out: *mut *mut suav_lander,
) -> suav_status {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: null or valid by the caller's contract.
        let (landing, tracking) = unsafe { params_of(params) }?;
        let (h, w) = (height as usize, width as usize);
        let lander = Lander::new(h, w, landing)?;
        let tracker = LandingTracker::new(h, w, landing, tracking)?;
        let probs = crate::alloc::filled(h * w * 3, 0.0f32, "lander probabilities")?;
        let last = Sites::with_capacity(landing.top);
        let handle = Box::into_raw(Box::new(suav_lander { lander, tracker, height: h, width: w, probs, last }));
        LANDERS.insert(handle);
        // SAFETY: checked non-null.
        unsafe { *out = handle };
        Ok(())
    })
}

/// The landing and tracking parameters a `suav_landing_params` (NULL: the defaults) says; one of
/// another size (a caller built against another `safeuav.h`, or one that did not start from
/// `suav_landing_params_default`) is refused before any other field is read.
///
/// # Safety
/// `params` is null or points to at least 4 readable bytes, and to a whole `suav_landing_params`
/// when those hold this library's size.
pub(super) unsafe fn params_of(params: *const suav_landing_params) -> Result<(LandingParams, TrackerParams), Error> {
    if params.is_null() {
        return Ok(convert(defaults()));
    }
    // SAFETY: the first field alone, which every version of the struct begins with (or, for one
    // older than the field, whose first four bytes are its radius_m: a float, never this size).
    let size = unsafe { params.cast::<u32>().read_unaligned() };
    if size != LANDING_PARAMS_SIZE {
        return Err(Error::InvalidArgument(format!(
            "suav_landing_params: struct_size {size}, expected {LANDING_PARAMS_SIZE} (this library's \
             sizeof(suav_landing_params)): start from suav_landing_params_default() with this library's safeuav.h"
        )));
    }
    // SAFETY: the caller's contract, the size being this library's.
    Ok(convert(unsafe { *params }))
}

fn convert(p: suav_landing_params) -> (LandingParams, TrackerParams) {
    let landing = LandingParams {
        radius_m: p.radius_m,
        radius_px: p.radius_px,
        top: p.top as usize,
        min_p_h: p.min_p_h,
        max_slope_deg: p.max_slope_deg,
        max_roughness_m: p.max_roughness_m,
        flat_ground_margin: p.flat_ground_margin,
        min_radius_px: p.min_radius_px,
        max_pixel_slope_deg: p.max_pixel_slope_deg,
        max_no_land: p.max_no_land,
        min_confidence: p.min_confidence,
        min_disc_px: p.min_disc_px,
        ..Default::default()
    };
    let tracking = TrackerParams { confirm_frames: p.confirm_frames, decay: p.decay, ..Default::default() };
    (landing, tracking)
}

fn lander_mut<'a>(l: *mut suav_lander) -> Result<&'a mut suav_lander, Error> {
    LANDERS.check(l)?;
    // SAFETY: from `create`, not destroyed (checked); one thread at a time (the header's contract).
    Ok(unsafe { &mut *l })
}

pub(super) fn camera_of(c: Option<&suav_camera>) -> Result<Camera, Error> {
    let Some(c) = c else { return Ok(Camera::default()) };
    let bad = |what: &str| Error::InvalidArgument(format!("camera: {what}, found {c:?}"));
    let k = [c.fx, c.fy, c.cx, c.cy];
    let intrinsics = if k.iter().all(|v| v.is_nan()) {
        None
    } else if k.iter().all(|v| v.is_finite()) {
        Some(Intrinsics { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy })
    } else {
        return Err(bad("expected fx, fy, cx, cy all finite (or all NaN: no intrinsics)"));
    };
    let position_m = if c.position_m.iter().all(|v| v.is_nan()) {
        None
    } else if c.position_m.iter().all(|v| v.is_finite()) {
        Some(c.position_m)
    } else {
        return Err(bad("expected a position of three finite values (or all NaN: no position)"));
    };
    let roll_deg = if c.roll_deg.is_nan() { 0.0 } else { c.roll_deg };
    let pose = (!c.altitude_m.is_nan()).then_some(Pose {
        altitude_m: c.altitude_m,
        tilt_deg: c.tilt_deg,
        heading_deg: c.heading_deg,
        roll_deg,
        position_m,
    });
    let camera = Camera { intrinsics, pose };
    // Ranges (focal lengths, altitude, tilt, roll) as the Rust API checks them.
    camera.check()?;
    Ok(camera)
}

fn site_of(s: &Site) -> suav_site {
    let o = |v: Option<f32>| v.unwrap_or(f32::NAN);
    suav_site {
        rank: s.rank,
        track: s.track.unwrap_or(u32::MAX),
        frames: s.frames,
        x: s.x,
        y: s.y,
        radius_px: s.radius_px,
        radius_m: o(s.radius_m),
        confidence: s.confidence,
        mean_p_h: s.mean_p_h,
        min_p_h: s.min_p_h,
        dist_v_px: s.dist_v_px,
        dist_v_m: o(s.dist_v_m),
        slope_deg: o(s.slope_deg),
        roughness_m: o(s.roughness_m),
        angle_x: o(s.angle_x),
        angle_y: o(s.angle_y),
        distance_m: o(s.distance_m),
        position_m: s.position_m.unwrap_or([f32::NAN; 3]),
        score: s.score,
    }
}

/// The caller's output: `cap` sites at `sites`, the count and the status.
pub(super) struct Outputs {
    pub(super) sites: *mut suav_site,
    pub(super) cap: usize,
    pub(super) count: *mut usize,
    pub(super) status: *mut suav_frame_status,
}

pub(super) fn write(out: &Outputs, result: &Sites) {
    let n = result.sites.len().min(out.cap);
    for (i, s) in result.sites.iter().take(n).enumerate() {
        // SAFETY: `sites` holds `cap` elements (checked non-null when cap > 0) and i < cap.
        unsafe { *out.sites.add(i) = site_of(s) };
    }
    let status = match result.status {
        FrameStatus::NoSite => suav_frame_status::SUAV_NO_SITE,
        FrameStatus::Candidate => suav_frame_status::SUAV_CANDIDATE,
        FrameStatus::Confirmed => suav_frame_status::SUAV_CONFIRMED,
        FrameStatus::OutOfDomain => suav_frame_status::SUAV_OUT_OF_DOMAIN,
    };
    // SAFETY: checked non-null by `run`.
    unsafe {
        *out.count = n;
        *out.status = status;
    }
}

/// `suav_motion` as the integer C passes: anything but the three values is refused (a C enum
/// holds any int, and a Rust enum holding another value is undefined behaviour).
pub(super) fn motion_of(kind: u32, h: *const f64) -> Result<Motion, Error> {
    Ok(match kind {
        0 => Motion::Unknown,
        2 => Motion::Poses,
        1 => {
            if h.is_null() {
                return Err(null("homography"));
            }
            // SAFETY: 9 doubles by the caller's contract.
            let v = unsafe { std::slice::from_raw_parts(h, 9) };
            Motion::Homography([[v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]])
        }
        other => {
            return Err(Error::InvalidArgument(format!(
                "motion must be 0 (SUAV_MOTION_UNKNOWN), 1 (SUAV_MOTION_HOMOGRAPHY) or 2 (SUAV_MOTION_POSES), found {other}"
            )))
        }
    })
}

/// The caller's output pointers, checked; the outputs say "no site" until the run says otherwise.
pub(super) fn begin(out: &Outputs) -> Result<(), Error> {
    if out.count.is_null() || out.status.is_null() {
        return Err(null("n_sites or status"));
    }
    // Nothing is known until the run says so: a failed call reports no site.
    // SAFETY: checked non-null.
    unsafe {
        *out.count = 0;
        *out.status = suav_frame_status::SUAV_NO_SITE;
    }
    if out.cap == 0 || out.sites.is_null() {
        // A status without its site would say "confirmed" of nothing the caller can see.
        return Err(Error::InvalidArgument(format!(
            "sites: expected a buffer of at least 1 suav_site (the first site is what the status is about), found {} with sites_cap {}",
            if out.sites.is_null() { "NULL" } else { "a pointer" },
            out.cap
        )));
    }
    Ok(())
}

/// Shared by extract and update; `motion` None for a single frame.
///
/// # Safety
/// As the two entry points.
#[allow(clippy::too_many_arguments)]
unsafe fn run(
    l: *mut suav_lander,
    probs: (*const f32, usize),
    depth: (*const f32, usize),
    no_land: (*const f32, usize),
    camera: *const suav_camera,
    motion: Option<(u32, *const f64)>,
    out: Outputs,
) -> Result<(), Error> {
    begin(&out)?;
    let l_ptr = l;
    let l = lander_mut(l)?;
    let _claim = LANDERS.claim(l_ptr)?;
    let n = l.height * l.width;
    // SAFETY: the caller's lengths, checked against the map's before the slices are made.
    let probs = unsafe { caller_slice(probs.0.cast_mut(), probs.1, n * 3, "probs", "f32 elements")? };
    // SAFETY: as above; null is None.
    let optional = |(p, len): (*const f32, usize), what: &str| -> Result<Option<&[f32]>, Error> {
        if p.is_null() {
            Ok(None)
        } else {
            Ok(Some(&*unsafe { caller_slice(p.cast_mut(), len, n, what, "f32 elements")? }))
        }
    };
    let maps = crate::landing::Maps { probs, depth: optional(depth, "depth")?, no_land: optional(no_land, "no_land")? };
    // SAFETY: null or valid by the caller's contract.
    let camera = camera_of(unsafe { camera.as_ref() })?;
    let result = match motion {
        None => l.lander.extract_with(&maps, &camera)?,
        Some((kind, h)) => l.tracker.update_with(&maps, &camera, motion_of(kind, h)?, None)?,
    };
    l.last.clone_from(result);
    write(&out, result);
    Ok(())
}

/// Sites of one frame alone (no fusion). `probs`: softmax `[H, W, 3]` (`probs_len` floats);
/// `depth`: null or `[H, W]` metres (`depth_len`); `camera`: null or the frame's camera. Writes up to
/// `sites_cap` sites, their count and the frame's status.
///
/// # Safety
/// Pointers are null (where allowed) or hold the lengths given.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn suav_lander_extract(
    l: *mut suav_lander,
    probs: *const f32,
    probs_len: usize,
    depth: *const f32,
    depth_len: usize,
    no_land: *const f32,
    no_land_len: usize,
    camera: *const suav_camera,
    sites: *mut suav_site,
    sites_cap: usize,
    n_sites: *mut usize,
    status: *mut suav_frame_status,
) -> suav_status {
    let out = Outputs { sites, cap: sites_cap, count: n_sites, status };
    // SAFETY: forwarded from this function's contract.
    guard(|| unsafe { run(l, (probs, probs_len), (depth, depth_len), (no_land, no_land_len), camera, None, out) })
}

/// One frame of a sequence: as `suav_lander_extract`, fused with the previous frames; `motion`
/// says how the camera moved (`homography`: 9 doubles, row-major, previous pixels to this frame's,
/// with SUAV_MOTION_HOMOGRAPHY; else ignored).
///
/// # Safety
/// Pointers are null (where allowed) or hold the lengths given.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn suav_lander_update(
    l: *mut suav_lander,
    probs: *const f32,
    probs_len: usize,
    depth: *const f32,
    depth_len: usize,
    no_land: *const f32,
    no_land_len: usize,
    camera: *const suav_camera,
    motion: u32,
    homography: *const f64,
    sites: *mut suav_site,
    sites_cap: usize,
    n_sites: *mut usize,
    status: *mut suav_frame_status,
) -> suav_status {
    let out = Outputs { sites, cap: sites_cap, count: n_sites, status };
    // SAFETY: forwarded from this function's contract.
    guard(|| unsafe { run(l, (probs, probs_len), (depth, depth_len), (no_land, no_land_len), camera, Some((motion, homography)), out) })
}

/// Runs `engine` on one RGB8 frame and the frame's probabilities through the lander's tracker:
/// the whole per-frame job in one call, with the softmax done for the caller (the engine's
/// `suav_engine_run_rgb8` returns logits, which the lander refuses). The engine must be an HVO
/// model built at the lander's size with batch 1.
///
/// # Safety
/// `rgb` holds `height * row_stride_bytes` bytes; the other pointers as `suav_lander_update`.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn suav_lander_run_rgb8(
    l: *mut suav_lander,
    e: *mut suav_engine,
    rgb: *const u8,
    row_stride_bytes: usize,
    depth: *const f32,
    depth_len: usize,
    camera: *const suav_camera,
    motion: u32,
    homography: *const f64,
    sites: *mut suav_site,
    sites_cap: usize,
    n_sites: *mut usize,
    status: *mut suav_frame_status,
) -> suav_status {
    let out = Outputs { sites, cap: sites_cap, count: n_sites, status };
    guard(|| {
        begin(&out)?;
        let engine = engine_mut(e)?;
        let lp = l;
        let l = lander_mut(l)?;
        let _claim = LANDERS.claim(lp)?;
        let c = engine.plan().config;
        if engine.meta().task != crate::model::Task::Hvo
            || c.out_channels != 3
            || c.batch != 1
            || (c.height, c.width) != (l.height, l.width)
        {
            return Err(Error::InvalidArgument(format!(
                "engine: expected an HVO model (3 output channels) at the lander's {}x{} with batch 1, found {} channels at {}x{} batch {}",
                l.height, l.width, c.out_channels, c.height, c.width, c.batch
            )));
        }
        let frames = rgb_frames(engine, rgb, row_stride_bytes)?;
        engine.infer(crate::Input::Rgb8 { data: frames, row_stride: row_stride_bytes }, crate::Output::F32(&mut l.probs))?;
        if !engine.softmax() {
            let inv = 1.0 / crate::model::temperature(engine.meta());
            l.probs.chunks_exact_mut(3).for_each(|p| crate::engine::softmax_at(p, inv));
        }
        let n = l.height * l.width;
        let depth = if depth.is_null() {
            None
        } else {
            // SAFETY: the caller's length, checked against the map's.
            Some(&*unsafe { caller_slice(depth.cast_mut(), depth_len, n, "depth", "f32 elements")? })
        };
        // SAFETY: null or valid by the caller's contract.
        let camera = camera_of(unsafe { camera.as_ref() })?;
        // A frame the model's guard refuses has no site, and ends the tracks (as the pipeline's).
        let domain = engine.domain().map(|d| d[0]);
        let maps = crate::landing::Maps { probs: &l.probs, depth, no_land: None };
        let result = l.tracker.step(domain, &maps, &camera, motion_of(motion, homography)?, Some(frames))?;
        l.last.clone_from(result);
        write(&out, result);
        Ok(())
    })
}

/// Why the last frame had no site, as a code (`suav_no_site_reason`; 0 when it had sites or no
/// frame has run, -1 for a pointer that is not a live lander).
///
/// # Safety
/// `l` is null or a lander.
#[no_mangle]
pub unsafe extern "C" fn suav_lander_reason_code(l: *const suav_lander) -> i32 {
    let Ok(l) = lander_mut(l.cast_mut()) else { return -1 };
    match l.last.reason() {
        None => 0,
        Some(r) => reason_code(r),
    }
}

/// The code of a reason (`suav_no_site_reason` in the header).
fn reason_code(r: Reason) -> i32 {
    match r {
        Reason::OutOfDomain => 1,
        Reason::Unknown => 2,
        Reason::Horizon => 3,
        Reason::LowPH => 4,
        Reason::NotH => 5,
        Reason::NoLand => 6,
        Reason::Slope => 7,
        Reason::ClearanceMetres => 8,
        Reason::ClearancePixels => 9,
        Reason::DiscSlope => 10,
        Reason::DiscRoughness => 11,
        Reason::Overflow => 12,
        Reason::LowConfidence => 13,
        Reason::Coarse => 14,
    }
}

/// Writes why the last frame had no site (one line with the numbers; "" when it had sites) into
/// `buf` (`cap` bytes, NUL-terminated, cut to fit); returns the line's full length in bytes.
///
/// # Safety
/// `buf` holds `cap` bytes (or is null with cap 0).
#[no_mangle]
pub unsafe extern "C" fn suav_lander_reason(l: *const suav_lander, buf: *mut std::ffi::c_char, cap: usize) -> usize {
    let Ok(l) = lander_mut(l.cast_mut()) else { return 0 };
    let text = if l.last.sites.is_empty() && l.last.diagnosis.pixels > 0 { l.last.diagnosis.describe() } else { String::new() };
    if !buf.is_null() && cap > 0 {
        let n = text.len().min(cap - 1);
        // SAFETY: `buf` holds `cap` bytes and n < cap.
        unsafe {
            std::ptr::copy_nonoverlapping(text.as_ptr(), buf.cast::<u8>(), n);
            *buf.add(n) = 0;
        }
    }
    text.len()
}

/// Most values `suav_softmax` takes: the largest map (4096 x 4096) of 64 channels.
const MAX_SOFTMAX_VALUES: usize = 4096 * 4096 * 64;

/// Softmax in place over each pixel's `channels` values (`len` floats): engine logits to the
/// probabilities the lander takes.
///
/// # Safety
/// `values` holds `len` floats.
#[no_mangle]
pub unsafe extern "C" fn suav_softmax(values: *mut f32, len: usize, channels: usize) -> suav_status {
    guard(|| {
        if !(1..=64).contains(&channels) || !len.is_multiple_of(channels) || len > MAX_SOFTMAX_VALUES {
            return Err(Error::InvalidArgument(format!(
                "softmax: expected 1..=64 channels and a multiple of them up to {MAX_SOFTMAX_VALUES} values, found {len} values of {channels} channels"
            )));
        }
        // SAFETY: the caller's length.
        let v = unsafe { caller_slice(values, len, len, "values", "f32 elements")? };
        v.chunks_exact_mut(channels).for_each(crate::engine::softmax);
        Ok(())
    })
}

/// Frees a lander; null and pointers that are not live landers are ignored.
///
/// # Safety
/// `l` is null or from `suav_lander_create`; not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn suav_lander_destroy(l: *mut suav_lander) {
    if !LANDERS.remove(l) {
        return;
    }
    // SAFETY: from Box::into_raw in create, still live (just removed).
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| drop(unsafe { Box::from_raw(l) })));
}
