//! The GPU engine's build, decided before the device allocates anything: the element type of
//! every tensor, the activation memory plan, the byte counts of weights and staging, and their
//! checks against the adapter's limits. Device-free, so it is unit-tested here; `GpuEngine`'s build
//! then runs it in steps (tune, upload, compile, I/O stages, warm-up).

use super::memory::{self, MemoryPlan};
use super::select::ConvKernel;
use crate::error::{Error, Result};
use crate::net::Plan;
use crate::numeric::DType;

/// The adapter limits a build is checked against, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferLimits {
    /// The largest storage binding (`max_storage_buffer_binding_size`).
    pub max_binding: u64,
    /// The largest buffer (`max_buffer_size`).
    pub max_buffer: u64,
}

/// What a GPU engine for one plan will allocate.
#[derive(Clone, Debug, PartialEq)]
pub struct BuildPlan {
    /// Element type of each plan tensor.
    pub tensor_types: Vec<DType>,
    /// Activation buffers after lifetime reuse, and each tensor's buffer.
    pub memory: MemoryPlan,
    /// Packed weights and biases of every conv layer for its kernel.
    pub weight_bytes: u64,
    /// Readbacks, the class map, the RGB8 upload and the guard's pooled sums.
    pub staging_bytes: u64,
    /// Bytes of each tensor at the plan's batch.
    pub tensor_bytes: Vec<u64>,
}

impl BuildPlan {
    /// The build of `plan` storing weights (and activations, where f16 is allowed) as
    /// `weight_type`, with each conv layer on `kernels[layer]` (`None` for pools) and
    /// `pooled_per_image` f32 sums of the guard per image. Refuses a plan whose input or output
    /// tensor exceeds a storage binding (the input stage and the head bind them whole; convs and
    /// pools bind batch slices) or whose activation buffer exceeds the largest buffer.
    pub fn new(
        plan: &Plan,
        weight_type: DType,
        kernels: &[Option<ConvKernel>],
        pooled_per_image: usize,
        limits: BufferLimits,
    ) -> Result<BuildPlan> {
        if kernels.len() != plan.layers.len() {
            return Err(Error::InvalidArgument(format!("{} layers, kernels for {}", plan.layers.len(), kernels.len())));
        }
        // f16 keeps f32 where precision or the caller needs it: input, output, Small's running sum.
        let mut ty = vec![weight_type; plan.tensors.len()];
        ty[plan.input] = DType::F32;
        ty[plan.output] = DType::F32;
        for l in &plan.layers {
            if let Some(s) = l.epilogue.sum_into {
                ty[s.dst.tensor] = DType::F32;
            }
        }
        let c = plan.config;
        let tensor_bytes: Vec<u64> = plan.tensors.iter().zip(&ty).map(|(t, ty)| (t.image_len() * c.batch * ty.size()) as u64).collect();
        for t in [plan.input, plan.output] {
            if tensor_bytes[t] > limits.max_binding {
                return Err(Error::TooLarge {
                    what: format!("tensor '{}' at batch {}", plan.tensors[t].name, c.batch),
                    needed: tensor_bytes[t],
                    limit: limits.max_binding,
                    limit_what: "the largest storage binding of the adapter; use a smaller batch or size".into(),
                });
            }
        }
        let mem = memory::plan_memory(plan, |t| tensor_bytes[t]);
        if let Some(&size) = mem.buffers.iter().max().filter(|&&b| b > limits.max_buffer) {
            return Err(Error::TooLarge {
                what: format!("an activation buffer at batch {}", c.batch),
                needed: size,
                limit: limits.max_buffer,
                limit_what: "the largest buffer of the adapter; use a smaller batch or size".into(),
            });
        }
        let weight_bytes =
            plan.layers.iter().zip(kernels).filter_map(|(l, k)| Some(super::layers::weight_bytes(l, (*k)?, weight_type))).sum();
        // Readbacks of the output and class map (each with the guard's pooled sums), the class
        // map itself, the RGB8 upload, the pooled sums.
        let pixels = (c.batch * c.height * c.width) as u64;
        let pooled = (c.batch * pooled_per_image * 4) as u64;
        let staging_bytes = 2 * (tensor_bytes[plan.output] + pixels.div_ceil(4) * 4 + pooled) + (pixels * 3).div_ceil(4) * 4 + pooled;
        Ok(BuildPlan { tensor_types: ty, memory: mem, weight_bytes, staging_bytes, tensor_bytes })
    }

