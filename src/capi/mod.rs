//! The C ABI (`include/safeuav.h`): an engine handle, status codes, and the last error's message per
//! thread. No panic crosses the boundary: every entry point catches it and returns
//! `SUAV_ERR_INTERNAL`.
//!
//! Threading: one engine must not be used from two threads at once; different engines may run on
//! different threads. `suav_last_error` is per thread.
//!
//! Handles are checked: every engine `create` returns is recorded, so a pointer that is not a live
//! engine (never created, or already destroyed) is `SUAV_ERR_INVALID_ARGUMENT`, and destroying one
//! twice is a no-op, not a double free. Lengths and strides are checked, with overflow-checked
//! arithmetic, before any caller buffer is looked at.

#![allow(non_camel_case_types)]

mod handles;
pub mod landing;
pub mod mavlink;
pub mod pipeline;
pub mod tuning;

use crate::engine::{Backend, Engine, EngineConfig, Input, Output, Precision};
use crate::error::Error;
use crate::model::Model;
use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// The engines `create` returned and `destroy` has not freed.
pub(crate) static ENGINES: handles::Handles = handles::Handles::new("engine");

/// Status of every call (`suav_status` in C).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_status {
    /// Success.
    SUAV_OK = 0,
    /// A null pointer, a wrong length or an unsupported configuration.
    SUAV_ERR_INVALID_ARGUMENT,
    /// A file could not be read.
    SUAV_ERR_IO,
    /// The model file is not valid.
    SUAV_ERR_MODEL,
    /// No GPU adapter (with the GPU backend).
    SUAV_ERR_NO_DEVICE,
    /// The GPU failed while running.
    SUAV_ERR_DEVICE_LOST,
    /// A bug: an internal panic was caught.
    SUAV_ERR_INTERNAL,
    /// A numerical fault: a NaN or infinity in the input, inside the net or in its output. The
    /// output was poisoned (NaN values, class 255 = unknown): never read it as a result.
    SUAV_ERR_NON_FINITE,
    /// More memory (or a larger device binding) than is available or allowed.
    SUAV_ERR_TOO_LARGE,
}

/// Backend choice (`suav_backend`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_backend {
    /// A hardware GPU if found, else the fast CPU engine (never a software Vulkan adapter).
    SUAV_BACKEND_AUTO = 0,
    /// GPU only (a software adapter too).
    SUAV_BACKEND_GPU,
    /// The fast CPU engine.
    SUAV_BACKEND_CPU,
    /// The plain CPU reference engine.
    SUAV_BACKEND_REFERENCE,
}

/// Precision (`suav_precision`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_precision {
    /// f32.
    SUAV_PRECISION_F32 = 0,
    /// f16 storage, f32 accumulation (GPU with SHADER_F16).
    SUAV_PRECISION_F16,
}

/// Engine configuration (`suav_config`).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct suav_config {
    /// Frame height, a multiple of 8.
    pub height: u32,
    /// Frame width, a multiple of 8.
    pub width: u32,
    /// Frames per run.
    pub batch: u32,
    /// Backend (an int in C; out-of-range values are rejected).
    pub backend: u32,
    /// Precision (likewise).
    pub precision: u32,
}

/// An engine behind an opaque pointer.
pub struct suav_engine {
    engine: Engine,
    /// [`Engine::device`] for `suav_engine_device`, made once.
    device: CString,
    /// [`Engine::warnings`] for `suav_engine_warning`, made once.
    warnings: Vec<CString>,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(msg: &str) {
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

fn status_of(e: &Error) -> suav_status {
    match e {
        Error::Config(_) | Error::InvalidArgument(_) | Error::BufferLength { .. } | Error::Image { .. } => {
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        }
        Error::Io { .. } => suav_status::SUAV_ERR_IO,
        Error::Model { .. } => suav_status::SUAV_ERR_MODEL,
        Error::NoDevice(_) => suav_status::SUAV_ERR_NO_DEVICE,
        Error::Gpu(_) => suav_status::SUAV_ERR_DEVICE_LOST,
        Error::NonFinite { .. } => suav_status::SUAV_ERR_NON_FINITE,
        Error::TooLarge { .. } => suav_status::SUAV_ERR_TOO_LARGE,
    }
}

/// Runs `f`, turning errors and panics into a status and the thread's last error.
pub(crate) fn guard(f: impl FnOnce() -> Result<(), Error>) -> suav_status {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(())) => {
            set_error("");
            suav_status::SUAV_OK
        }
        Ok(Err(e)) => {
            set_error(&e.to_string());
            status_of(&e)
        }
        Err(panic) => {
            let what = panic.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| panic.downcast_ref::<String>().cloned());
            set_error(&format!("internal error: {}", what.unwrap_or_else(|| "panic".into())));
            suav_status::SUAV_ERR_INTERNAL
        }
    }
}

