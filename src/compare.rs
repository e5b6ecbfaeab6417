//! How close two outputs are, in the measures the tests and `safeuav` report: normalised error
//! `mse(a - b) / mse(b)`, max-abs error against the reference's range, and class agreement.

/// Agreement of an output `a` with a reference `b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Agreement {
    /// `mse(a - b) / mse(b)` (0 when both are all zero).
    pub nmse: f64,
    /// `max |a - b|`.
    pub max_abs: f64,
    /// `max |b|`.
    pub max_ref: f64,
    /// Fraction of pixels whose argmax over `channels` agrees (1 for one channel).
    pub argmax: f64,
}

impl Agreement {
    /// Compares two `[.., channels]` buffers of equal length.
    pub fn of(a: &[f32], b: &[f32], channels: usize) -> Agreement {
        assert_eq!(a.len(), b.len(), "compared buffers differ in length");
        let (mut err, mut norm, mut max_abs, mut max_ref) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (&x, &y) in a.iter().zip(b) {
            let d = x as f64 - y as f64;
            err += d * d;
            norm += (y as f64) * (y as f64);
            max_abs = max_abs.max(d.abs());
            max_ref = max_ref.max((y as f64).abs());
        }
        if a.iter().chain(b).any(|v| v.is_nan()) {
            max_abs = f64::NAN;
        }
        let nmse = if norm == 0.0 {
            if err == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        } else {
            err / norm
        };
        let pixels = a.len() / channels.max(1);
        let same = a.chunks_exact(channels).zip(b.chunks_exact(channels)).filter(|(p, q)| argmax(p) == argmax(q)).count();
        Agreement { nmse, max_abs, max_ref, argmax: if pixels == 0 { 1.0 } else { same as f64 / pixels as f64 } }
    }

    /// f32 tolerance of the tests: nmse <= 1e-9 and max-abs <= 1e-4 x max |reference|.
    pub fn within_f32(&self) -> bool {
        self.nmse <= 1e-9 && self.max_abs <= 1e-4 * self.max_ref
    }
}

impl std::fmt::Display for Agreement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "nmse {:.3e}, max|a-b| {:.3e} (max|ref| {:.3e}), argmax agreement {:.4}%",
            self.nmse,
            self.max_abs,
            self.max_ref,
            100.0 * self.argmax
        )
    }
}

/// Index of the largest value (first on ties), as the engine's class maps use.
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}
