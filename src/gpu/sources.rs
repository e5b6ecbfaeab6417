//! The WGSL sources, embedded at build time: compiled into pipelines by the engine (the `gpu`
//! feature), and hashed into the tuning cache's key (so an edited kernel invalidates stale choices)
//! by every build.

#![cfg_attr(not(feature = "gpu"), allow(dead_code))] // the CPU-only build hashes only the conv sources

/// What both conv families share (overrides, bindings, epilogue): put in front of either.
pub const CONV_COMMON: &str = include_str!("../../kernels/conv_common.wgsl");
/// Register-tiled convs.
pub const CONV: &str = include_str!("../../kernels/conv.wgsl");
/// Workgroup-tiled implicit-GEMM convs.
pub const CONV_TILED: &str = include_str!("../../kernels/conv_tiled.wgsl");
/// Implicit-GEMM convs on cooperative matrices (f16, tensor cores).
pub const CONV_MATRIX: &str = include_str!("../../kernels/conv_matrix.wgsl");
/// 2x2 max pool.
pub const MAXPOOL: &str = include_str!("../../kernels/maxpool.wgsl");
/// RGB8 normalisation.
pub const FRAME: &str = include_str!("../../kernels/frame.wgsl");
/// Softmax and argmax of the head.
pub const HEAD: &str = include_str!("../../kernels/head.wgsl");
/// The out-of-domain guard's pooling.
pub const GUARD: &str = include_str!("../../kernels/guard.wgsl");
/// Channel placement between tensors (two-stage pipeline).
pub const CHANNELS: &str = include_str!("../../kernels/channels.wgsl");