pub(crate) fn null(what: &str) -> Error {
    Error::InvalidArgument(format!("{what} is null"))
}

pub(crate) fn engine_config(config: *const suav_config) -> Result<EngineConfig, Error> {
    // SAFETY: the caller passes a valid pointer or null (checked).
    let c = unsafe { config.as_ref() }.ok_or_else(|| null("config"))?;
    let backend = match c.backend {
        0 => Backend::Auto,
        1 => Backend::Gpu,
        2 => Backend::Cpu,
        3 => Backend::Reference,
        other => return Err(Error::InvalidArgument(format!("backend must be 0 (auto), 1 (gpu), 2 (cpu) or 3 (reference), found {other}"))),
    };
    let precision = match c.precision {
        0 => Precision::F32,
        1 => Precision::F16,
        other => return Err(Error::InvalidArgument(format!("precision must be 0 (f32) or 1 (f16), found {other}"))),
    };
    let (height, width, batch) = (c.height as usize, c.width as usize, c.batch as usize);
    // Sizes are checked before any model is read (a bad config fails fast); the channels are the
    // model's and are checked with it.
    crate::net::NetConfig::new(crate::net::Arch::Small, 3, 1).with_size(height, width, batch).validate()?;
    // The environment's settings (SAFEUAV_ADAPTER, SAFEUAV_MEMORY_LIMIT, ...) under the struct's.
    Ok(EngineConfig { height, width, batch, backend, precision, ..EngineConfig::from_env()? })
}

/// The shared body of the create entry points: check `out`, load the model, build, hand it over.
pub(crate) fn create(out: *mut *mut suav_engine, config: EngineConfig, load: impl FnOnce() -> Result<Model, Error>) -> Result<(), Error> {
    if out.is_null() {
        return Err(null("out"));
    }
    let engine = Engine::new(&load()?, &config)?;
    let c_string = |s: &str| CString::new(s.replace('\0', " ")).unwrap_or_default();
    let device = c_string(engine.device());
    let warnings = engine.warnings().iter().map(|w| c_string(w)).collect();
    let handle = Box::into_raw(Box::new(suav_engine { engine, device, warnings }));
    ENGINES.insert(handle);
    // SAFETY: `out` was checked non-null above.
    unsafe { *out = handle };
    Ok(())
}

/// Loads a model file and builds an engine into `*out`.
///
/// # Safety
/// `model_path` is a NUL-terminated string, `config` and `out` valid pointers (or null: an error).
#[no_mangle]
pub unsafe extern "C" fn suav_engine_create(
    model_path: *const c_char,
    config: *const suav_config,
    out: *mut *mut suav_engine,
) -> suav_status {
    guard(|| {
        create(out, engine_config(config)?, || {
            // SAFETY: checked non-null; the caller promises NUL termination.
            let path = unsafe { model_path.as_ref().map(|p| CStr::from_ptr(p)) }.ok_or_else(|| null("model_path"))?;
            Model::load(path.to_str().map_err(|_| Error::InvalidArgument("model_path is not UTF-8".into()))?)
        })
    })
}

/// Builds an engine from a model file held in memory (`len` bytes at `data`).
///
/// # Safety
/// `data` points to `len` readable bytes; `config` and `out` are valid pointers (or null: an error).
#[no_mangle]
pub unsafe extern "C" fn suav_engine_create_from_memory(
    data: *const u8,
    len: usize,
    config: *const suav_config,
    out: *mut *mut suav_engine,
) -> suav_status {
    guard(|| {
        create(out, engine_config(config)?, || {
            if data.is_null() {
                return Err(null("data"));
            }
            // SAFETY: the caller promises `len` readable bytes at `data`.
            Model::from_bytes(unsafe { std::slice::from_raw_parts(data, len) }, "<memory>")
        })
    })
}

