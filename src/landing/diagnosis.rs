//! Why a frame has no site: what the lander ruled out, counted per cause, so that "no site" always
//! comes with a reason a user (or a flight stack's log) can act on.

use serde::Serialize;

/// What ruled a frame's pixels and candidates out. Pixels are counted once, by the first rule they
/// fail in the order of the fields; candidates by the check that refused them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Diagnosis {
    /// Pixels of the map.
    pub pixels: u32,
    /// Pixels whose probabilities (or no-land value) are not finite: nothing is known there.
    pub unknown: u32,
    /// Pixels outside the frame's domain of evidence: the whole frame when it is out of the model's domain.
    pub out_of_domain: u32,
    /// Pixels above the horizon (or whose ray meets the ground beyond the documented range), with a pose.
    pub horizon: u32,
    /// Pixels whose P(H) is below `min_p_h` (fused over frames, or this frame's own).
    pub low_p_h: u32,
    /// Pixels whose own class in this frame (argmax) is not H.
    pub not_h: u32,
    /// Pixels a no-land map rules out (water, a user's mask, ...).
    pub no_land: u32,
    /// Pixels without a usable depth, or too steep on it (depth only).
    pub steep: u32,
    /// Safe pixels left.
    pub safe: u32,
    /// Of those, on ground too coarse to judge (with metres, the vehicle's disc spans fewer than
    /// `min_disc_px` of them there): no site is centred on them, their clearance still counts.
    pub coarse: u32,
    /// Candidates measured exactly.
    pub measured: u32,
    /// Of those, refused: clearance in metres below the required radius.
    pub small_m: u32,
    /// Refused: clearance in pixels below `min_radius_px` (metric) or `radius_px` (pixel mode).
    pub small_px: u32,
    /// Refused: the disc's fitted plane steeper than `max_slope_deg` (depth only).
    pub disc_slope: u32,
    /// Refused: the disc rougher than `max_roughness_m` (depth only).
    pub disc_rough: u32,
    /// Refused: metres that overflowed (absurd depths or intrinsics).
    pub overflow: u32,
    /// Refused: confidence below `min_confidence` (every other check passed).
    pub low_confidence: u32,
    /// The best confidence of those, when any.
    pub best_refused_confidence: Option<f32>,
    /// The least confidence a site needed (`min_confidence`).
    pub min_confidence: f32,
    /// The least radius in pixels the vehicle's disc needed (`min_disc_px`).
    pub min_disc_px: f32,
    /// The largest clearance of a safe pixel a site may be centred on (not coarse), metres (when
    /// metric), over the candidate rows; counted when the frame has fewer than `top` sites.
    pub best_clearance_m: Option<f32>,
    /// The largest clearance of such a pixel, pixels.
    pub best_clearance_px: f32,
    /// Coarse safe pixels of the candidate rows wide enough to have been candidates but for the
    /// coarse rule; counted when the frame has fewer than `top` sites.
    pub coarse_candidates: u32,
    /// The clearance a site needed: metres when metric (the radius, with the flat-ground margin
    /// when no depth), else pixels.
    pub required: f32,
    /// Whether `required` and `best_clearance_m` are metres.
    pub metric: bool,
    /// With a depth map and a pose: the factor the depth was multiplied by to agree with the flat
    /// ground below the pose (1: it did not run longer; below 1: it did, and every metre was
    /// measured on the shortened depth); None without both, or when too few pixels hold both.
    pub depth_scale: Option<f32>,
}

/// The main reason for no site, as a word a program can match.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Reason {
    /// The frame is outside the model's domain: nothing in it can be judged.
    OutOfDomain,
    /// No pixel is known (non-finite probabilities).
    Unknown,
    /// Every pixel is above the horizon (or too far).
    Horizon,
    /// No pixel is H enough.
    LowPH,
    /// Pixels with P(H) enough are not H in this frame's own map.
    NotH,
    /// A no-land map covers what was left.
    NoLand,
    /// Depth rules every pixel out (steep or unknown).
    Slope,
    /// Safe pixels exist, but no area of them is wide enough in metres.
    ClearanceMetres,
    /// Safe pixels exist, but no area of them spans enough pixels.
    ClearancePixels,
    /// Wide areas exist, but their fitted planes are too steep.
    DiscSlope,
    /// Wide areas exist, but they are too rough.
    DiscRoughness,
    /// Metres overflowed.
    Overflow,
    /// Wide areas passed every check, but none is likely enough to be safe (`min_confidence`).
    LowConfidence,
    /// The only areas wide enough are on ground too coarse for the maps to show the vehicle's disc
    /// (`min_disc_px`).
    Coarse,
}

