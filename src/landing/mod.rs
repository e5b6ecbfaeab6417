//! Landing sites: from an HVO probability map (and optionally a depth map) to a ranked, bounded list
//! of sites a flight stack can act on, and their fusion over a sequence of frames.
//!
//! Per frame ([`Lander`]):
//! 1. Safe mask: P(H) at least [`LandingParams::min_p_h`] (a pixel whose probabilities are not
//!    finite is unsafe), and, when depth is given, a finite positive depth and a local slope (the
//!    depth surface's normal against up) of at most [`LandingParams::max_pixel_slope_deg`].
//! 2. Exact Euclidean distance transforms (linear time) of the unsafe pixels, the frame's edge
//!    counted as unsafe, and of the V pixels (argmax V).
//! 3. Candidates: pixels whose clearance could cover the required radius, scored by the documented
//!    [`LandingParams`] weights; greedy non-maximum suppression picks the best, measures it exactly
//!    (step 4), keeps it if it passes and suppresses its disc, up to `top` sites and a bounded
//!    number of tries.
//! 4. A site's clearance in metres is the distance from its ground point to the nearest unsafe
//!    pixel's 3-D point (from depth, else from flat ground at the pose's altitude and tilt), found
//!    by scanning a bounded window; its confidence, mean and minimum P(H), slope and roughness (RMS
//!    distance from the plane fitted to its disc, depth only) come from its disc of the required
//!    radius.
//!
//! Over frames ([`LandingTracker`]): per-pixel log-odds of P(H) with decay and clamping, warped by a
//! caller-given homography or poses, reset when the view changes; sites associated across frames,
//! confirmed after [`TrackerParams::confirm_frames`] consistent frames, dropped when their area turns
//! unsafe, with hysteresis on the first choice.
//!
//! Units: pixels are columns/rows of the map (`x` right, `y` down, centre of pixel `(i, j)` at
//! `(i + 0.5, j + 0.5)`), metres, radians for bearings, degrees for slope and pose.

mod diagnosis;
mod draw;
mod edt;
pub mod eval;
pub mod extract;
pub mod geometry;
pub mod mavlink;
pub mod pipeline;
mod track;

pub use diagnosis::{Diagnosis, Reason};
pub use draw::{overlay, summary};
pub use extract::{Lander, Maps, CONFIDENCE_CELL_PX, DEFAULT_MAX_THREADS, MAX_GROUND_RANGE_M, PROB_SUM_TOLERANCE};
pub use pipeline::{Models, Pipeline, PipelineConfig, Role, Step};
pub use track::{LandingTracker, Motion, TrackerParams};

use crate::{Error, Result};

/// Camera intrinsics in pixels of the map the sites are found on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length, x (pixels).
    pub fx: f32,
    /// Focal length, y (pixels).
    pub fy: f32,
    /// Principal point, x (pixels from the left edge).
    pub cx: f32,
    /// Principal point, y (pixels from the top edge).
    pub cy: f32,
}

/// Where the camera is: enough for metres without a depth map (flat ground assumed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Metres above the ground below the camera.
    pub altitude_m: f32,
    /// Degrees between the optical axis and straight down.
    pub tilt_deg: f32,
    /// Degrees of the optical axis's ground direction, anticlockwise from the world's x axis.
    pub heading_deg: f32,
    /// Degrees of rotation of the image axes about the optical axis (`geometry`'s convention,
    /// that of `safeuav synth`), within ±[`MAX_ROLL_DEG`].
    pub roll_deg: f32,
    /// The camera's position in a world frame (metres, z up), for warping between frames.
    pub position_m: Option<[f32; 3]>,
}

/// Largest |roll| a pose may declare, degrees: any turn of the image about the optical axis. A
/// camera tilted towards its image's bottom or side has |roll| above 90 in this convention (tilt
/// is towards the heading): a nadir camera on a vehicle pitched nose-up, or rolled
/// (`landing::mavlink::camera_pose`).
pub const MAX_ROLL_DEG: f32 = 180.0;

