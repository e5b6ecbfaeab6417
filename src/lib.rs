//! safeuav: the SafeUAV nets (depth and HVO segmentation of aerial frames) on wgpu and on the CPU.
pub mod bench;
pub mod capi;
pub mod compare;
pub mod cpu;
pub mod engine;
pub mod error;
pub mod frame;
pub mod model;
pub mod net;
pub mod pipeline;

pub use engine::{Backend, Engine, EngineConfig, Input, Output, Precision};
pub use error::{ConfigError, Error, ModelError, Result};
pub use model::Model;
pub use net::{Arch, NetConfig, Plan};
pub use pipeline::TwoStage;
pub mod gpu;
