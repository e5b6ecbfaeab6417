"""A `safeuav synth` frame as a vehicle would fly it, and its ground truth (stdlib only).

Conventions are those of src/landing/geometry.rs and src/landing/mavlink.rs, written again here
from their definitions (not imported), so the peer test checks safeuav against an independent
computation:
- camera frame: x right, y down, z along the optical axis;
- the synth world: z up; tilt from nadir, heading anticlockwise from world x, roll about the optical
  axis (right' = cos r right + sin r down); read as east (x), north (y), up (z);
- local NED = (north, east, down) = (world y, world x, -world z);
- body FRD; ATTITUDE roll, pitch, yaw turn body into NED (z-y-x);
- the mount: at 0, 0, 0 the camera looks along body x with image right along body y; its roll,
  pitch, yaw turn it as an attitude does (0, -90, 0 looks straight down, image top to the nose).
"""

import json
import math
import os
import struct
from array import array


def mat_mul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


def apply(m, v):
    return [sum(m[i][k] * v[k] for k in range(3)) for i in range(3)]


def norm(v):
    return math.sqrt(sum(c * c for c in v))


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def add(a, b):
    return [a[i] + b[i] for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def euler_zyx(r, p, y):
    """v_ref = R v for a frame turned by roll r, pitch p, yaw y (radians)."""
    sr, cr, sp, cp, sy, cy = math.sin(r), math.cos(r), math.sin(p), math.cos(p), math.sin(y), math.cos(y)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def to_euler_zyx(m):
    """roll, pitch, yaw of a rotation (body to NED)."""
    pitch = -math.asin(max(-1.0, min(1.0, m[2][0])))
    return math.atan2(m[2][1], m[2][2]), pitch, math.atan2(m[1][0], m[0][0])


def mount_rotation(roll_deg, pitch_deg, yaw_deg):
    """Camera (right, down, forward) to body FRD."""
    zero = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    return mat_mul(euler_zyx(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg)), zero)


def camera_axes_world(tilt_deg, heading_deg, roll_deg):
    """Rows: the camera's right, down and forward in the world (geometry.rs Pose::rotation)."""
    t, h, r = math.radians(tilt_deg), math.radians(heading_deg), math.radians(roll_deg)
    forward = [math.sin(t) * math.cos(h), math.sin(t) * math.sin(h), -math.cos(t)]
    right = [math.sin(h), -math.cos(h), 0.0]
    down = cross(forward, right)
    c, s = math.cos(r), math.sin(r)
    return [[c * right[k] + s * down[k] for k in range(3)], [-s * right[k] + c * down[k] for k in range(3)], forward]


def world_to_ned(v):
    return [v[1], v[0], -v[2]]


def load_npy_f32(path):
    """A little-endian float32 2-D .npy (as synth writes depth): (height, width, values)."""
    with open(path, "rb") as f:
        data = f.read()
    if data[:6] != b"\x93NUMPY":
        raise ValueError(f"{path}: not a .npy file")
    major = data[6]
    if major == 1:
        (hlen,) = struct.unpack("<H", data[8:10])
        start = 10
    else:
        (hlen,) = struct.unpack("<I", data[8:12])
        start = 12
    header = data[start : start + hlen].decode("latin1")
    if "'<f4'" not in header or "'fortran_order': False" not in header:
        raise ValueError(f"{path}: expected C-order little-endian float32, found {header.strip()}")
    shape = header.split("'shape':")[1].split(")")[0].strip(" (")
    h, w = [int(s) for s in shape.split(",") if s.strip()]
    values = array("f")
    values.frombytes(data[start + hlen : start + hlen + 4 * h * w])
    return h, w, values


class Scene:
    """One synth frame: its camera, its depth, and the vehicle that carries the camera on `mount`."""

    def __init__(self, root, name, mount=(0.0, -90.0, 0.0), offset=(0.0, 0.0, 0.0)):
        self.root, self.name = root, name
        with open(os.path.join(root, "camera", name + ".json")) as f:
            self.cam = json.load(f)
        self.h, self.w, self.depth = load_npy_f32(os.path.join(root, "depth", name + ".npy"))
        self.rgb = os.path.join(root, "rgb", name + ".png")
        self.axes = camera_axes_world(self.cam["tilt_deg"], self.cam["heading_deg"], self.cam.get("roll_deg", 0.0))
        self.centre = list(self.cam["position"])
        self.mount = tuple(mount)
        self.offset = list(offset)
        # The camera's axes in NED as columns, and the vehicle's attitude that puts them there.
        r_nc = transpose([world_to_ned(a) for a in self.axes])
        self.r_bc = mount_rotation(*self.mount)
        self.r_nb = mat_mul(r_nc, transpose(self.r_bc))
        self.attitude = to_euler_zyx(self.r_nb)
        lever = apply(self.r_nb, self.offset)
        self.camera_ned = world_to_ned(self.centre)
        self.vehicle_ned = sub(self.camera_ned, lever)
        # Height of the vehicle's origin above the ground below the camera (flat ground assumed
        # there), and the slant range a downward rangefinder at the origin reads.
        self.vehicle_height = self.cam["altitude"] + lever[2]
        self.range_m = self.vehicle_height / self.r_nb[2][2]

    def camera_point(self, x, y):
        """The camera-frame point of continuous pixel (x, y), from the true depth of its pixel."""
        i = min(max(int(x), 0), self.w - 1)
        j = min(max(int(y), 0), self.h - 1)
        d = self.depth[j * self.w + i]
        c = self.cam
        return [(x - c["cx"]) / c["fx"] * d, (y - c["cy"]) / c["fy"] * d, d]

    def ned_of_camera_point(self, p):
        """A camera-frame point in local NED (the scene's world read as east, north, up)."""
        world = [self.centre[k] + sum(p[a] * self.axes[a][k] for a in range(3)) for k in range(3)]
        return world_to_ned(world)

    def body_of_camera_point(self, p):
        """A camera-frame point in body FRD from the camera."""
        return apply(self.r_bc, p)

    def flatness(self, tol=0.02):
        """Share of the pixels whose true point lies within tol x range of flat ground at the
        camera's altitude below it (what `land` assumes without a depth model)."""
        ground = self.centre[2] - self.cam["altitude"]
        good = total = 0
        for j in range(0, self.h, 4):
            for i in range(0, self.w, 4):
                p = self.camera_point(i + 0.5, j + 0.5)
                if p[2] >= 999.0:
                    continue
                total += 1
                world_z = self.centre[2] + sum(p[a] * self.axes[a][2] for a in range(3))
                good += abs(world_z - ground) <= tol * norm(p)
        return good / max(total, 1)