    /// Every byte the device will hold: activations, weights and staging.
    pub fn needed(&self) -> u64 {
        self.memory.total() + self.weight_bytes + self.staging_bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::Tiles;
    use crate::net::{Arch, NetConfig};

    const ROOMY: BufferLimits = BufferLimits { max_binding: 1 << 31, max_buffer: 1 << 32 };

    fn plan(arch: Arch, batch: usize) -> Plan {
        let mut config = NetConfig::new(arch, 3, 3);
        config.height = 48;
        config.width = 64;
        config.batch = batch;
        Plan::new(config).unwrap()
    }

    fn register(plan: &Plan) -> Vec<Option<ConvKernel>> {
        plan.layers.iter().map(|l| l.params.as_ref().map(|_| ConvKernel::Register(Tiles::SOFTWARE))).collect()
    }

    #[test]
    fn f16_keeps_input_output_and_running_sums_in_f32() {
        let p = plan(Arch::Small, 1);
        let b = BuildPlan::new(&p, DType::F16, &register(&p), 0, ROOMY).unwrap();
        let sums: Vec<usize> = p.layers.iter().filter_map(|l| l.epilogue.sum_into.map(|s| s.dst.tensor)).collect();
        assert!(!sums.is_empty(), "Small has a running sum");
        for (t, ty) in b.tensor_types.iter().enumerate() {
            let f32_needed = t == p.input || t == p.output || sums.contains(&t);
            assert_eq!(*ty, if f32_needed { DType::F32 } else { DType::F16 }, "tensor {}", p.tensors[t].name);
        }
        let f32_build = BuildPlan::new(&p, DType::F32, &register(&p), 0, ROOMY).unwrap();
        assert!(f32_build.tensor_types.iter().all(|t| *t == DType::F32));
        assert!(b.memory.total() < f32_build.memory.total() && b.weight_bytes < f32_build.weight_bytes);
    }

    #[test]
    fn byte_counts_follow_the_plan() {
        let p = plan(Arch::Large, 2);
        let b = BuildPlan::new(&p, DType::F32, &register(&p), 64, ROOMY).unwrap();
        for (t, tensor) in p.tensors.iter().enumerate() {
            assert_eq!(b.tensor_bytes[t], (tensor.image_len() * 2 * 4) as u64);
            assert!(b.memory.buffers[b.memory.buffer_of[t]] >= b.tensor_bytes[t]);
        }
        // Every weight and bias at least once (kernels pad output channels, never drop them).
        assert!(b.weight_bytes >= 4 * p.param_count() as u64);
        let pixels = 2 * 48 * 64;
        let pooled = 2 * 64 * 4;
        assert_eq!(b.staging_bytes, 2 * (b.tensor_bytes[p.output] + pixels + pooled) + pixels * 3 + pooled);
        assert_eq!(b.needed(), b.memory.total() + b.weight_bytes + b.staging_bytes);
        let unpooled = BuildPlan::new(&p, DType::F32, &register(&p), 0, ROOMY).unwrap();
        assert_eq!(b.staging_bytes - unpooled.staging_bytes, 3 * pooled);
    }

    #[test]
    fn limits_refuse_with_the_figures() {
        let p = plan(Arch::Small, 2);
        let k = register(&p);
        // RGB in, HVO out: the input and output tensors are the same size.
        let out = (p.tensors[p.output].image_len() * 2 * 4) as u64;
        match BuildPlan::new(&p, DType::F32, &k, 0, BufferLimits { max_binding: out - 4, ..ROOMY }) {
            Err(Error::TooLarge { needed, limit, .. }) => assert_eq!((needed, limit), (out, out - 4)),
            other => panic!("expected TooLarge, found {other:?}"),
        }
        let biggest = BuildPlan::new(&p, DType::F32, &k, 0, ROOMY).unwrap().memory.buffers.into_iter().max().unwrap();
        match BuildPlan::new(&p, DType::F32, &k, 0, BufferLimits { max_buffer: biggest - 1, ..ROOMY }) {
            Err(Error::TooLarge { needed, limit, .. }) => assert_eq!((needed, limit), (biggest, biggest - 1)),
            other => panic!("expected TooLarge, found {other:?}"),
        }
        assert!(matches!(BuildPlan::new(&p, DType::F32, &k[1..], 0, ROOMY), Err(Error::InvalidArgument(_))));
    }
}
