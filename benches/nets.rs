//! Both whole nets at batch 1 and 8 on the GPU, the fast CPU engine and the CPU reference, end to
//! end (upload, every layer, readback); throughput in images/s ("elem/s"). `cargo bench --bench nets`.

mod common;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use safeuav::{Arch, Backend};

fn nets(c: &mut Criterion) {
    for arch in [Arch::Small, Arch::Large] {
        let model = common::model(arch);
        for (backend, name) in [(Backend::Gpu, "gpu"), (Backend::Cpu, "cpu"), (Backend::Reference, "reference")] {
            let mut group = c.benchmark_group(format!("{arch}/{name}"));
            group.sample_size(10);
            for batch in [1, 8] {
                let Some(mut engine) = common::engine(&model, backend, batch) else {
                    continue;
                };
                let input = vec![0.5; engine.plan().input_len()];
                let mut output = vec![0.0; engine.plan().output_len()];
                group.throughput(Throughput::Elements(batch as u64));
                group.bench_function(format!("batch{batch}"), |b| b.iter(|| engine.run(&input, &mut output).unwrap()));
            }
            group.finish();
        }
    }
}

criterion_group!(benches, nets);
criterion_main!(benches);
