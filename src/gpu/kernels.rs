//! The WGSL kernels, embedded at build time, filled in per adapter and precision, and compiled into
//! pipelines with the layer's shapes as override constants.

use std::collections::HashMap;

/// Source of each kernel family.
pub const CONV: &str = include_str!("../../kernels/conv.wgsl");
/// 2x2 max pool.
pub const MAXPOOL: &str = include_str!("../../kernels/maxpool.wgsl");
/// RGB8 normalisation.
pub const FRAME: &str = include_str!("../../kernels/frame.wgsl");
/// Softmax and argmax of the head.
pub const HEAD: &str = include_str!("../../kernels/head.wgsl");

/// Fills `{{NAME}}` placeholders. `ENABLE_F16` is set from whether any type is f16.
pub fn instantiate(source: &str, subs: &[(&str, String)]) -> String {
    let mut out = source.to_string();
    let f16 = subs.iter().any(|(_, v)| v == "f16");
    out = out.replace("{{ENABLE_F16}}", if f16 { "enable f16;" } else { "" });
    for (k, v) in subs {
        out = out.replace(&format!("{{{{{k}}}}}"), v);
    }
    assert!(!out.contains("{{"), "unfilled placeholder in kernel: {}", &out[out.find("{{").unwrap()..][..30]);
    out
}

/// Storage binding of a kernel: `true` when read-only.
pub type Bindings<'a> = &'a [bool];

/// Builds pipelines, sharing shader modules and layouts between layers with the same source.
pub struct PipelineFactory<'a> {
    device: &'a wgpu::Device,
    modules: HashMap<String, wgpu::ShaderModule>,
    layouts: HashMap<Vec<bool>, (wgpu::BindGroupLayout, wgpu::PipelineLayout)>,
}

impl<'a> PipelineFactory<'a> {
    /// A factory on `device`.
    pub fn new(device: &'a wgpu::Device) -> Self {
        PipelineFactory { device, modules: HashMap::new(), layouts: HashMap::new() }
    }

    /// The device it builds on.
    pub fn device(&self) -> &'a wgpu::Device {
        self.device
    }

    /// The bind group layout for storage buffers `bindings` (index = binding).
    pub fn layout(&mut self, bindings: Bindings<'_>) -> &wgpu::BindGroupLayout {
        &self.layouts_for(bindings).0
    }

    fn layouts_for(&mut self, bindings: Bindings<'_>) -> &(wgpu::BindGroupLayout, wgpu::PipelineLayout) {
        let device = self.device;
        self.layouts.entry(bindings.to_vec()).or_insert_with(|| {
            let entries: Vec<_> = bindings
                .iter()
                .enumerate()
                .map(|(i, &read_only)| wgpu::BindGroupLayoutEntry {
                    binding: i as u32,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                })
                .collect();
            let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries: &entries });
            let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: None,
                bind_group_layouts: &[Some(&bgl)],
                immediate_size: 0,
            });
            (bgl, pl)
        })
    }

    /// A compute pipeline for `entry` of `source` with `constants`.
    pub fn pipeline(&mut self, label: &str, source: &str, entry: &str, bindings: Bindings<'_>, constants: &[(&str, f64)]) -> wgpu::ComputePipeline {
        let device = self.device;
        let module = self
            .modules
            .entry(source.to_string())
            .or_insert_with(|| device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            }))
            .clone();
        let layout = self.layouts_for(bindings).1.clone();
        device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(label),
            layout: Some(&layout),
            module: &module,
            entry_point: Some(entry),
            compilation_options: wgpu::PipelineCompilationOptions { constants, zero_initialize_workgroup_memory: false },
            cache: None,
        })
    }
}

/// Workgroups for `invocations` one-dimensional work items of 64 lanes, folded into a 2D grid past
/// the 65535-per-dimension limit. Returns `(x, y, invocations per row)`.
pub fn grid_1d(invocations: u64, max_per_dim: u32) -> (u32, u32, u32) {
    let groups = invocations.div_ceil(64).max(1);
    if groups <= max_per_dim as u64 {
        (groups as u32, 1, groups as u32 * 64)
    } else {
        let y = groups.div_ceil(max_per_dim as u64);
        (max_per_dim, y as u32, max_per_dim * 64)
    }
}
