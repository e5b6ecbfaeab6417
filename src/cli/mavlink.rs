//! `safeuav land --mavlink`: the flags, and the per-frame calls into `safeuav::mavlink` (land.rs
//! calls [`Session::begin`] before a frame runs and [`Session::end`] after).

use super::note;
use safeuav::landing::Camera;
use safeuav::{Error, Result};

#[derive(clap::Args, Debug)]
pub struct MavlinkArgs {
    /// Send MAVLink LANDING_TARGET to the flight stack and read the vehicle's state from it:
    /// udpout:HOST:PORT, udpin:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD (MAVLink 2).
    /// Needs --autopilot and --camera (intrinsics); the pose comes from the vehicle (docs/MAVLINK.md).
    #[arg(long, value_name = "ADDR")]
    mavlink: Option<String>,
    /// The flight stack's conventions: px4 (absolute local-NED position) or ardupilot (body-FRD
    /// angles and position).
    #[arg(long, value_parser = ["px4", "ardupilot"])]
    autopilot: Option<String>,
    /// The camera on the vehicle: roll,pitch,yaw degrees from the body frame (FRD; 0,-90,0 looks
    /// straight down, image top to the nose), or a JSON file (roll_deg, pitch_deg, yaw_deg,
    /// offset_m [x, y, z] body metres).
    #[arg(long, default_value = "0,-90,0", allow_hyphen_values = true)]
    mount: String,
    /// MAVLink system id safeuav sends as (the vehicle's, as a companion computer on it).
    #[arg(long, default_value_t = 1)]
    mavlink_sysid: u8,
    /// MAVLink component id (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    #[arg(long, default_value_t = 191)]
    mavlink_compid: u8,
    /// A frame older than this (capture to send) sends no target, milliseconds.
    #[arg(long, default_value_t = 500)]
    max_age_ms: u64,
    /// Vehicle state farther than this from a frame's capture time is not used, milliseconds.
    #[arg(long, default_value_t = 250)]
    state_max_age_ms: u64,
    /// Height above ground: sensor (a downward DISTANCE_SENSOR, else ALTITUDE.bottom_clearance) or
    /// home (GLOBAL_POSITION_INT.relative_alt: right only over ground at home's level).
    #[arg(long, default_value = "sensor", value_parser = ["sensor", "home"])]
    height_source: String,
    /// Seconds to wait for the vehicle's state before the first frame (frames without it send nothing).
    #[arg(long, default_value_t = 5.0)]
    wait_state: f64,
}

/// The MAVLink output of one `land` run.
pub struct Session {
    #[cfg(feature = "mavlink")]
    output: safeuav::mavlink::Output,
    pose_noted: bool,
}

/// A frame between [`Session::begin`] and [`Session::end`].
pub struct Frame {
    #[cfg(feature = "mavlink")]
    time: safeuav::mavlink::FrameTime,
}

impl Session {
    /// None without --mavlink. `camera_given`: --camera was passed (its intrinsics are needed).
    pub fn open(a: &MavlinkArgs, camera_given: bool) -> Result<Option<Session>> {
        let Some(address) = &a.mavlink else {
            if a.autopilot.is_some() {
                return Err(Error::InvalidArgument("--autopilot needs --mavlink ADDR".into()));
            }
            return Ok(None);
        };
        let Some(autopilot) = &a.autopilot else {
            return Err(Error::InvalidArgument(
                "--mavlink needs --autopilot px4 or --autopilot ardupilot (their LANDING_TARGET conventions differ)".into(),
            ));
        };
        if !camera_given {
            return Err(Error::InvalidArgument(
                "--mavlink needs --camera: a JSON with the camera's intrinsics fx, fy, cx, cy (in the frames' pixels; a pose in it is not needed): \
                 a site's bearing and metres come from them, and the pose from the vehicle's state"
                    .into(),
            ));
        }
        if !(a.wait_state.is_finite() && (0.0..=3600.0).contains(&a.wait_state)) {
            return Err(Error::InvalidArgument(format!("--wait-state: expected seconds in [0, 3600], found {}", a.wait_state)));
        }
        if a.max_age_ms == 0 || a.state_max_age_ms == 0 {
            return Err(Error::InvalidArgument("--max-age-ms and --state-max-age-ms must be positive".into()));
        }
        open(a, address, autopilot)
    }

    /// Before a frame runs: replaces the camera's pose with the vehicle's at this instant (or none:
    /// the frame then sends nothing, and its metres are not measured).
    pub fn begin(&mut self, camera: &mut Camera) -> Frame {
        self.begin_at(camera, std::time::Instant::now())
    }

    /// As [`Session::begin`], for a frame captured at `captured` (a video frame).
    pub fn begin_at(&mut self, camera: &mut Camera, captured: std::time::Instant) -> Frame {
        if camera.pose.is_some() && !self.pose_noted {
            note!("--mavlink: the camera file's pose is not used: the vehicle's state gives the pose");
            self.pose_noted = true;
        }
        #[cfg(feature = "mavlink")]
        {
            let (time, pose) = self.output.begin_at(captured);
            camera.pose = pose;
            Frame { time }
        }
        #[cfg(not(feature = "mavlink"))]
        {
            let _ = captured;
            camera.pose = None;
            Frame {}
        }
    }

    /// After the frame: what it sent, as `land --json`'s `mavlink` object.
    pub fn end(&mut self, frame: Frame, sites: &safeuav::landing::Sites) -> serde_json::Value {
        #[cfg(feature = "mavlink")]
        {
            self.output.end(frame.time, sites).to_json()
        }
        #[cfg(not(feature = "mavlink"))]
        {
            let _ = (frame, sites);
            serde_json::Value::Null
        }
    }

    /// The run's summary, on stderr.
    pub fn finish(self) {
        #[cfg(feature = "mavlink")]
        note!("{}", self.output.summary());
    }
}

#[cfg(feature = "mavlink")]
fn open(a: &MavlinkArgs, address: &str, autopilot: &str) -> Result<Option<Session>> {
    use safeuav::landing::mavlink::{Autopilot, Mount};
    use safeuav::mavlink::{HeightSource, LinkConfig, Output, OutputConfig};
    use std::time::Duration;
    let config = OutputConfig {
        link: LinkConfig { address: address.to_string(), system_id: a.mavlink_sysid, component_id: a.mavlink_compid },
        autopilot: Autopilot::parse(autopilot)?,
        mount: Mount::parse(&a.mount)?,
        max_age: Duration::from_millis(a.max_age_ms),
        state_max_age: Duration::from_millis(a.state_max_age_ms),
        height_source: HeightSource::parse(&a.height_source)?,
    };
    let output = Output::open(&config)?;
    note!("mavlink: {address} open ({autopilot}, mount {:?}); waiting up to {} s for the vehicle's state", config.mount, a.wait_state);
    match output.wait_for_state(Duration::from_secs_f64(a.wait_state)) {
        Ok(()) => note!("mavlink: vehicle state received"),
        Err(why) => note!("warning: mavlink: no usable vehicle state yet ({why}): frames send nothing until it comes"),
    }
    Ok(Some(Session { output, pose_noted: false }))
}

#[cfg(not(feature = "mavlink"))]
fn open(_: &MavlinkArgs, _: &str, _: &str) -> Result<Option<Session>> {
    Err(Error::InvalidArgument("--mavlink: this safeuav was built without the mavlink feature (cargo build --features mavlink)".into()))
}
