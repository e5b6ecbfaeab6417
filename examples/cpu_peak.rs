//! This CPU's f32 FMA peak as the fast engine's widest micro-kernels reach it: each kernel run on
//! inputs and weights that sit in L1, so nothing but the multiply-adds limits it. The per-layer
//! GFLOP/s of `safeuav bench --backend cpu --per-layer` are read against this figure.
//!
//!     cargo run --release --example cpu_peak

use safeuav::fast::kernels::{Isa, Tap, MAX_MR};
use std::time::Instant;

fn main() {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    for isa in Isa::all_supported() {
        for nv in [2, 1] {
            let one = peak(isa, nv);
            let all: f64 = std::thread::scope(|s| {
                let running: Vec<_> = (0..threads).map(|_| s.spawn(move || peak(isa, nv))).collect();
                running.into_iter().map(|h| h.join().unwrap()).sum()
            });
            let (mr, nb) = (isa.kernels(nv).mr[0], nv * isa.lanes());
            println!("{:>8} {mr:2}x{nb:<2}: {one:6.1} GFLOP/s on one thread, {all:6.1} GFLOP/s on {threads} threads", isa.name());
        }
    }
}

/// GFLOP/s of the widest kernel with channel blocks of `nv` vectors, best of five timed batches.
fn peak(isa: Isa, nv: usize) -> f64 {
    let kernels = isa.kernels(nv);
    let (mr, kernel) = (kernels.mr[0], kernels.f[0]);
    let nb = nv * isa.lanes();
    let cin = 64;
    let input = vec![0.5f32; cin * MAX_MR];
    let weights = vec![0.25f32; cin * nb];
    let mut acc = vec![0.0f32; MAX_MR * 32];
    let mut src = [input.as_ptr(); MAX_MR];
    for (p, s) in src.iter_mut().enumerate() {
        *s = input[p * cin..].as_ptr();
    }
    let taps = [Tap { w: weights.as_ptr(), src }; 9];
    let calls = 20_000;
    let mut best = f64::MAX;
    for _ in 0..5 {
        let start = Instant::now();
        for _ in 0..calls {
            // SAFETY: every pointer reads cin values (weights: cin * nb), acc holds mr * nb values.
            unsafe { kernel(std::hint::black_box(&taps), 0, cin, acc.as_mut_ptr()) };
        }
        best = best.min(start.elapsed().as_secs_f64());
    }
    std::hint::black_box(&acc);
    (calls * taps.len() * cin * mr * nb * 2) as f64 / best / 1e9
}
