//! Calibration of class probabilities: the expected calibration error over the top label (15
//! equal-width confidence bins) and a reliability diagram (accuracy against confidence per bin).

use serde::Serialize;

/// Bins of the top-label confidence.
pub const BINS: usize = 15;

/// Per-bin sums of the top-label confidence and hits.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Reliability {
    /// Pixels per bin.
    pub count: [u64; BINS],
    /// Sum of their top-label confidences.
    pub confidence: [f64; BINS],
    /// How many of them the top label was right.
    pub correct: [u64; BINS],
}

impl Reliability {
    /// Adds one pixel: its probabilities and its true class (out of range: skipped).
    pub fn add(&mut self, probs: &[f32], truth: u8) {
        if truth as usize >= probs.len() || !probs.iter().all(|p| p.is_finite()) {
            return;
        }
        let (best, p) = probs.iter().enumerate().fold((0, f32::NEG_INFINITY), |b, (i, &v)| if v > b.1 { (i, v) } else { b });
        let bin = ((p.clamp(0.0, 1.0) * BINS as f32) as usize).min(BINS - 1);
        self.count[bin] += 1;
        self.confidence[bin] += p as f64;
        self.correct[bin] += u64::from(best == truth as usize);
    }

    /// Expected calibration error: the count-weighted mean |accuracy - confidence| over bins.
    pub fn ece(&self) -> f64 {
        ece_of(&self.bins())
    }

    /// `(mean confidence, accuracy, count)` per non-empty bin.
    pub fn bins(&self) -> Vec<(f64, f64, u64)> {
        (0..BINS)
            .filter(|&b| self.count[b] > 0)
            .map(|b| (self.confidence[b] / self.count[b] as f64, self.correct[b] as f64 / self.count[b] as f64, self.count[b]))
            .collect()
    }
}

/// The calibration error of binned `(mean confidence, accuracy, count)`: the count-weighted mean
/// |accuracy - confidence| (0 with no counts): [`Reliability::ece`] over its own bins, and the
/// landing sites' confidence deciles, which are not `Reliability`'s equal bins.
pub fn ece_of(bins: &[(f64, f64, u64)]) -> f64 {
    let n: u64 = bins.iter().map(|b| b.2).sum();
    if n == 0 {
        return 0.0;
    }
    bins.iter().map(|&(c, a, k)| (a - c).abs() * k as f64).sum::<f64>() / n as f64
}

/// A reliability diagram, `h x w` RGB8, of `nbins` equal bins: per bin a bar of its accuracy (blue) beside the diagonal
/// of perfect calibration (grey), the bin's mean confidence a tick; the title says `label` and ECE.
pub fn diagram(bins: &[(f64, f64, u64)], nbins: usize, ece: f64, label: &str, (h, w): (usize, usize)) -> Vec<u8> {
    use crate::picture::{fill, put, text};
    let mut img = vec![255u8; h * w * 3];
    let (x0, y0, x1, y1) = (40i64, 24i64, w as i64 - 10, h as i64 - 30);
    let (pw, ph) = ((x1 - x0) as f64, (y1 - y0) as f64);
    let px = |v: f64| x0 + (v * pw) as i64;
    let py = |v: f64| y1 - (v * ph) as i64;
    for (conf, acc, _) in bins {
        let b = ((conf * nbins as f64) as usize).min(nbins - 1) as f64;
        let (a, z) = (b / nbins as f64, (b + 1.0) / nbins as f64);
        fill(&mut img, h, w, (px(a) + 1, py(*acc), px(z) - 1, y1), [70, 110, 200]);
        fill(&mut img, h, w, (px(a) + 1, py(*conf) - 1, px(z) - 1, py(*conf) + 1), [230, 120, 30]);
    }
    for k in 0..=400 {
        let t = k as f64 / 400.0;
        put(&mut img, h, w, px(t), py(t), [120, 120, 120]);
    }
    fill(&mut img, h, w, (x0, y1, x1, y1 + 1), [0, 0, 0]);
    fill(&mut img, h, w, (x0 - 1, y0, x0, y1), [0, 0, 0]);
    let white = [255, 255, 255];
    text(&mut img, h, w, 4, 4, &format!("{label} ece {ece:.4}"), white);
    text(&mut img, h, w, x0, h as i64 - 14, "confidence 0 to 1", white);
    text(&mut img, h, w, 2, y0, "acc", white);
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ece_of_bins_is_the_ece_of_the_pixels() {
        let mut r = Reliability::default();
        for (p, t) in [([0.9f32, 0.1], 0u8), ([0.9, 0.1], 1), ([0.6, 0.4], 0), ([0.3, 0.7], 1), ([0.45, 0.55], 0)] {
            r.add(&p, t);
        }
        assert!((ece_of(&r.bins()) - r.ece()).abs() < 1e-12);
        assert!(r.ece() > 0.1);
        // By hand: bins of 0.9 (2 pixels, 1 right), 0.6, 0.7 (right), 0.55 (wrong):
        // (2 x 0.4 + 0.4 + 0.3 + 0.55) / 5.
        assert!((r.ece() - 0.41).abs() < 1e-6, "{}", r.ece());
        assert_eq!(ece_of(&[]), 0.0);
    }
}
