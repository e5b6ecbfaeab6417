//! The WGSL kernels, embedded at build time, filled in per adapter and precision, and compiled into
//! pipelines with the layer's shapes as override constants.

use std::collections::HashMap;

pub use super::sources::*;

/// A defect of a kernel template or of the keys it was given (the templates are this crate's own
/// constants: a bug, but one the engine build reports instead of panicking).
fn defect(what: String) -> crate::Error {
    crate::Error::Gpu(format!("kernel template: {what}"))
}

/// Fills `{{NAME}}` placeholders, then expands the `@define`/`@use`, `@unroll` and `@if` blocks
/// (numeric values of `subs` are the counts and flags). `ENABLE_F16` is set from whether any type
/// is f16. An error, never a panic: a placeholder left unfilled, a key of `subs` the template never
/// uses (a misspelt key would otherwise be silently ignored), a block left open, a `@use` of an
/// unknown block, or a count or flag not among `subs`.
pub fn instantiate(source: &str, subs: &[(&str, String)]) -> crate::Result<String> {
    let mut out = source.to_string();
    let f16 = subs.iter().any(|(_, v)| v == "f16" || v.contains("<f16>"));
    out = out.replace("{{ENABLE_F16}}", if f16 { "enable f16;" } else { "" });
    let mut used = std::collections::HashSet::new();
    for (k, v) in subs {
        let placeholder = format!("{{{{{k}}}}}");
        if out.contains(&placeholder) {
            used.insert(k.to_string());
            out = out.replace(&placeholder, v);
        }
    }
    if let Some(at) = out.find("{{") {
        return Err(defect(format!("an unfilled placeholder: {}", out[at..].chars().take(30).collect::<String>())));
    }
    let counts: HashMap<String, usize> = subs.iter().filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?))).collect();
    let lines = expand_uses(out.lines().collect())?;
    // The counts and flags the template's blocks name (a branch left out, a @define block never
    // used, still names them: they are given for the other case).
    let all: Vec<&str> = out.lines().collect();
    let mut named = std::collections::HashSet::new();
    mark_keys(&all, &mut named);
    let lines: Vec<&str> = lines.iter().map(|l| l.as_str()).collect();
    let text = unroll(&lines, &counts)?.join("\n");
    if let Some((k, _)) = subs.iter().find(|(k, _)| !used.contains(*k) && !named.contains(*k)) {
        return Err(defect(format!("the key {k} is given but the template never uses it")));
    }
    Ok(text)
}

/// Keywords that open a block closed by `// @end`.
fn opens(l: &str) -> bool {
    l.starts_with("// @unroll(") || l.starts_with("// @if(") || l.starts_with("// @define(")
}

/// The index just past the `// @end` matching the block opened at `lines[start]`.
fn block_end(lines: &[&str], start: usize) -> crate::Result<usize> {
    let (mut depth, mut j) = (1, start + 1);
    while depth > 0 {
        let l = lines.get(j).ok_or_else(|| defect(format!("the block '{}' is never closed by // @end", lines[start].trim())))?.trim();
        depth += opens(l) as i32 - (l == "// @end") as i32;
        j += 1;
    }
    Ok(j)
}

