//! The MAVLink 2 link: opening it (with a clear error for an address that cannot be used), a
//! reader thread that files the vehicle's state and answers TIMESYNC, and a ticker thread that
//! sends HEARTBEAT (1 Hz, `MAV_TYPE_ONBOARD_CONTROLLER`) and TIMESYNC requests.
//!
//! Memory is bounded whatever arrives: the state's series have a fixed capacity, malformed bytes
//! are counted and dropped by the decoder, messages from systems other than the autopilot are
//! counted and ignored.

use super::state::StateStore;
use super::timesync::{Clock, Offset};
use super::transport::{self, Rx, Tx};
use crate::landing::mavlink::LandingTargetFields;
use crate::{Error, Result};
use mavlink::dialects::common::{self as mav, MavMessage};
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, Message};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// `MAV_COMP_ID_ONBOARD_COMPUTER`: the default component id.
pub const DEFAULT_COMPONENT_ID: u8 = 191;

/// Where and as whom the link speaks.
#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// `udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpout:HOST:PORT` or `serial:DEV:BAUD`.
    pub address: String,
    /// Our system id (default 1: the vehicle's, as a companion computer on it).
    pub system_id: u8,
    /// Our component id (default [`DEFAULT_COMPONENT_ID`]).
    pub component_id: u8,
}

/// What the link has counted.
#[derive(Clone, Copy, Debug, Default)]
pub struct LinkStats {
    /// Messages decoded.
    pub received: u64,
    /// Bytes read.
    pub bytes_in: u64,
    /// Bytes of the frames decoded (the rest of `bytes_in` was not MAVLink of the common dialect:
    /// noise, bad checksums, unknown ids, or still buffered).
    pub bytes_framed: u64,
    /// CRC-valid frames whose payload did not parse.
    pub unparsed: u64,
    /// Messages from a system other than the autopilot (or before its HEARTBEAT), ignored.
    pub foreign: u64,
    /// TIMESYNC requests answered.
    pub timesync_answered: u64,
    /// State samples stamped through TIMESYNC (the rest: on arrival).
    pub synced_stamps: u64,
    /// State samples stamped on arrival.
    pub arrival_stamps: u64,
    /// Messages sent.
    pub sent: u64,
    /// Messages not sent: no peer yet (udpin before the autopilot spoke).
    pub unsent: u64,
    /// Sends that failed.
    pub send_errors: u64,
    /// Read errors other than timeouts (refused, closed).
    pub read_errors: u64,
}

impl LinkStats {
    /// Bytes read that were not a frame (approximately: a frame still being read counts too).
    pub fn malformed_bytes(&self) -> u64 {
        self.bytes_in.saturating_sub(self.bytes_framed)
    }
}

/// The autopilot the link follows: the first system whose HEARTBEAT names an autopilot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Peer {
    /// Its system id.
    pub system_id: u8,
    /// Its component id.
    pub component_id: u8,
    /// `MAV_AUTOPILOT_*` of its HEARTBEAT (12 PX4, 3 ArduPilot).
    pub autopilot: u8,
}

/// What the reader thread keeps.
#[derive(Debug, Default)]
pub struct Heard {
    /// The vehicle's state.
    pub store: StateStore,
    /// Our requests' round trips.
    pub offset: Offset,
    /// The autopilot, once its HEARTBEAT came.
    pub peer: Option<Peer>,
    /// Counters.
    pub stats: LinkStats,
    /// The last read or send error, for the user.
    pub last_error: Option<String>,
}

/// The sending side, shared by the threads.
struct Sender {
    tx: Mutex<Tx>,
    sequence: AtomicU8,
    header: MavHeader,
}

/// An open link (threads stop when it is dropped).
pub struct Link {
    sender: Arc<Sender>,
    heard: Arc<Mutex<Heard>>,
    bytes_in: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// safeuav's clock (the link's time stamps).
    pub clock: Clock,
    /// The address as given.
    pub address: String,
}

