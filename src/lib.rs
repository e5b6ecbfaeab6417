//! safeuav runs the SafeUAV networks: from an RGB aerial frame, a depth map or a per-pixel
//! Horizontal / Vertical / Other class map, with hand-written WGSL kernels on any GPU wgpu reaches,
//! with a fast CPU engine (SIMD micro-kernels picked at run time) where there is no GPU, or with the
//! plain-Rust CPU reference that the tests hold both (and PyTorch) to.
//!
//! Load a [`Model`] once, build an [`Engine`] once (buffers, pipelines, warm-up), then run it every
//! frame into caller-owned buffers:
//!
//! ```
//! use safeuav::model::{DType, ModelMeta, Task};
//! use safeuav::{Arch, Backend, Engine, EngineConfig, Input, Model, Output};
//!
//! # fn main() -> safeuav::Result<()> {
//! // A trained model comes from `Model::load("small-hvo.safetensors")`; seeded weights run the same way.
//! let model = Model::seeded(ModelMeta::new(Arch::Small, Task::Hvo, 3), 1, DType::F32)?;
//! let config = EngineConfig { height: 16, width: 24, backend: Backend::Cpu, ..Default::default() };
//! let mut engine = Engine::new(&model, &config)?;
//!
//! let frame = vec![128u8; 16 * 24 * 3]; // RGB8, rows of 24 * 3 bytes
//! let mut logits = vec![0.0f32; 16 * 24 * 3]; // [H, W, 3]: H, V, O
//! engine.run_rgb8(&frame, 24 * 3, &mut logits)?;
//!
//! let mut classes = vec![0u8; 16 * 24]; // 0 = Horizontal, 1 = Vertical, 2 = Other
//! engine.infer(Input::Rgb8 { data: &frame, row_stride: 24 * 3 }, Output::Classes(&mut classes))?;
//! assert!(classes.iter().all(|&c| c < 3));
//! # Ok(())
//! # }
//! ```
//!
//! Modules: [`net`] (the two nets as a plan of layers), [`model`] (model files), [`reference`](mod@reference) (the CPU
//! reference), [`threads`] (the worker rows every CPU path shares), [`host`] (the run both CPU engines share), [`fast`] (the fast CPU engine), [`gpu`] (the wgpu engine), [`engine`] (one API over
//! all three), [`pipeline`] (two models
//! in one run), [`bench`](mod@bench), [`capi`] (the C ABI of `include/safeuav.h`), [`frame`] (pre- and
//! post-processing), [`compare`] (agreement measures).
#![warn(missing_docs)]
pub mod alloc;
pub mod bench;
pub mod calibrate;
pub mod capi;
pub mod compare;
mod contain;
pub mod engine;
pub mod error;
pub mod eval;
pub mod fast;
pub mod files;
pub mod frame;
pub mod guard;
pub mod host;
pub mod images;
pub mod landing;
#[cfg(feature = "mavlink")]
pub mod mavlink;
pub mod model;
pub mod net;
pub mod numeric;
pub mod picture;
pub mod pipeline;
pub mod reference;
pub mod synth;
pub mod threads;
#[cfg(feature = "video")]
pub mod video;

pub use engine::{Backend, Engine, EngineConfig, Input, Output, Precision};
pub use error::{ConfigError, Error, ModelError, Result};
pub use model::Model;
pub use net::{Arch, NetConfig, Plan};
pub use pipeline::{Chain, TwoStage};
pub mod gpu;
