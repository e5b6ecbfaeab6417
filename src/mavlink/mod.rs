//! MAVLink to the flight stack (`safeuav land --mavlink`, feature `mavlink`): per frame with a
//! confirmed first site, one `LANDING_TARGET` filled for PX4 or ArduPilot
//! ([`crate::landing::mavlink`] has the geometry); the vehicle's state in over the same link gives
//! the camera's pose at each frame's capture time. Nothing is sent for a frame without a
//! confirmed site, out of the model's domain, without a fresh and sane vehicle state, or older
//! than the maximum age; a `STATUSTEXT` at most once a second says why (docs/MAVLINK.md).
//!
//! Per frame: [`Output::begin`] when the frame is captured (its time, the vehicle's state then and
//! the pose for the lander), [`Output::end`] with the frame's sites.

pub mod link;
pub mod state;
pub mod timesync;
pub mod transport;

pub use link::{Link, LinkConfig, LinkStats, Peer, DEFAULT_COMPONENT_ID};
pub use state::HeightSource;

use crate::landing::mavlink::{camera_pose, landing_target, Autopilot, LandingTargetFields, Mount, Refusal, VehicleState};
use crate::landing::{FrameStatus, Pose, Site, Sites};
use crate::Result;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// How to run the output.
#[derive(Clone, Debug)]
pub struct OutputConfig {
    /// Where, as whom.
    pub link: LinkConfig,
    /// Which flight stack's conventions.
    pub autopilot: Autopilot,
    /// The camera on the vehicle.
    pub mount: Mount,
    /// A frame older than this when its target would go is not sent.
    pub max_age: Duration,
    /// A state sample older (or newer) than this from a frame's time is not used.
    pub state_max_age: Duration,
    /// Where the height above ground comes from.
    pub height_source: HeightSource,
}

/// Why a frame sent nothing.
#[derive(Clone, Debug, PartialEq)]
pub enum Why {
    /// No fresh, sane vehicle state at the frame's time (what was missing).
    NoVehicleState(String),
    /// The frame is outside the model's domain.
    OutOfDomain,
    /// No site.
    NoSite,
    /// A site, not yet confirmed over frames.
    NotConfirmed,
    /// The frame was older than the maximum age when its target was ready (milliseconds).
    Stale(u64),
    /// The geometry refused (see [`Refusal`]).
    Refused(Refusal),
    /// The send failed (the link's last error says why).
    SendFailed,
}

impl Why {
    /// The STATUSTEXT's words.
    pub fn text(&self) -> String {
        match self {
            Why::NoVehicleState(what) => format!("no vehicle state ({what})"),
            Why::OutOfDomain => "out of domain".into(),
            Why::NoSite => "no site".into(),
            Why::NotConfirmed => "no site (not confirmed)".into(),
            Why::Stale(ms) => format!("frame too old ({ms} ms)"),
            Why::Refused(r) => r.name().into(),
            Why::SendFailed => "send failed".into(),
        }
    }

    /// A short key for counts.
    pub fn key(&self) -> &'static str {
        match self {
            Why::NoVehicleState(_) => "no vehicle state",
            Why::OutOfDomain => "out of domain",
            Why::NoSite => "no site",
            Why::NotConfirmed => "not confirmed",
            Why::Stale(_) => "too old",
            Why::Refused(_) => "refused",
            Why::SendFailed => "send failed",
        }
    }

    /// Warnings (the rest are information).
    pub fn warning(&self) -> bool {
        !matches!(self, Why::NoSite | Why::NotConfirmed)
    }
}

/// A frame between [`Output::begin`] and [`Output::end`].
#[derive(Clone, Debug)]
pub struct FrameTime {
    /// Capture time, safeuav's clock (microseconds).
    pub time_usec: u64,
    captured: Instant,
    state: std::result::Result<VehicleState, String>,
}

/// What a frame sent, or why not.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The frame's capture time.
    pub time_usec: u64,
    /// The fields sent.
    pub sent: Option<LandingTargetFields>,
    /// Why nothing was sent.
    pub why: Option<Why>,
    /// The vehicle's state used.
    pub state: Option<VehicleState>,
    /// Capture to send, milliseconds (when sent).
    pub latency_ms: Option<f64>,
}

fn num(v: f32) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

