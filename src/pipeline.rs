//! The two-stage pipeline: a first model (e.g. depth from RGB) whose output, with the RGB frame,
//! feeds a second model (e.g. HVO from RGB + depth). On the GPU both run in one submit and the
//! intermediate never leaves the device; on the CPU the same computation runs step by step.

#[cfg(feature = "gpu")]
use crate::engine::DomainCheck;
use crate::engine::{on_backend, Backend, CpuChoice, Engine, EngineConfig, Output};
use crate::error::{Error, Result};
use crate::frame;
#[cfg(feature = "gpu")]
use crate::gpu::{describe, GpuTwoStage};
use crate::model::{InputMap, Model, ModelMeta};

enum Stages {
    #[cfg(feature = "gpu")]
    Gpu {
        stages: GpuTwoStage,
        rgb: Vec<u8>,
        /// The first model's guard (the CPU path's first engine has its own).
        check: Option<DomainCheck>,
    },
    Cpu {
        first: Engine,
        second: Engine,
        input: Vec<f32>,
    },
}

/// Two models run as one.
pub struct TwoStage {
    second_meta: ModelMeta,
    config: EngineConfig,
    out_channels: (usize, usize),
    stages: Stages,
    device: String,
    /// Whether the last run succeeded (its verdict stands).
    judged: bool,
}

/// The second model must take RGB followed by exactly the first model's output channels.
fn check_models(first: &Model, second: &Model) -> Result<()> {
    if first.meta.inputs != [InputMap::Rgb] {
        return Err(Error::InvalidArgument(format!("the first stage must take RGB alone; it takes '{}'", first.meta.inputs_string())));
    }
    let expected = 3 + first.meta.out_channels;
    if second.meta.inputs.first() != Some(&InputMap::Rgb) || second.meta.in_channels != expected {
        return Err(Error::InvalidArgument(format!(
            "the second stage must take RGB plus the first stage's {} channel(s) ({expected} channels, e.g. rgb,depth); it takes '{}' ({} channels)",
            first.meta.out_channels,
            second.meta.inputs_string(),
            second.meta.in_channels
        )));
    }
    Ok(())
}

impl TwoStage {
    /// Builds both stages at `config`'s size and batch (GPU: on one device).
    pub fn new(first: &Model, second: &Model, config: &EngineConfig) -> Result<TwoStage> {
        check_models(first, second)?;
        #[cfg(not(feature = "gpu"))]
        let gpu = || -> Result<(Stages, String)> { Err(Error::NoDevice(crate::gpu::NOT_BUILT.into())) };
        #[cfg(feature = "gpu")]
        let gpu = || -> Result<(Stages, String)> {
            let (h, w, b) = (config.height, config.width, config.batch);
            let first_plan = first.plan(h, w, b)?;
            let check = DomainCheck::new(first, &first_plan, false)?;
            let taps = check.as_ref().map_or(&[][..], DomainCheck::taps);
            let stages = GpuTwoStage::new(
                (first, first_plan.clone()),
                (second, second.plan(h, w, b)?),
                taps,
                config.precision,
                (config.adapter.as_deref(), &config.kernels()),
                config.memory_limit,
            )?;
            let device = format!("gpu {} [{}]", describe(stages.first().adapter()), config.precision.name());
            Ok((Stages::Gpu { stages, rgb: vec![0; b * h * w * 3], check }, device))
        };
        let cpu = |choice: CpuChoice| -> Result<(Stages, String)> {
            let backend = if choice.reference { Backend::Reference } else { Backend::Cpu };
            let cfg = EngineConfig { backend, softmax: false, ..config.clone() };
            let (first, second) = (Engine::new(first, &cfg)?, Engine::new(second, &cfg)?);
            let mut device = first.device().to_string();
            if let Some(why) = choice.why {
                device.push_str(&format!("; not a GPU: {why}"));
            }
            let input = vec![0.0; second.plan().input_len()];
            Ok((Stages::Cpu { first, second, input }, device))
        };
        let (stages, device) = on_backend(config, gpu, cpu)?;
        Ok(TwoStage {
            second_meta: second.meta.clone(),
            config: config.clone(),
            out_channels: (first.meta.out_channels, second.meta.out_channels),
            stages,
            device,
            judged: false,
        })
    }

    /// Both stages' build warnings (a corrupt or stale tuning cache, ...), the first's first.
    pub fn warnings(&self) -> Vec<String> {
        match &self.stages {
            #[cfg(feature = "gpu")]
            Stages::Gpu { stages, .. } => [stages.first().warnings(), stages.second().warnings()].concat(),
            Stages::Cpu { first, second, .. } => [first.warnings(), second.warnings()].concat(),
        }
    }

    /// What it runs on.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// The first model's out-of-domain verdict on each image of the last run (None when it has no
    /// calibrated guard, or the last run failed). The first model judges the frame: it is the one
    /// that sees the frame alone, and the shipped second stages (RGB + depth) carry no guard.
    pub fn domain(&self) -> Option<&[crate::guard::Domain]> {
        if !self.judged {
            return None;
        }
        match &self.stages {
            #[cfg(feature = "gpu")]
            Stages::Gpu { check, .. } => check.as_ref().and_then(DomainCheck::domain),
            Stages::Cpu { first, .. } => first.domain(),
        }
    }

    /// Whether the first model carries a calibrated guard.
    pub fn has_guard(&self) -> bool {
        match &self.stages {
            #[cfg(feature = "gpu")]
            Stages::Gpu { check, .. } => check.as_ref().is_some_and(DomainCheck::has_guard),
            Stages::Cpu { first, .. } => first.has_guard(),
        }
    }

    /// Output channels of (first, second).
    pub fn out_channels(&self) -> (usize, usize) {
        self.out_channels
    }

