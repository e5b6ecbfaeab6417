//! Weights packed once at engine build for the micro-kernels: output channels in blocks of `nb`
//! (one tile's width), `[block][tap][ci][nb]`, the last block padded with zero weights so every
//! tile loads whole vectors. The bias is padded alike.

use super::kernels::{Isa, Kernels};
use crate::error::Result;
use crate::model::ConvWeights;

/// One conv layer's weights in the kernels' layout.
pub struct Packed {
    /// Kernel side (1 or 3).
    pub kernel: usize,
    /// Input channels.
    pub cin: usize,
    /// Output channels.
    pub cout: usize,
    /// Output channels per block (a whole number of vectors).
    pub nb: usize,
    /// Number of output-channel blocks.
    pub blocks: usize,
    /// `[block][tap][ci][nb]`.
    pub w: Vec<f32>,
    /// `[blocks * nb]`, zero past `cout`.
    pub bias: Vec<f32>,
    /// Input channels per chunk: the chunk's weights for every tap of a block fill at most about
    /// 32 KiB, most of an L1 data cache.
    pub kc: usize,
    /// The kernels for blocks of `nb` channels.
    pub kernels: Kernels,
    /// Their instruction set.
    pub isa: Isa,
    /// Winograd F(2x2, 3x3) weights (`kernel` 4: 16 positions), run by `winograd.rs`.
    pub winograd: bool,
}

impl Packed {
    /// Packs `w` for `isa`: blocks of two vectors, or one where the layer has at most one
    /// vector's worth of output channels (Small's 16-channel layers on AVX-512 would otherwise
    /// spend half of every multiply on padding).
    pub fn new(w: &ConvWeights, isa: Isa) -> Result<Packed> {
        if !isa.supported() {
            return Err(crate::error::Error::InvalidArgument(format!("this CPU cannot run the {} kernels", isa.name())));
        }
        let lanes = isa.lanes();
        let nv = if w.cout <= lanes { 1 } else { 2 };
        let nb = nv * lanes;
        let blocks = w.cout.div_ceil(nb);
        let taps = w.kernel * w.kernel;
        let mut packed = crate::alloc::zeroed(blocks * taps * w.cin * nb, "the fast CPU engine's packed weights")?;
        for tap in 0..taps {
            for ci in 0..w.cin {
                let row = &w.taps[(tap * w.cin + ci) * w.cout..][..w.cout];
                for (co, &v) in row.iter().enumerate() {
                    let (b, j) = (co / nb, co % nb);
                    packed[((b * taps + tap) * w.cin + ci) * nb + j] = v;
                }
            }
        }
        let mut bias = crate::alloc::zeroed(blocks * nb, "the fast CPU engine's bias")?;
        bias[..w.cout].copy_from_slice(&w.bias);
        // Chunks of even size (64 channels as 22+21+21, not 28+28+8): a short last chunk would
        // pay a whole pass of accumulator loads and stores for little arithmetic. Budgets of 4 and
        // 8 K floats measured alike on Large; 16 K and 32 K were slower.
        let kc_max = (8192 / (taps * nb)).clamp(8, w.cin.max(8));
        let kc = w.cin.div_ceil(w.cin.div_ceil(kc_max));
        Ok(Packed {
            kernel: w.kernel,
            cin: w.cin,
            cout: w.cout,
            nb,
            blocks,
            w: packed,
            bias,
            kc,
            kernels: isa.kernels(nv),
            isa,
            winograd: false,
        })
    }

    /// The `[cin][nb]` panel of `tap` in `block`.
    pub fn panel(&self, block: usize, tap: usize) -> *const f32 {
        let taps = self.kernel * self.kernel;
        self.w[((block * taps + tap) * self.cin) * self.nb..].as_ptr()
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        (self.w.len() + self.bias.len()) * 4
    }
}