/// Smallest and largest focal length a camera may declare, pixels.
pub const MIN_FOCAL_PX: f32 = 0.01;
/// See [`MIN_FOCAL_PX`]; also the bound on |cx| and |cy|.
pub const MAX_FOCAL_PX: f32 = 1e7;
/// Highest altitude a pose may declare, metres.
pub const MAX_ALTITUDE_M: f32 = 1e5;

/// The keys a camera JSON may hold.
pub const CAMERA_KEYS: [&str; 10] = ["fx", "fy", "cx", "cy", "altitude", "tilt_deg", "heading_deg", "roll_deg", "position", "hfov_deg"];

/// What is known of the camera for one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Camera {
    /// Intrinsics: needed for bearings and for any metric output.
    pub intrinsics: Option<Intrinsics>,
    /// Pose: gives metres without depth, and the up direction for slopes.
    pub pose: Option<Pose>,
}

impl Camera {
    /// A camera from a JSON object: `fx`, `fy`, `cx`, `cy` (required, together), optionally
    /// `altitude` (m) and `tilt_deg` (together), `heading_deg` and `roll_deg` (default 0),
    /// `position` ([x, y, z] m) and `hfov_deg` (informational) — the layout of `safeuav synth`'s
    /// `camera/NAME.json`. Anything else is refused, naming what was found: not an object, an
    /// unknown key (a misspelt `tilt_deg` would otherwise read as "no pose"), a missing intrinsic.
    pub fn from_json(text: &str) -> Result<Camera> {
        let v: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| Error::InvalidArgument(format!("camera JSON: expected an object, found invalid JSON ({e})")))?;
        let Some(obj) = v.as_object() else {
            let kind = match &v {
                serde_json::Value::Null => "null",
                serde_json::Value::Bool(_) => "a boolean",
                serde_json::Value::Number(_) => "a number",
                serde_json::Value::String(_) => "a string",
                serde_json::Value::Array(_) => "an array",
                serde_json::Value::Object(_) => "an object",
            };
            return Err(Error::InvalidArgument(format!("camera JSON: expected an object with fx, fy, cx, cy, found {kind}")));
        };
        if let Some(k) = obj.keys().find(|k| !CAMERA_KEYS.contains(&k.as_str())) {
            return Err(Error::InvalidArgument(format!("camera JSON: unknown key '{k}' (expected only {})", CAMERA_KEYS.join(", "))));
        }
        let num = |k: &str| -> Result<Option<f32>> {
            match v.get(k) {
                None | Some(serde_json::Value::Null) => Ok(None),
                Some(x) => match x.as_f64() {
                    Some(f) if f.is_finite() && (f as f32).is_finite() => Ok(Some(f as f32)),
                    _ => Err(Error::InvalidArgument(format!("camera JSON: '{k}': expected a finite number, found {x}"))),
                },
            }
        };
        let intr = [num("fx")?, num("fy")?, num("cx")?, num("cy")?];
        let intrinsics = match intr {
            [Some(fx), Some(fy), Some(cx), Some(cy)] => Some(Intrinsics { fx, fy, cx, cy }),
            _ => {
                let missing: Vec<&str> =
                    ["fx", "fy", "cx", "cy"].into_iter().zip(intr).filter(|(_, v)| v.is_none()).map(|(k, _)| k).collect();
                return Err(Error::InvalidArgument(format!(
                    "camera JSON: expected fx, fy, cx, cy (pixels of the frame), found no {}",
                    missing.join(", ")
                )));
            }
        };
        let position_m = match v.get("position") {
            None | Some(serde_json::Value::Null) => None,
            Some(p) => {
                let a = p.as_array().filter(|a| a.len() == 3).and_then(|a| a.iter().map(|x| x.as_f64()).collect::<Option<Vec<_>>>());
                match a {
                    Some(a) if a.iter().all(|x| x.is_finite() && (*x as f32).is_finite()) => Some([a[0] as f32, a[1] as f32, a[2] as f32]),
                    _ => return Err(Error::InvalidArgument(format!("camera JSON: 'position': expected [x, y, z] in metres, found {p}"))),
                }
            }
        };
        num("hfov_deg")?;
        let pose = match (num("altitude")?, num("tilt_deg")?) {
            (Some(altitude_m), Some(tilt_deg)) => Some(Pose {
                altitude_m,
                tilt_deg,
                heading_deg: num("heading_deg")?.unwrap_or(0.0),
                roll_deg: num("roll_deg")?.unwrap_or(0.0),
                position_m,
            }),
            (None, None) => {
                if let Some(k) = ["heading_deg", "roll_deg", "position"].iter().find(|k| obj.get(**k).is_some_and(|v| !v.is_null())) {
                    return Err(Error::InvalidArgument(format!(
                        "camera JSON: '{k}' without a pose: expected altitude and tilt_deg with it"
                    )));
                }
                None
            }
            _ => return Err(Error::InvalidArgument("camera JSON: expected both altitude and tilt_deg or neither, found one".into())),
        };
        let camera = Camera { intrinsics, pose };
        camera.check()?;
        Ok(camera)
    }

    /// [`Camera::from_json`] of a file of at most 1 MiB; errors name the file.
    pub fn read(path: &std::path::Path) -> Result<Camera> {
        let bytes = crate::files::read_limited(path, 1 << 20)?;
        let text =
            String::from_utf8(bytes).map_err(|_| Error::InvalidArgument(format!("camera {}: expected UTF-8 JSON", path.display())))?;
        Camera::from_json(&text).map_err(|e| {
            let why = match e {
                Error::InvalidArgument(m) => m,
                other => other.to_string(),
            };
            Error::InvalidArgument(format!("camera {}: {}", path.display(), why.trim_start_matches("camera JSON: ")))
        })
    }

    /// Refuses values no camera has.
    pub fn check(&self) -> Result<()> {
        if let Some(k) = self.intrinsics {
            // Bounds a real camera is far inside; beyond them rays and metres overflow f32.
            let focal = |f: f32| (MIN_FOCAL_PX..=MAX_FOCAL_PX).contains(&f);
            let centre = |c: f32| c.is_finite() && c.abs() <= MAX_FOCAL_PX;
            if !(focal(k.fx) && focal(k.fy) && centre(k.cx) && centre(k.cy)) {
                return Err(Error::InvalidArgument(format!(
                    "camera: expected fx, fy in [{MIN_FOCAL_PX}, {MAX_FOCAL_PX:e}] pixels and |cx|, |cy| <= {MAX_FOCAL_PX:e}, found {k:?}"
                )));
            }
        }
        if let Some(p) = self.pose {
            let ok = p.altitude_m.is_finite()
                && p.altitude_m > 0.0
                && p.altitude_m <= MAX_ALTITUDE_M
                && (0.0..90.0).contains(&p.tilt_deg)
                && p.heading_deg.is_finite()
                && p.roll_deg.is_finite()
                && p.roll_deg.abs() <= MAX_ROLL_DEG
                && p.position_m.is_none_or(|q| q.iter().all(|x| x.is_finite()));
            if !ok {
                return Err(Error::InvalidArgument(format!(
                    "camera pose: expected altitude in (0, {MAX_ALTITUDE_M}] m, tilt in [0, 90) degrees, |roll| <= {MAX_ROLL_DEG} degrees and finite heading and position, found {p:?}"
                )));
            }
            if self.intrinsics.is_none() {
                return Err(Error::InvalidArgument("camera: a pose needs intrinsics (fx, fy, cx, cy)".into()));
            }
        }
        Ok(())
    }
}

