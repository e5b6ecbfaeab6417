//! The MAVLink link end to end: `safeuav land --mavlink` against the pymavlink autopilot of
//! tools/mavlink/peer.py (when its venv exists: `python3 -m venv target/pyv && target/pyv/bin/pip
//! install pymavlink`; CI makes it), a Rust peer on 127.0.0.1 for the library's link, addresses
//! that cannot be used, and the C entry point's misuse.

#[cfg(feature = "mavlink")]
use std::path::PathBuf;
#[cfg(feature = "mavlink")]
use std::process::{Command, Output};

#[cfg(feature = "mavlink")]
use crate::common;

// `land --mavlink` needs the mavlink feature (a default one).
#[cfg(feature = "mavlink")]
fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[cfg(feature = "mavlink")]
fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[cfg(feature = "mavlink")]
fn scratch(name: &str) -> PathBuf {
    crate::common::scratch("mavlink", name)
}

#[cfg(feature = "mavlink")]
/// `land` on one example frame with its intrinsics, and `extra` arguments.
fn land(extra: &[&str]) -> Output {
    let r = root();
    let mut args = vec![
        "land".to_string(),
        "--model".into(),
        r.join("weights/small-hvo.safetensors").display().to_string(),
        "--backend".into(),
        "cpu".into(),
        "--camera".into(),
        r.join("examples/cameras/aerial_0.json").display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.push(r.join("examples/frames/aerial_0.png").display().to_string());
    Command::new(env!("CARGO_BIN_EXE_safeuav")).args(&args).output().expect("run safeuav")
}

#[cfg(feature = "mavlink")]
/// The venv's python with pymavlink, or None (and why) where there is none.
fn peer_python() -> Result<PathBuf, String> {
    let py = root().join("target/pyv/bin/python");
    if !py.exists() {
        return Err(format!("no {} (python3 -m venv target/pyv && target/pyv/bin/pip install pymavlink)", py.display()));
    }
    let ok = Command::new(&py).args(["-c", "import pymavlink"]).output().map(|o| o.status.success()).unwrap_or(false);
    if ok {
        Ok(py)
    } else {
        Err(format!("{} has no pymavlink", py.display()))
    }
}

#[cfg(feature = "mavlink")]
fn run_peer(autopilot: &str, transport: &str) {
    let py = match peer_python() {
        Ok(p) => p,
        Err(why) => {
            assert!(std::env::var("CI").is_err(), "CI must run the pymavlink peer: {why}");
            common::skipped(format_args!("{why}"));
            return;
        }
    };
    let work = scratch(&format!("peer-{autopilot}-{transport}"));
    let out = Command::new(py)
        .arg(root().join("tools/mavlink/peer.py"))
        .args(["--autopilot", autopilot, "--transport", transport, "--safeuav", env!("CARGO_BIN_EXE_safeuav"), "--work"])
        .arg(&work)
        .arg("--model")
        .arg(root().join("weights/small-hvo.safetensors"))
        // An unoptimised build takes longer from capture to send (the checks use the same figure).
        .args(["--max-age-ms", if cfg!(debug_assertions) { "3000" } else { "500" }])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}{}", stderr(&out));
    assert!(out.status.success() && text.contains(" passed, 0 failed"), "the peer's checks failed:\n{text}{}", stderr(&out));
    let _ = std::fs::remove_dir_all(work);
}

#[cfg(feature = "mavlink")]
#[test]
fn px4_over_udp_against_the_pymavlink_peer() {
    run_peer("px4", "udpout");
}

#[cfg(feature = "mavlink")]
#[test]
fn ardupilot_over_tcp_against_the_pymavlink_peer() {
    run_peer("ardupilot", "tcpout");
}

