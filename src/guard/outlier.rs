//! The guard's outlier head: a linear classifier over the same pooled features, learnt to tell the
//! training frames from pictures that are not aerial views (outlier exposure).
//!
//! Why beside the Mahalanobis distance: a Gaussian over the training frames' features is wide,
//! since world v2 is varied on purpose (haze, sensor noise, colours no camera gives), and measured
//! on the pictures of `tools/guard/make_ood.py` (seed 7) with the shipped HVO model the distance
//! alone accepted 143 of 360 non-aerial pictures at 1 % validation refusals. The directions that
//! matter are few and learnable: an L2-regularised logistic regression fitted on other pictures of
//! those kinds (seed 11) accepts 61 there, and when each kind is left out of its fit, that kind's
//! pictures are still mostly refused (`docs/GUARD.md`), so it learns more than the kinds it saw.
//! It is not a proof either: a picture unlike every kind it was shown can pass it.

use crate::error::{Error, ModelError, Result};
use std::collections::BTreeMap;

/// Metadata keys of the outlier head (all or none).
pub const KEYS: [&str; 3] = ["safeuav.guard.outlier.weights", "safeuav.guard.outlier.bias", "safeuav.guard.outlier.threshold"];

/// L2 penalty of the fit, on standardised features (measured: 0.01 accepted 61 of 360 pictures
/// where 0.1 accepted 82 and 0.001 56 at twice the test refusals).
pub const LAMBDA: f64 = 0.01;

/// The learnt head: `logit = weights . (features - mean) + bias`, `mean` the guard's.
#[derive(Clone, Debug, PartialEq)]
pub struct Outlier {
    /// One weight per feature, on the raw (not standardised) feature scale.
    pub weights: Vec<f32>,
    /// The logit's offset.
    pub bias: f32,
    /// Logit above which a frame is refused.
    pub threshold: f32,
}

impl Outlier {
    /// The logit of one image's features (`mean` the guard's); NaN when a feature is not finite.
    pub fn logit(&self, mean: &[f32], features: &[f32]) -> f32 {
        if features.len() != self.weights.len() || features.iter().any(|f| !f.is_finite()) {
            return f32::NAN;
        }
        let mut s = self.bias as f64;
        for ((w, m), f) in self.weights.iter().zip(mean).zip(features) {
            s += *w as f64 * (*f as f64 - *m as f64);
        }
        s as f32
    }