/// How sites are found and ranked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandingParams {
    /// Clearance radius the vehicle needs, metres (default 1.5).
    pub radius_m: f32,
    /// Clearance radius in pixels when nothing metric is known (no depth and no pose) (default 8).
    pub radius_px: f32,
    /// Most sites per frame (default 5).
    pub top: usize,
    /// Least P(H) of a safe pixel (default 0.5).
    pub min_p_h: f32,
    /// Steepest slope of a site's fitted plane, degrees (depth only) (default 10).
    pub max_slope_deg: f32,
    /// Steepest local slope of a safe pixel, degrees (depth only): the depth surface's normal
    /// from central differences 2 pixels either side. Looser than `max_slope_deg` because a
    /// predicted depth map is noisy pixel to pixel (its 10° test ruled out nearly every pixel):
    /// this rules out walls and steep banks, and the site's plane over its whole disc is held to
    /// `max_slope_deg` (default 30; 90 turns it off).
    pub max_pixel_slope_deg: f32,
    /// Largest RMS distance of a site's disc from its fitted plane, metres (depth only) (default 0.25).
    pub max_roughness_m: f32,
    /// Score weights (the score is their weighted sum, each term in \[0, 1\]): clearance
    /// (min(clearance / radius, 3) / 3) (default 0.4), confidence (default 0.3), distance to V
    /// (min(dist / (3 radius), 1)) (default 0.2), nearness to the image centre (1 - dist / half diagonal) (default 0.1).
    pub weights: [f32; 4],
    /// Without depth, metres come from flat ground below the camera's pose, which overstates them
    /// where the ground rises (hills, roofs): a site must then clear `radius_m x (1 + margin)`
    /// (default 0.1; 0 trusts flat ground; at most 1).
    pub flat_ground_margin: f32,
    /// Least clearance in pixels of a site measured in metres (default 3). The HVO map cannot show
    /// an obstacle a pixel or two wide (the labels it learnt are a 5x5 majority), so a disc a few
    /// pixels across is no evidence of clearance however many metres its pixels span: far from
    /// the camera, 1.5 pixels can measure 2 m. 0 trusts the metres alone; at most 64.
    pub min_radius_px: f32,
    /// Largest P(no-land) of a safe pixel, when a no-land map is given (default 0.5): above it a
    /// pixel is unsafe as a V pixel is.
    pub max_no_land: f32,
    /// Least confidence of a site (the estimated probability that it is truly safe, from this
    /// frame's own map) (default MIN_CONFIDENCE): a candidate below it is not offered. Out of its
    /// world the net's P(H) is low and patchy, so every disc's product of cells is tiny (the real
    /// non-aerial pictures' sites were all under it), where a site in the world it knows is
    /// rarely under it (docs/BENCHMARKS.md, "confidence floor"). 0 offers every candidate.
    pub min_confidence: f32,
    /// Least radius, in pixels, of the vehicle's own disc (`radius_m`) where a site is centred,
    /// when metres are known (default MIN_DISC_PX): no site is centred on ground so far or so
    /// oblique that its pixels span more than `radius_m / min_disc_px` (along their longer side on
    /// the ground); such pixels still count as clear for a site beside them (reason `coarse` when
    /// only they were wide enough). There one pixel of the maps averages more ground than the vehicle
    /// needs, so they cannot show that it fits, and sites there were measured to be wrong far
    /// more often while their confidence was higher (a disc of one or two pixels multiplies one or
    /// two cells; docs/BENCHMARKS.md, "coarse ground"). 0 trusts any pixel; at most 16.
    pub min_disc_px: f32,
}