#[cfg(feature = "mavlink")]
#[test]
fn addresses_that_cannot_be_used_are_errors_naming_them() {
    let cases: [(&[&str], &str); 7] = [
        (&["--mavlink", "tcpout:127.0.0.1:1", "--autopilot", "px4"], "cannot connect to 127.0.0.1:1"),
        // Not an address of this machine: bind fails, nothing is sent anywhere.
        (&["--mavlink", "udpin:192.0.2.1:14540", "--autopilot", "px4"], "cannot listen on 192.0.2.1:14540"),
        (&["--mavlink", "udpout:127.0.0.1", "--autopilot", "px4"], "expected HOST:PORT with a port number"),
        (&["--mavlink", "udp:127.0.0.1:14540", "--autopilot", "px4"], "unknown scheme 'udp'"),
        (&["--mavlink", "serial:/dev/no-such-tty:57600", "--autopilot", "ardupilot"], "cannot open serial device /dev/no-such-tty"),
        (&["--mavlink", "udpout:127.0.0.1:14540"], "--mavlink needs --autopilot"),
        (&["--mavlink", "udpout:127.0.0.1:14540", "--autopilot", "px4", "--mount", "0,-95,0"], "pitch within ±90"),
    ];
    for (args, want) in cases {
        let o = land(args);
        assert!(!o.status.success() && stderr(&o).contains(want), "{args:?}: {}", stderr(&o));
    }
    // Without a camera file: the intrinsics are needed, and said so.
    let r = root();
    let o = Command::new(env!("CARGO_BIN_EXE_safeuav"))
        .args(["land", "--model"])
        .arg(r.join("weights/small-hvo.safetensors"))
        .args(["--backend", "cpu", "--mavlink", "udpout:127.0.0.1:14540", "--autopilot", "px4"])
        .arg(r.join("examples/frames/aerial_0.png"))
        .output()
        .unwrap();
    assert!(!o.status.success() && stderr(&o).contains("--mavlink needs --camera"), "{}", stderr(&o));
}

