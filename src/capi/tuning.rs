//! GPU kernel tuning from C: `suav_engine_create_tuned` says how each conv layer's kernel is
//! chosen (a tuning cache read only — the default, and what a flight build wants —, no cache, or
//! timing at build within a budget, written back), and `suav_engine_warning*` hand back what the
//! build warned of (a corrupt or stale cache, a candidate the adapter could not run), which the
//! plain `suav_engine_create` would leave unseen.

use super::{create, engine_config, guard, null, suav_config, suav_engine, suav_status};
use crate::gpu::Tuning;
use crate::{Error, Model};
use std::ffi::{c_char, CStr};
use std::path::PathBuf;
use std::time::Duration;

/// How conv kernels are chosen (`suav_tuning_mode`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_tuning_mode {
    /// Cached choices where the cache has them, defaults elsewhere; the file is never written.
    SUAV_TUNING_CACHED = 0,
    /// No cache: every layer runs the adapter kind's default kernel.
    SUAV_TUNING_OFF,
    /// Layers the cache lacks are timed at build (within `budget_ms` in all) and written back.
    SUAV_TUNING_TUNE,
}

/// Tuning options (`suav_tuning`).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct suav_tuning {
    /// A `suav_tuning_mode` (an int in C; out-of-range values are rejected).
    pub mode: u32,
    /// The cache file, NUL-terminated UTF-8; null: `SAFEUAV_TUNING_CACHE`, else the user's cache
    /// folder (as the CLI).
    pub cache_path: *const c_char,
    /// Longest the timing may take at build, milliseconds (`SUAV_TUNING_TUNE` only; 1..=3,600,000).
    pub budget_ms: u32,
}

/// The most a build may spend timing kernels (an hour): a larger budget is a mistake, not a plan.
const MAX_BUDGET_MS: u32 = 3_600_000;

/// The tuning a `suav_tuning` asks for; a null cache_path is `env_cache` (SAFEUAV_TUNING_CACHE),
/// else the user's cache.
fn tuning_of(t: *const suav_tuning, env_cache: Option<PathBuf>) -> Result<Tuning, Error> {
    // SAFETY: the caller passes a valid pointer or null (checked).
    let t = unsafe { t.as_ref() }.ok_or_else(|| null("tuning"))?;
    let cache = if t.cache_path.is_null() {
        None
    } else {
        // SAFETY: non-null; the caller promises NUL termination.
        let s = unsafe { CStr::from_ptr(t.cache_path) }.to_str();
        let s = s.map_err(|_| Error::InvalidArgument("tuning cache_path is not UTF-8".into()))?;
        if s.is_empty() {
            return Err(Error::InvalidArgument("tuning cache_path is empty (null means the default cache)".into()));
        }
        Some(PathBuf::from(s))
    };
    match t.mode {
        0 => Ok(Tuning::Cached { cache: cache.or(env_cache) }),
        1 if cache.is_none() => Ok(Tuning::Off),
        1 => Err(Error::InvalidArgument("tuning: SUAV_TUNING_OFF uses no cache, but a cache_path was given".into())),
        2 if (1..=MAX_BUDGET_MS).contains(&t.budget_ms) => {
            Ok(Tuning::Tune { cache: cache.or(env_cache), budget: Duration::from_millis(t.budget_ms as u64) })
        }
        2 => Err(Error::InvalidArgument(format!(
            "tuning budget_ms: expected 1..={MAX_BUDGET_MS} with SUAV_TUNING_TUNE, found {}",
            t.budget_ms
        ))),
        other => Err(Error::InvalidArgument(format!("tuning mode must be 0 (cached), 1 (off) or 2 (tune), found {other}"))),
    }
}

/// Loads a model file and builds an engine into `*out`, choosing GPU conv kernels as `tuning` says
/// (null: as `suav_engine_create`, the default cache read only). CPU backends ignore it.
///
/// # Safety
/// `model_path` is a NUL-terminated string; `config`, `tuning` and `out` valid pointers (or null:
/// an error, except `tuning`).
#[no_mangle]
pub unsafe extern "C" fn suav_engine_create_tuned(
    model_path: *const c_char,
    config: *const suav_config,
    tuning: *const suav_tuning,
    out: *mut *mut suav_engine,
) -> suav_status {
    guard(|| {
        let mut config = engine_config(config)?;
        if !tuning.is_null() {
            let env_cache = match &config.tuning {
                Tuning::Cached { cache } | Tuning::Tune { cache, .. } => cache.clone(),
                Tuning::Off => None,
            };
            config.tuning = tuning_of(tuning, env_cache)?;
        }
        create(out, config, || {
            // SAFETY: checked non-null; the caller promises NUL termination.
            let path = unsafe { model_path.as_ref().map(|p| CStr::from_ptr(p)) }.ok_or_else(|| null("model_path"))?;
            Model::load(path.to_str().map_err(|_| Error::InvalidArgument("model_path is not UTF-8".into()))?)
        })
    })
}

/// How many warnings the engine's build gave (0 for a pointer that is not a live engine).
///
/// # Safety
/// `e` is null or a pointer from `suav_engine_create*`.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_warning_count(e: *const suav_engine) -> usize {
    if e.is_null() || !super::ENGINES.contains(e) {
        return 0;
    }
    // SAFETY: live (checked just above).
    unsafe { (*e).warnings.len() }
}

/// Warning `i` of the engine's build, NUL-terminated, owned by the engine (valid until it is
/// destroyed); null past the last one or for a pointer that is not a live engine.
///
/// # Safety
/// `e` is null or a pointer from `suav_engine_create*`.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_warning(e: *const suav_engine, i: usize) -> *const c_char {
    let mut out = std::ptr::null();
    guard(|| {
        if e.is_null() {
            return Err(null("engine"));
        }
        if !super::ENGINES.contains(e) {
            return Err(Error::InvalidArgument("engine is not a live engine (never created, or already destroyed)".into()));
        }
        // SAFETY: live (checked just above).
        let warnings = unsafe { &(*e).warnings };
        let w = warnings
            .get(i)
            .ok_or_else(|| Error::InvalidArgument(format!("warning index: expected below {}, found {i}", warnings.len())))?;
        out = w.as_ptr();
        Ok(())
    });
    out
}