fn lock(m: &Mutex<Heard>) -> MutexGuard<'_, Heard> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Link {
    /// Opens the link (see [`transport::open`] for its errors) and starts its threads.
    pub fn open(config: &LinkConfig) -> Result<Link> {
        let (rx, tx) = transport::open(&config.address)?;
        let bytes_in = rx.bytes.clone();
        let header = MavHeader { system_id: config.system_id as u32, component_id: config.component_id, sequence: 0 };
        let sender = Arc::new(Sender { tx: Mutex::new(tx), sequence: AtomicU8::new(0), header });
        let heard = Arc::new(Mutex::new(Heard::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let clock = Clock::new();
        let spawn = |name: &str, f: Box<dyn FnOnce() + Send>| {
            std::thread::Builder::new().name(name.into()).spawn(f).map_err(|e| Error::io(format!("mavlink {name} thread"), e))
        };
        let reader = {
            let (sender, heard, stop) = (sender.clone(), heard.clone(), stop.clone());
            spawn("mavlink-rx", Box::new(move || read_loop(rx, &sender, &heard, &stop, clock)))?
        };
        let ticker = {
            let (sender, heard, stop) = (sender.clone(), heard.clone(), stop.clone());
            spawn("mavlink-tick", Box::new(move || tick_loop(&sender, &heard, &stop, clock)))?
        };
        Ok(Link { sender, heard, bytes_in, stop, threads: vec![reader, ticker], clock, address: config.address.clone() })
    }

    /// What the reader has heard (locked: keep it short).
    pub fn heard(&self) -> MutexGuard<'_, Heard> {
        let mut h = lock(&self.heard);
        h.stats.bytes_in = self.bytes_in.load(Ordering::Relaxed);
        h
    }

    /// Sends a message; a failure is counted and kept as the last error.
    pub fn send(&self, msg: &MavMessage) -> bool {
        send(&self.sender, &self.heard, msg)
    }

    /// Sends a `LANDING_TARGET`.
    pub fn landing_target(&self, f: &LandingTargetFields) -> bool {
        let frame = if f.frame == crate::landing::mavlink::MAV_FRAME_BODY_FRD {
            mav::MavFrame::MAV_FRAME_BODY_FRD
        } else {
            mav::MavFrame::MAV_FRAME_LOCAL_NED
        };
        let msg = MavMessage::LANDING_TARGET(mav::LANDING_TARGET_DATA {
            time_usec: f.time_usec,
            angle_x: f.angle_x,
            angle_y: f.angle_y,
            distance: f.distance,
            size_x: f.size_x,
            size_y: f.size_y,
            target_num: f.target_num,
            frame,
            x: f.x,
            y: f.y,
            z: f.z,
            q: f.q,
            mavtype: mav::LandingTargetType::LANDING_TARGET_TYPE_VISION_OTHER,
            position_valid: if f.position_valid == 1 { mav::MavBool::MAV_BOOL_TRUE } else { mav::MavBool::MAV_BOOL_FALSE },
        });
        self.send(&msg)
    }

    /// Sends a `STATUSTEXT` (at most 50 bytes are sent).
    pub fn statustext(&self, warning: bool, text: &str) -> bool {
        let severity = if warning { mav::MavSeverity::MAV_SEVERITY_WARNING } else { mav::MavSeverity::MAV_SEVERITY_INFO };
        let msg = MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA { severity, text: text.into(), id: 0, chunk_seq: 0 });
        self.send(&msg)
    }
}

