#!/usr/bin/env python3
"""A pymavlink autopilot for `safeuav land --mavlink`, on 127.0.0.1 only.

It renders a `safeuav synth` scene (or reuses one), flies a vehicle over it: HEARTBEAT,
ATTITUDE, LOCAL_POSITION_NED, DISTANCE_SENSOR at the attitude and height that put the mounted camera
exactly at the frame's camera, and TIMESYNC (its own requests, and answers to safeuav's) - then runs
`safeuav land --mavlink` on copies of the frame and checks what comes back:

- HEARTBEAT: MAVLink 2, MAV_TYPE_ONBOARD_CONTROLLER, the configured ids, about 1 Hz;
- every LANDING_TARGET is one frame whose first site was confirmed (land's JSON says which), and no
  frame without a confirmed site sent one;
- PX4: MAV_FRAME_LOCAL_NED, position_valid 1, x/y/z the site's true ground point (from the scene's
  depth) within 5 % of the distance; distance = |target - camera|;
- ArduPilot: MAV_FRAME_BODY_FRD, angle_x/angle_y the true bearing in body FRD (signs and
  magnitudes), (-tan angle_y, tan angle_x, 1) along x/y/z, distance = |x, y, z|;
- both: type VISION_OTHER, target_num the track id, size the clearance disc's angular diameter;
  time_usec increasing and, through the offset this peer measured with TIMESYNC (PX4's formula),
  the frame's capture time: before the message's arrival by land's own latency figure;
- bad input: absurd attitudes and heights (NaN, pitch beyond 90 degrees, a range beyond the
  sensor's maximum), a foreign system's messages and a flood of malformed bytes: no target from
  a frame captured then, a STATUSTEXT "no vehicle state", land still running, its memory bounded;
- after the state stops: nothing captured later than the state's maximum age is sent, and a
  STATUSTEXT says "no vehicle state".

Prints one line per check and "N passed, M failed"; exits 1 on any failure.
usage: peer.py --autopilot px4|ardupilot [--transport udpout|udpin|tcpout] [--safeuav BIN] [--model M]
"""

import argparse
import json
import math
import os
import random
import shutil
import socket
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav2  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import scene as sc  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
STATE_HZ = 50.0
MAX_AGE_MS = 500  # land's --max-age-ms (--max-age-ms here: a slow, unoptimised build needs more)
STATE_MAX_AGE_MS = 250
OFFSET = [0.1, 0.0, 0.05]  # the camera's lever arm in body FRD, metres


def free_port(kind):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def make_scene(args, root):
    if not os.path.exists(os.path.join(root, "dataset.json")):
        run([args.safeuav, "synth", "--out", root, "--count", str(args.scenes), "--split", "test", "--seed", str(args.seed)])
    return sorted(n[:-5] for n in os.listdir(os.path.join(root, "camera")))


def pick_frame(args, root, names, work):
    """A frame whose confirmed site lies where flat ground below the camera puts it (what `land`
    assumes without a depth model), so that the 5 % check measures the link and its geometry."""
    cands = []
    for n in names:
        s = sc.Scene(root, n)
        c = s.cam
        if 20 <= c["altitude"] <= 150 and c["tilt_deg"] <= 50:
            cands.append((-s.flatness(), n))
    for _, n in sorted(cands)[:6]:
        d = os.path.join(work, "pick-" + n)
        os.makedirs(os.path.join(d, "camera"), exist_ok=True)
        frames = []
        for k in range(3):
            shutil.copy(os.path.join(root, "rgb", n + ".png"), os.path.join(d, f"f{k}.png"))
            shutil.copy(os.path.join(root, "camera", n + ".json"), os.path.join(d, "camera", f"f{k}.json"))
            frames.append(os.path.join(d, f"f{k}.png"))
        out = os.path.join(d, "land.jsonl")
        run([args.safeuav, "land", "--model", args.model, "--backend", "cpu", "--camera", os.path.join(d, "camera"), "--json", out] + frames)
        last = [json.loads(line) for line in open(out)][-1]
        if last["status"] != "confirmed" or not last["sites"][0]["distance_m"]:
            continue
        site = last["sites"][0]
        true = sc.norm(sc.Scene(root, n).camera_point(site["x"], site["y"]))
        err = abs(site["distance_m"] - true) / true
        if err <= 0.02:
            return n, err
    raise SystemExit("no synth frame with a confirmed site on flat ground: try another --seed")


