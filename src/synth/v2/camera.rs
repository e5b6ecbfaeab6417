//! The v2 camera: a pinhole at any altitude, tilt (0 = nadir .. 90 = horizontal), heading and roll,
//! and the distribution views are drawn from.

use super::math::{cross, dot, norm, sub, V3};
use crate::synth::trace::Camera;
use crate::synth::world::Rng;
use serde::Serialize;

/// A camera pose relative to the ground below it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct View {
    /// Metres above the terrain below the camera.
    pub altitude: f64,
    /// Degrees between the optical axis and straight down (0 = nadir, 90 = horizontal).
    pub tilt_deg: f64,
    /// Degrees of the optical axis's ground direction, anticlockwise from the world's x axis.
    pub heading_deg: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Roll about the optical axis, degrees (see [`Camera::roll_deg`]).
    pub roll_deg: f64,
}

/// Log-uniform in [a, b).
fn log_range(rng: &mut Rng, a: f64, b: f64) -> f64 {
    (a.ln() + (b.ln() - a.ln()) * rng.f()).exp()
}

impl View {
    /// The view distribution of `safeuav synth` v2, drawn from `rng`:
    /// - altitude: 65 % log-uniform 20-120 m, 20 % log-uniform 15-300 m, 15 % log-uniform 100-300 m;
    /// - tilt: 12 % 0-10° (nadir), 58 % 15-60°, 20 % 55-80° (shallow, horizon and sky in view),
    ///   10 % 0-80°, each uniform;
    /// - heading uniform 0-360°; hfov uniform 50-90°; roll triangular on ±10° (mode 0).
    pub fn draw(rng: &mut Rng) -> View {
        let a = rng.f();
        let altitude = if a < 0.65 {
            log_range(rng, 20.0, 120.0)
        } else if a < 0.85 {
            log_range(rng, 15.0, 300.0)
        } else {
            log_range(rng, 100.0, 300.0)
        };
        let t = rng.f();
        let tilt_deg = if t < 0.12 {
            rng.range(0.0, 10.0)
        } else if t < 0.70 {
            rng.range(15.0, 60.0)
        } else if t < 0.90 {
            rng.range(55.0, 80.0)
        } else {
            rng.range(0.0, 80.0)
        };
        let heading_deg = rng.range(0.0, 360.0);
        let hfov_deg = rng.range(50.0, 90.0);
        let roll_deg = 10.0 * (rng.f() - rng.f());
        View { altitude, tilt_deg, heading_deg, hfov_deg, roll_deg }
    }
}

/// The camera of `view` at `position`, for frames of `height x width`.
pub fn posed(position: V3, (height, width): (usize, usize), view: &View) -> Camera {
    let (t, h, r) = (view.tilt_deg.to_radians(), view.heading_deg.to_radians(), view.roll_deg.to_radians());
    let forward = [t.sin() * h.cos(), t.sin() * h.sin(), -t.cos()];
    // The heading's right-hand side, horizontal (defined at nadir too).
    let right0 = [h.sin(), -h.cos(), 0.0];
    let down0 = cross(forward, right0);
    let right = norm([0, 1, 2].map(|k| r.cos() * right0[k] + r.sin() * down0[k]));
    let down = norm([0, 1, 2].map(|k| -r.sin() * right0[k] + r.cos() * down0[k]));
    let fx = width as f64 / 2.0 / (view.hfov_deg.to_radians() / 2.0).tan();
    Camera {
        fx,
        fy: fx,
        cx: width as f64 / 2.0,
        cy: height as f64 / 2.0,
        altitude: view.altitude,
        tilt_deg: view.tilt_deg,
        heading_deg: view.heading_deg,
        hfov_deg: view.hfov_deg,
        roll_deg: view.roll_deg,
        position,
        forward,
        right,
        down,
    }
}

/// The ray through a sub-pixel position (x, y in pixels from the top-left corner), not normalised:
/// its component along the optical axis is 1, so a hit at parameter `t` has depth `t`.
#[inline]
pub fn ray_at(cam: &Camera, x: f64, y: f64) -> V3 {
    let (u, v) = ((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy);
    [0, 1, 2].map(|k| cam.forward[k] + u * cam.right[k] + v * cam.down[k])
}

/// The camera's view frustum as four inward plane normals through its centre, widened by
/// `margin` (a fraction of the half-angles' tangents).
pub fn frustum(cam: &Camera, (height, width): (usize, usize), margin: f64) -> [V3; 4] {
    let tx = width as f64 / 2.0 / cam.fx * (1.0 + margin) + 0.02;
    let ty = height as f64 / 2.0 / cam.fy * (1.0 + margin) + 0.02;
    let (f, r, d) = (cam.forward, cam.right, cam.down);
    let p = |a: V3, s: f64, t: f64| [0, 1, 2].map(|k| s * a[k] + t * f[k]);
    [p(r, 1.0, tx), p(r, -1.0, tx), p(d, 1.0, ty), p(d, -1.0, ty)]
}

/// False when the box `lo..hi` lies wholly outside one plane of `planes` (through `apex`).
pub fn box_visible(planes: &[V3; 4], apex: V3, lo: V3, hi: V3) -> bool {
    planes.iter().all(|n| {
        // The box corner furthest along n.
        let c = [0, 1, 2].map(|k| if n[k] >= 0.0 { hi[k] } else { lo[k] });
        dot(*n, sub(c, apex)) >= 0.0
    })
}