impl Drop for Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn send(sender: &Sender, heard: &Mutex<Heard>, msg: &MavMessage) -> bool {
    let header = MavHeader { sequence: sender.sequence.fetch_add(1, Ordering::Relaxed), ..sender.header };
    let mut frame = Vec::with_capacity(280);
    let r = mavlink::write_v2_msg(&mut frame, header, msg)
        .map_err(|e| e.to_string())
        .and_then(|_| sender.tx.lock().unwrap_or_else(|p| p.into_inner()).send_frame(&frame).map_err(|e| e.to_string()));
    let mut h = lock(heard);
    match r {
        Ok(true) => {
            h.stats.sent += 1;
            true
        }
        Ok(false) => {
            h.stats.unsent += 1;
            false
        }
        Err(e) => {
            h.stats.send_errors += 1;
            h.last_error = Some(format!("send: {e}"));
            false
        }
    }
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: mav::MavModeFlag::empty(),
        system_status: mav::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// HEARTBEAT every second; a TIMESYNC request every second (five a second for the first two).
fn tick_loop(sender: &Sender, heard: &Mutex<Heard>, stop: &AtomicBool, clock: Clock) {
    let start = Instant::now();
    let (mut next_beat, mut next_sync) = (start, start);
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if now >= next_beat {
            send(sender, heard, &heartbeat());
            next_beat += Duration::from_secs(1);
        }
        if now >= next_sync {
            let ts1 = clock.now_ns();
            let target = lock(heard).peer;
            lock(heard).offset.sent(ts1);
            let msg = MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
                tc1: 0,
                ts1,
                target_system: target.map_or(0, |p| p.system_id),
                target_component: target.map_or(0, |p| p.component_id),
            });
            send(sender, heard, &msg);
            next_sync += if now - start < Duration::from_secs(2) { Duration::from_millis(200) } else { Duration::from_secs(1) };
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn raw_len(raw: &MAVLinkMessageRaw) -> usize {
    match raw {
        MAVLinkMessageRaw::V1(m) => m.raw_bytes().len(),
        MAVLinkMessageRaw::V2(m) => m.raw_bytes().len(),
    }
}

fn read_loop(rx: Rx, sender: &Sender, heard: &Mutex<Heard>, stop: &AtomicBool, clock: Clock) {
    let mut reader = MavlinkReader::new(rx);
    while !stop.load(Ordering::Relaxed) {
        match reader.read_any_raw_message::<MavMessage>() {
            Ok(raw) => {
                lock(heard).stats.bytes_framed += raw_len(&raw) as u64;
                let from = MavHeader { system_id: raw.system_id(), component_id: raw.component_id(), sequence: raw.sequence() };
                match MavMessage::parse(raw.version(), raw.message_id(), raw.payload()) {
                    Ok(msg) => handle(sender, heard, clock, from, msg),
                    Err(_) => lock(heard).stats.unparsed += 1,
                }
            }
            Err(mavlink::error::MessageReadError::Io(e)) => {
                use std::io::ErrorKind::*;
                if matches!(e.kind(), WouldBlock | TimedOut | Interrupted) {
                    continue;
                }
                {
                    let mut h = lock(heard);
                    h.stats.read_errors += 1;
                    h.last_error = Some(match e.kind() {
                        ConnectionRefused => "the peer refuses (nothing listens at that address?)".to_string(),
                        UnexpectedEof | ConnectionReset | ConnectionAborted | BrokenPipe => format!("the peer closed the link ({e})"),
                        _ => format!("read: {e}"),
                    });
                }
                // Not a spin on an error that repeats (a closed TCP peer reads EOF at once).
                std::thread::sleep(Duration::from_millis(200));
            }
            Err(_) => lock(heard).stats.unparsed += 1,
        }
    }
}

fn handle(sender: &Sender, heard: &Mutex<Heard>, clock: Clock, from: MavHeader, msg: MavMessage) {
    let header = sender.header;
    let arrival = clock.now_us();
    let now_ns = clock.now_ns();
    let sys = from.system_id.min(255) as u8;
    let mut h = lock(heard);
    h.stats.received += 1;
    if let MavMessage::TIMESYNC(t) = &msg {
        let for_us = t.target_system == 0 || t.target_system == header.system_id as u8;
        if !for_us {
            return;
        }
        if t.tc1 == 0 {
            h.stats.timesync_answered += 1;
            drop(h);
            let answer = MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
                tc1: now_ns,
                ts1: t.ts1,
                target_system: sys,
                target_component: from.component_id,
            });
            send(sender, heard, &answer);
        } else {
            h.offset.answer(t.tc1, t.ts1, now_ns);
        }
        return;
    }
    if let MavMessage::HEARTBEAT(b) = &msg {
        let autopilot = b.autopilot as u8;
        if h.peer.is_none() && autopilot != mav::MavAutopilot::MAV_AUTOPILOT_INVALID as u8 {
            h.peer = Some(Peer { system_id: sys, component_id: from.component_id, autopilot });
        }
        return;
    }
    let Some(peer) = h.peer else {
        h.stats.foreign += 1;
        return;
    };
    if peer.system_id != sys || peer.component_id != from.component_id {
        h.stats.foreign += 1;
        return;
    }
    let stamp = |h: &mut Heard, remote_us: u64| {
        let (t, synced) = h.offset.to_local_us(remote_us, arrival);
        if synced {
            h.stats.synced_stamps += 1;
        } else {
            h.stats.arrival_stamps += 1;
        }
        t
    };
    match msg {
        MavMessage::ATTITUDE(a) => {
            let t = stamp(&mut h, a.time_boot_ms as u64 * 1000);
            h.store.attitude(t, a.roll, a.pitch, a.yaw);
        }
        MavMessage::LOCAL_POSITION_NED(p) => {
            let t = stamp(&mut h, p.time_boot_ms as u64 * 1000);
            h.store.position(t, [p.x, p.y, p.z]);
        }
        MavMessage::DISTANCE_SENSOR(d) => {
            let t = stamp(&mut h, d.time_boot_ms as u64 * 1000);
            let downward = d.orientation == mav::MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270;
            h.store.distance_sensor(t, d.id, downward, d.current_distance, d.min_distance, d.max_distance, d.signal_quality);
        }
        MavMessage::ALTITUDE(a) => {
            let t = stamp(&mut h, a.time_usec);
            h.store.altitude(t, a.bottom_clearance);
        }
        MavMessage::GLOBAL_POSITION_INT(g) => {
            let t = stamp(&mut h, g.time_boot_ms as u64 * 1000);
            h.store.global_position(t, g.relative_alt);
        }
        _ => {}
    }
}