class Peer:
    """The autopilot's side of the link."""

    def __init__(self, conn, autopilot):
        self.conn = conn
        self.autopilot = autopilot
        self.t0 = time.monotonic_ns()
        self.pending = {}
        self.sync = []  # (rtt_ns, offset_ns = peer - land)
        self.heartbeats = []
        self.targets = []
        self.texts = []
        self.answered = 0
        self.other = 0

    def now_ns(self):
        return time.monotonic_ns() - self.t0 + 1_000_000_000

    def boot_ms(self):
        return self.now_ns() // 1_000_000

    def handle(self, m):
        t = m.get_type()
        now = self.now_ns()
        if t == "HEARTBEAT":
            self.heartbeats.append((now, m.type, m.autopilot, m.get_srcSystem(), m.get_srcComponent(), m.get_msgbuf()[0]))
        elif t == "TIMESYNC":
            if m.tc1 == 0:
                self.conn.mav.timesync_send(now, m.ts1)
                self.answered += 1
            elif m.ts1 in self.pending:
                del self.pending[m.ts1]
                # PX4's Timesync::update: offset = (ts1 + now - 2 tc1) / 2, local minus remote.
                self.sync.append((now - m.ts1, (m.ts1 + now - 2 * m.tc1) // 2))
        elif t == "LANDING_TARGET":
            f = {k: getattr(m, k) for k in ("time_usec", "target_num", "frame", "angle_x", "angle_y", "distance", "size_x", "size_y", "x", "y", "z", "q", "type", "position_valid")}
            self.targets.append((now, f, m.get_msgbuf()[0]))
        elif t == "STATUSTEXT":
            self.texts.append((now, m.text if isinstance(m.text, str) else m.text.decode(errors="replace"), m.severity))
        elif t != "BAD_DATA":
            self.other += 1

    def request_sync(self):
        ts1 = self.now_ns()
        self.pending[ts1] = True
        if len(self.pending) > 64:
            self.pending.pop(next(iter(self.pending)))
        self.conn.mav.timesync_send(0, ts1)

    def offset_ns(self):
        return min(self.sync)[1] if self.sync else None


def garbage(rng):
    """Bytes that are not MAVLink, and MAVLink 2 frames with a wrong checksum."""
    kind = rng.randrange(3)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280)))
    n = rng.randrange(0, 256)
    head = bytes([0xFD, n, 0, 0, rng.randrange(256), 1, 1]) + (30).to_bytes(3, "little")
    body = bytes(rng.randrange(256) for _ in range(n if kind == 1 else rng.randrange(0, n + 1)))
    return head + body + bytes([rng.randrange(256), rng.randrange(256)])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--autopilot", choices=["px4", "ardupilot"], required=True)
    ap.add_argument("--transport", choices=["udpout", "udpin", "tcpout"], default="udpout", help="land's side of the link")
    ap.add_argument("--port", type=int, default=0, help="0: a free port")
    ap.add_argument("--safeuav", default=os.path.join(ROOT, "target", "release", "safeuav"))
    ap.add_argument("--model", default=os.path.join(ROOT, "weights", "small-hvo.safetensors"))
    ap.add_argument("--work", default=os.path.join(ROOT, "target", "mavlink-peer"))
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    # Enough for every phase at land's pace on an idle 2-core CPU (about 40 ms a frame: the
    # phases take about 3 s); a slower land just takes longer.
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--max-age-ms", type=int, default=MAX_AGE_MS, help="land's --max-age-ms")
    ap.add_argument("--video", action="store_true",
                    help="feed land the frames as an MJPEG AVI through --video (a binary built with the video feature; needs gst-launch-1.0)")
    args = ap.parse_args()
    os.makedirs(args.work, exist_ok=True)
    scene_root = os.path.join(args.work, f"scene-{args.seed}")
    names = make_scene(args, scene_root)
    name, flat_err = pick_frame(args, scene_root, names, args.work)

    cam = json.load(open(os.path.join(scene_root, "camera", name + ".json")))
    mount = (0.0, float(round(-90 + cam["tilt_deg"]) + 3), 0.0)
    s = sc.Scene(scene_root, name, mount=mount, offset=OFFSET)
    run_dir = os.path.join(args.work, f"run-{args.autopilot}-{args.transport}")
    shutil.rmtree(run_dir, ignore_errors=True)
    os.makedirs(run_dir)
    frames = []
    for k in range(args.frames):
        p = os.path.join(run_dir, f"f{k:03d}.png")
        shutil.copy(s.rgb, p)
        frames.append(p)
    source = frames
    if args.video:
        # The same frames as a recorded clip: land --video decodes them (every frame of a file).
        clip = os.path.join(run_dir, "clip.avi")
        run(["gst-launch-1.0", "-q", "multifilesrc", f"location={run_dir}/f%03d.png", "index=0", f"stop-index={args.frames - 1}",
             "caps=image/png,framerate=30/1", "!", "pngdec", "!", "videoconvert", "!", "jpegenc", "quality=95", "!", "avimux", "!",
             "filesink", f"location={clip}"])
        source = ["--video", clip]
    intrinsics = os.path.join(run_dir, "intrinsics.json")
    json.dump({k: cam[k] for k in ("fx", "fy", "cx", "cy")}, open(intrinsics, "w"))
    mount_file = os.path.join(run_dir, "mount.json")
    json.dump({"roll_deg": mount[0], "pitch_deg": mount[1], "yaw_deg": mount[2], "offset_m": OFFSET}, open(mount_file, "w"))
    att = [math.degrees(a) for a in s.attitude]
    print(f"scene {name}: altitude {cam['altitude']:.1f} m, tilt {cam['tilt_deg']:.1f}, heading {cam['heading_deg']:.1f}, roll {cam.get('roll_deg', 0):.1f} deg; "
          f"flat-ground error at the site {100 * flat_err:.2f} %; mount {mount}; vehicle roll {att[0]:.1f} pitch {att[1]:.1f} yaw {att[2]:.1f} deg, "
          f"range {s.range_m:.2f} m")

    port = args.port or free_port(socket.SOCK_STREAM if args.transport == "tcpout" else socket.SOCK_DGRAM)
    peer_addr = {"udpout": f"udpin:127.0.0.1:{port}", "udpin": f"udpout:127.0.0.1:{port}", "tcpout": f"tcpin:127.0.0.1:{port}"}[args.transport]
    conn = mavutil.mavlink_connection(peer_addr, source_system=1, source_component=1, dialect="common")
    peer = Peer(conn, args.autopilot)
    out_json = os.path.join(run_dir, "land.jsonl")
    cmd = [args.safeuav, "land", "--model", args.model, "--backend", "cpu", "--camera", intrinsics, "--mavlink", f"{args.transport}:127.0.0.1:{port}",
           "--autopilot", args.autopilot, "--mount", mount_file, "--json", out_json, "--wait-state", "10",
           "--max-age-ms", str(args.max_age_ms), "--state-max-age-ms", str(STATE_MAX_AGE_MS)] + source
    print("$ " + " ".join(cmd[:20]) + f" ... ({len(frames)} frames{', as an MJPEG AVI' if args.video else ''})")
    err_path = os.path.join(run_dir, "land.stderr")
    land = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(err_path, "w"))

    rng = random.Random(7)
    foreign = mav2.MAVLink(None, srcSystem=77, srcComponent=1)
    ap_type = mavutil.mavlink.MAV_AUTOPILOT_PX4 if args.autopilot == "px4" else mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    phase, phase_start, phase_targets = "good1", peer.now_ns(), 0
    windows = {}
    next_state = next_beat = next_sync = 0
    rss = {}
    ended = None
    while True:
        m = conn.recv_match(blocking=True, timeout=0.002)
        while m is not None:
            peer.handle(m)
            m = conn.recv_match(blocking=False)
        now = peer.now_ns()
        got = len(peer.targets) - phase_targets
        nxt = None
        if phase == "good1" and got >= 3:
            nxt = "absurd"
        # Longer than land's 1 s between STATUSTEXTs: one can always go out within the window,
        # however soon after the last one it began (a fast land reaches it within 0.3 s).
        elif phase == "absurd" and now - phase_start >= 1_300_000_000:
            nxt = "good2"
        elif phase == "good2" and got >= 2:
            nxt = "flood"
        elif phase == "flood" and now - phase_start >= 600_000_000:
            nxt = "good3"
        elif phase == "good3" and got >= 2:
            nxt = "stopped"
        if nxt:
            windows[phase] = (phase_start, now)
            if nxt == "flood" or phase == "flood":
                rss[nxt] = rss_kb(land.pid)
            phase, phase_start, phase_targets = nxt, now, len(peer.targets)
        if now >= next_beat:
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR, ap_type, 0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
            next_beat = now + 1_000_000_000
        if now >= next_sync:
            peer.request_sync()
            next_sync = now + 100_000_000
        if now >= next_state and phase != "stopped":
            if phase == "absurd" and "first_bad" not in windows:
                windows["first_bad"] = (now, now)
            send_state(conn, peer, s, phase, rng)
            next_state = now + int(1e9 / STATE_HZ)
        if phase == "flood":
            for _ in range(40):
                conn.write(garbage(rng))
            conn.write(foreign.attitude_encode(peer.boot_ms(), float("nan"), 3.0, 9.0, 0, 0, 0).pack(foreign))
        if ended is None and land.poll() is not None:
            ended = now
        if ended is not None and now - ended > 300_000_000:
            break
    windows[phase] = (phase_start, peer.now_ns())
    conn.close()
    stderr = open(err_path).read()
    lines = [json.loads(line) for line in open(out_json)] if os.path.exists(out_json) else []
    ok = check(args, peer, s, lines, windows, land.returncode, stderr, rss)
    sys.exit(0 if ok else 1)


