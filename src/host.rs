//! What the two CPU engines share: a plan walked layer by layer over one host buffer per tensor.
//!
//! The reference ([`crate::reference::CpuEngine`]) and the fast engine ([`crate::fast::FastEngine`])
//! differ only in how one layer computes; the run around it (checks, the input copy, the fault
//! count, the output's settling), the tensor access and the per-layer timing are written once
//! here, as provided methods, so the two cannot drift apart.

use crate::error::Result;
use crate::net::Plan;
use crate::numeric::{check_finite_input, check_len, settle_output};

/// A CPU engine of one plan. Implementors give the plan, the tensors and one layer's run; the
/// rest is provided.
pub trait HostNet {
    /// The plan it runs.
    fn plan(&self) -> &Plan;

    /// A tensor's values after a run, `[batch, H, W, C]` (every tensor has its own buffer).
    fn tensor(&self, t: usize) -> &[f32];

    /// The same, to write (a slice: its length, which the kernels rely on, cannot change).
    fn tensor_mut(&mut self, t: usize) -> &mut [f32];

    /// Runs one layer alone on what its inputs hold; returns how many values it computed that
    /// were not finite before its ReLU (a ReLU would hide a NaN: max(NaN, 0) is 0 on most paths).
    fn run_layer(&mut self, index: usize) -> usize;

    /// Bytes held: `(weights as packed, activations and working memory)`.
    fn memory(&self) -> (u64, u64);

    /// The routine each layer runs, e.g. `fast-avx512 conv 12x32` or `cpu-gather`.
    fn kernels(&self) -> Vec<String>;

    /// What it is, e.g. `cpu fast (avx512 kernels, 2 threads)` or `cpu reference (2 threads)`.
    fn describe(&self) -> String;

    /// Runs the net: `input` is `[batch, H, W, Cin]`, `output` receives `[batch, H, W, Cout]`.
    ///
    /// A NaN or infinity in the input is refused; one computed inside the net (before a ReLU could
    /// hide it) or in the output makes the run an [`crate::Error::NonFinite`] with the output all NaN.
    fn run(&mut self, input: &[f32], output: &mut [f32]) -> Result<()> {
        let (input_len, output_len, input_tensor) = {
            let plan = self.plan();
            (plan.input_len(), plan.output_len(), plan.input)
        };
        check_len("input", "f32 elements", input.len(), input_len)?;
        check_len("output", "f32 elements", output.len(), output_len)?;
        check_finite_input("input", input)?;
        self.tensor_mut(input_tensor).copy_from_slice(input);
        let (mut first_fault, mut faults) = (None, 0);
        for i in 0..self.plan().layers.len() {
            let bad = self.run_layer(i);
            if bad > 0 {
                first_fault.get_or_insert(i);
                faults += bad;
            }
        }
        let plan = self.plan();
        output.copy_from_slice(self.tensor(plan.output));
        settle_output(output, first_fault.map(|i| (plan.layers[i].name.as_str(), faults)))
    }

    /// Overwrites a whole tensor (e.g. a skip input of a one-op plan) before [`HostNet::run`].
    fn write_tensor(&mut self, tensor: usize, data: &[f32]) -> Result<()> {
        let t = self.tensor_mut(tensor);
        check_len("tensor", "f32 elements", data.len(), t.len())?;
        t.copy_from_slice(data);
        Ok(())
    }

    /// Seconds each layer takes, run alone on what the last [`HostNet::run`] left in its inputs.
    fn layer_times(&mut self) -> Vec<f64> {
        (0..self.plan().layers.len())
            .map(|i| {
                let start = std::time::Instant::now();
                self.run_layer(i);
                start.elapsed().as_secs_f64()
            })
            .collect()
    }
}

/// One host buffer per tensor of `plan`, reserved fallibly (one the allocator refuses is
/// [`crate::Error::TooLarge`]).
pub(crate) fn tensors(plan: &Plan) -> Result<Vec<Vec<f32>>> {
    let batch = plan.config.batch;
    plan.tensors.iter().map(|t| crate::alloc::zeroed(t.image_len() * batch, &format!("CPU tensor '{}'", t.name))).collect()
}

/// Bytes of every activation tensor of `plan`.
pub(crate) fn activation_bytes(plan: &Plan) -> u64 {
    let batch = plan.config.batch as u64;
    4 * plan.tensors.iter().map(|t| t.image_len() as u64 * batch).sum::<u64>()
}
