//! The geometry of MAVLink `LANDING_TARGET` for PX4 and ArduPilot, written once: from a landing
//! [`Site`] (camera frame), the vehicle's state and the camera's mount to the message's fields
//! ([`landing_target`]), and from the vehicle's state to the lander's [`Pose`] ([`camera_pose`]).
//! Pure: no I/O, no MAVLink library (the link is `safeuav::mavlink`, behind the `mavlink` feature;
//! C users call `suav_landing_target`).
//!
//! Frames (docs/MAVLINK.md cites the sources):
//! - camera: x right, y down (image rows), z along the optical axis (the lander's, `Site::position_m`);
//! - body FRD: x forward, y right, z down; the mount gives the camera's axes in it: at mount
//!   roll = pitch = yaw = 0 the camera looks forward along body x, image right along body y, image
//!   down along body z; the mount's angles then turn it as an attitude does (yaw about z, then
//!   pitch about the new y, then roll about the new x; pitch -90° looks straight down with the
//!   image top towards the nose, [`Mount::NADIR`]);
//! - local NED: x north, y east, z down; `ATTITUDE`'s roll, pitch, yaw turn body FRD into it (the
//!   same z-y-x order);
//! - the lander's world ([`Pose`]): z up, x east, y north (so heading is anticlockwise from east).
//!
//! Per autopilot:
//! - PX4 takes a target only with `position_valid = 1` in `MAV_FRAME_LOCAL_NED`, x/y/z the
//!   target's absolute position in the local frame: the vehicle's `LOCAL_POSITION_NED`, plus its
//!   attitude applied to the camera's offset and to the site's camera-frame position.
//! - ArduPilot (`PLND_TYPE = 1`) takes `MAV_FRAME_BODY_FRD`: the direction to the target in body
//!   axes from the camera, as angles (it rebuilds the direction as `(-tan angle_y, tan angle_x, 1)`)
//!   or, with `position_valid = 1`, as x/y/z divided by `distance` (so `distance` is their length);
//!   it applies its own attitude and `PLND_CAM_POS_*`, so neither is in the fields.

use super::geometry::{apply, cross, dot, mul, norm, M3, V3};
use super::{Pose, Site, MAX_ALTITUDE_M};
use crate::{Error, Result};

/// `MAV_FRAME_LOCAL_NED`.
pub const MAV_FRAME_LOCAL_NED: u8 = 1;
/// `MAV_FRAME_BODY_FRD`.
pub const MAV_FRAME_BODY_FRD: u8 = 12;
/// `LANDING_TARGET_TYPE_VISION_OTHER`.
pub const LANDING_TARGET_TYPE_VISION_OTHER: u8 = 3;

/// Largest |offset| of the camera from the vehicle's origin, per axis, metres.
pub const MAX_MOUNT_OFFSET_M: f32 = 100.0;

/// The flight stack the fields are for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Autopilot {
    /// PX4: absolute local-NED position (`position_valid = 1`, `MAV_FRAME_LOCAL_NED`).
    Px4,
    /// ArduPilot: body-FRD angles, and x/y/z when the site is metric (`MAV_FRAME_BODY_FRD`).
    ArduPilot,
}

impl Autopilot {
    /// `px4` or `ardupilot`.
    pub fn name(self) -> &'static str {
        match self {
            Autopilot::Px4 => "px4",
            Autopilot::ArduPilot => "ardupilot",
        }
    }

    /// From `px4` or `ardupilot` (any case).
    pub fn parse(s: &str) -> Result<Autopilot> {
        match s.to_ascii_lowercase().as_str() {
            "px4" => Ok(Autopilot::Px4),
            "ardupilot" | "apm" => Ok(Autopilot::ArduPilot),
            _ => Err(Error::InvalidArgument(format!("autopilot: expected px4 or ardupilot, found '{s}'"))),
        }
    }
}

/// How the camera sits on the vehicle: its orientation in body FRD (see the module docs) and its
/// position from the vehicle's origin (the point `LOCAL_POSITION_NED` and the height refer to).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mount {
    /// Degrees about the camera's forward axis (after yaw and pitch).
    pub roll_deg: f32,
    /// Degrees up from body x (-90: straight down).
    pub pitch_deg: f32,
    /// Degrees right of body x.
    pub yaw_deg: f32,
    /// The camera's position in body FRD, metres (x forward, y right, z down).
    pub offset_m: [f32; 3],
}

impl Default for Mount {
    fn default() -> Self {
        Mount::NADIR
    }
}

/// The keys a mount JSON may hold.
pub const MOUNT_KEYS: [&str; 4] = ["roll_deg", "pitch_deg", "yaw_deg", "offset_m"];