/// Writes one output frame's height, width and channels.
///
/// # Safety
/// `e` is an engine from `suav_engine_create*`; the others are valid pointers or null.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_output_shape(
    e: *const suav_engine,
    height: *mut u32,
    width: *mut u32,
    channels: *mut u32,
) -> suav_status {
    guard(|| {
        let e = &*engine_mut(e.cast_mut())?;
        if height.is_null() || width.is_null() || channels.is_null() {
            return Err(null("an output pointer"));
        }
        let (h, w, c) = e.output_shape();
        // SAFETY: checked non-null.
        unsafe {
            *height = h as u32;
            *width = w as u32;
            *channels = c as u32;
        }
        Ok(())
    })
}

/// What the engine runs on, and why `auto` chose it (e.g. `cpu fast (avx512 kernels, 2 threads); not
/// a GPU: the best GPU adapter, llvmpipe ..., is a software rasteriser ...`): a NUL-terminated string
/// owned by the engine, valid until it is destroyed. Null (with the reason in `suav_last_error`)
/// for a pointer that is not a live engine.
///
/// # Safety
/// `e` is null or a pointer from `suav_engine_create*`.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_device(e: *const suav_engine) -> *const c_char {
    let mut out = std::ptr::null();
    guard(|| {
        engine_mut(e.cast_mut())?;
        // SAFETY: checked live just above.
        out = unsafe { (*e).device.as_ptr() };
        Ok(())
    });
    out
}

pub(crate) fn engine_mut<'a>(e: *mut suav_engine) -> Result<&'a mut Engine, Error> {
    ENGINES.check(e)?;
    // SAFETY: `e` came from `create` and was not destroyed (checked above); the caller does not use
    // it on another thread at the same time (the header's contract).
    Ok(unsafe { &mut (*e).engine })
}

/// The caller's RGB8 frames: exactly the bytes the engine reads (every row but the last at full
/// stride), computed with overflow checks before a slice is made.
pub(crate) fn rgb_frames<'a>(e: &Engine, rgb: *const u8, row_stride: usize) -> Result<&'a [u8], Error> {
    if rgb.is_null() {
        return Err(null("rgb"));
    }
    let c = e.plan().config;
    let span = crate::frame::rgb8_span(c.height, c.width, c.batch, row_stride)?;
    // SAFETY: the header documents that `rgb` holds batch * height rows of `row_stride` bytes;
    // `span` is no more than that and fits the address space (checked).
    Ok(unsafe { std::slice::from_raw_parts(rgb, span) })
}

/// `len` elements at `ptr` as a slice, once `len` is the `expected` count (checked first, so that
/// no slice longer than the engine's buffers is ever made from a caller's length).
///
/// # Safety
/// `ptr` holds `len` writable elements (the caller's contract).
pub(crate) unsafe fn caller_slice<'a, T>(
    ptr: *mut T,
    len: usize,
    expected: usize,
    what: &str,
    unit: &'static str,
) -> Result<&'a mut [T], Error> {
    if ptr.is_null() {
        return Err(null(what));
    }
    crate::numeric::check_len(what, unit, len, expected)?;
    // SAFETY: non-null, `len` elements by the caller's contract, and `len` is the engine's own
    // buffer length, which fits the address space.
    Ok(unsafe { std::slice::from_raw_parts_mut(ptr, len) })
}

/// Runs on `batch` RGB8 frames (rows of `row_stride_bytes`, frames back to back), normalised as the
/// model declares; writes `out_len` floats `[batch, H, W, Cout]`.
///
/// # Safety
/// `rgb` holds `batch * height * row_stride_bytes` bytes; `out` holds `out_len` floats.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_run_rgb8(
    e: *mut suav_engine,
    rgb: *const u8,
    row_stride_bytes: usize,
    out: *mut f32,
    out_len: usize,
) -> suav_status {
    // SAFETY: forwarded from this function's contract.
    unsafe { run_rgb8_into(e, rgb, row_stride_bytes, (out, out_len), "out") }
}

/// What a caller's output buffer holds: f32 values, or u8 classes.
trait CallerOutput: Sized {
    /// Its unit, in messages.
    const UNIT: &'static str;
    /// Elements the engine writes.
    fn expected(e: &Engine) -> usize;
    /// As the engine's output.
    fn wrap(out: &mut [Self]) -> Output<'_>;
}

impl CallerOutput for f32 {
    const UNIT: &'static str = "f32 elements";
    fn expected(e: &Engine) -> usize {
        e.plan().output_len()
    }
    fn wrap(out: &mut [f32]) -> Output<'_> {
        Output::F32(out)
    }
}

impl CallerOutput for u8 {
    const UNIT: &'static str = "bytes";
    fn expected(e: &Engine) -> usize {
        let c = e.plan().config;
        c.batch * c.height * c.width
    }
    fn wrap(out: &mut [u8]) -> Output<'_> {
        Output::Classes(out)
    }
}