impl Reason {
    /// The kebab-case word (`clearance-metres`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Reason::OutOfDomain => "out-of-domain",
            Reason::Unknown => "unknown",
            Reason::Horizon => "horizon",
            Reason::LowPH => "low-p-h",
            Reason::NotH => "not-h",
            Reason::NoLand => "no-land",
            Reason::Slope => "slope",
            Reason::ClearanceMetres => "clearance-metres",
            Reason::ClearancePixels => "clearance-pixels",
            Reason::DiscSlope => "disc-slope",
            Reason::DiscRoughness => "disc-roughness",
            Reason::Overflow => "overflow",
            Reason::LowConfidence => "low-confidence",
            Reason::Coarse => "coarse",
        }
    }
}

impl Diagnosis {
    /// The main reason: the whole frame's rule when one covers it, else the pixel rule that ruled
    /// out most pixels when none is safe, else the candidate check that refused most candidates
    /// (a safe area too small when none was measured).
    pub fn reason(&self) -> Reason {
        if self.out_of_domain > 0 && self.out_of_domain == self.pixels {
            return Reason::OutOfDomain;
        }
        if self.safe == 0 {
            let pixel = [
                (self.unknown, Reason::Unknown),
                (self.horizon, Reason::Horizon),
                (self.low_p_h, Reason::LowPH),
                (self.not_h, Reason::NotH),
                (self.no_land, Reason::NoLand),
                (self.steep, Reason::Slope),
            ];
            return pixel.iter().max_by_key(|(n, _)| *n).map_or(Reason::LowPH, |&(_, r)| r);
        }
        let checks = [
            (self.small_m, Reason::ClearanceMetres),
            (self.small_px, Reason::ClearancePixels),
            (self.disc_slope, Reason::DiscSlope),
            (self.disc_rough, Reason::DiscRoughness),
            (self.overflow, Reason::Overflow),
            (self.low_confidence, Reason::LowConfidence),
        ];
        match checks.iter().filter(|(n, _)| *n > 0).max_by_key(|(n, _)| *n) {
            Some(&(_, r)) => r,
            // Nothing measured, and the only areas wide enough lay where no site may be centred.
            None if self.coarse_candidates > 0 => Reason::Coarse,
            None if self.metric => Reason::ClearanceMetres,
            None => Reason::ClearancePixels,
        }
    }

    /// One line: the reason, with the numbers behind it.
    pub fn describe(&self) -> String {
        let pct = |n: u32| 100.0 * n as f64 / self.pixels.max(1) as f64;
        let reason = self.reason();
        let ruled = || {
            let mut parts = Vec::new();
            for (n, what) in [
                (self.unknown, "unknown"),
                (self.horizon, "above the horizon"),
                (self.low_p_h, "P(H) too low"),
                (self.not_h, "not H in this frame"),
                (self.no_land, "no-land"),
                (self.steep, "steep or no depth"),
            ] {
                if n > 0 {
                    parts.push(format!("{what} {:.0} %", pct(n)));
                }
            }
            parts.join(", ")
        };
        let best = match (self.metric, self.best_clearance_m) {
            (true, Some(m)) => format!("widest safe area {m:.2} m ({:.1} px)", self.best_clearance_px),
            _ => format!("widest safe area {:.1} px", self.best_clearance_px),
        };
        let need = if self.metric { format!("{:.2} m", self.required) } else { format!("{:.1} px", self.required) };
        match reason {
            Reason::OutOfDomain => "out of the model's domain: the frame cannot be judged".into(),
            Reason::Unknown | Reason::Horizon | Reason::LowPH | Reason::NotH | Reason::NoLand | Reason::Slope => {
                format!("{}: no safe pixel ({})", reason.name(), ruled())
            }
            Reason::Coarse => {
                let why = format!("the vehicle's disc spans fewer than min_disc_px {:.2} of their pixels", self.min_disc_px);
                if self.coarse == self.safe {
                    format!("coarse: the {} safe pixel(s) are all on ground too coarse to judge ({why})", self.safe)
                } else {
                    format!(
                        "coarse: wide areas only on ground too coarse to judge ({} of {} safe pixels; {why}); elsewhere no area clears {need}: {best}",
                        self.coarse, self.safe
                    )
                }
            }
            Reason::ClearanceMetres | Reason::ClearancePixels => {
                format!("{}: {} safe pixel(s), but no area clears {need}: {best}", reason.name(), self.safe)
            }
            Reason::DiscSlope | Reason::DiscRoughness | Reason::Overflow => format!(
                "{}: {} wide area(s) measured, refused: {} by slope, {} by roughness, {} too small, {} overflowed",
                reason.name(),
                self.measured,
                self.disc_slope,
                self.disc_rough,
                self.small_m + self.small_px,
                self.overflow
            ),
            Reason::LowConfidence => format!(
                "low-confidence: {} area(s) passed every check, but the likeliest to be safe is {:.3}, under min_confidence {:.2}",
                self.low_confidence,
                self.best_refused_confidence.unwrap_or(0.0),
                self.min_confidence
            ),
        }
    }
}
