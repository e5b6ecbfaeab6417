//! The out-of-domain check beside a net's run: the guard's taps, the features of the last run, each
//! image's contrast and (with a fitted guard) the verdict. One type for [`crate::Engine`] and the
//! GPU two-stage pipeline, so that both judge a frame the same way.

use super::Input;
use crate::error::Result;
use crate::guard::{Domain, Guard, Tap};
use crate::model::Model;
use crate::net::Plan;

/// The guard's state for one built net.
pub(crate) struct DomainCheck {
    taps: Vec<Tap>,
    guard: Option<Guard>,
    /// `[batch, dim]`.
    features: Vec<f32>,
    domain: Vec<Domain>,
    /// Each image's grey-level spread ([`crate::guard::contrast_rgb8`]), measured on the input.
    contrast: Vec<f32>,
    /// Each image's mean chroma ([`crate::guard::chroma_rgb8`]; colour models only).
    chroma: Vec<f32>,
    /// Colour channels of the input (1 for a grey model), for the f32 input's contrast.
    colour: usize,
    /// Whether `features` hold the last run's (false after a failed run).
    fresh: bool,
}

impl DomainCheck {
    /// The check for `model` built at `plan`: None when the model has no guard and no features are
    /// asked for (`features`).
    pub(crate) fn new(model: &Model, plan: &Plan, features: bool) -> Result<Option<DomainCheck>> {
        if model.meta.guard.is_none() && !features {
            return Ok(None);
        }
        let taps = crate::guard::taps(plan)?;
        let dim = crate::guard::dim(&taps);
        if let Some(g) = &model.meta.guard {
            if g.dim != dim {
                return Err(crate::Error::InvalidArgument(format!("the model's guard has {} features, its net's taps make {dim}", g.dim)));
            }
        }
        let batch = plan.config.batch;
        Ok(Some(DomainCheck {
            features: crate::alloc::zeroed(batch * dim, "the guard's features")?,
            domain: vec![Domain::default(); batch],
            contrast: vec![0.0; batch],
            chroma: vec![0.0; batch],
            colour: if model.meta.gray_input() { 1 } else { 3 },
            taps,
            guard: model.meta.guard.clone(),
            fresh: false,
        }))
    }

    /// The tensors pooled (what a GPU engine is told to pool on the device).
    #[cfg(feature = "gpu")]
    pub(crate) fn taps(&self) -> &[Tap] {
        &self.taps
    }

    /// Before a run: nothing of the last one holds until [`DomainCheck::judge`].
    pub(crate) fn start(&mut self) {
        self.fresh = false;
    }

    /// Each image's grey-level spread and (colour models) mean chroma, for the guard's featureless
    /// and colourless tests (a pass over the input each, about 0.1 ms at 240x320; only with a
    /// fitted guard).
    pub(crate) fn measure(&mut self, plan: &Plan, input: Input<'_>) {
        if self.guard.is_none() {
            return;
        }
        let c = plan.config;
        for image in 0..self.contrast.len() {
            (self.contrast[image], self.chroma[image]) = match input {
                Input::Rgb8 { data, row_stride } => {
                    let rgb = &data[image * c.height * row_stride..];
                    (
                        crate::guard::contrast_rgb8(rgb, c.height, c.width, row_stride),
                        crate::guard::chroma_rgb8(rgb, c.height, c.width, row_stride),
                    )
                }
                Input::F32(x) => {
                    let x = &x[image * c.height * c.width * c.in_channels..][..c.height * c.width * c.in_channels];
                    let chroma = if self.colour == 3 { crate::guard::chroma_f32(x, c.in_channels) } else { f32::INFINITY };
                    (crate::guard::contrast_f32(x, c.in_channels, self.colour), chroma)
                }
            };
        }
    }

    /// After a successful run: each image's features from `pool(taps, image, out)` (false: the
    /// run left none) and the verdict on them.
    pub(crate) fn judge(&mut self, batch: usize, pool: impl Fn(&[Tap], usize, &mut [f32]) -> bool) {
        let dim = crate::guard::dim(&self.taps);
        for image in 0..batch {
            let out = &mut self.features[image * dim..(image + 1) * dim];
            if !pool(&self.taps, image, out) {
                return;
            }
            if let Some(fitted) = &self.guard {
                let chroma = (self.colour == 3).then_some(self.chroma[image]);
                self.domain[image] = fitted.judge_frame(out, self.contrast[image], chroma);
            }
        }
        self.fresh = true;
    }

    /// The verdict on each image of the last run (None without a fitted guard, or after a failed run).
    pub(crate) fn domain(&self) -> Option<&[Domain]> {
        Some(&self.domain[..]).filter(|_| self.fresh && self.guard.is_some())
    }

    /// The features of each image of the last run, `[batch, dim]` (None after a failed run).
    pub(crate) fn features(&self) -> Option<&[f32]> {
        Some(&self.features[..]).filter(|_| self.fresh)
    }

    /// Whether the model carries a fitted guard.
    pub(crate) fn has_guard(&self) -> bool {
        self.guard.is_some()
    }
}
