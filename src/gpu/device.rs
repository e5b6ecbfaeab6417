//! Adapter choice and device creation: a real GPU first, else a software adapter (lavapipe);
//! `SAFEUAV_ADAPTER` or [`crate::EngineConfig::adapter`] picks one by name or index instead.

use crate::error::{Error, Result};
use std::sync::{Arc, Mutex};

/// Register-tile shape of the conv kernel, chosen per adapter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tiles {
    /// Output pixels per invocation along a row.
    pub px: u32,
    /// vec4 groups of output channels per invocation.
    pub cov: u32,
}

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
    /// Conv tile shape for this adapter.
    pub tiles: Tiles,
    /// The first uncaptured device error, if any (validation, out of memory, device lost).
    pub error: Arc<Mutex<Option<String>>>,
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

/// Picks an adapter: `choice` (or `SAFEUAV_ADAPTER`) is an index into [`adapters`], `cpu` for a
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
    let env = std::env::var("SAFEUAV_ADAPTER").ok();
    let Some(choice) = choice.map(str::to_string).or(env).filter(|c| !c.is_empty()) else {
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

/// `SAFEUAV_TILES=PXxCO` (e.g. `8x8`: 8 pixels by 8 output channels per invocation) overrides the
/// tile shape, for tuning on a new adapter.
fn tiles_from_env() -> Result<Option<Tiles>> {
    let Ok(v) = std::env::var("SAFEUAV_TILES") else {
        return Ok(None);
    };
    let bad = || Error::InvalidArgument(format!("SAFEUAV_TILES must be PXxCO with PX in 1..=16 and CO in 4, 8, 12, 16; found '{v}'"));
    let (px, co) = v.split_once('x').ok_or_else(bad)?;
    let (px, co): (u32, u32) = (px.parse().map_err(|_| bad())?, co.parse().map_err(|_| bad())?);
    if !(1..=16).contains(&px) || co % 4 != 0 || !(4..=16).contains(&co) {
        return Err(bad());
    }
    Ok(Some(Tiles { px, cov: co / 4 }))
}

impl Gpu {
    /// Opens the chosen adapter with every feature the engine can use that it has, and its own limits.
    pub fn open(choice: Option<&str>) -> Result<Gpu> {
        let adapter = pick(choice)?;
        let info = adapter.get_info();
        let wanted = wgpu::Features::SHADER_F16
            | wgpu::Features::TIMESTAMP_QUERY
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_PASSES
            | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let features = adapter.features() & wanted;
        let limits = adapter.limits();
        let desc = wgpu::DeviceDescriptor {
            label: Some("safeuav"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc))
            .map_err(|e| Error::NoDevice(format!("{}: cannot open device: {e}", describe(&info))))?;
        let error = Arc::new(Mutex::new(None));
        let sink = error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut slot = sink.lock().unwrap_or_else(|p| p.into_inner());
            slot.get_or_insert_with(|| e.to_string());
        }));
        // lavapipe runs a workgroup on one CPU thread: wide register tiles pay there (lavapipe.md §5).
        // On GPUs smaller tiles keep more invocations in flight.
        let tiles = tiles_from_env()?.unwrap_or(match info.device_type {
            wgpu::DeviceType::Cpu => Tiles { px: 8, cov: 2 },
            _ => Tiles { px: 4, cov: 2 },
        });
        Ok(Gpu { device, queue, info, limits, features, tiles, error })
    }

    /// The first device error since it was opened, as an [`Error::Gpu`].
    pub fn check(&self) -> Result<()> {
        match self.error.lock().unwrap_or_else(|p| p.into_inner()).take() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }
}