impl Mount {
    /// Straight down at the origin, the image top towards the nose.
    pub const NADIR: Mount = Mount { roll_deg: 0.0, pitch_deg: -90.0, yaw_deg: 0.0, offset_m: [0.0; 3] };

    /// Refuses angles and offsets no mount has.
    pub fn check(&self) -> Result<()> {
        let angle = |a: f32| a.is_finite() && a.abs() <= 360.0;
        let ok = angle(self.roll_deg)
            && angle(self.yaw_deg)
            && self.pitch_deg.is_finite()
            && self.pitch_deg.abs() <= 90.0
            && self.offset_m.iter().all(|o| o.is_finite() && o.abs() <= MAX_MOUNT_OFFSET_M);
        if ok {
            Ok(())
        } else {
            Err(Error::InvalidArgument(format!(
                "mount: expected roll and yaw within ±360 degrees, pitch within ±90 degrees and offsets within ±{MAX_MOUNT_OFFSET_M} m, found {self:?}"
            )))
        }
    }

    /// Camera-to-body rotation: body FRD = R · camera (x right, y down, z forward).
    pub fn rotation(&self) -> M3 {
        // The camera's axes at mount zero: forward = body x, right = body y, down = body z.
        let zero: M3 = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        mul(&euler_zyx(self.roll_deg.to_radians() as f64, self.pitch_deg.to_radians() as f64, self.yaw_deg.to_radians() as f64), &zero)
    }

    /// From `roll,pitch,yaw` (degrees) or the path of a JSON file (`roll_deg`, `pitch_deg`,
    /// `yaw_deg`, optional `offset_m` [x, y, z]).
    pub fn parse(arg: &str) -> Result<Mount> {
        let parts: Vec<&str> = arg.split(',').map(str::trim).collect();
        if parts.len() == 3 {
            if let [Ok(roll_deg), Ok(pitch_deg), Ok(yaw_deg)] = [0, 1, 2].map(|i| parts[i].parse::<f32>()) {
                let m = Mount { roll_deg, pitch_deg, yaw_deg, offset_m: [0.0; 3] };
                m.check()?;
                return Ok(m);
            }
        }
        let path = std::path::Path::new(arg);
        if !path.is_file() {
            return Err(Error::InvalidArgument(format!(
                "--mount: expected roll,pitch,yaw in degrees (e.g. 0,-90,0) or a JSON file, found '{arg}'"
            )));
        }
        let bytes = crate::files::read_limited(path, 1 << 16)?;
        let text = String::from_utf8_lossy(&bytes);
        Mount::from_json(&text).map_err(|e| {
            Error::InvalidArgument(format!("mount {}: {}", path.display(), e.to_string().trim_start_matches("invalid argument: ")))
        })
    }

    /// From a JSON object of [`MOUNT_KEYS`]; the angles are required, the offset defaults to 0.
    pub fn from_json(text: &str) -> Result<Mount> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::InvalidArgument(format!("mount JSON: {e}")))?;
        let obj = v.as_object().ok_or_else(|| Error::InvalidArgument("mount JSON: expected an object".into()))?;
        if let Some(k) = obj.keys().find(|k| !MOUNT_KEYS.contains(&k.as_str())) {
            return Err(Error::InvalidArgument(format!("mount JSON: unknown key '{k}' (expected only {})", MOUNT_KEYS.join(", "))));
        }
        let num = |k: &str| -> Result<f32> {
            v.get(k)
                .and_then(|x| x.as_f64())
                .map(|x| x as f32)
                .ok_or_else(|| Error::InvalidArgument(format!("mount JSON: expected a number '{k}' (degrees)")))
        };
        let offset_m = match v.get("offset_m") {
            None | Some(serde_json::Value::Null) => [0.0; 3],
            Some(o) => {
                let a: Option<Vec<f64>> = o.as_array().filter(|a| a.len() == 3).and_then(|a| a.iter().map(|x| x.as_f64()).collect());
                let a = a.ok_or_else(|| Error::InvalidArgument(format!("mount JSON: 'offset_m': expected [x, y, z] metres, found {o}")))?;
                [a[0] as f32, a[1] as f32, a[2] as f32]
            }
        };
        let m = Mount { roll_deg: num("roll_deg")?, pitch_deg: num("pitch_deg")?, yaw_deg: num("yaw_deg")?, offset_m };
        m.check()?;
        Ok(m)
    }
}

