//! Tuning's correctness check: every candidate kernel of a layer runs once on the same
//! deterministic inputs, and one whose output differs from the reference candidate's is left out.
//! The tests hold every kernel to the CPU reference on lavapipe, but a tuned choice runs on
//! adapters no test has run (a driver's miscompile, a race only real hardware shows); timing alone
//! would keep the fastest wrong kernel. The reference is the first candidate: the adapter's
//! register tiles, the family with no workgroup memory or barriers.

use super::layers::{Dispatch, Tensors};
use super::Gpu;
use crate::error::Result;
use crate::net::Layer;
use crate::numeric::DType;
use std::time::Duration;

/// Most normalised squared error a candidate may show against the reference: far above what a
/// different summation order gives (f32 ~1e-14; f16 storage, rounding of some values by one ulp,
/// ~1e-8), far below any wrong tap, channel or pixel (~1e-2 and up).
fn tolerance(dtype: DType) -> f64 {
    match dtype {
        DType::F32 => 1e-8,
        DType::F16 => 1e-5,
    }
}

/// The deterministic inputs of one layer and the tensors whose first image a run is judged by.
pub struct Probe {
    /// `(tensor, bytes of its first image)` written before each run: what the layer reads, and
    /// its output (so channels outside the output slice read back the same for every candidate).
    writes: Vec<(usize, Vec<u8>)>,
    /// Tensors read back: the output and the running sum, if any.
    outputs: Vec<usize>,
    dtype: DType,
}

impl Probe {
    /// For `layer` on `tensors`; `dtype` is the engine's precision.
    pub fn new(tensors: &Tensors<'_>, layer: &Layer, dtype: DType) -> Probe {
        let ep = layer.epilogue;
        let mut read = vec![layer.input.tensor, layer.output.tensor];
        read.extend(ep.add.map(|s| s.tensor));
        read.extend(ep.sum_into.map(|s| s.dst.tensor));
        read.sort_unstable();
        read.dedup();
        let image = |t: usize| tensors.plan.tensors[t].image_len();
        let writes = read
            .into_iter()
            .map(|t| {
                // Values in [-1, 1) from an integer hash of the index: the same for every candidate.
                let values = (0..image(t)).map(|i| {
                    let h = (i as u32 ^ (t as u32).wrapping_mul(0x9e37_79b9)).wrapping_mul(0x85eb_ca6b);
                    let h = (h ^ (h >> 13)).wrapping_mul(0xc2b2_ae35);
                    ((h >> 8) as f32 / (1u32 << 23) as f32) - 1.0
                });
                let bytes = match tensors.ty[t] {
                    DType::F32 => values.flat_map(f32::to_le_bytes).collect(),
                    DType::F16 => values.flat_map(|v| half::f16::from_f32(v).to_le_bytes()).collect(),
                };
                (t, bytes)
            })
            .collect();
        let mut outputs = vec![layer.output.tensor];
        outputs.extend(ep.sum_into.map(|s| s.dst.tensor).filter(|&t| t != layer.output.tensor));
        Probe { writes, outputs, dtype }
    }

    /// Runs `dispatch` once on the probe's inputs; the first image of each output tensor, as f32.
    pub fn run(&self, gpu: &Gpu, tensors: &Tensors<'_>, dispatch: &Dispatch) -> Result<Vec<f32>> {
        const TIMEOUT: Duration = Duration::from_secs(60);
        let device = &gpu.device;
        for (t, bytes) in &self.writes {
            gpu.queue.write_buffer(tensors.buffer[*t], 0, bytes);
        }
        let sizes: Vec<u64> = self.outputs.iter().map(|&t| tensors.bytes(t) / tensors.plan.config.batch as u64).collect();
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("tuning check"),
            size: sizes.iter().sum::<u64>().max(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = device.create_command_encoder(&Default::default());
        dispatch.record(&mut encoder.begin_compute_pass(&Default::default()));
        let mut at = 0;
        for (&t, &size) in self.outputs.iter().zip(&sizes) {
            encoder.copy_buffer_to_buffer(tensors.buffer[t], 0, &readback, at, size);
            at += size;
        }
        let index = gpu.queue.submit([encoder.finish()]);
        gpu.wait(index, TIMEOUT)?;
        let view = gpu.read_mapped(&readback, "a tuning check", TIMEOUT)?;
        let (mut values, mut at) = (Vec::new(), 0usize);
        for (&t, &size) in self.outputs.iter().zip(&sizes) {
            let bytes = &view[at..at + size as usize];
            match tensors.ty[t] {
                DType::F32 => values.extend(bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))),
                DType::F16 => values.extend(bytes.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())),
            }
            at += size as usize;
        }
        Ok(values)
    }

    /// `Err` with the disagreement when `got` is not `reference` within the precision's tolerance
    /// (a non-finite value where the reference has a finite one always fails).
    pub fn agrees(&self, got: &[f32], reference: &[f32]) -> std::result::Result<(), String> {
        let (mut err, mut norm) = (0.0f64, 0.0f64);
        for (&g, &r) in got.iter().zip(reference) {
            if r.is_finite() && !g.is_finite() {
                return Err(format!("a non-finite value ({g}) where the reference has {r}"));
            }
            if r.is_finite() {
                err += (g as f64 - r as f64).powi(2);
                norm += (r as f64).powi(2);
            }
        }
        let nmse = err / norm.max(f64::MIN_POSITIVE);
        if got.len() != reference.len() || nmse > tolerance(self.dtype) {
            return Err(format!("normalised squared error {nmse:.2e} against the reference (at most {:.0e})", tolerance(self.dtype)));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agreement_allows_rounding_and_refuses_wrong_values() {
        let probe = Probe { writes: Vec::new(), outputs: Vec::new(), dtype: DType::F32 };
        let reference: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.37).sin()).collect();
        let rounded: Vec<f32> = reference.iter().map(|v| v * (1.0 + 1e-7)).collect();
        assert!(probe.agrees(&rounded, &reference).is_ok());
        let mut wrong = reference.clone();
        wrong[10] += 0.5;
        assert!(probe.agrees(&wrong, &reference).unwrap_err().contains("normalised squared error"));
        let mut nan = reference.clone();
        nan[3] = f32::NAN;
        assert!(probe.agrees(&nan, &reference).unwrap_err().contains("non-finite"));
        assert!(probe.agrees(&reference[..999], &reference).is_err());
    }
}