def rss_kb(pid):
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def send_state(conn, peer, s, phase, rng):
    t = peer.boot_ms()
    r, p, y = s.attitude
    n, e, d = s.vehicle_ned
    rng_cm = int(round(s.range_m * 100))
    if phase == "absurd":
        # Each kind of nonsense in turn: no true pose can be made from any of it.
        # (A good attitude goes with an absurd range, and the other way round.)
        k = rng.randrange(6)
        r, p, y = [(float("nan"), p, y), (r, 3.0, y), (9.0, p, y), (r, p, float("inf")), (r, p, y), (r, p, y)][k]
        rng_cm = [rng_cm, rng_cm, rng_cm, rng_cm, 65000, 0][k]
    conn.mav.attitude_send(t, r, p, y, 0.0, 0.0, 0.0)
    conn.mav.local_position_ned_send(t, n, e, d, 0.0, 0.0, 0.0)
    conn.mav.distance_sensor_send(t, 20, 60000, rng_cm, mavutil.mavlink.MAV_DISTANCE_SENSOR_LASER, 0, mavutil.mavlink.MAV_SENSOR_ROTATION_PITCH_270, 0)


class Checks:
    def __init__(self):
        self.passed = self.failed = 0

    def __call__(self, ok, what):
        print(("PASS " if ok else "FAIL ") + what)
        if ok:
            self.passed += 1
        else:
            self.failed += 1
        return ok


