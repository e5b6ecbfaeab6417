//! The C entry point of the MAVLink geometry (`include/safeuav.h`): a site, the vehicle's state and
//! the camera's mount to the fields of a `LANDING_TARGET` for PX4 or ArduPilot, the same
//! computation as `landing::mavlink::landing_target` (users with their own MAVLink stack send it).

use super::landing::suav_site;
use super::{guard, null, suav_status};
use crate::landing::mavlink::{landing_target, Autopilot, LandingTargetFields, Mount, Refusal, VehicleState};
use crate::landing::Site;
use crate::Error;

/// The flight stack (`suav_autopilot`), passed as an int.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_autopilot {
    /// PX4: absolute local-NED position.
    SUAV_AUTOPILOT_PX4 = 0,
    /// ArduPilot: body-FRD angles and position.
    SUAV_AUTOPILOT_ARDUPILOT = 1,
}

/// Why no fields were made (`suav_target_refusal`).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum suav_target_refusal {
    /// Fields made.
    SUAV_TARGET_OK = 0,
    /// The site has no bearing (no intrinsics).
    SUAV_TARGET_NO_BEARING,
    /// The site has no metric position (PX4 needs one).
    SUAV_TARGET_NO_DISTANCE,
    /// No attitude.
    SUAV_TARGET_NO_ATTITUDE,
    /// No local position (PX4).
    SUAV_TARGET_NO_POSITION,
    /// No height (not used by this call; `landing::mavlink::camera_pose` needs it).
    SUAV_TARGET_NO_HEIGHT,
    /// The target is not below the camera.
    SUAV_TARGET_NOT_BELOW,
    /// The camera looks at or above the horizon.
    SUAV_TARGET_ABOVE_HORIZON,
    /// A value out of any range a vehicle has.
    SUAV_TARGET_ABSURD,
}

fn refusal_code(r: Refusal) -> suav_target_refusal {
    use suav_target_refusal::*;
    match r {
        Refusal::NoBearing => SUAV_TARGET_NO_BEARING,
        Refusal::NoDistance => SUAV_TARGET_NO_DISTANCE,
        Refusal::NoAttitude => SUAV_TARGET_NO_ATTITUDE,
        Refusal::NoPosition => SUAV_TARGET_NO_POSITION,
        Refusal::NoHeight => SUAV_TARGET_NO_HEIGHT,
        Refusal::NotBelow => SUAV_TARGET_NOT_BELOW,
        Refusal::AboveHorizon => SUAV_TARGET_ABOVE_HORIZON,
        Refusal::Absurd => SUAV_TARGET_ABSURD,
    }
}

/// The vehicle's state at the frame's capture time (`suav_vehicle_state`); NaN = unknown.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct suav_vehicle_state {
    /// Copied to the fields' time_usec.
    pub time_usec: u64,
    /// `ATTITUDE` roll, radians (all three NaN: unknown).
    pub roll: f32,
    /// Pitch, radians.
    pub pitch: f32,
    /// Yaw, radians.
    pub yaw: f32,
    /// `LOCAL_POSITION_NED` x, y, z, metres (all NaN: unknown).
    pub position_ned_m: [f32; 3],
    /// Metres above the ground (NaN: unknown).
    pub height_m: f32,
}

/// The camera on the vehicle (`suav_mount`): see `landing::mavlink::Mount`; {0, -90, 0, {0, 0, 0}}
/// looks straight down, the image top to the nose.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct suav_mount {
    /// Degrees.
    pub roll_deg: f32,
    /// Degrees (-90 down).
    pub pitch_deg: f32,
    /// Degrees.
    pub yaw_deg: f32,
    /// The camera's position in body FRD, metres.
    pub offset_m: [f32; 3],
}

/// The fields of one MAVLink `LANDING_TARGET` (`suav_landing_target_fields`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct suav_landing_target_fields {
    /// Microseconds.
    pub time_usec: u64,
    /// Radians.
    pub angle_x: f32,
    /// Radians.
    pub angle_y: f32,
    /// Metres (0: unknown).
    pub distance: f32,
    /// Radians (0: unknown).
    pub size_x: f32,
    /// Radians.
    pub size_y: f32,
    /// Metres (NaN with position_valid 0).
    pub x: f32,
    /// Metres.
    pub y: f32,
    /// Metres.
    pub z: f32,
    /// w, x, y, z.
    pub q: [f32; 4],
    /// Track id modulo 256.
    pub target_num: u8,
    /// MAV_FRAME (1 LOCAL_NED, 12 BODY_FRD).
    pub frame: u8,
    /// LANDING_TARGET_TYPE (3 VISION_OTHER).
    pub target_type: u8,
    /// 1: x, y, z given.
    pub position_valid: u8,
}

