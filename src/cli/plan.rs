//! `safeuav plan`: the per-layer table of a net.

use super::out;
use safeuav::{Arch, NetConfig, Plan, Result};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which net: large or small.
    #[arg(long)]
    arch: Arch,
    /// Input channels (3 = RGB, 4 = RGB + depth, ...).
    #[arg(long, default_value_t = 3)]
    in_channels: usize,
    /// Output channels (1 = depth, 3 = HVO).
    #[arg(long, default_value_t = 1)]
    out_channels: usize,
    /// Frame size HxW, multiples of 8.
    #[arg(long, default_value = "240x320", value_parser = super::parse_size)]
    size: (usize, usize),
    /// Frames per run.
    #[arg(long, default_value_t = 1)]
    batch: usize,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<()> {
    let config = NetConfig::new(a.arch, a.in_channels, a.out_channels).with_size(a.size.0, a.size.1, a.batch);
    let plan = Plan::new(config)?;
    if a.json {
        out!("{:#}", to_json(&plan))
    } else {
        print_table(&plan)
    }
}

fn shape(s: [usize; 3], batch: usize) -> String {
    format!("{batch}x{}x{}x{}", s[1], s[2], s[0])
}

fn print_table(plan: &Plan) -> Result<()> {
    let c = plan.config;
    out!("SafeUAV-Net-{} {}->{} at {}x{}, batch {} (shapes NHWC)", c.arch, c.in_channels, c.out_channels, c.height, c.width, c.batch)?;
    out!("{:>3}  {:<54} {:<14} {:>24}    {:<16} {:>10} {:>10}", "#", "name", "op", "in", "out", "params", "MMAC")?;
    for (i, l) in plan.layers.iter().enumerate() {
        out!(
            "{:>3}  {:<54} {:<14} {:>24} -> {:<16} {:>10} {:>10.2}",
            i,
            l.name,
            l.op.label(),
            shape(plan.slice_shape(&l.input), c.batch),
            shape(plan.slice_shape(&l.output), c.batch),
            l.param_count(),
            (l.macs() * c.batch as u64) as f64 / 1e6
        )?;
    }
    out!(
        "total: {} layers, {} parameters, {:.2} GMAC ({:.2} GFLOP); transposed convs count every input pixel x 9 taps",
        plan.layers.len(),
        plan.param_count(),
        plan.macs() as f64 / 1e9,
        2.0 * plan.macs() as f64 / 1e9
    )
}

fn to_json(plan: &Plan) -> serde_json::Value {
    let c = plan.config;
    let layers: Vec<_> = plan
        .layers
        .iter()
        .enumerate()
        .map(|(i, l)| {
            serde_json::json!({
                "index": i,
                "name": l.name,
                "op": l.op.label(),
                "input": shape(plan.slice_shape(&l.input), c.batch),
                "output": shape(plan.slice_shape(&l.output), c.batch),
                "params": l.param_count(),
                "macs": l.macs() * c.batch as u64,
                "weights": l.params.as_ref().map(|(w, b)| serde_json::json!({
                    w.name.clone(): w.shape, b.name.clone(): b.shape
                })),
            })
        })
        .collect();
    serde_json::json!({
        "arch": c.arch.name(),
        "in_channels": c.in_channels,
        "out_channels": c.out_channels,
        "height": c.height,
        "width": c.width,
        "batch": c.batch,
        "params": plan.param_count(),
        "macs": plan.macs(),
        "layers": layers,
    })
}
