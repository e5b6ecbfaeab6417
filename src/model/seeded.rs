//! Seeded weights, bit-identical to `tests/fixtures/make_golden.py`, so whole-net goldens need no
//! weights in git and a fresh clone can run the nets before trained weights exist.
//!
//! splitmix64 gives 53-bit uniforms in [0, 1); a parameter is `((2u - 1) * bound) as f32` computed in
//! f64 (exact in both languages). Weights use a He-uniform bound on the layer's fan-in; biases 0.1.

use crate::net::{Layer, Op, Plan};

/// splitmix64 (Steele, Lea, Flood 2014).
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [-bound, bound), rounded once to f32.
    pub fn symmetric(&mut self, bound: f64) -> f32 {
        ((2.0 * self.uniform() - 1.0) * bound) as f32
    }
}

/// He-uniform bound `sqrt(6 / fan_in)`; a stride-2 transposed conv output sees 9/4 taps on average.
fn weight_bound(layer: &Layer) -> f64 {
    let taps = match layer.op {
        Op::Conv3x3 { .. } => 9.0,
        Op::ConvTranspose3x3 { .. } => 2.25,
        Op::Conv1x1 => 1.0,
        Op::MaxPool2x2 => unreachable!("pools have no weights"),
    };
    (6.0 / (layer.input.channels as f64 * taps)).sqrt()
}

/// Bound of the seeded biases.
pub const BIAS_BOUND: f64 = 0.1;

/// Every parameter of the plan in registration order: `(name, PyTorch shape, row-major values)`.
pub fn seeded_params(plan: &Plan, seed: u64) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut rng = SplitMix64(seed);
    let mut out = Vec::new();
    for layer in &plan.layers {
        let Some((w, b)) = &layer.params else {
            continue;
        };
        let bound = weight_bound(layer);
        out.push((w.name.clone(), w.shape.clone(), (0..w.len()).map(|_| rng.symmetric(bound)).collect()));
        out.push((b.name.clone(), b.shape.clone(), (0..b.len()).map(|_| rng.symmetric(BIAS_BOUND)).collect()));
    }
    out
}

/// A seeded input in [0, 1): `len` values from `SplitMix64(seed)`.
pub fn seeded_input(seed: u64, len: usize) -> Vec<f32> {
    let mut rng = SplitMix64(seed);
    (0..len).map(|_| rng.uniform() as f32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_matches_the_published_sequence() {
        // First outputs for seed 1234567 from the reference C implementation.
        let mut r = SplitMix64(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
    }
}
