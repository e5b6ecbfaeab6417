//! The WGSL kernels, embedded at build time, filled in per adapter and precision, and compiled into
//! pipelines with the layer's shapes as override constants.

use std::collections::HashMap;

pub use super::sources::*;

/// Fills `{{NAME}}` placeholders. `ENABLE_F16` is set from whether any type is f16.
pub fn instantiate(source: &str, subs: &[(&str, String)]) -> String {
    let mut out = source.to_string();
    let f16 = subs.iter().any(|(_, v)| v == "f16" || v.contains("<f16>"));
    out = out.replace("{{ENABLE_F16}}", if f16 { "enable f16;" } else { "" });
    for (k, v) in subs {
        out = out.replace(&format!("{{{{{k}}}}}"), v);
    }
    assert!(!out.contains("{{"), "unfilled placeholder in kernel: {}", &out[out.find("{{").unwrap()..][..30]);
    let counts: HashMap<String, usize> = subs.iter().filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?))).collect();
    let lines = expand_uses(out.lines().collect());
    let lines: Vec<&str> = lines.iter().map(|l| l.as_str()).collect();
    unroll(&lines, &counts).join("\n")
}

/// Takes out `// @define(NAME)` ... `// @end` blocks and puts each block's lines in place of every
/// `// @use(NAME)` line (uses inside a block too): one text for code a kernel needs in two places
/// (the double-buffered tiled kernel's prologue and loop) without a function call between register
/// tiles and their use. The templates are this crate's own constants: a malformed one (an unclosed
/// block, an unknown name) is a bug that panics here as it does in `unroll`, and the naga test
/// instantiates every variant, so none reaches a user.
fn expand_uses(lines: Vec<&str>) -> Vec<String> {
    let opens = |l: &str| l.starts_with("// @unroll(") || l.starts_with("// @if(") || l.starts_with("// @define(");
    let mut blocks: HashMap<&str, Vec<&str>> = HashMap::new();
    let mut rest = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if let Some(name) = lines[i].trim().strip_prefix("// @define(").and_then(|r| r.strip_suffix(')')) {
            let (mut depth, mut j) = (1, i + 1);
            while depth > 0 {
                let l = lines[j].trim();
                depth += opens(l) as i32 - (l == "// @end") as i32;
                j += 1;
            }
            blocks.insert(name.trim(), lines[i + 1..j - 1].to_vec());
            i = j;
        } else {
            rest.push(lines[i]);
            i += 1;
        }
    }
    fn put(lines: &[&str], blocks: &HashMap<&str, Vec<&str>>, depth: usize, out: &mut Vec<String>) {
        assert!(depth < 8, "kernel template: @use nested too deep (a block using itself?)");
        for l in lines {
            match l.trim().strip_prefix("// @use(").and_then(|r| r.strip_suffix(')')) {
                Some(name) => put(&blocks[name.trim()], blocks, depth + 1, out),
                None => out.push(l.to_string()),
            }
        }
    }
    let mut out = Vec::new();
    put(&rest, &blocks, 0, &mut out);
    out
}

/// Replaces `{var}` by `k` and `{var+N}` by `k + N` (neighbours in a sliding window).
fn substitute(line: &str, var: &str, k: usize) -> String {
    let open = format!("{{{var}");
    let mut out = String::new();
    let mut rest = line;
    while let Some(at) = rest.find(&open) {
        let tail = &rest[at + open.len()..];
        let Some(close) = tail.find('}') else { break };
        let inner = &tail[..close];
        let offset = if inner.is_empty() { Some(0) } else { inner.strip_prefix('+').and_then(|n| n.parse::<usize>().ok()) };
        match offset {
            Some(n) => {
                out.push_str(&rest[..at]);
                out.push_str(&(k + n).to_string());
                rest = &tail[close + 1..];
            }
            None => {
                out.push_str(&rest[..at + open.len()]);
                rest = tail;
            }
        }
    }
    out.push_str(rest);
    out
}

/// Expands `// @unroll(v, N)` ... `// @end` blocks (nestable; `// @if(FLAG)` blocks too, below): the lines in between repeated with
/// `{v}` replaced by 0..N-1 (and `{v+K}` by the K-th next one), N being a numeric placeholder value (e.g. PX). Register tiles stay
/// registers this way on drivers that would not unroll the loop themselves.
fn unroll(lines: &[&str], counts: &HashMap<String, usize>) -> Vec<String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i].trim();
        let opens = |l: &str| l.starts_with("// @unroll(") || l.starts_with("// @if(");
        // The block's end: its matching `// @end`.
        let end = || {
            let (mut depth, mut j) = (1, i + 1);
            while depth > 0 {
                let l = lines[j].trim();
                depth += opens(l) as i32 - (l == "// @end") as i32;
                j += 1;
            }
            j
        };
        if let Some(args) = line.strip_prefix("// @unroll(").and_then(|r| r.strip_suffix(')')) {
            let (var, count) = args.split_once(',').expect("@unroll(var, COUNT)");
            let n = counts[count.trim()];
            let j = end();
            let body = unroll(&lines[i + 1..j - 1], counts);
            let var = var.trim();
            for k in 0..n {
                out.extend(body.iter().map(|l| substitute(l, var, k)));
            }
            i = j;
        } else if let Some(flag) = line.strip_prefix("// @if(").and_then(|r| r.strip_suffix(')')) {
            // `// @if(FLAG)` / `// @if(!FLAG)` ... `// @end`: the lines kept when the numeric
            // placeholder FLAG is non-zero (zero).
            let (negated, flag) = flag.strip_prefix('!').map_or((false, flag), |f| (true, f));
            let j = end();
            if (counts[flag.trim()] != 0) != negated {
                out.extend(unroll(&lines[i + 1..j - 1], counts));
            }
            i = j;
        } else {
            out.push(lines[i].to_string());
            i += 1;
        }
    }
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
    pub fn pipeline(
        &mut self,
        label: &str,
        source: &str,
        entry: &str,
        bindings: Bindings<'_>,
        constants: &[(&str, f64)],
    ) -> wgpu::ComputePipeline {
        let device = self.device;
        let module = self
            .modules
            .entry(source.to_string())
            .or_insert_with(|| {
                device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(label),
                    source: wgpu::ShaderSource::Wgsl(source.into()),
                })
            })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unroll_repeats_and_if_keeps_or_drops() {
        let src = "a\n// @unroll(k, N)\nx{k} y{k+1}\n// @if(F)\nf{k}\n// @end\n// @if(!F)\nnf{k}\n// @end\n// @end\nb";
        let on = instantiate(src, &[("N", "2".into()), ("F", "1".into())]);
        assert_eq!(on, "a\nx0 y1\nf0\nx1 y2\nf1\nb");
        let off = instantiate(src, &[("N", "2".into()), ("F", "0".into())]);
        assert_eq!(off, "a\nx0 y1\nnf0\nx1 y2\nnf1\nb");
    }

    #[test]
    fn a_defined_block_stands_in_for_each_use() {
        let src = "// @define(B)\n  b{k}\n// @if(F)\n  f\n// @end\n// @end\na\n// @unroll(k, N)\n// @use(B)\n// @end\n// @use(B)\nz";
        let out = instantiate(src, &[("N", "2".into()), ("F", "1".into())]);
        assert_eq!(out, "a\n  b0\n  f\n  b1\n  f\n  b{k}\n  f\nz");
    }
}
