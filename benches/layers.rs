//! Every distinct layer of both nets (by op and shapes) on the GPU, the fast CPU engine and the CPU
//! reference; criterion's throughput is FLOP (2 x MACs), so it prints GFLOP/s as "Gelem/s".
//! `cargo bench --bench layers` (SAFEUAV_BENCH_SIZE=HxW for a smaller size).

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use safeuav::{Arch, Backend};

fn layers(c: &mut Criterion) {
    for arch in [Arch::Small, Arch::Large] {
        let model = common::model(arch);
        for (backend, name) in [(Backend::Gpu, "gpu"), (Backend::Cpu, "cpu"), (Backend::Reference, "reference")] {
            let Some(mut engine) = common::engine(&model, backend, 1) else {
                continue;
            };
            let plan = engine.plan().clone();
            let input = vec![0.5; plan.input_len()];
            let mut output = vec![0.0; plan.output_len()];
            engine.run(&input, &mut output).unwrap();
            let mut group = c.benchmark_group(format!("{arch}/{name}"));
            group.sample_size(10);
            let mut seen = Vec::new();
            for (i, l) in plan.layers.iter().enumerate() {
                let key = (l.op, plan.slice_shape(&l.input), plan.slice_shape(&l.output));
                if seen.contains(&key) {
                    continue;
                }
                seen.push(key);
                group.throughput(Throughput::Elements(2 * l.macs().max(1)));
                group.bench_function(format!("{i:02}-{}", l.name), |b| b.iter(|| engine.run_layer(i).unwrap()));
            }
            group.finish();
        }
    }
}

criterion_group!(benches, layers);
criterion_main!(benches);
