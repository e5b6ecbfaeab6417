//! Adapter choice and device creation: a real GPU first, else a software adapter (lavapipe);
//! [`crate::EngineConfig::adapter`] (`SAFEUAV_ADAPTER` through `EngineConfig::from_env`) picks one
//! by name or index instead.

use super::select::{requested_adapter, ConvKernel, KernelConfig, MatrixUnit, Tiles};
use super::Tuning;
use crate::error::{Error, Result};
use std::sync::{Arc, Mutex};

/// An opened device and what it offers.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Name, driver, backend, type.
    pub info: wgpu::AdapterInfo,
    /// Limits granted (the adapter's own).
    pub limits: wgpu::Limits,
    /// Features granted.
    pub features: wgpu::Features,
    /// Register-tile shape for this adapter (the default of the register kernels).
    pub tiles: Tiles,
    /// The kernel every conv layer must run, when the caller fixed one.
    pub forced: Option<ConvKernel>,
    /// Where the cooperative-matrix kernel can run at f16: the adapter offers square f16 x f16 +
    /// f32 matrices of 16 or 8 (`EXPERIMENTAL_COOPERATIVE_MATRIX`, granted) and one fixed subgroup
    /// size. `None` elsewhere (lavapipe of Mesa 22 among them; Mesa 26's has 8x8x8).
    pub matrix: Option<MatrixUnit>,
    /// How engines on it use the tuning cache.
    pub tuning: Tuning,
    /// The first uncaptured device error, if any (validation, out of memory, device lost).
    pub error: Arc<Mutex<Option<String>>>,
    /// Why the device was lost, once it is (driver reset, removal, `Device::destroy`): every later
    /// run is refused with it; the remedy is a new engine.
    pub lost: Arc<Mutex<Option<String>>>,
}

/// Whether the adapter can run conv_matrix.wgsl, and on which fragments: cooperative matrices
/// (wgpu's experimental feature) of f16 x f16 + f32, 16x16x16 or else 8x8x8, and one fixed
/// subgroup size (its workgroup is one subgroup). Else what it offers instead, for the refusal of a
/// forced matrix kernel.
fn matrix_offer(adapter: &wgpu::Adapter, info: &wgpu::AdapterInfo) -> std::result::Result<MatrixUnit, String> {
    use wgpu::CooperativeScalarType as T;
    let features = adapter.features();
    if !features.contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX) {
        return Err("wgpu reports no cooperative matrices on it (EXPERIMENTAL_COOPERATIVE_MATRIX)".into());
    }
    if !features.contains(wgpu::Features::SHADER_F16) {
        return Err("it has cooperative matrices but no f16 in shaders (SHADER_F16)".into());
    }
    let shapes = adapter.cooperative_matrix_properties();
    let has = |f: u32| shapes.iter().any(|p| (p.m_size, p.n_size, p.k_size, p.ab_type, p.cr_type) == (f, f, f, T::F16, T::F32));
    let Some(frag) = [16, 8].into_iter().find(|&f| has(f)) else {
        let found: Vec<String> = shapes
            .iter()
            .map(|p| format!("{}x{}x{} {:?}x{:?}+{:?}", p.m_size, p.n_size, p.k_size, p.ab_type, p.ab_type, p.cr_type))
            .collect();
        return Err(format!(
            "expected 16x16x16 or 8x8x8 f16 x f16 + f32 cooperative matrices, found {}",
            if found.is_empty() { "no shapes".to_string() } else { found.join(", ") }
        ));
    };
    if info.subgroup_min_size != info.subgroup_max_size {
        return Err(format!(
            "it has {frag}x{frag}x{frag} f16 matrices but subgroups of {} to {} invocations, not one fixed size",
            info.subgroup_min_size, info.subgroup_max_size
        ));
    }
    Ok(MatrixUnit { subgroup: info.subgroup_min_size, frag })
}

/// Rank of an adapter kind: real GPUs before virtual ones before software rasterisers.
fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// One line about an adapter, for messages and reports.
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    let driver = if info.driver_info.is_empty() { info.driver.clone() } else { format!("{} {}", info.driver, info.driver_info) };
    format!("{} ({:?}, {:?}, driver {})", info.name, info.backend, info.device_type, driver.trim())
}

/// Every adapter wgpu finds, best first.
pub fn adapters() -> Vec<wgpu::Adapter> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    let mut list = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
    list.sort_by_key(|a| rank(a.get_info().device_type));
    list
}

