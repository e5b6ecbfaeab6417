//! The C ABI of the landing pipeline (`suav_pipeline_*` in `include/safeuav.h`): the HVO model
//! with an optional depth and hazard model on one backend, a user's no-land mask, and the tracker,
//! one RGB8 frame in and sites out: [`Pipeline`], the type `safeuav land` runs, behind a handle
//! checked like the others. What a C integrator needs who has no semantic net of their own: the
//! hazard model's no-land map is made and applied inside.

use super::handles::{Claim, Handles};
use super::landing::{
    begin, camera_of, motion_of, params_of, suav_camera, suav_frame_status, suav_landing_params, suav_site, write, Outputs,
};
use super::{engine_config, guard, null, suav_config, suav_status};
use crate::error::Error;
use crate::landing::{Models, Pipeline, PipelineConfig};
use crate::model::Model;
use std::ffi::{c_char, CStr};

/// A pipeline handle.
pub struct suav_pipeline {
    pipeline: Pipeline,
    height: usize,
    width: usize,
    /// The caller's rows made contiguous (a row stride wider than `W * 3`), made once.
    rows: Vec<u8>,
    /// The last frame's out-of-domain verdict.
    domain: Option<crate::guard::Domain>,
}

/// The pipelines `create` returned and `destroy` has not freed, and those a call is using.
static PIPELINES: Handles = Handles::new("pipeline");

fn pipeline_mut<'a>(p: *mut suav_pipeline) -> Result<(&'a mut suav_pipeline, Claim), Error> {
    PIPELINES.check(p)?;
    let claim = PIPELINES.claim(p)?;
    // SAFETY: from `create`, not destroyed (checked), claimed by this call alone.
    Ok((unsafe { &mut *p }, claim))
}

/// A model path argument: NULL is None where `optional`.
fn path_of(p: *const c_char, what: &str, optional: bool) -> Result<Option<String>, Error> {
    if p.is_null() {
        return if optional { Ok(None) } else { Err(null(what)) };
    }
    // SAFETY: non-null; the caller promises NUL termination.
    let s = unsafe { CStr::from_ptr(p) }.to_str().map_err(|_| Error::InvalidArgument(format!("{what} is not UTF-8")))?;
    Ok(Some(s.to_string()))
}

/// Builds the pipeline: `hvo_path` (required), `depth_path` and `hazard_path` (NULL: none) on
/// `config`'s backend and size (batch must be 1), `params` NULL for the defaults.
///
/// # Safety
/// Paths are NULL or NUL-terminated; `config` and `out` valid pointers; `params` NULL or valid.
#[no_mangle]
pub unsafe extern "C" fn suav_pipeline_create(
    hvo_path: *const c_char,
    depth_path: *const c_char,
    hazard_path: *const c_char,
    config: *const suav_config,
    params: *const suav_landing_params,
    out: *mut *mut suav_pipeline,
) -> suav_status {
    guard(|| {
        if out.is_null() {
            return Err(null("out"));
        }
        // SAFETY: null or a valid pointer by the caller's contract.
        unsafe { *out = std::ptr::null_mut() };
        let engine = engine_config(config)?;
        if engine.batch != 1 {
            return Err(Error::InvalidArgument(format!("pipeline: expected batch 1 (one frame a step), found {}", engine.batch)));
        }
        let load = |p: Option<String>| p.map(Model::load).transpose();
        let hvo = load(path_of(hvo_path, "hvo_path", false)?)?.ok_or_else(|| null("hvo_path"))?;
        let depth = load(path_of(depth_path, "depth_path", true)?)?;
        let hazard = load(path_of(hazard_path, "hazard_path", true)?)?;
        // SAFETY: null or valid by the caller's contract.
        let (landing, tracker) = unsafe { params_of(params) }?;
        let (height, width) = (engine.height, engine.width);
        let config = PipelineConfig { engine, landing, tracker };
        let pipeline = Pipeline::new(Models { hvo: &hvo, depth: depth.as_ref(), hazard: hazard.as_ref() }, &config)?;
        let rows = crate::alloc::zeroed(height * width * 3, "the pipeline's frame rows")?;
        let handle = Box::into_raw(Box::new(suav_pipeline { pipeline, height, width, rows, domain: None }));
        PIPELINES.insert(handle);
        // SAFETY: checked non-null.
        unsafe { *out = handle };
        Ok(())
    })
}

