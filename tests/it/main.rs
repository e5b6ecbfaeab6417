//! The integration tests in one binary: each file is the module of one area (`cli`, `landing`,
//! `gpu_golden`, ...; `cargo test --release --test it -- landing::` runs one). One binary, not 24:
//! their builds and links were about a minute of CI's two cores (issue 28), and their tests now
//! share the harness's threads. Three stay binaries of their own because they replace the global
//! allocator or measure the process as a whole: `soak` (RSS), `no_alloc` and `video` (allocation
//! counters).

#[path = "../common/mod.rs"]
mod common;

mod batch_split;
mod capi;
mod cli;
mod convert;
mod cpu_golden;
mod device_lost;
mod engine;
mod eval;
mod failsafe_cli;
mod failsafe_commands;
mod faults;
mod fuzz_corpus;
mod gpu_golden;
mod guard;
mod landing;
mod landing_failsafe;
mod mavlink;
mod no_land;
mod ops;
mod synth;
mod synth_v2;
mod tuning;
mod two_stage;
mod weights;