    /// Runs both stages on `batch` RGB8 frames (rows of `row_stride` bytes). `first_out` receives the
    /// first model's output `[batch, H, W, C1]`; `second_out` the second's, as values or classes.
    /// A run that fails for any reason but an invalid argument poisons both outputs (NaN values,
    /// unknown classes).
    pub fn run_rgb8(&mut self, rgb: &[u8], row_stride: usize, first_out: &mut [f32], mut second_out: Output<'_>) -> Result<()> {
        let result = self.run_unpoisoned(rgb, row_stride, first_out, &mut second_out);
        self.judged = result.is_ok();
        if matches!(&result, Err(e) if e.poisons()) {
            first_out.fill(f32::NAN);
            second_out.poison();
        }
        result
    }

    fn run_unpoisoned(&mut self, rgb: &[u8], row_stride: usize, first_out: &mut [f32], second_out: &mut Output<'_>) -> Result<()> {
        let c = &self.config;
        frame::check_rgb8(rgb.len(), c.height, c.width, c.batch, row_stride)?;
        let second_out = second_out.reborrow();
        match &mut self.stages {
            #[cfg(feature = "gpu")]
            Stages::Gpu { stages, rgb: packed, check } => {
                frame::compact_rows(rgb, row_stride, c.width * 3, packed);
                if let Some(check) = check.as_mut() {
                    check.start();
                }
                stages.run(packed, first_out, second_out)?;
                if let Some(check) = check.as_mut() {
                    let (engine, plan) = (stages.first(), stages.first().plan());
                    check.measure(plan, crate::engine::Input::Rgb8 { data: rgb, row_stride });
                    check.judge(c.batch, |taps, image, out| crate::engine::backend::gpu_features(engine, plan, taps, image, out));
                }
                Ok(())
            }
            Stages::Cpu { first, second, input } => {
                first.run_rgb8(rgb, row_stride, first_out)?;
                let (cin, c1) = (self.second_meta.in_channels, self.out_channels.0);
                let frame_len = c.height * c.width * cin;
                for (n, dst) in input.chunks_exact_mut(frame_len).enumerate() {
                    frame::normalize_rgb8(&self.second_meta, &rgb[n * row_stride * c.height..], c.height, c.width, row_stride, cin, dst);
                }
                for (px, extra) in input.chunks_exact_mut(cin).zip(first_out.chunks_exact(c1)) {
                    px[3..].copy_from_slice(extra);
                }
                second.infer(crate::engine::Input::F32(input), second_out)
            }
        }
    }
}

/// One model, or two chained (the first's output, with the frame, feeding the second): what
/// `infer` and `eval` run, so that neither switches on how many models there are.
pub struct Chain {
    stages: Chained,
    /// The model whose output is the chain's.
    last: ModelMeta,
}

enum Chained {
    One(Engine),
    Two {
        stages: TwoStage,
        /// The first model's output of the last run.
        first_out: Vec<f32>,
    },
}

impl Chain {
    /// `first` alone, or `first` then `second` (a model taking RGB plus the first's output).
    pub fn new(first: &Model, second: Option<&Model>, config: &EngineConfig) -> Result<Chain> {
        let stages = match second {
            None => Chained::One(Engine::new(first, config)?),
            Some(s) => {
                let stages = TwoStage::new(first, s, config)?;
                let first_out = crate::alloc::zeroed(
                    config.batch * config.height * config.width * first.meta.out_channels,
                    "the first stage's output",
                )?;
                Chained::Two { stages, first_out }
            }
        };
        Ok(Chain { stages, last: second.unwrap_or(first).meta.clone() })
    }

    /// Runs on `batch` RGB8 frames (rows of `row_stride` bytes) into the last model's `output`
    /// (values or classes); a failed run poisons it (and the first model's output).
    pub fn run_rgb8(&mut self, rgb: &[u8], row_stride: usize, output: Output<'_>) -> Result<()> {
        match &mut self.stages {
            Chained::One(e) => e.infer(crate::engine::Input::Rgb8 { data: rgb, row_stride }, output),
            Chained::Two { stages, first_out } => stages.run_rgb8(rgb, row_stride, first_out, output),
        }
    }

    /// The first model's output of the last run, when there are two (its own pictures to write).
    pub fn first_output(&self) -> Option<&[f32]> {
        match &self.stages {
            Chained::One(_) => None,
            Chained::Two { first_out, .. } => Some(first_out),
        }
    }

    /// The model whose output the chain gives.
    pub fn last(&self) -> &ModelMeta {
        &self.last
    }

    /// Whether two models run.
    pub fn is_two(&self) -> bool {
        matches!(self.stages, Chained::Two { .. })
    }

    /// The out-of-domain verdict of the (first) model on each image of the last run (None without
    /// a calibrated guard, or after a failed run).
    pub fn domain(&self) -> Option<&[crate::guard::Domain]> {
        match &self.stages {
            Chained::One(e) => e.domain(),
            Chained::Two { stages, .. } => stages.domain(),
        }
    }

    /// Whether the (first) model carries a calibrated guard.
    pub fn has_guard(&self) -> bool {
        match &self.stages {
            Chained::One(e) => e.has_guard(),
            Chained::Two { stages, .. } => stages.has_guard(),
        }
    }

    /// What it runs on.
    pub fn device(&self) -> &str {
        match &self.stages {
            Chained::One(e) => e.device(),
            Chained::Two { stages, .. } => stages.device(),
        }
    }

    /// The build warnings (a corrupt or stale tuning cache, ...).
    pub fn warnings(&self) -> Vec<String> {
        match &self.stages {
            Chained::One(e) => e.warnings().to_vec(),
            Chained::Two { stages, .. } => stages.warnings(),
        }
    }
}