impl From<LandingTargetFields> for suav_landing_target_fields {
    fn from(f: LandingTargetFields) -> Self {
        suav_landing_target_fields {
            time_usec: f.time_usec,
            angle_x: f.angle_x,
            angle_y: f.angle_y,
            distance: f.distance,
            size_x: f.size_x,
            size_y: f.size_y,
            x: f.x,
            y: f.y,
            z: f.z,
            q: f.q,
            target_num: f.target_num,
            frame: f.frame,
            target_type: f.target_type,
            position_valid: f.position_valid,
        }
    }
}

/// All NaN: None; all finite: Some; a mix: refused (never half a value).
fn all_or_none<const N: usize>(v: [f32; N], what: &str) -> Result<Option<[f32; N]>, Error> {
    if v.iter().all(|x| x.is_nan()) {
        Ok(None)
    } else if v.iter().all(|x| x.is_finite()) {
        Ok(Some(v))
    } else {
        Err(Error::InvalidArgument(format!("{what}: expected all finite or all NaN (unknown), found {v:?}")))
    }
}

fn site_of(s: &suav_site) -> Result<Site, Error> {
    let one = |v: f32, what: &str| all_or_none([v], what).map(|o| o.map(|[x]| x));
    Ok(Site {
        rank: s.rank,
        x: s.x,
        y: s.y,
        radius_px: s.radius_px,
        radius_m: one(s.radius_m, "site radius_m")?,
        confidence: s.confidence,
        angle_x: one(s.angle_x, "site angle_x")?,
        angle_y: one(s.angle_y, "site angle_y")?,
        distance_m: one(s.distance_m, "site distance_m")?,
        position_m: all_or_none(s.position_m, "site position_m")?,
        track: (s.track != u32::MAX).then_some(s.track),
        frames: s.frames,
        ..Default::default()
    })
}

/// Fills `*out` with the `LANDING_TARGET` fields of `site` for `autopilot` (a `suav_autopilot`)
/// given the vehicle's `state` at the frame's capture time and the camera's `mount` (NULL: straight
/// down). When no true fields can be made (PX4 without a metric site, an attitude or a local
/// position; a target not below the camera; absurd values) the status is
/// `SUAV_ERR_INVALID_ARGUMENT` with a message, `*refusal` (if not NULL) says why, and `*out` is zeroed.
///
/// # Safety
/// `site`, `state` and `out` are valid pointers (or null: an error); `mount` and `refusal` valid or null.
#[no_mangle]
pub unsafe extern "C" fn suav_landing_target(
    site: *const suav_site,
    state: *const suav_vehicle_state,
    mount: *const suav_mount,
    autopilot: u32,
    out: *mut suav_landing_target_fields,
    refusal: *mut i32,
) -> suav_status {
    // SAFETY: the caller passes valid pointers or null (checked).
    if let Some(o) = unsafe { out.as_mut() } {
        *o = suav_landing_target_fields::default();
    }
    let mut why = suav_target_refusal::SUAV_TARGET_OK;
    let status = guard(|| {
        let out = unsafe { out.as_mut() }.ok_or_else(|| null("out"))?;
        let site = site_of(unsafe { site.as_ref() }.ok_or_else(|| null("site"))?)?;
        let st = unsafe { state.as_ref() }.ok_or_else(|| null("state"))?;
        let state = VehicleState {
            time_usec: st.time_usec,
            attitude_rad: all_or_none([st.roll, st.pitch, st.yaw], "state attitude")?,
            position_ned_m: all_or_none(st.position_ned_m, "state position_ned_m")?,
            height_m: all_or_none([st.height_m], "state height_m")?.map(|[h]| h),
        };
        let mount = match unsafe { mount.as_ref() } {
            None => Mount::NADIR,
            Some(m) => Mount { roll_deg: m.roll_deg, pitch_deg: m.pitch_deg, yaw_deg: m.yaw_deg, offset_m: m.offset_m },
        };
        mount.check()?;
        let autopilot = match autopilot {
            0 => Autopilot::Px4,
            1 => Autopilot::ArduPilot,
            other => return Err(Error::InvalidArgument(format!("autopilot must be 0 (px4) or 1 (ardupilot), found {other}"))),
        };
        match landing_target(&site, &state, &mount, autopilot) {
            Ok(f) => {
                *out = f.into();
                Ok(())
            }
            Err(r) => {
                why = refusal_code(r);
                Err(Error::InvalidArgument(format!("no landing target for {}: {}", autopilot.name(), r.name())))
            }
        }
    });
    if let Some(r) = unsafe { refusal.as_mut() } {
        *r = why as i32;
    }
    status
}
