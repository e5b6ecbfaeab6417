//! The end of a run: the output (or class map) and the numerical-fault counters copied into one
//! staging buffer, mapped once, copied to the caller; a fault the kernels counted poisons the
//! output and is the run's error.

use super::GpuEngine;
use crate::error::{Error, Result};
use crate::frame::Output;
use std::sync::atomic::Ordering;

/// Bytes of the fault counters: `[stores with a fault, 65535 - first layer, pixels with a
/// non-finite logit, unused]` (see `kernels/conv.wgsl` and `kernels/head.wgsl`).
pub(super) const FAULT_BYTES: u64 = 16;

impl GpuEngine {
    /// Copies the output (or the class map), then the fault counters, to its readback buffer;
    /// returns `(buffer, bytes of the output)`.
    pub(crate) fn copy_out(&self, encoder: &mut wgpu::CommandEncoder, classes: bool) -> (wgpu::Buffer, u64) {
        let (src, staging, bytes) = if classes {
            (&self.head.classes, &self.class_staging, self.head.classes.size())
        } else {
            (&self.buffers[self.output.0], &self.staging, self.output.1)
        };
        encoder.copy_buffer_to_buffer(src, 0, staging, 0, bytes);
        encoder.copy_buffer_to_buffer(&self.faults, 0, staging, bytes, FAULT_BYTES);
        if let Some(g) = &self.guard {
            encoder.copy_buffer_to_buffer(&g.pooled, 0, staging, bytes + FAULT_BYTES, g.bytes());
        }
        // A wgpu::Buffer is a reference-counted handle: the clone does not allocate.
        (staging.clone(), bytes)
    }

    /// Waits for `index`, maps the readback buffer and copies it into `output`; a numerical fault
    /// the kernels counted poisons it and is the error.
    pub(crate) fn read_back(
        &mut self,
        index: wgpu::SubmissionIndex,
        (staging, bytes): (wgpu::Buffer, u64),
        mut output: Output<'_>,
    ) -> Result<()> {
        // The map status flag is made once and reused (an Arc clone does not allocate).
        self.map_state.store(0, Ordering::Relaxed);
        let done = self.map_state.clone();
        let pooled_bytes = self.guard.as_ref().map_or(0, |g| g.bytes());
        let mapped = bytes + FAULT_BYTES + pooled_bytes;
        staging.slice(..mapped).map_async(wgpu::MapMode::Read, move |r| done.store(if r.is_ok() { 1 } else { 2 }, Ordering::Release));
        self.wait(index)?;
        if self.map_state.load(Ordering::Acquire) != 1 {
            return Err(Error::Gpu("reading the output back failed (device lost?)".into()));
        }
        let pooled = &mut self.pooled;
        let faults = staging.slice(..mapped).get_mapped_range().map(|view| {
            let (data, rest) = view.split_at(bytes as usize);
            let (counters, sums) = rest.split_at(FAULT_BYTES as usize);
            // By bytes: the mapped range's alignment past the output is only 4 bytes' worth.
            for (v, b) in pooled.iter_mut().zip(sums.chunks_exact(4)) {
                *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            match &mut output {
                Output::F32(y) => y.copy_from_slice(bytemuck::cast_slice(data)),
                Output::Classes(y) => {
                    let n = y.len();
                    y.copy_from_slice(&data[..n]);
                }
            }
            bytemuck::pod_read_unaligned::<[u32; 4]>(counters)
        });
        // Unmapped whatever happened, so that the next run can map it again.
        staging.unmap();
        let faults = faults.map_err(|e| Error::Gpu(format!("cannot map the output: {e}")))?;
        self.fault_error(faults).inspect_err(|_| {
            output.poison();
        })
    }

    /// The error the fault counters read back describe, if any.
    fn fault_error(&self, [stores, first, pixels, _]: [u32; 4]) -> Result<()> {
        if stores > 0 {
            let layer = self.plan.layers.get(65535usize.saturating_sub(first as usize)).map_or("?", |l| l.name.as_str());
            // Only an engine that stores tensors in f16 can overflow on the store.
            let f16 = self.tensor_types.contains(&crate::numeric::DType::F16);
            let place = if f16 {
                format!("layer '{layer}' (the first of the layers that computed one, or stored one beyond its f16 range)")
            } else {
                format!("layer '{layer}' (the first of the layers that computed one)")
            };
            return Err(Error::NonFinite { place, count: stores as usize });
        }
        if pixels > 0 {
            return Err(Error::NonFinite { place: "the logits behind the class map".into(), count: pixels as usize });
        }
        Ok(())
    }
}