#[cfg(feature = "mavlink")]
/// UDP to a port nobody listens on: land runs (a UDP peer may come up later), sends no target,
/// and says why per frame and in its summary.
#[test]
fn a_closed_udp_port_is_a_status_not_a_target() {
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let dir = scratch("closed");
    let json = dir.join("land.jsonl");
    let addr = format!("udpout:127.0.0.1:{port}");
    let o = land(&["--mavlink", &addr, "--autopilot", "px4", "--wait-state", "0.3", "--json", json.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let line: serde_json::Value = serde_json::from_str(std::fs::read_to_string(&json).unwrap().lines().next().unwrap()).unwrap();
    assert_eq!(line["mavlink"]["sent"], false, "{line}");
    assert!(line["mavlink"]["reason"].as_str().unwrap().contains("no vehicle state"), "{line}");
    let e = stderr(&o);
    assert!(e.contains("0 LANDING_TARGET sent for 1 frame(s)") && e.contains("no autopilot HEARTBEAT heard"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

/// One MAVLink 2 frame each of HEARTBEAT (PX4), ATTITUDE, LOCAL_POSITION_NED and a downward
/// DISTANCE_SENSOR (40.02 m), as an autopilot (system 1, component 1) sends them.
#[cfg(feature = "mavlink")]
fn vehicle_frames(time_boot_ms: u32, yaw: f32) -> Vec<Vec<u8>> {
    use mavlink::dialects::common::{self as mav, MavMessage};
    let hdr = mavlink::MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    let msgs = [
        MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA { autopilot: mav::MavAutopilot::MAV_AUTOPILOT_PX4, ..Default::default() }),
        MavMessage::ATTITUDE(mav::ATTITUDE_DATA { time_boot_ms, roll: 0.02, pitch: -0.03, yaw, ..Default::default() }),
        MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA { time_boot_ms, x: 3.0, y: 4.0, z: -40.0, ..Default::default() }),
        MavMessage::DISTANCE_SENSOR(mav::DISTANCE_SENSOR_DATA {
            time_boot_ms,
            min_distance: 20,
            max_distance: 10000,
            current_distance: 4002,
            orientation: mav::MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
            ..Default::default()
        }),
    ];
    msgs.iter()
        .map(|m| {
            let mut buf = Vec::new();
            mavlink::write_v2_msg(&mut buf, hdr, m).unwrap();
            buf
        })
        .collect()
}

/// The link over a serial line (a pseudo-terminal pair; the autopilot on the master side): the
/// vehicle's state in, a pose out, safeuav's HEARTBEAT on the wire.
#[cfg(all(feature = "mavlink", unix))]
#[test]
fn the_link_over_a_serial_line() {
    use mavlink::dialects::common::{self as mav, MavMessage};
    use safeuav::landing::mavlink::{Autopilot, Mount};
    use safeuav::mavlink::{HeightSource, LinkConfig, Output, OutputConfig};
    use serialport::SerialPort;
    use std::io::{Read, Write};
    use std::time::{Duration, Instant};
    let (mut master, slave) = serialport::TTYPort::pair().expect("a pseudo-terminal pair");
    let name = slave.name().expect("the pty's name");
    master.set_timeout(Duration::from_millis(20)).unwrap();
    let config = OutputConfig {
        link: LinkConfig { address: format!("serial:{name}:115200"), system_id: 1, component_id: 191 },
        autopilot: Autopilot::Px4,
        mount: Mount::NADIR,
        max_age: Duration::from_millis(500),
        state_max_age: Duration::from_millis(200),
        height_source: HeightSource::Sensor,
    };
    let out = Output::open(&config).unwrap();
    let t0 = Instant::now();
    let mut heard = Vec::new();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < Duration::from_millis(1500) {
        for f in vehicle_frames(t0.elapsed().as_millis() as u32, 0.5) {
            master.write_all(&f).unwrap();
        }
        if let Ok(n) = master.read(&mut buf) {
            heard.extend_from_slice(&buf[..n]);
        }
        if out.wait_for_state(Duration::ZERO).is_ok() && heard.len() > 20 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    out.wait_for_state(Duration::from_millis(100)).expect("the state over serial");
    let mut r = mavlink::MavlinkReader::new(&heard[..]);
    let mut beat = false;
    while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
        beat |= matches!(m, MavMessage::HEARTBEAT(b) if b.mavtype == mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER) && h.component_id == 191;
    }
    assert!(beat, "no HEARTBEAT from safeuav in {} byte(s)", heard.len());
    drop(slave);
}

/// The library's link against a Rust peer (the mavlink crate as the autopilot): state in, the
/// pose and one LANDING_TARGET out with the fields landing_target computes, garbage ignored, and
/// nothing once the state is stale.
#[cfg(feature = "mavlink")]
#[test]
fn the_link_against_a_rust_peer() {
    use mavlink::dialects::common::{self as mav, MavMessage};
    use mavlink::{MavHeader, MavlinkReader};
    use safeuav::landing::mavlink::{landing_target, Autopilot, Mount};
    use safeuav::landing::{Diagnosis, FrameStatus, Site, Sites};
    use safeuav::mavlink::{HeightSource, LinkConfig, Output, OutputConfig};
    use std::net::UdpSocket;
    use std::time::{Duration, Instant};

    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let config = OutputConfig {
        link: LinkConfig { address: format!("udpout:{}", peer.local_addr().unwrap()), system_id: 1, component_id: 191 },
        autopilot: Autopilot::Px4,
        mount: Mount::NADIR,
        max_age: Duration::from_millis(500),
        state_max_age: Duration::from_millis(200),
        height_source: HeightSource::Sensor,
    };
    let mut out = Output::open(&config).unwrap();
    let hdr = MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    let t0 = Instant::now();
    let ms = || t0.elapsed().as_millis() as u32;
    let mut land_at = None;
    let send = |to: std::net::SocketAddr, m: &MavMessage| {
        let mut buf = Vec::new();
        mavlink::write_v2_msg(&mut buf, hdr, m).unwrap();
        peer.send_to(&buf, to).unwrap();
    };
    let state = |to, yaw: f32| {
        send(to, &MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA { autopilot: mav::MavAutopilot::MAV_AUTOPILOT_PX4, ..Default::default() }));
        send(to, &MavMessage::ATTITUDE(mav::ATTITUDE_DATA { time_boot_ms: ms(), roll: 0.02, pitch: -0.03, yaw, ..Default::default() }));
        send(
            to,
            &MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms(),
                x: 3.0,
                y: 4.0,
                z: -40.0,
                ..Default::default()
            }),
        );
        send(
            to,
            &MavMessage::DISTANCE_SENSOR(mav::DISTANCE_SENSOR_DATA {
                time_boot_ms: ms(),
                min_distance: 20,
                max_distance: 10000,
                current_distance: 4002,
                orientation: mav::MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
                ..Default::default()
            }),
        );
    };
    // Learn land's address from its HEARTBEAT, then stream the state while reading.
    let mut buf = [0u8; 2048];
    let mut got = Vec::new();
    let mut pump = |land_at: &mut Option<std::net::SocketAddr>, got: &mut Vec<MavMessage>| {
        if let Ok((n, from)) = peer.recv_from(&mut buf) {
            *land_at = Some(from);
            let mut r = MavlinkReader::new(&buf[..n]);
            while let Ok((_, m)) = r.read_any_message::<MavMessage>() {
                got.push(m);
            }
        }
    };
    while land_at.is_none() && t0.elapsed() < Duration::from_secs(3) {
        pump(&mut land_at, &mut got);
    }
    let to = land_at.expect("land's HEARTBEAT");
    assert!(got.iter().any(|m| matches!(m, MavMessage::HEARTBEAT(h) if h.mavtype == mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER)));
    // Garbage first: ignored, counted.
    for k in 0..200u32 {
        let junk: Vec<u8> = (0..(k % 270 + 1)).map(|i| ((i * 7919 + k * 31) % 251) as u8 | if i == 0 { 0xFD } else { 0 }).collect();
        peer.send_to(&junk, to).unwrap();
    }
    for _ in 0..10 {
        state(to, 1.2);
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(50));
    out.wait_for_state(Duration::from_secs(2)).unwrap();
    assert!(out.link().heard().stats.malformed_bytes() > 0);
    let (frame, pose) = out.begin();
    let pose = pose.expect("a pose from the state");
    assert!((pose.altitude_m - 40.02 * 0.02f32.cos() * 0.03f32.cos()).abs() < 0.05, "{pose:?}");
    let site = Site {
        x: 100.0,
        y: 80.0,
        radius_m: Some(3.0),
        angle_x: Some(-0.1),
        angle_y: Some(0.05),
        distance_m: Some(40.3),
        position_m: Some([-4.0, 2.0, 40.0]),
        track: Some(7),
        ..Default::default()
    };
    let sites = Sites { sites: vec![site], status: FrameStatus::Confirmed, diagnosis: Diagnosis::default() };
    let o = out.end(frame.clone(), &sites);
    let sent = o.sent.expect("a target");
    assert_eq!(sent, landing_target(&site, &o.state.unwrap(), &Mount::NADIR, Autopilot::Px4).unwrap());
    // It arrives with the same fields (and extensions).
    let until = Instant::now() + Duration::from_secs(1);
    while Instant::now() < until && !got.iter().any(|m| matches!(m, MavMessage::LANDING_TARGET(_))) {
        pump(&mut land_at, &mut got);
    }
    let lt = got
        .iter()
        .find_map(|m| if let MavMessage::LANDING_TARGET(t) = m { Some(t.clone()) } else { None })
        .expect("LANDING_TARGET on the wire");
    assert_eq!((lt.time_usec, lt.x, lt.y, lt.z, lt.target_num), (sent.time_usec, sent.x, sent.y, sent.z, 7));
    assert_eq!((lt.frame, lt.position_valid.as_bool()), (mav::MavFrame::MAV_FRAME_LOCAL_NED, true));
    // Not confirmed, out of domain: nothing.
    let (f2, _) = out.begin();
    assert!(out.end(f2, &Sites { status: FrameStatus::Candidate, ..sites.clone() }).sent.is_none());
    let (f3, _) = out.begin();
    assert!(out
        .end(f3, &Sites { sites: vec![], status: FrameStatus::OutOfDomain, ..sites.clone() })
        .why
        .unwrap()
        .text()
        .contains("out of domain"));
    // The state stops: stale after state_max_age, and the frame says so.
    std::thread::sleep(Duration::from_millis(300));
    let (f4, pose) = out.begin();
    assert!(pose.is_none());
    let o = out.end(f4, &sites);
    assert!(o.sent.is_none() && o.why.unwrap().text().contains("no vehicle state (attitude stale)"));
    // A frame held longer than max_age is not sent either.
    state(to, 1.2);
    std::thread::sleep(Duration::from_millis(30));
    let (f5, pose) = out.begin();
    assert!(pose.is_some());
    std::thread::sleep(Duration::from_millis(550));
    state(to, 1.2);
    assert!(out.end(f5, &sites).why.unwrap().text().contains("frame too old"));
    // The state is good when a frame begins, and an absurd attitude arrives before its target is
    // ready (the link's reader runs beside inference): the state around the capture is absurd
    // now, and nothing goes out.
    state(to, 1.2);
    std::thread::sleep(Duration::from_millis(30));
    let (f6, pose) = out.begin();
    assert!(pose.is_some());
    send(to, &MavMessage::ATTITUDE(mav::ATTITUDE_DATA { time_boot_ms: ms(), roll: 0.02, pitch: 3.0, yaw: 1.2, ..Default::default() }));
    std::thread::sleep(Duration::from_millis(30));
    let o = out.end(f6, &sites);
    let why = o.why.map(|w| w.text());
    assert!(o.sent.is_none() && why.as_deref() == Some("no vehicle state (attitude bad, heard after the capture)"), "{why:?}");
    assert!(out.summary().contains("1 LANDING_TARGET sent for 6 frame(s)"), "{}", out.summary());
}