    /// The head a metadata map declares (None without its keys; an error naming a missing or bad one).
    pub fn from_map(map: &BTreeMap<String, String>, dim: usize) -> std::result::Result<Option<Outlier>, ModelError> {
        if !KEYS.iter().any(|k| map.contains_key(*k)) {
            return Ok(None);
        }
        let get = |key: &'static str, expected: &'static str| {
            map.get(key).map(String::as_str).ok_or(ModelError::MissingMetadata { key, expected })
        };
        let weights = super::decode(KEYS[0], get(KEYS[0], "base64 f32 values")?, dim)?;
        let number = |key: &'static str| -> std::result::Result<f32, ModelError> {
            let t = get(key, "a finite number")?;
            match t.parse::<f32>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(super::bad(key, "a finite number", t)),
            }
        };
        Ok(Some(Outlier { weights, bias: number(KEYS[1])?, threshold: number(KEYS[2])? }))
    }

    /// Its metadata keys.
    pub fn to_map(&self, map: &mut BTreeMap<String, String>) {
        map.insert(KEYS[0].into(), super::encode(&self.weights));
        map.insert(KEYS[1].into(), self.bias.to_string());
        map.insert(KEYS[2].into(), self.threshold.to_string());
    }

    /// Fits the head on `inside` (training frames' features) against `outside` (non-aerial
    /// pictures', in groups), each side weighted to half the total and the outside half split
    /// equally between its non-empty groups, by Newton's method on the L2-regularised logistic
    /// loss over features standardised by `inside`'s mean and deviation. The threshold is left at
    /// 0 (even odds): [`super::Guard`]'s calibration sets it on validation frames.
    ///
    /// Why groups: the 158 real photographs of `tools/guard/real_fourth.py` pooled with the 800
    /// made-here pictures would weigh a sixth of the outside; as a group of their own they weigh
    /// half (measured: `docs/GUARD.md`).
    ///
    /// `inliers`: groups of real aerial frames, which share the inside half equally with
    /// `inside` (whose statistics alone standardise the features). Why: taught real photographs
    /// as outliers and only rendered frames as inliers, a head can learn "a real camera" instead
    /// of "not a view from above", and it refused 7 of 64 real aerial frames (`docs/GUARD.md`).
    pub fn fit(inside: &[Vec<f32>], inliers: &[Vec<Vec<f32>>], outside: &[Vec<Vec<f32>>], lambda: f64) -> Result<Outlier> {
        let dim = inside.first().map_or(0, Vec::len);
        let groups: Vec<&Vec<Vec<f32>>> = outside.iter().filter(|g| !g.is_empty()).collect();
        let real: Vec<&Vec<Vec<f32>>> = inliers.iter().filter(|g| !g.is_empty()).collect();
        let outside_rows = || groups.iter().flat_map(|g| g.iter());
        // Every vector: the training frames, the outside, then the inliers.
        let all = || inside.iter().chain(outside_rows()).chain(real.iter().flat_map(|g| g.iter()));
        if dim == 0 || inside.len() < 2 || groups.is_empty() || all().any(|f| f.len() != dim) {
            return Err(Error::InvalidArgument(format!(
                "outlier head fit: expected feature vectors of one dimension, at least 2 inside and 1 outside, found {} inside, {} outside and {} inliers",
                inside.len(),
                outside_rows().count(),
                real.iter().map(|g| g.len()).sum::<usize>()
            )));
        }
        if let Some(i) = all().position(|f| f.iter().any(|v| !v.is_finite())) {
            return Err(Error::InvalidArgument(format!("outlier head fit: feature vector {i} is not finite")));
        }
        let n = inside.len() as f64;
        let mut mean = vec![0f64; dim];
        for f in inside {
            mean.iter_mut().zip(f).for_each(|(m, &v)| *m += v as f64 / n);
        }
        let mut sd = vec![0f64; dim];
        for f in inside {
            sd.iter_mut().zip(f).zip(&mean).for_each(|((s, &v), m)| *s += (v as f64 - m).powi(2) / n);
        }
        // The guard's variance floor (guard::Guard::fit): a feature constant over the training
        // frames must not get a weight that a rounding-level change turns into a refusal.
        sd.iter_mut().for_each(|s| *s = (s.max(1e-8) + 1e-6).sqrt());
        // Rows: standardised features and a constant 1; label 1 outside.
        let d = dim + 1;
        let row = |f: &[f32]| -> Vec<f64> { f.iter().zip(&mean).zip(&sd).map(|((&v, m), s)| (v as f64 - m) / s).chain([1.0]).collect() };
        let share_in = 0.5 / (1 + real.len()) as f64;
        let rows: Vec<(Vec<f64>, f64, f64)> = inside
            .iter()
            .map(|f| (row(f), 0.0, share_in / n))
            .chain(real.iter().flat_map(|g| g.iter().map(|f| (row(f), 0.0, share_in / g.len() as f64))))
            .chain(groups.iter().flat_map(|g| g.iter().map(|f| (row(f), 1.0, 0.5 / groups.len() as f64 / g.len() as f64))))
            .collect();
        // The weighted logistic loss with the L2 penalty (the bias free).
        let loss = |w: &[f64]| -> f64 {
            let data: f64 = rows
                .iter()
                .map(|(x, y, weight)| {
                    let z: f64 = x.iter().zip(w).map(|(a, b)| a * b).sum();
                    // log(1 + e^z) - y z, stable for large |z|.
                    weight * (z.max(0.0) + (-z.abs()).exp().ln_1p() - y * z)
                })
                .sum();
            data + 0.5 * lambda * w[..dim].iter().map(|v| v * v).sum::<f64>()
        };
        let mut w = vec![0f64; d];
        let mut current = loss(&w);
        let mut converged = false;
        for _ in 0..50 {
            let mut grad: Vec<f64> = w.iter().map(|v| lambda * v).collect();
            let mut hess = vec![0f64; d * d];
            for i in 0..dim {
                hess[i * d + i] = lambda;
            }
            grad[dim] = 0.0; // the bias is not penalised
            for (x, y, weight) in &rows {
                let z: f64 = x.iter().zip(&w).map(|(a, b)| a * b).sum();
                let p = 1.0 / (1.0 + (-z).exp());
                let (g, h) = (weight * (p - y), weight * p * (1.0 - p));
                for i in 0..d {
                    grad[i] += g * x[i];
                    let hx = h * x[i];
                    for j in 0..=i {
                        hess[i * d + j] += hx * x[j];
                    }
                }
            }
            for i in 0..d {
                for j in 0..i {
                    hess[j * d + i] = hess[i * d + j];
                }
            }
            hess[dim * d + dim] += 1e-9;
            let inv = super::invert_spd(&hess, d)
                .ok_or_else(|| Error::InvalidArgument("outlier head fit: the Hessian is not positive definite".into()))?;
            let step: Vec<f64> = (0..d).map(|i| (0..d).map(|j| inv[i * d + j] * grad[j]).sum()).collect();
            // Newton's step, halved until the loss does not rise (it is convex, so a full step
            // is taken near the optimum).
            let mut scale = 1.0;
            let mut next: Vec<f64> = w.iter().zip(&step).map(|(a, s)| a - s).collect();
            let mut value = loss(&next);
            while !(value <= current) && scale > 1e-6 {
                scale *= 0.5;
                next = w.iter().zip(&step).map(|(a, s)| a - scale * s).collect();
                value = loss(&next);
            }
            let largest = step.iter().fold(0f64, |m, s| m.max((scale * s).abs()));
            (w, current) = (next, value);
            if largest < 1e-9 {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(Error::InvalidArgument(format!(
                "outlier head fit: Newton's method did not converge in 50 steps (loss {current}); the pictures may be inseparable in a way the penalty cannot settle"
            )));
        }
        if w.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidArgument("outlier head fit: the weights diverged".into()));
        }
        // Back to the raw feature scale, centred on the guard's mean (the same `inside` mean).
        Ok(Outlier { weights: (0..dim).map(|i| (w[i] / sd[i]) as f32).collect(), bias: w[dim] as f32, threshold: 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_head_separates_two_clouds_and_round_trips() {
        let mut rng = crate::model::seeded::SplitMix64(3);
        let mut rnd = || (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
        // Inside: around (0, 0, 0); outside: shifted along the second feature only.
        let inside: Vec<Vec<f32>> = (0..300).map(|_| vec![rnd(), rnd(), rnd()]).collect();
        let outside: Vec<Vec<f32>> = (0..100).map(|_| vec![rnd(), rnd() + 2.0, rnd()]).collect();
        let h = Outlier::fit(&inside, &[], std::slice::from_ref(&outside), LAMBDA).unwrap();
        let mean = [0.0; 3];
        assert!(h.weights[1] > 10.0 * h.weights[0].abs().max(h.weights[2].abs()), "{:?}", h.weights);
        assert!(h.logit(&mean, &[0.0, 0.0, 0.0]) < 0.0 && h.logit(&mean, &[0.0, 2.0, 0.0]) > 0.0);
        assert!(h.logit(&mean, &[f32::NAN, 0.0, 0.0]).is_nan());
        let mut map = BTreeMap::new();
        h.to_map(&mut map);
        assert_eq!(Outlier::from_map(&map, 3).unwrap(), Some(h.clone()));
        assert!(Outlier::from_map(&map, 4).unwrap_err().to_string().contains("safeuav.guard.outlier.weights"));
        map.insert(KEYS[2].into(), "inf".into());
        assert!(Outlier::from_map(&map, 3).unwrap_err().to_string().contains("safeuav.guard.outlier.threshold"));
        map.remove(KEYS[1]);
        assert!(Outlier::from_map(&map, 3).unwrap_err().to_string().contains("safeuav.guard.outlier.bias"));
        assert_eq!(Outlier::from_map(&BTreeMap::new(), 3).unwrap(), None);
        // Groups weigh the same whatever their size: a small group beside a large one
        // (shifted along the third feature, within the inside's spread) gets a weight it would
        // not get pooled with the large one.
        let few: Vec<Vec<f32>> = (0..5).map(|_| vec![rnd(), rnd(), rnd() + 0.6]).collect();
        let grouped = Outlier::fit(&inside, &[], &[outside.clone(), few.clone()], LAMBDA).unwrap();
        let pooled = Outlier::fit(&inside, &[], &[[outside.clone(), few.clone()].concat()], LAMBDA).unwrap();
        assert!(grouped.weights[2] > 1.5 * pooled.weights[2].max(0.0), "grouped {:?}, pooled {:?}", grouped.weights, pooled.weights);
        assert!(grouped.logit(&mean, &[0.0, 0.0, 0.6]) > pooled.logit(&mean, &[0.0, 0.0, 0.6]));
        assert!(Outlier::fit(&inside, &[], &[], LAMBDA).is_err());
        assert!(Outlier::fit(&inside, &[], &[vec![]], LAMBDA).is_err());
        assert!(Outlier::fit(&inside, &[], &[vec![vec![f32::NAN, 0.0, 0.0]]], LAMBDA).is_err());
        assert!(Outlier::fit(&inside, &[vec![vec![0.0, f32::NAN, 0.0]]], std::slice::from_ref(&outside), LAMBDA).is_err());
        // Inliers: real frames that sit towards the outside along the second feature (a real
        // camera's look, say) are kept in by the fit that is given them, and the outside stays
        // out (in numpy, over five seeds: mean logit 1.4-1.8 without, -1.7 to -2.9 with, 94-97 %
        // of the outside still out).
        let real: Vec<Vec<f32>> = (0..20).map(|_| vec![rnd(), rnd() + 1.3, rnd()]).collect();
        let without = Outlier::fit(&inside, &[], std::slice::from_ref(&outside), LAMBDA).unwrap();
        let with = Outlier::fit(&inside, std::slice::from_ref(&real), std::slice::from_ref(&outside), LAMBDA).unwrap();
        let mean_logit = |h: &Outlier, set: &[Vec<f32>]| set.iter().map(|f| h.logit(&mean, f)).sum::<f32>() / set.len() as f32;
        assert!(mean_logit(&without, &real) > 0.0, "without inliers the real frames read outside: {}", mean_logit(&without, &real));
        assert!(mean_logit(&with, &real) < 0.0, "with them they read inside: {}", mean_logit(&with, &real));
        let out = outside.iter().filter(|f| with.logit(&mean, f) > 0.0).count();
        assert!(out >= 90, "the outside stays out: {out} of 100");
    }
}
