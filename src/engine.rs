//! One engine for both backends: a model file, a size, a batch, a backend and a precision in;
//! `run` into caller-owned buffers out. Everything is allocated when the engine is built.

use crate::cpu::{check_len, CpuEngine};
use crate::error::{Error, Result};
use crate::frame;
use crate::model::{InputMap, Model, ModelMeta};
use crate::net::Plan;
use std::str::FromStr;

/// Where the net runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Backend {
    /// A GPU when one is found, else the CPU.
    #[default]
    Auto,
    /// wgpu (Vulkan, Metal, DX12), real GPU first, else a software adapter.
    Gpu,
    /// The CPU reference.
    Cpu,
}

impl FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "auto" => Ok(Backend::Auto),
            "gpu" => Ok(Backend::Gpu),
            "cpu" => Ok(Backend::Cpu),
            _ => Err(Error::InvalidArgument(format!("backend must be auto, gpu or cpu, found '{s}'"))),
        }
    }
}

/// Arithmetic of the GPU kernels. The CPU reference is always f32.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Precision {
    /// f32 storage and arithmetic.
    #[default]
    F32,
    /// f16 storage of weights and activations, f32 accumulation (needs SHADER_F16).
    F16,
}

impl FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "f32" => Ok(Precision::F32),
            "f16" => Ok(Precision::F16),
            _ => Err(Error::InvalidArgument(format!("precision must be f32 or f16, found '{s}'"))),
        }
    }
}

/// How to build an [`Engine`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EngineConfig {
    /// Frame height (multiple of 8).
    pub height: usize,
    /// Frame width (multiple of 8).
    pub width: usize,
    /// Frames per run.
    pub batch: usize,
    /// Where to run.
    pub backend: Backend,
    /// Kernel precision.
    pub precision: Precision,
}

impl Default for EngineConfig {
    fn default() -> Self {
        EngineConfig { height: 240, width: 320, batch: 1, backend: Backend::Auto, precision: Precision::F32 }
    }
}

enum Runner {
    Cpu(CpuEngine),
}

/// A model ready to run at one size and batch.
pub struct Engine {
    meta: ModelMeta,
    plan: Plan,
    runner: Runner,
    /// Reused by [`Engine::run_rgb8`] for the normalised frames.
    input: Vec<f32>,
    device: String,
}

impl Engine {
    /// Builds the engine: plan, weights, every buffer.
    pub fn new(model: &Model, config: &EngineConfig) -> Result<Engine> {
        let plan = model.plan(config.height, config.width, config.batch)?;
        let (runner, device) = match config.backend {
            Backend::Cpu | Backend::Auto => {
                if config.precision != Precision::F32 {
                    return Err(Error::InvalidArgument("the CPU backend runs f32 only; found precision f16".into()));
                }
                let threads = rayon::current_num_threads();
                (Runner::Cpu(CpuEngine::new(model, plan.clone())?), format!("cpu reference ({threads} threads)"))
            }
            Backend::Gpu => return Err(Error::NoDevice("this build has no GPU backend".into())),
        };
        let input = vec![0.0; plan.input_len()];
        Ok(Engine { meta: model.meta.clone(), plan, runner, input, device })
    }

    /// The plan it runs.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// What it runs on, e.g. `cpu reference (2 threads)` or the adapter's name and backend.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// `(height, width, channels)` of one output frame.
    pub fn output_shape(&self) -> (usize, usize, usize) {
        let c = self.plan.config;
        (c.height, c.width, c.out_channels)
    }

    /// Runs on `[batch, H, W, Cin]` f32 input, writing `[batch, H, W, Cout]` f32 output.
    pub fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        match &mut self.runner {
            Runner::Cpu(e) => e.run(input, output),
        }
    }

    /// Runs on `batch` RGB8 frames stacked one after another (each `H` rows of `row_stride` bytes),
    /// normalised as the model file declares. Only for models whose input is RGB alone.
    pub fn run_rgb8(&mut self, rgb: &[u8], row_stride: usize, output: &mut [f32]) -> Result<()> {
        let c = self.plan.config;
        if self.meta.inputs != [InputMap::Rgb] {
            return Err(Error::InvalidArgument(format!(
                "the model takes inputs '{}'; RGB frames alone can feed only an 'rgb' model",
                self.meta.inputs_string()
            )));
        }
        if row_stride < c.width * 3 {
            return Err(Error::InvalidArgument(format!("row stride must be at least {} bytes, found {row_stride}", c.width * 3)));
        }
        let frame_bytes = row_stride * (c.height - 1) + c.width * 3;
        let expected = row_stride * c.height * (c.batch - 1) + frame_bytes;
        if rgb.len() < expected {
            return Err(Error::InvalidArgument(format!("rgb buffer: expected at least {expected} bytes, found {}", rgb.len())));
        }
        check_len("output", output.len(), self.plan.output_len())?;
        let frame_len = c.height * c.width * c.in_channels;
        let mut input = std::mem::take(&mut self.input);
        for (n, dst) in input.chunks_exact_mut(frame_len).enumerate() {
            let src = &rgb[n * row_stride * c.height..];
            frame::normalize_rgb8(&self.meta, src, c.height, c.width, row_stride, c.in_channels, dst);
        }
        let result = self.run(&input, output);
        self.input = input;
        result
    }
}