/// suav_landing_target's misuse: a status with a message, zeroed fields, no crash.
#[test]
fn the_c_entry_point_refuses_misuse() {
    use safeuav::capi::landing::suav_site;
    use safeuav::capi::mavlink::*;
    use safeuav::capi::{suav_last_error, suav_status};
    let err = || unsafe { std::ffi::CStr::from_ptr(suav_last_error()) }.to_string_lossy().into_owned();
    let site = suav_site {
        x: 10.0,
        y: 10.0,
        radius_m: 2.0,
        angle_x: 0.1,
        angle_y: -0.1,
        distance_m: 30.3,
        position_m: [3.0, -3.0, 30.0],
        track: 5,
        ..Default::default()
    };
    let state = suav_vehicle_state { time_usec: 9, roll: 0.0, pitch: 0.0, yaw: 0.0, position_ned_m: [0.0, 0.0, -30.0], height_m: 30.0 };
    let mut out = suav_landing_target_fields::default();
    let mut why = -1;
    unsafe {
        assert_eq!(suav_landing_target(&site, &state, std::ptr::null(), 0, &mut out, &mut why), suav_status::SUAV_OK);
        assert_eq!((out.frame, out.position_valid, out.target_num, why), (1, 1, 5, 0));
        assert_eq!(
            suav_landing_target(std::ptr::null(), &state, std::ptr::null(), 0, &mut out, &mut why),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        assert!(err().contains("site is null") && out.frame == 0);
        assert_eq!(
            suav_landing_target(&site, &state, std::ptr::null(), 0, std::ptr::null_mut(), std::ptr::null_mut()),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        assert_eq!(suav_landing_target(&site, &state, std::ptr::null(), 2, &mut out, &mut why), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(err().contains("autopilot must be 0 (px4) or 1 (ardupilot), found 2"), "{}", err());
        let half = suav_vehicle_state { position_ned_m: [0.0, f32::NAN, 1.0], ..state };
        assert_eq!(suav_landing_target(&site, &half, std::ptr::null(), 0, &mut out, &mut why), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(err().contains("all finite or all NaN"), "{}", err());
        let upside_down = suav_vehicle_state { roll: std::f32::consts::PI, ..state };
        assert_eq!(
            suav_landing_target(&site, &upside_down, std::ptr::null(), 0, &mut out, &mut why),
            suav_status::SUAV_ERR_INVALID_ARGUMENT
        );
        assert_eq!(why, suav_target_refusal::SUAV_TARGET_NOT_BELOW as i32);
        let absurd = suav_vehicle_state { pitch: 2.0, ..state };
        assert_eq!(suav_landing_target(&site, &absurd, std::ptr::null(), 0, &mut out, &mut why), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert_eq!(why, suav_target_refusal::SUAV_TARGET_ABSURD as i32);
        let bad_mount = suav_mount { roll_deg: 0.0, pitch_deg: f32::NAN, yaw_deg: 0.0, offset_m: [0.0; 3] };
        assert_eq!(suav_landing_target(&site, &state, &bad_mount, 1, &mut out, &mut why), suav_status::SUAV_ERR_INVALID_ARGUMENT);
        assert!(err().contains("mount"), "{}", err());
        // ArduPilot needs no vehicle state: the body-FRD bearing.
        let nothing = suav_vehicle_state {
            roll: f32::NAN,
            pitch: f32::NAN,
            yaw: f32::NAN,
            position_ned_m: [f32::NAN; 3],
            height_m: f32::NAN,
            ..state
        };
        assert_eq!(suav_landing_target(&site, &nothing, std::ptr::null(), 1, &mut out, &mut why), suav_status::SUAV_OK);
        assert_eq!((out.frame, out.position_valid), (12, 1));
    }
}
