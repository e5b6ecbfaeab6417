//! `safeuav inspect`: what a model file or checkpoint holds, and whether it is ready to run.

use super::out;
use safeuav::model::{find_net, read_checkpoint, Layout, Model};
use safeuav::Result;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A model file or any checkpoint `safeuav convert` reads.
    file: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Longest metadata value printed whole (the training command, the guard's provenance fit in it).
const MAX_SHOWN: usize = 2000;

pub fn run(a: Args) -> Result<()> {
    let ck = read_checkpoint(&a.file)?;
    let found = find_net(&ck, None);
    let ready = if ck.format == "safetensors" { Model::load(&a.file).map(|_| ()).map_err(|e| e.to_string()) } else { Err(String::new()) };
    let readiness = match (&ready, &found) {
        (Ok(()), _) => "ready to run".to_string(),
        (Err(e), _) if !e.is_empty() && !ck.metadata.is_empty() => format!("not ready: {e}"),
        (_, Ok(_)) => {
            format!("not ready: a {} checkpoint; convert it: safeuav convert {} -o MODEL.safetensors", ck.format, a.file.display())
        }
        (_, Err(e)) => format!("not ready: {e}"),
    };
    let params: usize = ck.tensors.values().fold(0usize, |n, t| n.saturating_add(t.elements()));
    let net = found.as_ref().ok().map(|f| {
        let layout = match &f.layout {
            Layout::Named(p) if p.is_empty() => "state_dict names".to_string(),
            Layout::Named(p) => format!("state_dict names under '{p}'"),
            Layout::Positional => "reference weights list (by position)".to_string(),
        };
        (f.arch, f.in_channels, f.out_channels, layout, f.tensors.values().map(|t| t.values.len()).sum::<usize>())
    });
    if a.json {
        let tensors: Vec<_> = ck.tensors.iter().map(|(n, t)| serde_json::json!({"name": n, "dtype": t.dtype, "shape": t.shape})).collect();
        let v = serde_json::json!({
            "file": a.file.display().to_string(),
            "format": ck.format,
            "sha256": ck.sha256,
            "tensor_count": ck.tensors.len(),
            "elements": params,
            "net": net.as_ref().map(|(arch, cin, cout, layout, p)| serde_json::json!({
                "arch": arch.name(), "in_channels": cin, "out_channels": cout, "layout": layout, "params": p,
            })),
            "net_error": found.as_ref().err().map(|e| e.to_string()),
            "metadata": ck.metadata,
            "ready": ready.is_ok(),
            "status": readiness,
            "tensors": tensors,
        });
        return out!("{v:#}");
    }
    out!("{}: {} ({} tensors, {} elements), sha256 {}", a.file.display(), ck.format, ck.tensors.len(), params, ck.sha256)?;
    match &net {
        Some((arch, cin, cout, layout, p)) => out!("net: SafeUAV-Net-{arch} {cin}->{cout}, {p} parameters, found by {layout}")?,
        None => out!("net: none found ({})", found.as_ref().err().map(|e| e.to_string()).unwrap_or_default())?,
    }
    if !ck.metadata.is_empty() {
        out!("metadata:")?;
        for (k, v) in &ck.metadata {
            // The guard's arrays are base64 of up to a million bytes: the start and the size say
            // enough on a terminal (--json has them whole).
            match v.char_indices().nth(MAX_SHOWN) {
                Some((end, _)) => out!("  {k} = {}... ({} characters)", &v[..end], v.len())?,
                None => out!("  {k} = {v}")?,
            }
        }
    }
    out!("{:<64} {:<6} shape", "tensor", "dtype")?;
    for (n, t) in &ck.tensors {
        out!("{n:<64} {:<6} {:?}", t.dtype, t.shape)?;
    }
    out!("{readiness}")
}
