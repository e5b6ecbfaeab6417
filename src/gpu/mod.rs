//! The wgpu engine: the plan's layers as hand-written WGSL dispatches, recorded into one command
//! encoder per run and submitted once.
//!
//! Built once: device, memory plan and buffers (lifetime reuse), weights, pipelines with shapes as
//! override constants, bind groups, staging buffers; every pipeline is warmed by a first run so no
//! frame pays a shader compile.
//!
//! Without the `gpu` feature only the kernel choices (tiles, blocks, matrix shapes, the tuning
//! cache) and the memory plan are built: what the configuration types and the command line name,
//! so that a CPU-only build keeps the same API and refuses `--backend gpu` with a clear error.

// The kernel contracts are in every build: the tuning cache's key hashes the conv declarations.
mod contract;
pub mod memory;
pub mod select;
mod sources;
pub mod tuning;

/// Declares modules that exist only with the `gpu` feature (they name wgpu types).
macro_rules! with_gpu {
    ($($v:vis mod $m:ident;)*) => { $(#[cfg(feature = "gpu")] $v mod $m;)* };
}

with_gpu! {
    mod autotune;
    pub mod build;
    mod conv_build;
    mod device;
    mod engine;
    mod frame;
    mod guard;
    mod kernels;
    mod layers;
    mod profile;
    mod readback;
    mod two_stage;
    mod verify;
}

#[cfg(feature = "gpu")]
pub use device::{adapters, best_adapter, describe, Gpu};
#[cfg(feature = "gpu")]
pub use engine::{GpuEngine, GpuInput, Post};
#[cfg(feature = "gpu")]
pub use profile::ProfileMethod;
pub use select::{requested_adapter, tiles_from_text, Block, ConvKernel, KernelConfig, Matrix, MatrixUnit, Tiles};
pub use tuning::{LayerChoice, Source, Tuning, TuningReport};

/// Why a build without the `gpu` feature runs no GPU engine.
#[cfg(not(feature = "gpu"))]
pub const NOT_BUILT: &str = "this build of safeuav has no GPU engine (built without the `gpu` feature: rebuild with default features)";
#[cfg(feature = "gpu")]
pub use two_stage::GpuTwoStage;

/// Device memory the engine allocated, in bytes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeviceMemory {
    /// Packed weights and biases.
    pub weights: u64,
    /// Activation buffers after lifetime reuse.
    pub activations: u64,
    /// Upload, class-map and readback buffers.
    pub staging: u64,
}

impl DeviceMemory {
    /// Everything.
    pub fn total(&self) -> u64 {
        self.weights + self.activations + self.staging
    }
}
