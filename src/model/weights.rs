//! A layer's weights repacked once for the backends: `[tap][ci][co]`, so that both the CPU gather
//! and the GPU kernels read a contiguous run of output channels per input channel and tap.
//!
//! It lives with the model (not in a backend) because every backend starts from it.

use super::Model;
use crate::net::{Layer, Op};

/// Conv weights repacked for the gather: `taps[(ky*k + kx)*cin*cout + ci*cout + co]`.
#[derive(Clone, Debug)]
pub struct ConvWeights {
    /// Kernel side (1 or 3).
    pub kernel: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Repacked weights.
    pub taps: Vec<f32>,
    /// Bias, `[cout]`.
    pub bias: Vec<f32>,
}

impl ConvWeights {
    /// From a PyTorch Conv2d weight `[cout, cin, k, k]`.
    pub fn from_conv(weight: &[f32], bias: &[f32], cin: usize, cout: usize, kernel: usize) -> Self {
        Self::repack(bias, cin, cout, kernel, |co, ci, tap| weight[(co * cin + ci) * kernel * kernel + tap])
    }

    /// From a PyTorch ConvTranspose2d weight `[cin, cout, k, k]`.
    pub fn from_transposed(weight: &[f32], bias: &[f32], cin: usize, cout: usize, kernel: usize) -> Self {
        Self::repack(bias, cin, cout, kernel, |co, ci, tap| weight[(ci * cout + co) * kernel * kernel + tap])
    }

    fn repack(bias: &[f32], cin: usize, cout: usize, kernel: usize, at: impl Fn(usize, usize, usize) -> f32) -> Self {
        let mut taps = vec![0.0; kernel * kernel * cin * cout];
        for tap in 0..kernel * kernel {
            for ci in 0..cin {
                for co in 0..cout {
                    taps[(tap * cin + ci) * cout + co] = at(co, ci, tap);
                }
            }
        }
        ConvWeights { kernel, cin, cout, taps, bias: bias.to_vec() }
    }
}

/// The layer's weights from a model, repacked for the gather (`None` for pools).
pub fn layer_weights(model: &Model, layer: &Layer) -> Option<ConvWeights> {
    let (w, b) = layer.params.as_ref()?;
    let (w, b) = (&model.tensor(&w.name).values, &model.tensor(&b.name).values);
    let (cin, cout) = (layer.input.channels, layer.output.channels);
    Some(match layer.op {
        Op::ConvTranspose3x3 { .. } => ConvWeights::from_transposed(w, b, cin, cout, 3),
        Op::Conv1x1 => ConvWeights::from_conv(w, b, cin, cout, 1),
        _ => ConvWeights::from_conv(w, b, cin, cout, 3),
    })
}