/// The default [`LandingParams::min_confidence`].
pub const MIN_CONFIDENCE: f32 = 0.1;

/// The default [`LandingParams::min_disc_px`].
pub const MIN_DISC_PX: f32 = 1.5;

impl Default for LandingParams {
    fn default() -> Self {
        LandingParams {
            radius_m: 1.5,
            radius_px: 8.0,
            top: 5,
            min_p_h: 0.5,
            max_slope_deg: 10.0,
            max_pixel_slope_deg: 30.0,
            max_roughness_m: 0.25,
            weights: [0.4, 0.3, 0.2, 0.1],
            flat_ground_margin: 0.1,
            min_radius_px: 3.0,
            max_no_land: 0.5,
            min_confidence: MIN_CONFIDENCE,
            min_disc_px: MIN_DISC_PX,
        }
    }
}

impl LandingParams {
    /// Refuses parameters that cannot mean anything.
    pub fn check(&self) -> Result<()> {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let ok = pos(self.radius_m)
            && pos(self.radius_px)
            && (1..=MAX_TOP).contains(&self.top)
            && (0.0..=1.0).contains(&self.min_p_h)
            && self.max_slope_deg.is_finite()
            && (0.0..=90.0).contains(&self.max_slope_deg)
            && (0.0..=90.0).contains(&self.max_pixel_slope_deg)
            && self.max_roughness_m.is_finite()
            && self.max_roughness_m >= 0.0
            && self.weights.iter().all(|w| w.is_finite() && *w >= 0.0)
            && self.weights.iter().sum::<f32>() > 0.0
            && (0.0..=1.0).contains(&self.flat_ground_margin)
            && (0.0..=64.0).contains(&self.min_radius_px)
            && (0.0..=1.0).contains(&self.max_no_land)
            && (0.0..=1.0).contains(&self.min_confidence)
            && (0.0..=16.0).contains(&self.min_disc_px);
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "landing parameters: expected radius_m, radius_px > 0, top in 1..={MAX_TOP}, min_p_h in [0, 1], max_slope_deg and max_pixel_slope_deg in [0, 90], \
                 max_roughness_m >= 0, non-negative weights not all zero, flat_ground_margin in [0, 1], min_radius_px in [0, 64], max_no_land in [0, 1], min_confidence in [0, 1] and min_disc_px in [0, 16], found {self:?}"
            )))
        }
    }
}