impl Outcome {
    /// A JSON object (`land --json`'s `mavlink`).
    pub fn to_json(&self) -> serde_json::Value {
        let target = self.sent.map_or(serde_json::Value::Null, |f| {
            serde_json::json!({
                "time_usec": f.time_usec, "target_num": f.target_num, "frame": f.frame, "angle_x": num(f.angle_x), "angle_y": num(f.angle_y),
                "distance": num(f.distance), "size_x": num(f.size_x), "size_y": num(f.size_y), "x": num(f.x), "y": num(f.y), "z": num(f.z),
                "type": f.target_type, "position_valid": f.position_valid,
            })
        });
        let state = self.state.map_or(serde_json::Value::Null, |s| {
            serde_json::json!({
                "attitude_rad": s.attitude_rad.map(|a| a.map(num)), "position_ned_m": s.position_ned_m.map(|p| p.map(num)), "height_m": s.height_m.map(num),
            })
        });
        serde_json::json!({
            "sent": self.sent.is_some(), "reason": self.why.as_ref().map(Why::text), "time_usec": self.time_usec,
            "latency_ms": self.latency_ms.map(|l| (l * 1000.0).round() / 1000.0), "target": target, "state": state,
        })
    }
}

/// Latencies kept for the median.
const LATENCIES: usize = 4096;
/// Least interval between STATUSTEXTs, and between repeats of the same one.
const STATUS_EVERY: Duration = Duration::from_secs(1);
const STATUS_REPEAT: Duration = Duration::from_secs(10);

/// The MAVLink output of a landing run.
pub struct Output {
    link: Link,
    config: OutputConfig,
    last_text: Option<(String, Instant)>,
    frames: u64,
    sent: u64,
    not_sent: BTreeMap<&'static str, u64>,
    latencies: Vec<f64>,
}

impl Output {
    /// Opens the link (see [`Link::open`]).
    pub fn open(config: &OutputConfig) -> Result<Output> {
        config.mount.check()?;
        let link = Link::open(&config.link)?;
        Ok(Output { link, config: config.clone(), last_text: None, frames: 0, sent: 0, not_sent: BTreeMap::new(), latencies: Vec::new() })
    }

    /// The link.
    pub fn link(&self) -> &Link {
        &self.link
    }

    fn state_at(&self, t_us: u64) -> std::result::Result<VehicleState, String> {
        let need_position = self.config.autopilot == Autopilot::Px4;
        let h = self.link.heard();
        if h.peer.is_none() {
            return Err("no autopilot HEARTBEAT".into());
        }
        h.store.at(t_us, self.config.state_max_age.as_micros() as u64, self.config.height_source, need_position).map_err(|e| e.0)
    }