def check(args, peer, s, lines, windows, rc, stderr, rss):
    c = Checks()
    c(rc == 0, f"land exited {rc}" + ("" if rc == 0 else ": " + stderr.strip().splitlines()[-1] if stderr.strip() else ""))
    c(len(lines) == args.frames, f"land wrote {len(lines)} JSON line(s) for {args.frames} frame(s)")
    summary = [ln for ln in stderr.splitlines() if ln.startswith("mavlink ")]
    print("land: " + (summary[-1] if summary else "(no summary)"))

    hb = peer.heartbeats
    c(len(hb) >= 1 and all(h[1] == 18 and h[3] == 1 and h[4] == 191 and h[5] == 0xFD for h in hb),
      f"{len(hb)} HEARTBEAT(s): MAVLink 2, MAV_TYPE_ONBOARD_CONTROLLER, system 1 component 191")
    gaps = [(b[0] - a[0]) / 1e9 for a, b in zip(hb, hb[1:])]
    c(not gaps or all(0.8 <= g <= 1.3 for g in gaps), "HEARTBEAT at 1 Hz: gaps " + ", ".join(f"{g:.2f}" for g in gaps) + " s")

    by_time = {ln["mavlink"]["time_usec"]: ln for ln in lines if ln.get("mavlink")}
    sent_lines = [ln for ln in lines if ln.get("mavlink", {}).get("sent")]
    c(len(peer.targets) == len(sent_lines) and len(sent_lines) > 0, f"{len(peer.targets)} LANDING_TARGET received, {len(sent_lines)} frame(s) say they sent one")
    c(all(ln["status"] == "confirmed" for ln in sent_lines), "only frames whose first site is confirmed sent one")
    unconfirmed = [ln for ln in lines if ln["status"] != "confirmed"]
    c(len(unconfirmed) > 0 and all(not ln["mavlink"]["sent"] for ln in unconfirmed),
      f"{len(unconfirmed)} frame(s) without a confirmed site sent nothing (reasons: {sorted(set(ln['mavlink']['reason'] for ln in unconfirmed))})")
    c(all(m[2] == 0xFD for m in peer.targets), "LANDING_TARGET in MAVLink 2 framing (the extension fields arrive)")

    offset = peer.offset_ns()
    c(offset is not None, f"TIMESYNC: {len(peer.sync)} answer(s) from land, least round trip {min(peer.sync)[0] / 1e6:.2f} ms" if peer.sync else "TIMESYNC: land answered none")
    stamps = [int(x) for x in __import__("re").findall(r"(\d+) state stamps on the autopilot's clock", stderr)]
    c(peer.answered > 0 and stamps and stamps[0] > 0, f"land asked TIMESYNC {peer.answered} time(s) and stamped {stamps[0] if stamps else 0} state sample(s) on this peer's clock")

    pos_err, ang_err, lat_err = [], [], []
    times = []
    fields_ok = matched = True
    for arrival, f, _ in peer.targets:
        ln = by_time.get(f["time_usec"])
        if ln is None or not ln["mavlink"]["sent"]:
            matched = False
            continue
        site = ln["sites"][0]
        times.append(f["time_usec"])
        p_true = s.camera_point(site["x"], site["y"])
        d_true = sc.norm(p_true)
        size = 2 * math.atan(site["radius_m"] / site["distance_m"])
        fields_ok &= f["type"] == 3 and f["target_num"] == site["track"] % 256 and abs(f["size_x"] - size) <= 1e-4 and abs(f["size_y"] - size) <= 1e-4
        fields_ok &= abs(f["distance"] - site["distance_m"]) <= 1e-3 * site["distance_m"] and list(f["q"]) == [1.0, 0.0, 0.0, 0.0]
        if args.autopilot == "px4":
            fields_ok &= f["frame"] == 1 and f["position_valid"] == 1
            xyz = [f["x"], f["y"], f["z"]]
            pos_err.append(sc.norm(sc.sub(xyz, s.ned_of_camera_point(p_true))) / d_true)
            fields_ok &= abs(sc.norm(sc.sub(xyz, s.camera_ned)) - f["distance"]) <= 1e-3 * f["distance"]
        else:
            fields_ok &= f["frame"] == 12 and f["position_valid"] == 1
            b = s.body_of_camera_point(p_true)
            true_ax, true_ay = math.atan2(b[1], b[2]), math.atan2(-b[0], b[2])
            signs = all((abs(t) < 0.01) or (t > 0) == (v > 0) for t, v in ((true_ax, f["angle_x"]), (true_ay, f["angle_y"])))
            ang_err.append(max(abs(true_ax - f["angle_x"]), abs(true_ay - f["angle_y"])) + (0 if signs else 10))
            xyz = [f["x"], f["y"], f["z"]]
            rebuilt = [-math.tan(f["angle_y"]), math.tan(f["angle_x"]), 1.0]
            unit = [v / sc.norm(rebuilt) for v in rebuilt]
            fields_ok &= all(abs(unit[k] - xyz[k] / f["distance"]) <= 1e-4 for k in range(3))
            fields_ok &= abs(sc.norm(xyz) - f["distance"]) <= 1e-4 * f["distance"]
            pos_err.append(sc.norm(sc.sub(xyz, b)) / d_true)
        if offset is not None:
            capture = f["time_usec"] * 1000 + offset
            lat_err.append((arrival - capture) / 1e6 - ln["mavlink"]["latency_ms"])
            fields_ok &= capture <= arrival + 2_000_000 and arrival - capture <= (args.max_age_ms + 50) * 1_000_000
    c(matched, "each LANDING_TARGET is one frame of land's JSON (by time_usec)")
    frame_name = "MAV_FRAME_LOCAL_NED" if args.autopilot == "px4" else "MAV_FRAME_BODY_FRD"
    c(fields_ok, f"fields: {frame_name}, position_valid 1, VISION_OTHER, target_num = track, size = 2 atan(radius / distance), distance = |x, y, z|" +
      (" from the camera" if args.autopilot == "px4" else ""))
    if pos_err:
        what = "local-NED target vs the site's true ground point" if args.autopilot == "px4" else "body-FRD x/y/z vs the true point"
        c(max(pos_err) <= 0.05, f"{what}: error max {100 * max(pos_err):.2f} % of the distance (limit 5 %)")
    if ang_err:
        f0 = peer.targets[0][1]
        c(max(ang_err) <= 2e-3, f"ArduPilot angles vs the true body-FRD bearing: signs agree, error max {math.degrees(max(ang_err)):.4f} deg "
          f"(first: angle_x {math.degrees(f0['angle_x']):.2f}, angle_y {math.degrees(f0['angle_y']):.2f} deg)")
    c(len(times) > 1 and all(b > a for a, b in zip(times, times[1:])), "time_usec increases")
    if lat_err:
        # The arrival is stamped when this loop gets to it (it also floods and streams): within 30 ms.
        lat = sorted(abs(e) for e in lat_err)
        c(lat[-1] <= 30.0, f"time_usec + TIMESYNC offset = capture time on this peer's clock: arrival - capture = land's own latency figure, "
          f"within {lat[len(lat) // 2]:.2f} ms median, {lat[-1]:.2f} ms max")

    def captured_in(w):
        if offset is None:
            return []
        return [f for _, f, _ in peer.targets if w[0] + 1_000_000 < f["time_usec"] * 1000 + offset <= w[1]]

    if "absurd" in windows:
        # From the first absurd sample sent (until then land's last sample was a good one).
        w = (windows["first_bad"][0], windows["absurd"][1])
        bad = captured_in(w)
        texts = [t for t in peer.texts if w[0] <= t[0] and "no vehicle state" in t[1]]
        c(not bad, f"absurd attitudes and ranges for {(w[1] - w[0]) / 1e9:.1f} s: no target from a frame captured then ({len(bad)} sent)")
        c(len(texts) > 0, "STATUSTEXT during absurd state: " + (texts[0][1] if texts else "none"))
        reasons = sorted(set(str(ln["mavlink"]["reason"] or "sent") for ln in lines if ln.get("mavlink") and offset is not None and w[0] + 1e6 < ln["mavlink"]["time_usec"] * 1000 + offset <= w[1]))
        print(f"     frames captured during it said: {reasons}")
    if "flood" in windows:
        w = windows["flood"]
        grown = (rss.get("good3") or 0) - (rss.get("flood") or 0)
        mal = [int(x) for x in __import__("re").findall(r"malformed (\d+) byte", stderr)]
        c(rc == 0 and mal and mal[0] > 0, f"malformed flood for {(w[1] - w[0]) / 1e9:.1f} s (and a foreign system's absurd ATTITUDE): land kept running, counted {mal[0] if mal else 0} malformed byte(s)")
        c(rss.get("flood") is not None and grown <= 64 * 1024, f"memory bounded: RSS {rss.get('flood')} kB before the flood, {rss.get('good3')} kB after")
        c(any(arr > w[1] for arr, _, _ in peer.targets), "targets resumed after the flood")
    if "stopped" in windows:
        w = windows["stopped"]
        limit = w[0] + (STATE_MAX_AGE_MS + 5) * 1_000_000
        late = [f for _, f, _ in peer.targets if offset is not None and f["time_usec"] * 1000 + offset > limit]
        after = [ln for ln in lines if ln.get("mavlink") and offset is not None and ln["mavlink"]["time_usec"] * 1000 + offset > limit]
        c(not late, f"state stopped: no target from a frame captured more than {STATE_MAX_AGE_MS} ms later ({len(late)} sent)")
        c(len(after) >= 3 and all("no vehicle state" in (ln["mavlink"]["reason"] or "") for ln in after),
          f"{len(after)} frame(s) after it: " + (after[0]["mavlink"]["reason"] if after else "none (raise --frames)"))
        texts = [t for t in peer.texts if t[0] > w[0] and "no vehicle state" in t[1]]
        c(len(texts) > 0, "STATUSTEXT after the state stopped: " + (texts[0][1] if texts else "none"))
    else:
        c(False, f"the run ended in phase {[k for k in windows if k != 'first_bad'][-1]}: land had too few frames (raise --frames)")
    gaps = [(b[0] - a[0]) / 1e9 for a, b in zip(peer.texts, peer.texts[1:])]
    c(len(peer.texts) > 0 and all(g >= 0.95 for g in gaps), f"{len(peer.texts)} STATUSTEXT, at most one a second: " + "; ".join(sorted(set(t[1] for t in peer.texts))))
    print(f"{c.passed} passed, {c.failed} failed")
    return c.failed == 0


if __name__ == "__main__":
    main()