/// What the best-ranked adapter is, without opening it (`None`: wgpu finds none).
pub fn best_adapter() -> Option<wgpu::AdapterInfo> {
    adapters().first().map(|a| a.get_info())
}

/// Picks an adapter: `choice` is an index into [`adapters`], `cpu` for a
/// software adapter, or part of an adapter's name; without one, the best-ranked adapter.
fn pick(choice: Option<&str>) -> Result<wgpu::Adapter> {
    let mut list = adapters();
    let names = |list: &[wgpu::Adapter]| {
        list.iter().enumerate().map(|(i, a)| format!("  {i}: {}", describe(&a.get_info()))).collect::<Vec<_>>().join("\n")
    };
    if list.is_empty() {
        return Err(Error::NoDevice(
            "wgpu found no adapter (install a Vulkan driver; on Debian `apt-get install mesa-vulkan-drivers libvulkan1` gives the software one)".into(),
        ));
    }
    let Some(choice) = requested_adapter(choice) else {
        return Ok(list.remove(0));
    };
    let found = if let Ok(i) = choice.parse::<usize>() {
        (i < list.len()).then_some(i)
    } else if choice.eq_ignore_ascii_case("cpu") || choice.eq_ignore_ascii_case("software") {
        list.iter().position(|a| a.get_info().device_type == wgpu::DeviceType::Cpu)
    } else {
        let c = choice.to_lowercase();
        list.iter().position(|a| a.get_info().name.to_lowercase().contains(&c))
    };
    match found {
        Some(i) => Ok(list.remove(i)),
        None => Err(Error::NoDevice(format!("no adapter matches '{choice}'; found:\n{}", names(&list)))),
    }
}