/// The shared body of the RGB8 entry points: check, wrap the caller's output, run.
///
/// # Safety
/// As `suav_engine_run_rgb8`, with `out` holding `len` elements of `T`.
unsafe fn run_rgb8_into<T: CallerOutput>(
    e: *mut suav_engine,
    rgb: *const u8,
    row_stride: usize,
    (out, len): (*mut T, usize),
    what: &str,
) -> suav_status {
    guard(|| {
        let e = engine_mut(e)?;
        let frames = rgb_frames(e, rgb, row_stride)?;
        // SAFETY: the caller promises `len` writable elements at `out`.
        let out = unsafe { caller_slice(out, len, T::expected(e), what, T::UNIT)? };
        e.infer(Input::Rgb8 { data: frames, row_stride }, T::wrap(out))
    })
}

/// Like `suav_engine_run_rgb8`, writing the class of each pixel (argmax, `[batch, H, W]` bytes).
///
/// # Safety
/// As `suav_engine_run_rgb8`; `classes` holds `classes_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_run_rgb8_classes(
    e: *mut suav_engine,
    rgb: *const u8,
    row_stride_bytes: usize,
    classes: *mut u8,
    classes_len: usize,
) -> suav_status {
    // SAFETY: forwarded from this function's contract.
    unsafe { run_rgb8_into(e, rgb, row_stride_bytes, (classes, classes_len), "classes") }
}

/// Runs on `in_len` floats `[batch, H, W, Cin]`, writing `out_len` floats `[batch, H, W, Cout]`.
///
/// # Safety
/// `nhwc` holds `in_len` floats and `out` holds `out_len` floats.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_run_f32(
    e: *mut suav_engine,
    nhwc: *const f32,
    in_len: usize,
    out: *mut f32,
    out_len: usize,
) -> suav_status {
    guard(|| {
        let e = engine_mut(e)?;
        let (input_len, output_len) = (e.plan().input_len(), e.plan().output_len());
        // SAFETY: the caller promises the lengths; the input is only read.
        let input = unsafe { caller_slice(nhwc.cast_mut(), in_len, input_len, "nhwc", "f32 elements")? };
        // SAFETY: likewise.
        let out = unsafe { caller_slice(out, out_len, output_len, "out", "f32 elements")? };
        e.run(input, out)
    })
}

/// The out-of-domain verdict on image `image` of the engine's last run: its score, the threshold,
/// and 1 / 0 for in / out of the model's domain (out also when featureless or refused by the
/// guard's outlier head, whatever the score). SUAV_ERR_INVALID_ARGUMENT when the model has no
/// calibrated guard (`safeuav calibrate`), the last run failed, or `image` is out of the batch.
///
/// # Safety
/// `e` is null or an engine; the three outputs are valid for writing.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_domain(
    e: *mut suav_engine,
    image: u32,
    score: *mut f32,
    threshold: *mut f32,
    in_domain: *mut i32,
) -> suav_status {
    guard(|| {
        let e = engine_mut(e)?;
        if score.is_null() || threshold.is_null() || in_domain.is_null() {
            return Err(null("score, threshold or in_domain"));
        }
        let d = e.domain().ok_or_else(|| {
            Error::InvalidArgument("the model has no out-of-domain guard (safeuav calibrate fits one), or the last run failed".into())
        })?;
        let d = d.get(image as usize).ok_or_else(|| Error::InvalidArgument(format!("image {image} is beyond the batch of {}", d.len())))?;
        // SAFETY: checked non-null.
        unsafe {
            *score = d.score;
            *threshold = d.threshold;
            *in_domain = i32::from(d.in_domain);
        }
        Ok(())
    })
}

/// The message of the last failed call on this thread ("" after a success); valid until the next
/// call on this thread.
#[no_mangle]
pub extern "C" fn suav_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Frees an engine. Null, and a pointer that is not a live engine (destroyed already, or never
/// created), are ignored: destroying twice is harmless.
///
/// # Safety
/// `e` is null or came from `suav_engine_create*`; it is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn suav_engine_destroy(e: *mut suav_engine) {
    if !ENGINES.remove(e) {
        return;
    }
    // SAFETY: created by Box::into_raw in `create` and still live (just removed from the set, so
    // no second destroy can reach here).
    let _ = catch_unwind(AssertUnwindSafe(|| drop(unsafe { Box::from_raw(e) })));
}
