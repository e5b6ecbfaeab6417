//! Per-layer wall-clock times of a seeded net on the GPU: `cargo run --release --example layer_times -- small 240x320`.
use safeuav::gpu::GpuEngine;
use safeuav::model::{DType, ModelMeta, Task};
use safeuav::{Arch, Model, Precision};

fn main() -> safeuav::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arch: Arch = args.get(1).map_or("small", |s| s).parse()?;
    let (h, w) = safeuav::net::parse_size(args.get(2).map_or("240x320", |s| s))?;
    let model = Model::seeded(ModelMeta::new(arch, Task::Hvo, 3), 1, DType::F32)?;
    let plan = model.plan(h, w, 1)?;
    let mut e = GpuEngine::new(&model, plan.clone(), Precision::F32, None, false)?;
    let times = e.layer_wall_times(3)?;
    let kernels: Vec<String> = e.kernels().map(String::from).collect();
    let total: f64 = times.iter().sum();
    for ((l, t), k) in plan.layers.iter().zip(&times).zip(&kernels) {
        println!(
            "{:<55} {:<24} {:>9.2} ms {:>6.1} GFLOP/s",
            l.name,
            k,
            t * 1e3,
            2.0 * l.macs() as f64 / t / 1e9
        );
    }
    println!(
        "sum {:.1} ms, {:.1} GFLOP/s",
        total * 1e3,
        2.0 * plan.macs() as f64 / total / 1e9
    );
    Ok(())
}