/// The most sites one frame may report.
pub const MAX_TOP: usize = 64;

/// One landing site.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Site {
    /// Rank in this frame, from 0 (best).
    pub rank: u32,
    /// Centre, pixels (continuous coordinates: the centre of pixel (i, j) is (i + 0.5, j + 0.5)).
    pub x: f32,
    /// Centre, pixels.
    pub y: f32,
    /// Clearance radius in pixels: distance to the nearest unsafe pixel centre, minus half a pixel.
    pub radius_px: f32,
    /// Clearance radius in metres, when depth or a pose is known.
    pub radius_m: Option<f32>,
    /// The estimated probability that the site is truly safe: that every pixel of its disc of the
    /// required radius is truly H. From this frame's (calibrated) P(H): the product over the
    /// disc's cells of [`extract::CONFIDENCE_CELL_PX`] pixels of each cell's least P(H) (one bad
    /// pixel lowers it; the mean would hide it). Over frames ([`LandingTracker`]), the mean over
    /// the track's consecutive frames, never above this frame's. `eval --landing` checks it
    /// against the truth per confidence decile.
    pub confidence: f32,
    /// Mean P(H) over the disc of the required radius.
    pub mean_p_h: f32,
    /// Least P(H) over that disc.
    pub min_p_h: f32,
    /// Distance to the nearest V pixel, pixels (to the frame's edge if none is nearer).
    pub dist_v_px: f32,
    /// The same in metres.
    pub dist_v_m: Option<f32>,
    /// Slope of the plane fitted to the disc, degrees (depth only).
    pub slope_deg: Option<f32>,
    /// RMS distance of the disc from that plane, metres (depth only).
    pub roughness_m: Option<f32>,
    /// Bearing from the optical axis, x (radians, positive right): MAVLink LANDING_TARGET angle_x.
    pub angle_x: Option<f32>,
    /// Bearing from the optical axis, y (radians, positive down): MAVLink LANDING_TARGET angle_y.
    pub angle_y: Option<f32>,
    /// Distance from the camera, metres: LANDING_TARGET distance.
    pub distance_m: Option<f32>,
    /// Position in the camera frame (x right, y down, z forward), metres: LANDING_TARGET x, y, z.
    pub position_m: Option<[f32; 3]>,
    /// The ranking score.
    pub score: f32,
    /// Track id ([`LandingTracker`] only).
    pub track: Option<u32>,
    /// Consecutive frames this site's track has been seen ([`LandingTracker`] only; 1 per frame otherwise).
    pub frames: u32,
}