/// The vehicle's state at one instant (a frame's capture time), as `ATTITUDE`,
/// `LOCAL_POSITION_NED` and a height above the ground give it. Unknown parts are `None`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VehicleState {
    /// The instant, microseconds (copied to `LANDING_TARGET.time_usec`: the sender's clock; see
    /// docs/MAVLINK.md on TIMESYNC).
    pub time_usec: u64,
    /// Roll, pitch, yaw, radians: body FRD to local NED (`ATTITUDE`).
    pub attitude_rad: Option<[f32; 3]>,
    /// The vehicle's origin in the local NED frame, metres (`LOCAL_POSITION_NED`).
    pub position_ned_m: Option<[f32; 3]>,
    /// Metres above the (flat) ground below the vehicle's origin.
    pub height_m: Option<f32>,
}

/// Why no fields (or no pose) could be made: each is a reason to send nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// The site has no bearing (no intrinsics).
    NoBearing,
    /// The site has no metric position (PX4 needs one).
    NoDistance,
    /// No attitude.
    NoAttitude,
    /// No local position (PX4 needs one).
    NoPosition,
    /// No height above the ground.
    NoHeight,
    /// The target is not below the camera in the frame asked for (ArduPilot's angles cannot say
    /// it; a target above the vehicle is not a landing site).
    NotBelow,
    /// The camera looks at or above the horizon.
    AboveHorizon,
    /// A value out of any range a vehicle has (non-finite, or the pose check refused it).
    Absurd,
}

