//! safeuav: the SafeUAV nets (depth and HVO segmentation of aerial frames) on wgpu and on the CPU.
pub mod error;
pub mod net;
pub use error::{ConfigError, Error, ModelError, Result};
pub use net::{Arch, NetConfig, Plan};
pub mod model;
pub use model::Model;
pub mod cpu;
pub mod compare;