/// One frame: the nets, the guards, the no-land map and the tracker.
///
/// # Safety
/// `rgb` holds `height` rows of `row_stride_bytes` (the last at least `width * 3`); the outputs
/// as `suav_lander_update`.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn suav_pipeline_run_rgb8(
    p: *mut suav_pipeline,
    rgb: *const u8,
    row_stride_bytes: usize,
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
        let (p, _claim) = pipeline_mut(p)?;
        p.domain = None;
        let (h, w) = (p.height, p.width);
        // The bytes the rows span, with overflow checks: an absurd stride is an error, never a
        // wrapped length (which read past the caller's buffer: a test's SIGSEGV).
        let needed =
            crate::frame::rgb8_span(h, w, 1, row_stride_bytes).map_err(|e| Error::InvalidArgument(format!("row_stride_bytes: {e}")))?;
        if rgb.is_null() {
            return Err(null("rgb"));
        }
        // SAFETY: non-null, `needed` bytes by the caller's contract; only read.
        let frame = unsafe { std::slice::from_raw_parts(rgb, needed) };
        crate::frame::compact_rows(frame, row_stride_bytes, w * 3, &mut p.rows);
        // SAFETY: null or valid by the caller's contract.
        let camera = camera_of(unsafe { camera.as_ref() })?;
        let step = p.pipeline.run(&p.rows, &camera, motion_of(motion, homography)?)?;
        p.domain = step.domain;
        write(&out, step.sites);
        Ok(())
    })
}

/// A no-land mask in the pipeline's pixels (`height * width` values in [0, 1], 1 forbidden), or
/// NULL to clear it.
///
/// # Safety
/// `mask` is NULL or holds `len` floats.
#[no_mangle]
pub unsafe extern "C" fn suav_pipeline_set_no_land_mask(p: *mut suav_pipeline, mask: *const f32, len: usize) -> suav_status {
    guard(|| {
        let (p, _claim) = pipeline_mut(p)?;
        let n = p.height * p.width;
        let mask = if mask.is_null() {
            None
        } else {
            crate::numeric::check_len("mask", "f32 elements", len, n)?;
            // SAFETY: non-null, `len` floats by the caller's contract (checked to be the map's); only read.
            Some(unsafe { std::slice::from_raw_parts(mask, len) }.to_vec())
        };
        p.pipeline.set_no_land_mask(mask)
    })
}

/// The last frame's out-of-domain verdict (the worst of its models' guards).
///
/// # Safety
/// `score`, `threshold`, `in_domain` valid pointers.
#[no_mangle]
pub unsafe extern "C" fn suav_pipeline_domain(
    p: *mut suav_pipeline,
    score: *mut f32,
    threshold: *mut f32,
    in_domain: *mut i32,
) -> suav_status {
    guard(|| {
        if score.is_null() || threshold.is_null() || in_domain.is_null() {
            return Err(null("score, threshold or in_domain"));
        }
        let (p, _claim) = pipeline_mut(p)?;
        let d = p.domain.ok_or_else(|| {
            Error::InvalidArgument("pipeline: no verdict (no model carries a calibrated guard, or the last frame failed)".into())
        })?;
        // SAFETY: checked non-null.
        unsafe {
            *score = d.score;
            *threshold = d.threshold;
            *in_domain = i32::from(d.in_domain);
        }
        Ok(())
    })
}

/// Frees a pipeline; NULL and pointers that are not live pipelines are ignored.
///
/// # Safety
/// `p` is NULL or a pipeline no other call is using.
#[no_mangle]
pub unsafe extern "C" fn suav_pipeline_destroy(p: *mut suav_pipeline) {
    if PIPELINES.remove(p) {
        // SAFETY: from `create` (it was live), removed so it cannot be freed twice.
        drop(unsafe { Box::from_raw(p) });
    }
}