impl Refusal {
    /// A short phrase (fits a STATUSTEXT).
    pub fn name(self) -> &'static str {
        match self {
            Refusal::NoBearing => "no bearing (no intrinsics)",
            Refusal::NoDistance => "no metric position",
            Refusal::NoAttitude => "no attitude",
            Refusal::NoPosition => "no local position",
            Refusal::NoHeight => "no height above ground",
            Refusal::NotBelow => "target not below the camera",
            Refusal::AboveHorizon => "camera above horizon",
            Refusal::Absurd => "absurd values",
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The fields of one MAVLink `LANDING_TARGET` (message 149, with its MAVLink 2 extensions).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LandingTargetFields {
    /// The frame's capture time, microseconds ([`VehicleState::time_usec`]).
    pub time_usec: u64,
    /// The site's track id modulo 256 (0 without a track).
    pub target_num: u8,
    /// [`MAV_FRAME_LOCAL_NED`] (PX4) or [`MAV_FRAME_BODY_FRD`] (ArduPilot).
    pub frame: u8,
    /// Radians. PX4: the camera-frame bearing (`atan(x / z)`, the image's own, ignored by PX4 when
    /// `position_valid = 1`); ArduPilot: `atan2(y, z)` of the body-FRD direction.
    pub angle_x: f32,
    /// Radians. PX4: camera-frame `atan(y / z)`; ArduPilot: `atan2(-x, z)` of the body-FRD direction.
    pub angle_y: f32,
    /// Metres from the camera to the target; 0 when unknown (ArduPilot then uses its rangefinder).
    pub distance: f32,
    /// The clearance disc's angular diameter seen from the camera, `2 atan(radius_m / distance)`,
    /// radians; 0 when unknown.
    pub size_x: f32,
    /// As `size_x` (a disc).
    pub size_y: f32,
    /// Metres. PX4: the target's absolute local-NED north; ArduPilot: body-FRD forward from the
    /// camera; NaN when unknown (`position_valid = 0`).
    pub x: f32,
    /// Metres: local-NED east (PX4) or body-FRD right (ArduPilot).
    pub y: f32,
    /// Metres: local-NED down (PX4) or body-FRD down (ArduPilot).
    pub z: f32,
    /// The target's orientation, w x y z: identity (a disc on level ground has no heading of its own).
    pub q: [f32; 4],
    /// [`LANDING_TARGET_TYPE_VISION_OTHER`].
    pub target_type: u8,
    /// 1 when x, y, z are given.
    pub position_valid: u8,
}

/// Rotation from a frame turned by roll `r`, pitch `p`, yaw `y` (radians, z-y-x) to its reference:
/// `v_ref = R · v`.
pub fn euler_zyx(r: f64, p: f64, y: f64) -> M3 {
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

fn attitude(state: &VehicleState) -> std::result::Result<M3, Refusal> {
    let [r, p, y] = state.attitude_rad.ok_or(Refusal::NoAttitude)?;
    // ATTITUDE gives roll and yaw in [-pi, pi] and pitch in [-pi/2, pi/2]; anything else is a bug or noise.
    let pi = std::f32::consts::PI + 1e-3;
    if !(r.is_finite() && p.is_finite() && y.is_finite() && r.abs() <= pi && p.abs() <= pi / 2.0 && y.abs() <= 2.0 * pi) {
        return Err(Refusal::Absurd);
    }
    Ok(euler_zyx(r as f64, p as f64, y as f64))
}

fn v64(v: [f32; 3]) -> V3 {
    v.map(|c| c as f64)
}

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// The `LANDING_TARGET` fields of `site` for `autopilot`, with the vehicle's `state` at the frame's
/// capture time and the camera's `mount` (see the module docs for the frames).
///
/// PX4 needs the site's metric position, the attitude and the local position; ArduPilot needs the
/// site's bearing only (its metric position adds x/y/z and `distance`), and no vehicle state: it
/// applies its own attitude. A target that is not below the camera is refused.
pub fn landing_target(
    site: &Site,
    state: &VehicleState,
    mount: &Mount,
    autopilot: Autopilot,
) -> std::result::Result<LandingTargetFields, Refusal> {
    let (Some(ax), Some(ay)) = (site.angle_x, site.angle_y) else { return Err(Refusal::NoBearing) };
    mount.check().map_err(|_| Refusal::Absurd)?;
    let metric = site.position_m.filter(|p| p.iter().all(|c| c.is_finite()) && norm(v64(*p)) > 1e-6).map(v64);
    let distance = metric.map_or(0.0, norm);
    let size = match (site.radius_m, metric) {
        (Some(r), Some(_)) if r.is_finite() && r > 0.0 => 2.0 * (r as f64 / distance).atan(),
        _ => 0.0,
    };
    let r_bc = mount.rotation();
    let mut f = LandingTargetFields {
        time_usec: state.time_usec,
        target_num: site.track.map_or(0, |t| (t % 256) as u8),
        frame: MAV_FRAME_LOCAL_NED,
        angle_x: ax,
        angle_y: ay,
        distance: distance as f32,
        size_x: size as f32,
        size_y: size as f32,
        x: f32::NAN,
        y: f32::NAN,
        z: f32::NAN,
        q: [1.0, 0.0, 0.0, 0.0],
        target_type: LANDING_TARGET_TYPE_VISION_OTHER,
        position_valid: 0,
    };
    match autopilot {
        Autopilot::Px4 => {
            let p = metric.ok_or(Refusal::NoDistance)?;
            let r_nb = attitude(state)?;
            let pos = state.position_ned_m.ok_or(Refusal::NoPosition)?;
            if !pos.iter().all(|c| c.is_finite()) {
                return Err(Refusal::Absurd);
            }
            let from_camera = apply(&r_nb, apply(&r_bc, p));
            if from_camera[2] <= 1e-6 * distance {
                return Err(Refusal::NotBelow);
            }
            let t = add(add(v64(pos), apply(&r_nb, v64(mount.offset_m))), from_camera);
            (f.x, f.y, f.z, f.position_valid) = (t[0] as f32, t[1] as f32, t[2] as f32, 1);
        }
        Autopilot::ArduPilot => {
            let dir = metric.unwrap_or([(ax as f64).tan(), (ay as f64).tan(), 1.0]);
            let b = apply(&r_bc, dir);
            if b[2] <= 1e-6 * norm(b) {
                return Err(Refusal::NotBelow);
            }
            f.frame = MAV_FRAME_BODY_FRD;
            f.angle_x = b[1].atan2(b[2]) as f32;
            f.angle_y = (-b[0]).atan2(b[2]) as f32;
            if metric.is_some() {
                (f.x, f.y, f.z, f.position_valid) = (b[0] as f32, b[1] as f32, b[2] as f32, 1);
            }
        }
    }
    let finite = [f.angle_x, f.angle_y, f.distance, f.size_x].iter().all(|v| v.is_finite())
        && (f.position_valid == 0 || [f.x, f.y, f.z].iter().all(|v| v.is_finite()));
    if !finite {
        return Err(Refusal::Absurd);
    }
    Ok(f)
}

/// The camera's axes in the local NED frame (columns: right, down, forward), and its position
/// there when the state has one.
pub fn camera_in_ned(state: &VehicleState, mount: &Mount) -> std::result::Result<(M3, Option<V3>), Refusal> {
    let r_nb = attitude(state)?;
    let r_nc = mul(&r_nb, &mount.rotation());
    let offset = apply(&r_nb, v64(mount.offset_m));
    let position = state.position_ned_m.filter(|p| p.iter().all(|c| c.is_finite())).map(|p| add(v64(p), offset));
    Ok((r_nc, position))
}

/// The lander's [`Pose`] of the camera from the vehicle's state and the mount: altitude (the
/// height above ground, less the camera's offset below the origin), tilt, heading and roll (see
/// [`Pose::rotation`]: the pose's rotation is the camera's, exactly), and the position when the
/// state has a local position (the world is east, north, up).
pub fn camera_pose(state: &VehicleState, mount: &Mount) -> std::result::Result<Pose, Refusal> {
    let (r_nc, position) = camera_in_ned(state, mount)?;
    let height = state.height_m.ok_or(Refusal::NoHeight)?;
    let r_nb = attitude(state)?;
    let altitude = height as f64 - apply(&r_nb, v64(mount.offset_m))[2];
    if !(height.is_finite() && altitude > 0.0 && altitude <= MAX_ALTITUDE_M as f64) {
        return Err(Refusal::Absurd);
    }
    // NED to the lander's world (east, north, up).
    let world = |v: V3| [v[1], v[0], -v[2]];
    let column = |j: usize| world([r_nc[0][j], r_nc[1][j], r_nc[2][j]]);
    let (right, down, forward) = (column(0), column(1), column(2));
    let tilt = (-forward[2]).clamp(-1.0, 1.0).acos().to_degrees();
    if !(tilt < 89.9) {
        return Err(Refusal::AboveHorizon);
    }
    let horizontal = forward[0].hypot(forward[1]);
    // Straight down, the heading is the image top's (Pose::rotation keeps it at tilt 0).
    let heading = if horizontal > 1e-9 { forward[1].atan2(forward[0]) } else { (-down[1]).atan2(-down[0]) };
    let (sh, ch) = heading.sin_cos();
    let right0 = [sh, -ch, 0.0];
    let down0 = cross(forward, right0);
    let roll = dot(right, down0).atan2(dot(right, right0));
    let pose = Pose {
        altitude_m: altitude as f32,
        tilt_deg: tilt as f32,
        heading_deg: heading.to_degrees() as f32,
        roll_deg: roll.to_degrees() as f32,
        position_m: position.map(|p| world(p).map(|c| c as f32)),
    };
    let camera = super::Camera { intrinsics: Some(super::Intrinsics { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0 }), pose: Some(pose) };
    camera.check().map_err(|_| Refusal::Absurd)?;
    Ok(pose)
}

/// A downward rangefinder's slant range to a height above flat ground: `range · cos(tilt)`, the
/// tilt of body z from vertical given by the attitude.
pub fn rangefinder_height(range_m: f32, attitude_rad: [f32; 3]) -> f32 {
    let [r, p, _] = attitude_rad;
    range_m * (r.cos() * p.cos()).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::super::geometry::plane_depth;
    use super::super::Intrinsics;
    use super::*;

    const K: Intrinsics = Intrinsics { fx: 300.0, fy: 300.0, cx: 160.0, cy: 120.0 };

    /// A site seen at continuous pixel (x, y), `z` metres along the optical axis.
    fn site_at(x: f32, y: f32, z: f32) -> Site {
        let (u, v) = (((x - K.cx) / K.fx) as f64, ((y - K.cy) / K.fy) as f64);
        let p = [u * z as f64, v * z as f64, z as f64];
        Site {
            x,
            y,
            radius_m: Some(2.0),
            angle_x: Some(u.atan() as f32),
            angle_y: Some(v.atan() as f32),
            distance_m: Some(norm(p) as f32),
            position_m: Some(p.map(|c| c as f32)),
            track: Some(300),
            ..Default::default()
        }
    }

    fn state(att_deg: [f32; 3], height: f32) -> VehicleState {
        VehicleState {
            time_usec: 42,
            attitude_rad: Some(att_deg.map(f32::to_radians)),
            position_ned_m: Some([10.0, -5.0, -height]),
            height_m: Some(height),
        }
    }

    fn close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol
    }

    /// ArduPilot's reading of the angles: the body-FRD direction (-tan angle_y, tan angle_x, 1).
    fn ardupilot_direction(f: &LandingTargetFields) -> V3 {
        let v = [-(f.angle_y as f64).tan(), (f.angle_x as f64).tan(), 1.0];
        v.map(|c| c / norm(v))
    }

    #[test]
    fn nadir_camera_level_vehicle_centre_site_is_straight_below() {
        let s = site_at(160.0, 120.0, 30.0);
        let st = state([0.0, 0.0, 0.0], 30.0);
        let px4 = landing_target(&s, &st, &Mount::NADIR, Autopilot::Px4).unwrap();
        assert_eq!((px4.frame, px4.position_valid, px4.target_type, px4.target_num, px4.time_usec), (MAV_FRAME_LOCAL_NED, 1, 3, 44, 42));
        assert!(close(px4.x, 10.0, 1e-4) && close(px4.y, -5.0, 1e-4) && close(px4.z, 0.0, 1e-4), "{px4:?}");
        assert!(close(px4.distance, 30.0, 1e-4) && close(px4.size_x, 2.0 * (2.0f32 / 30.0).atan(), 1e-6));
        let ap = landing_target(&s, &st, &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        assert_eq!((ap.frame, ap.position_valid), (MAV_FRAME_BODY_FRD, 1));
        assert!(close(ap.angle_x, 0.0, 1e-6) && close(ap.angle_y, 0.0, 1e-6));
        assert!(close(ap.x, 0.0, 1e-4) && close(ap.y, 0.0, 1e-4) && close(ap.z, 30.0, 1e-4));
        assert_eq!(ap.q, [1.0, 0.0, 0.0, 0.0]);
    }

    /// Image right is the vehicle's right and the image top its nose: with the nose north, a
    /// site right of centre is east, one above centre north; ArduPilot's angles keep the
    /// image's signs (angle_y negative ahead).
    #[test]
    fn nadir_camera_axes_and_signs() {
        let st = state([0.0, 0.0, 0.0], 40.0);
        let right = site_at(220.0, 120.0, 40.0);
        let px4 = landing_target(&right, &st, &Mount::NADIR, Autopilot::Px4).unwrap();
        assert!(close(px4.x, 10.0, 1e-4) && close(px4.y, -5.0 + 40.0 * 60.0 / 300.0, 1e-3) && close(px4.z, 0.0, 1e-4), "{px4:?}");
        let ap = landing_target(&right, &st, &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        assert!(ap.angle_x > 0.0 && close(ap.angle_x, right.angle_x.unwrap(), 1e-6) && close(ap.angle_y, 0.0, 1e-6), "{ap:?}");
        let ahead = site_at(160.0, 60.0, 40.0);
        let px4 = landing_target(&ahead, &st, &Mount::NADIR, Autopilot::Px4).unwrap();
        assert!(close(px4.x, 10.0 + 40.0 * 60.0 / 300.0, 1e-3) && close(px4.y, -5.0, 1e-4));
        let ap = landing_target(&ahead, &st, &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        assert!(ap.angle_y < 0.0 && close(ap.angle_y, ahead.angle_y.unwrap(), 1e-6) && close(ap.angle_x, 0.0, 1e-6));
        // Body FRD: ahead is +x.
        assert!(ap.x > 0.0 && close(ap.y, 0.0, 1e-4) && close(ap.distance, norm(v64([ap.x, ap.y, ap.z])) as f32, 1e-4));
    }

    /// Yawed 90° (nose east): image right is south.
    #[test]
    fn yawed_vehicle_turns_the_ned_position_not_the_body_angles() {
        let st = state([0.0, 0.0, 90.0], 40.0);
        let s = site_at(220.0, 120.0, 40.0);
        let px4 = landing_target(&s, &st, &Mount::NADIR, Autopilot::Px4).unwrap();
        assert!(close(px4.x, 10.0 - 8.0, 1e-3) && close(px4.y, -5.0, 1e-3) && close(px4.z, 0.0, 1e-3), "{px4:?}");
        let ap = landing_target(&s, &st, &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        let level = landing_target(&s, &state([0.0; 3], 40.0), &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        assert_eq!((ap.angle_x, ap.angle_y, ap.x, ap.y, ap.z), (level.angle_x, level.angle_y, level.x, level.y, level.z));
    }

    /// Rolled right 10° (right side down): the belly, and the nadir camera, look left (west with
    /// the nose north); the centre pixel lands h tan 10° west. ArduPilot's body angles do not
    /// change (it applies its own attitude).
    #[test]
    fn rolled_vehicle() {
        let h = 40.0f32;
        let st = state([10.0, 0.0, 0.0], h);
        let slant = h / 10f32.to_radians().cos();
        let s = site_at(160.0, 120.0, slant);
        let px4 = landing_target(&s, &st, &Mount::NADIR, Autopilot::Px4).unwrap();
        assert!(close(px4.x, 10.0, 1e-3) && close(px4.y, -5.0 - h * 10f32.to_radians().tan(), 1e-3) && close(px4.z, 0.0, 1e-3), "{px4:?}");
        let ap = landing_target(&s, &st, &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        assert!(close(ap.angle_x, 0.0, 1e-6) && close(ap.angle_y, 0.0, 1e-6) && close(ap.z, slant, 1e-3));
        // The pose the lander gets sees the same ground point on its flat ground (the pose holds
        // f32 degrees: its axes agree to 1e-6).
        check_pose_round_trip(&st, &Mount::NADIR);
    }

    /// A camera tilted 30° forward of nadir on a level vehicle: its centre pixel is h tan 30°
    /// ahead; ArduPilot's angle_y is -30°.
    #[test]
    fn tilted_mount() {
        let h = 50.0f32;
        let mount = Mount { pitch_deg: -60.0, ..Mount::NADIR };
        let st = state([0.0, 0.0, 0.0], h);
        let s = site_at(160.0, 120.0, h / 30f32.to_radians().cos());
        let px4 = landing_target(&s, &st, &mount, Autopilot::Px4).unwrap();
        assert!(close(px4.x, 10.0 + h * 30f32.to_radians().tan(), 1e-3) && close(px4.y, -5.0, 1e-3) && close(px4.z, 0.0, 1e-3), "{px4:?}");
        let ap = landing_target(&s, &st, &mount, Autopilot::ArduPilot).unwrap();
        assert!(close(ap.angle_y, -30f32.to_radians(), 1e-5) && close(ap.angle_x, 0.0, 1e-6), "{ap:?}");
        let pose = camera_pose(&st, &mount).unwrap();
        assert!(close(pose.tilt_deg, 30.0, 1e-3) && close(pose.heading_deg, 90.0, 1e-3) && close(pose.roll_deg, 0.0, 1e-3), "{pose:?}");
    }

    /// The camera's offset moves PX4's target (not ArduPilot's, which has PLND_CAM_POS).
    #[test]
    fn mount_offset() {
        let mount = Mount { offset_m: [0.2, 0.0, 0.1], ..Mount::NADIR };
        let st = state([0.0, 0.0, 90.0], 40.0);
        let s = site_at(160.0, 120.0, 39.9);
        let px4 = landing_target(&s, &st, &mount, Autopilot::Px4).unwrap();
        assert!(close(px4.x, 10.0, 1e-4) && close(px4.y, -5.0 + 0.2, 1e-4) && close(px4.z, 0.0, 1e-4), "{px4:?}");
        assert!(close(camera_pose(&st, &mount).unwrap().altitude_m, 39.9, 1e-4));
    }

    /// Without a metric position ArduPilot still gets the bearing (position_valid 0, distance 0,
    /// x/y/z NaN); PX4 gets nothing.
    #[test]
    fn bearing_only() {
        let s = Site { position_m: None, distance_m: None, radius_m: None, ..site_at(200.0, 100.0, 30.0) };
        let st = state([3.0, -2.0, 40.0], 30.0);
        assert_eq!(landing_target(&s, &st, &Mount::NADIR, Autopilot::Px4), Err(Refusal::NoDistance));
        let ap = landing_target(&s, &st, &Mount::NADIR, Autopilot::ArduPilot).unwrap();
        assert_eq!((ap.position_valid, ap.distance, ap.size_x), (0, 0.0, 0.0));
        assert!(ap.x.is_nan() && close(ap.angle_x, s.angle_x.unwrap(), 1e-6) && close(ap.angle_y, s.angle_y.unwrap(), 1e-6));
        let no_bearing = Site { angle_x: None, ..s };
        assert_eq!(landing_target(&no_bearing, &st, &Mount::NADIR, Autopilot::ArduPilot), Err(Refusal::NoBearing));
    }

    #[test]
    fn missing_or_absurd_state_is_refused() {
        let s = site_at(160.0, 120.0, 30.0);
        let st = state([0.0; 3], 30.0);
        assert_eq!(landing_target(&s, &VehicleState { attitude_rad: None, ..st }, &Mount::NADIR, Autopilot::Px4), Err(Refusal::NoAttitude));
        assert_eq!(
            landing_target(&s, &VehicleState { position_ned_m: None, ..st }, &Mount::NADIR, Autopilot::Px4),
            Err(Refusal::NoPosition)
        );
        for bad in [[f32::NAN, 0.0, 0.0], [0.0, 2.0, 0.0], [7.0, 0.0, 0.0], [0.0, 0.0, f32::INFINITY]] {
            let st = VehicleState { attitude_rad: Some(bad), ..st };
            assert_eq!(landing_target(&s, &st, &Mount::NADIR, Autopilot::Px4), Err(Refusal::Absurd));
            assert_eq!(camera_pose(&st, &Mount::NADIR), Err(Refusal::Absurd));
        }
        for h in [f32::NAN, -1.0, 0.0, 1e9] {
            assert_eq!(camera_pose(&VehicleState { height_m: Some(h), ..st }, &Mount::NADIR), Err(Refusal::Absurd), "{h}");
        }
        assert_eq!(camera_pose(&VehicleState { height_m: None, ..st }, &Mount::NADIR), Err(Refusal::NoHeight));
        // Upside down: the camera looks at the sky, and a target "below" the image is above.
        let flipped = state([180.0, 0.0, 0.0], 30.0);
        assert_eq!(camera_pose(&flipped, &Mount::NADIR), Err(Refusal::AboveHorizon));
        assert_eq!(landing_target(&s, &flipped, &Mount::NADIR, Autopilot::Px4), Err(Refusal::NotBelow));
        let forward = Mount { pitch_deg: 10.0, ..Mount::NADIR };
        assert_eq!(landing_target(&s, &st, &forward, Autopilot::ArduPilot), Err(Refusal::NotBelow));
        assert!(landing_target(&s, &st, &Mount { pitch_deg: f32::NAN, ..Mount::NADIR }, Autopilot::Px4).is_err());
    }

    /// The pose's rotation is the camera's, and a pixel's flat-ground point from the pose (as the
    /// lander measures it) is the ground point PX4's position puts it at.
    fn check_pose_round_trip(st: &VehicleState, mount: &Mount) {
        let pose = camera_pose(st, mount).unwrap();
        let (r_nc, _) = camera_in_ned(st, mount).unwrap();
        let rot = pose.rotation();
        for axis in 0..3 {
            let ned = [r_nc[0][axis], r_nc[1][axis], r_nc[2][axis]];
            let want = [ned[1], ned[0], -ned[2]];
            assert!((0..3).all(|k| (rot[axis][k] - want[k]).abs() < 1e-6), "axis {axis}: {:?} vs {want:?} ({pose:?})", rot[axis]);
        }
        for (x, y) in [(160.0, 120.0), (20.0, 30.0), (300.0, 200.0), (100.0, 220.0)] {
            let Some(z) = plane_depth(&K, pose.up(), pose.altitude_m as f64, x as f64 - 0.5, y as f64 - 0.5) else { continue };
            let s = site_at(x, y, z as f32);
            let t = landing_target(&s, st, mount, Autopilot::Px4).unwrap();
            let ground = st.position_ned_m.unwrap()[2] + st.height_m.unwrap();
            assert!(close(t.z, ground, 1e-3 * t.distance), "pixel ({x}, {y}): target down {} vs ground {ground}", t.z);
            let ap = landing_target(&s, st, mount, Autopilot::ArduPilot).unwrap();
            let b = v64([ap.x, ap.y, ap.z]).map(|c| c / ap.distance as f64);
            let d = ardupilot_direction(&ap);
            assert!((0..3).all(|k| (b[k] - d[k]).abs() < 1e-5), "{b:?} {d:?}");
        }
    }

    /// Any attitude a flying vehicle has, nadir and tilted mounts, the camera tilted towards any
    /// side of its image (a nadir camera on a vehicle pitched up looks behind the image bottom:
    /// roll near 180° in the pose's convention).
    #[test]
    fn poses_round_trip_for_many_attitudes() {
        let mounts = [Mount::NADIR, Mount { pitch_deg: -55.0, yaw_deg: 20.0, roll_deg: 3.0, offset_m: [0.1, -0.05, 0.2] }];
        for mount in mounts {
            for roll in [-25.0, -3.0, 0.0, 4.0, 30.0] {
                for pitch in [-20.0, -2.0, 0.0, 5.0, 25.0] {
                    for yaw in [-170.0, -45.0, 0.0, 60.0, 179.0] {
                        check_pose_round_trip(&state([roll, pitch, yaw], 35.0), &mount);
                    }
                }
            }
        }
    }

    #[test]
    fn rangefinder_height_is_tilt_compensated() {
        assert!(close(rangefinder_height(50.0, [0.0; 3]), 50.0, 1e-6));
        let att = [20f32.to_radians(), 10f32.to_radians(), 1.0];
        assert!(close(rangefinder_height(50.0, att), 50.0 * 20f32.to_radians().cos() * 10f32.to_radians().cos(), 1e-4));
    }

    #[test]
    fn mounts_parse() {
        assert_eq!(Mount::parse("0,-90,0").unwrap(), Mount::NADIR);
        assert_eq!(Mount::parse(" 5, -60 ,10").unwrap(), Mount { roll_deg: 5.0, pitch_deg: -60.0, yaw_deg: 10.0, offset_m: [0.0; 3] });
        assert!(Mount::parse("0,-100,0").unwrap_err().to_string().contains("pitch within ±90"));
        assert!(Mount::parse("/no/such/mount.json").unwrap_err().to_string().contains("expected roll,pitch,yaw"));
        let m = Mount::from_json(r#"{"roll_deg": 0, "pitch_deg": -90, "yaw_deg": 0, "offset_m": [0.1, 0, 0.05]}"#).unwrap();
        assert_eq!(m.offset_m, [0.1, 0.0, 0.05]);
        assert!(Mount::from_json(r#"{"roll": 0, "pitch_deg": -90, "yaw_deg": 0}"#).unwrap_err().to_string().contains("unknown key 'roll'"));
        assert!(Mount::from_json(r#"{"pitch_deg": -90, "yaw_deg": 0}"#).unwrap_err().to_string().contains("'roll_deg'"));
        assert_eq!(Autopilot::parse("PX4").unwrap(), Autopilot::Px4);
        assert!(Autopilot::parse("inav").is_err());
    }
}