impl Gpu {
    /// Opens the chosen adapter with every feature the engine can use that it has, and its own
    /// limits; `kernels` says how conv kernels are chosen (register tiles: `kernels.tiles`, else
    /// the adapter kind's default).
    pub fn open(choice: Option<&str>, kernels: &KernelConfig) -> Result<Gpu> {
        let tiles = kernels.tiles;
        if let Some(t) = tiles {
            t.check()?;
        }
        if let Some(b) = kernels.block {
            b.check()?;
        }
        let adapter = pick(choice)?;
        let info = adapter.get_info();
        let wanted = wgpu::Features::SHADER_F16
            | wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let offered = matrix_offer(&adapter, &info);
        let limits = adapter.limits();
        let open = |matrix: bool| {
            let extra = if matrix { wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX } else { wgpu::Features::empty() };
            let desc = wgpu::DeviceDescriptor {
                label: Some("safeuav"),
                required_features: adapter.features() & wanted | extra,
                required_limits: limits.clone(),
                // SAFETY: wgpu's experimental features are only enabled when the adapter reports
                // cooperative matrices; conv_matrix.wgsl keeps its matrix operations in uniform
                // control flow of whole subgroups, as the Vulkan and Metal specs require, and
                // tuning holds its output to the register kernel's before using it (verify.rs).
                experimental_features: if matrix { unsafe { wgpu::ExperimentalFeatures::enabled() } } else { Default::default() },
                ..Default::default()
            };
            pollster::block_on(adapter.request_device(&desc)).map(|(d, q)| (d, q, desc.required_features))
        };
        // An experimental feature must never cost the engine its device: without it on refusal.
        let (device, queue, features, matrix) = match offered.is_ok().then(|| open(true)) {
            Some(Ok((d, q, f))) => (d, q, f, offered.clone()),
            _ => {
                let (d, q, f) = open(false).map_err(|e| Error::NoDevice(format!("{}: cannot open device: {e}", describe(&info))))?;
                (d, q, f, Err(offered.err().unwrap_or_else(|| "it refused a device with cooperative matrices".into())))
            }
        };
        let error = Arc::new(Mutex::new(None));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink.lock().unwrap_or_else(|p| p.into_inner());
            slot.get_or_insert_with(|| e.to_string());
        }));
        // lavapipe runs a workgroup on one CPU thread: wide register tiles pay there (docs/DESIGN.md §8),
        // and the sliding window gains from 16 pixels (Large: 281 -> 220 ms a 64->64 conv at 240x320)
        // while the other kernels lose from it; Small's 16-channel layers at full size gain from
        // 16 channels per invocation (up1_tr 25 -> 15 ms), the rest lose. On GPUs smaller tiles keep more invocations in flight.
        let lost = Arc::new(Mutex::new(None));
        let lost_sink = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            *lost_sink.lock().unwrap_or_else(|p| p.into_inner()) = Some(format!("{reason:?}: {message}"));
        });
        let given: Vec<ConvKernel> =
            [tiles.map(ConvKernel::Register), kernels.block.map(ConvKernel::Tiled), kernels.matrix.map(ConvKernel::Matrix)]
                .into_iter()
                .flatten()
                .collect();
        if given.len() > 1 {
            let names: Vec<String> = given.iter().map(|k| k.to_string()).collect();
            return Err(Error::InvalidArgument(format!(
                "conv kernels: {} were all given (register tiles by tiles or SAFEUAV_TILES, a workgroup block, a matrix shape); give one",
                names.join(" and ")
            )));
        }
        let forced = given.first().copied();
        if let Some(ConvKernel::Matrix(m)) = forced {
            m.check()?;
            if matrix.as_ref() != Ok(&m.unit()) {
                return Err(Error::InvalidArgument(format!(
                    "conv kernel {m}: this adapter ({}) {}",
                    describe(&info),
                    match &matrix {
                        Ok(u) => format!(
                            "has k{} fragments and subgroups of {}: a matrix kernel -k{}-s{} runs there",
                            u.frag, u.subgroup, u.frag, u.subgroup
                        ),
                        Err(why) => format!("cannot run it: {why}"),
                    }
                )));
            }
        }
        let tiles = tiles.unwrap_or(match info.device_type {
            wgpu::DeviceType::Cpu => Tiles::SOFTWARE,
            _ => Tiles::HARDWARE,
        });
        Ok(Gpu { device, queue, info, limits, features, tiles, forced, matrix: matrix.ok(), tuning: kernels.tuning.clone(), error, lost })
    }

    /// Whether it is a software rasteriser (lavapipe, llvmpipe, SwiftShader).
    pub fn software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Waits for a submission (at most `timeout`), then reports any device error.
    pub fn wait(&self, index: wgpu::SubmissionIndex, timeout: std::time::Duration) -> Result<()> {
        self.device.poll(wgpu::PollType::Wait { submission_index: Some(index), timeout: Some(timeout) }).map_err(|e| {
            // A lost device is reported by its callback, which runs on a poll: poll once more so
            // that the error says the device is gone rather than that a wait failed.
            let _ = self.device.poll(wgpu::PollType::Poll);
            self.alive().err().unwrap_or_else(|| Error::Gpu(format!("waiting for the GPU: {e}")))
        })?;
        self.check()
    }

    /// [`Error::Gpu`] once the device is lost.
    pub fn alive(&self) -> Result<()> {
        match &*self.lost.lock().unwrap_or_else(|p| p.into_inner()) {
            Some(why) => Err(Error::Gpu(format!("the device {} was lost ({why}); build a new engine", self.info.name))),
            None => Ok(()),
        }
    }

    /// Maps `buffer` (MAP_READ, its work submitted) and copies it out: for build-time and profiling
    /// reads (the frame loop's readback reuses its own buffers, `readback.rs`). `what` names it in
    /// errors.
    pub fn read_mapped(&self, buffer: &wgpu::Buffer, what: &str, timeout: std::time::Duration) -> Result<Vec<u8>> {
        let state = Arc::new(std::sync::atomic::AtomicU8::new(0));
        let done = state.clone();
        buffer
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| done.store(if r.is_ok() { 1 } else { 2 }, std::sync::atomic::Ordering::Release));
        self.device
            .poll(wgpu::PollType::Wait { submission_index: None, timeout: Some(timeout) })
            .map_err(|e| Error::Gpu(format!("reading {what} back: {e}")))?;
        if state.load(std::sync::atomic::Ordering::Acquire) != 1 {
            return Err(Error::Gpu(format!("reading {what} back failed")));
        }
        let bytes = buffer.slice(..).get_mapped_range().map(|view| view.to_vec());
        // Unmapped whatever happened.
        buffer.unmap();
        bytes.map_err(|e| Error::Gpu(format!("cannot map {what}: {e}")))
    }

    /// The first device error since it was opened (or its loss), as an [`Error::Gpu`].
    pub fn check(&self) -> Result<()> {
        self.alive()?;
        match self.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }
}