/// Takes out `// @define(NAME)` ... `// @end` blocks and puts each block's lines in place of every
/// `// @use(NAME)` line (uses inside a block too): one text for code a kernel needs in two places
/// (the double-buffered tiled kernel's prologue and loop) without a function call between register
/// tiles and their use. The naga test instantiates every variant.
fn expand_uses(lines: Vec<&str>) -> crate::Result<Vec<String>> {
    let mut blocks: HashMap<&str, Vec<&str>> = HashMap::new();
    let mut rest = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if let Some(name) = lines[i].trim().strip_prefix("// @define(").and_then(|r| r.strip_suffix(')')) {
            let j = block_end(&lines, i)?;
            blocks.insert(name.trim(), lines[i + 1..j - 1].to_vec());
            i = j;
        } else {
            rest.push(lines[i]);
            i += 1;
        }
    }
    fn put(lines: &[&str], blocks: &HashMap<&str, Vec<&str>>, depth: usize, out: &mut Vec<String>) -> crate::Result<()> {
        if depth >= 8 {
            return Err(defect("@use nested too deep (a block using itself?)".into()));
        }
        for l in lines {
            match l.trim().strip_prefix("// @use(").and_then(|r| r.strip_suffix(')')) {
                Some(name) => {
                    let block = blocks.get(name.trim()).ok_or_else(|| defect(format!("@use({name}) of a block never defined")))?;
                    put(block, blocks, depth + 1, out)?;
                }
                None => out.push(l.to_string()),
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    put(&rest, &blocks, 0, &mut out)?;
    Ok(out)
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

/// Records the counts and flags that `// @unroll` and `// @if` lines name in `lines`.
fn mark_keys(lines: &[&str], used: &mut std::collections::HashSet<String>) {
    for l in lines {
        let l = l.trim();
        if let Some((_, count)) = l.strip_prefix("// @unroll(").and_then(|r| r.strip_suffix(')')).and_then(|a| a.split_once(',')) {
            used.insert(count.trim().to_string());
        } else if let Some(flag) = l.strip_prefix("// @if(").and_then(|r| r.strip_suffix(')')) {
            used.insert(flag.trim_start_matches('!').trim().to_string());
        }
    }
}

/// Expands `// @unroll(v, N)` ... `// @end` blocks (nestable; `// @if(FLAG)` blocks too, below):
/// the lines in between repeated with `{v}` replaced by 0..N-1 (and `{v+K}` by the K-th next one),
/// N being a numeric placeholder value (e.g. PX). Register tiles stay registers this way on drivers
/// that would not unroll the loop themselves.
fn unroll(lines: &[&str], counts: &HashMap<String, usize>) -> crate::Result<Vec<String>> {
    let mut out = Vec::new();
    let mut i = 0;
    let value = |key: &str| -> crate::Result<usize> {
        counts.get(key).copied().ok_or_else(|| defect(format!("the count or flag {key} is not among the numeric keys given")))
    };
    while i < lines.len() {
        let line = lines[i].trim();
        if let Some(args) = line.strip_prefix("// @unroll(").and_then(|r| r.strip_suffix(')')) {
            let (var, count) = args.split_once(',').ok_or_else(|| defect(format!("'{line}': expected // @unroll(var, COUNT)")))?;
            let n = value(count.trim())?;
            let j = block_end(lines, i)?;
            let body = unroll(&lines[i + 1..j - 1], counts)?;
            let var = var.trim();
            for k in 0..n {
                out.extend(body.iter().map(|l| substitute(l, var, k)));
            }
            i = j;
        } else if let Some(flag) = line.strip_prefix("// @if(").and_then(|r| r.strip_suffix(')')) {
            // `// @if(FLAG)` / `// @if(!FLAG)` ... `// @end`: the lines kept when the numeric
            // placeholder FLAG is non-zero (zero).
            let (negated, flag) = flag.strip_prefix('!').map_or((false, flag), |f| (true, f));
            let j = block_end(lines, i)?;
            if (value(flag.trim())? != 0) != negated {
                out.extend(unroll(&lines[i + 1..j - 1], counts)?);
            }
            i = j;
        } else {
            out.push(lines[i].to_string());
            i += 1;
        }
    }
    Ok(out)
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
        let on = instantiate(src, &[("N", "2".into()), ("F", "1".into())]).unwrap();
        assert_eq!(on, "a\nx0 y1\nf0\nx1 y2\nf1\nb");
        let off = instantiate(src, &[("N", "2".into()), ("F", "0".into())]).unwrap();
        assert_eq!(off, "a\nx0 y1\nnf0\nx1 y2\nnf1\nb");
    }

    #[test]
    fn a_defined_block_stands_in_for_each_use() {
        let src = "// @define(B)\n  b{k}\n// @if(F)\n  f\n// @end\n// @end\na\n// @unroll(k, N)\n// @use(B)\n// @end\n// @use(B)\nz";
        let out = instantiate(src, &[("N", "2".into()), ("F", "1".into())]).unwrap();
        assert_eq!(out, "a\n  b0\n  f\n  b1\n  f\n  b{k}\n  f\nz");
    }

    /// A template or key defect is an error naming it, never a panic.
    #[test]
    fn template_defects_are_errors() {
        let err = |src: &str, subs: &[(&str, &str)]| {
            let subs: Vec<(&str, String)> = subs.iter().map(|(k, v)| (*k, v.to_string())).collect();
            instantiate(src, &subs).unwrap_err().to_string()
        };
        assert!(err("x {{T}} {{U}}", &[("T", "f32")]).contains("unfilled placeholder: {{U}}"));
        assert!(err("x {{T}}", &[("T", "f32"), ("TYPO", "1")]).contains("the key TYPO is given but the template never uses it"));
        assert!(err("// @unroll(k, N)\nx", &[("N", "2")]).contains("never closed"));
        assert!(err("// @define(B)\nx", &[]).contains("never closed"));
        assert!(err("// @use(C)", &[]).contains("@use(C) of a block never defined"));
        assert!(err("// @if(G)\nx\n// @end", &[]).contains("the count or flag G"));
        assert!(err("// @unroll(k)\nx\n// @end", &[]).contains("expected // @unroll(var, COUNT)"));
        assert!(err("// @define(B)\n// @use(B)\n// @end\n// @use(B)", &[]).contains("nested too deep"));
        // A count used only by @unroll counts as used; so does a flag of a block left out.
        assert_eq!(instantiate("// @unroll(k, N)\nx{k}\n// @end", &[("N", "2".into())]).unwrap(), "x0\nx1");
    }
}