    /// Waits up to `timeout` for a complete vehicle state; says what is still missing if none came.
    pub fn wait_for_state(&self, timeout: Duration) -> std::result::Result<(), String> {
        let until = Instant::now() + timeout;
        loop {
            let r = self
                .state_at(self.link.clock.now_us())
                .and_then(|s| camera_pose(&s, &self.config.mount).map(|_| ()).map_err(|r| r.name().to_string()));
            if r.is_ok() || Instant::now() >= until {
                return r;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A frame is captured now: its time, and the camera's pose from the vehicle's state then
    /// (None, and the frame will send nothing, when the state is missing, stale or absurd).
    pub fn begin(&mut self) -> (FrameTime, Option<Pose>) {
        self.begin_at(Instant::now())
    }

    /// As [`Output::begin`], for a frame captured at `captured` (a video frame's capture time):
    /// the state, the pose and the message's `time_usec` are the capture's, and the age that
    /// `max_age` limits counts from it.
    pub fn begin_at(&mut self, captured: Instant) -> (FrameTime, Option<Pose>) {
        let time_usec = self.link.clock.us_at(captured);
        let state = self.state_at(time_usec);
        let pose = state.as_ref().ok().map(|s| camera_pose(s, &self.config.mount));
        let (state, pose) = match pose {
            Some(Ok(p)) => (state, Some(p)),
            Some(Err(r)) => (Err(r.name().to_string()), None),
            None => (state, None),
        };
        (FrameTime { time_usec, captured, state }, pose)
    }

    /// The frame's sites are known: one `LANDING_TARGET` for a confirmed first site, or nothing
    /// and a (rate-limited) `STATUSTEXT` saying why.
    pub fn end(&mut self, frame: FrameTime, sites: &Sites) -> Outcome {
        self.frames += 1;
        let state = frame.state.as_ref().ok().copied();
        let mut out = Outcome { time_usec: frame.time_usec, sent: None, why: None, state, latency_ms: None };
        let why = match (&frame.state, sites.status, sites.sites.first()) {
            (Err(e), _, _) => Some(Why::NoVehicleState(e.clone())),
            (_, FrameStatus::OutOfDomain, _) => Some(Why::OutOfDomain),
            (_, FrameStatus::NoSite, _) | (_, _, None) => Some(Why::NoSite),
            (_, FrameStatus::Candidate, _) => Some(Why::NotConfirmed),
            (Ok(state), FrameStatus::Confirmed, Some(site)) => self.send_target(&frame, state, site, &mut out),
        };
        if let Some(w) = &why {
            *self.not_sent.entry(w.key()).or_default() += 1;
            self.status(w);
        }
        out.why = why;
        out
    }

    /// A confirmed site's `LANDING_TARGET`, or why it was not sent.
    fn send_target(&mut self, frame: &FrameTime, state: &VehicleState, site: &Site, out: &mut Outcome) -> Option<Why> {
        // The state at the capture is looked up again with what the link has heard by now: the
        // link's reader runs beside inference, so a sample stamped at or just before the capture
        // (an absurd attitude, a bad range) can arrive after `begin` looked. If it makes the
        // state at the capture missing or absurd, nothing goes out. The fields still use the
        // state `begin` found, the one the frame's sites were measured with.
        let recheck =
            self.state_at(frame.time_usec).and_then(|s| camera_pose(&s, &self.config.mount).map(|_| ()).map_err(|r| r.name().to_string()));
        if let Err(e) = recheck {
            return Some(Why::NoVehicleState(format!("{e}, heard after the capture")));
        }
        let fields = match landing_target(site, state, &self.config.mount, self.config.autopilot) {
            Err(r) => return Some(Why::Refused(r)),
            Ok(fields) => fields,
        };
        let age = frame.captured.elapsed();
        if age > self.config.max_age {
            return Some(Why::Stale(age.as_millis() as u64));
        }
        if !self.link.landing_target(&fields) {
            return Some(Why::SendFailed);
        }
        let ms = age.as_secs_f64() * 1000.0;
        out.latency_ms = Some(ms);
        if self.latencies.len() < LATENCIES {
            self.latencies.push(ms);
        } else {
            self.latencies[(self.sent as usize) % LATENCIES] = ms;
        }
        out.sent = Some(fields);
        self.sent += 1;
        None
    }

    fn status(&mut self, why: &Why) {
        let text = format!("safeuav: {}", why.text());
        let now = Instant::now();
        let due = match &self.last_text {
            None => true,
            Some((last, at)) => (*last != text && now - *at >= STATUS_EVERY) || now - *at >= STATUS_REPEAT,
        };
        if due {
            self.link.statustext(why.warning(), &text);
            self.last_text = Some((text, now));
        }
    }

    /// Frames seen and targets sent.
    pub fn counts(&self) -> (u64, u64) {
        (self.frames, self.sent)
    }

    /// One paragraph: what was sent, why not, the latency, the link's counters.
    pub fn summary(&self) -> String {
        let h = self.link.heard();
        let why: Vec<String> = self.not_sent.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let mut lat = self.latencies.clone();
        lat.sort_by(f64::total_cmp);
        let latency = if lat.is_empty() {
            String::new()
        } else {
            format!("; capture to send {:.1} ms median (max {:.1} ms)", lat[lat.len() / 2], lat[lat.len() - 1])
        };
        let peer = h.peer.map_or("no autopilot HEARTBEAT heard".to_string(), |p| {
            format!("autopilot {}/{} (MAV_AUTOPILOT {})", p.system_id, p.component_id, p.autopilot)
        });
        let sync =
            h.offset.rtt_ns().map_or("our TIMESYNC unanswered".to_string(), |r| format!("TIMESYNC round trip {:.2} ms", r as f64 / 1e6));
        let s = h.stats;
        let mut text = format!(
            "mavlink {} ({}): {} LANDING_TARGET sent for {} frame(s){}{latency}; {peer}; received {} message(s), ignored {}, malformed {} byte(s) of {}; {sync}, {} TIMESYNC answered; {} state stamps on the autopilot's clock, {} on arrival",
            self.link.address,
            self.config.autopilot.name(),
            self.sent,
            self.frames,
            if why.is_empty() { String::new() } else { format!(", none for: {}", why.join(", ")) },
            s.received,
            s.foreign,
            s.malformed_bytes(),
            s.bytes_in,
            s.timesync_answered,
            s.synced_stamps,
            s.arrival_stamps
        );
        if let Some(e) = &h.last_error {
            text.push_str(&format!("; last link error: {e}"));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every reason fits a STATUSTEXT (50 bytes) with its prefix.
    #[test]
    fn status_texts_fit_statustext() {
        let from_pose =
            [Refusal::NoAttitude, Refusal::NoHeight, Refusal::AboveHorizon, Refusal::Absurd].map(|r| Why::NoVehicleState(r.name().into()));
        let missing =
            ["no autopilot HEARTBEAT", "local position missing", "attitude stale", "height bad"].map(|s| Why::NoVehicleState(s.into()));
        let refused = [Refusal::NoBearing, Refusal::NoDistance, Refusal::NoPosition, Refusal::NotBelow, Refusal::Absurd].map(Why::Refused);
        let others = [Why::OutOfDomain, Why::NoSite, Why::NotConfirmed, Why::Stale(99_999), Why::SendFailed];
        for w in from_pose.iter().chain(&missing).chain(&refused).chain(&others) {
            let text = format!("safeuav: {}", w.text());
            assert!(text.len() <= 50, "{text} ({} bytes)", text.len());
        }
    }
}