/// What a frame's output says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameStatus {
    /// No site: nowhere in view is known to be safe.
    NoSite,
    /// Sites, none yet confirmed over frames (a single-frame extraction never confirms).
    Candidate,
    /// The first site has been confirmed over consecutive frames.
    Confirmed,
    /// The frame is outside the model's domain: it cannot be judged, so it has no site, and a
    /// tracker neither confirms nor keeps a site through it.
    OutOfDomain,
}

impl FrameStatus {
    /// `no-site`, `candidate`, `confirmed`, `out-of-domain`.
    pub fn name(self) -> &'static str {
        match self {
            FrameStatus::NoSite => "no-site",
            FrameStatus::Candidate => "candidate",
            FrameStatus::Confirmed => "confirmed",
            FrameStatus::OutOfDomain => "out-of-domain",
        }
    }
}

/// The sites of one frame, best first.
#[derive(Clone, Debug)]
pub struct Sites {
    /// At most `top` sites.
    pub sites: Vec<Site>,
    /// The frame's status.
    pub status: FrameStatus,
    /// What ruled pixels and candidates out: the reason when there is no site.
    pub diagnosis: Diagnosis,
}

impl Sites {
    pub(crate) fn with_capacity(n: usize) -> Sites {
        Sites { sites: Vec::with_capacity(n), status: FrameStatus::NoSite, diagnosis: Diagnosis::default() }
    }

    /// Why there is no site (None when there are sites).
    pub fn reason(&self) -> Option<Reason> {
        self.sites.is_empty().then(|| self.diagnosis.reason())
    }

    /// One JSON object: status and sites (unknown values as null).
    pub fn to_json(&self) -> serde_json::Value {
        let opt = |v: Option<f32>| v.map_or(serde_json::Value::Null, |x| serde_json::json!(x));
        let sites: Vec<serde_json::Value> = self
            .sites
            .iter()
            .map(|s| {
                serde_json::json!({
                    "rank": s.rank, "x": s.x, "y": s.y, "radius_px": s.radius_px, "radius_m": opt(s.radius_m),
                    "confidence": s.confidence, "mean_p_h": s.mean_p_h, "min_p_h": s.min_p_h,
                    "dist_v_px": s.dist_v_px, "dist_v_m": opt(s.dist_v_m), "slope_deg": opt(s.slope_deg),
                    "roughness_m": opt(s.roughness_m), "angle_x": opt(s.angle_x), "angle_y": opt(s.angle_y),
                    "distance_m": opt(s.distance_m), "position_m": s.position_m.map_or(serde_json::Value::Null, |p| serde_json::json!(p)),
                    "score": s.score, "track": s.track, "frames": s.frames,
                })
            })
            .collect();
        let reason = self.reason().map_or(serde_json::Value::Null, |r| serde_json::json!(r.name()));
        let detail = if self.sites.is_empty() { serde_json::json!(self.diagnosis.describe()) } else { serde_json::Value::Null };
        serde_json::json!({
            "status": self.status.name(), "sites": sites, "reason": reason, "reason_detail": detail,
            "diagnosis": serde_json::to_value(self.diagnosis).unwrap_or(serde_json::Value::Null),
        })
    }
}
