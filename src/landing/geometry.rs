//! Camera geometry: rays, the ground plane a pose implies, the homography a pair of poses
//! implies, and small 3-vector / 3x3 helpers.
//!
//! Conventions (those of `safeuav synth`): pixel `(x, y)` covers `[x, x + 1) x [y, y + 1)`, so its
//! centre is `(x + 0.5, y + 0.5)`; the camera frame has x right, y down (image rows), z along the
//! optical axis; the world has z up; tilt is the angle between the optical axis and straight down,
//! heading the ground direction of the optical axis, anticlockwise from the world's x axis; no roll.

use super::{Intrinsics, Pose};

/// A 3-vector.
pub type V3 = [f64; 3];
/// A 3x3 matrix, rows first.
pub type M3 = [[f64; 3]; 3];

/// Dot product.
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product.
pub fn cross(a: V3, b: V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// a - b.
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Euclidean length.
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}

/// Matrix product.
pub fn mul(a: &M3, b: &M3) -> M3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// Matrix times vector.
pub fn apply(m: &M3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// The inverse, or None when (nearly) singular.
pub fn inverse(m: &M3) -> Option<M3> {
    let c = [cross(m[1], m[2]), cross(m[2], m[0]), cross(m[0], m[1])];
    let det = dot(m[0], c[0]);
    if !det.is_finite() || det.abs() < 1e-12 * (norm(m[0]) * norm(m[1]) * norm(m[2])).max(1e-300) {
        return None;
    }
    Some([
        [c[0][0] / det, c[1][0] / det, c[2][0] / det],
        [c[0][1] / det, c[1][1] / det, c[2][1] / det],
        [c[0][2] / det, c[1][2] / det, c[2][2] / det],
    ])
}

impl Intrinsics {
    /// The ray through the centre of pixel (x, y), scaled to z = 1.
    pub fn ray(&self, x: f64, y: f64) -> V3 {
        [(x + 0.5 - self.cx as f64) / self.fx as f64, (y + 0.5 - self.cy as f64) / self.fy as f64, 1.0]
    }

    /// `K`: camera-frame directions to continuous pixel coordinates.
    pub fn matrix(&self) -> M3 {
        [[self.fx as f64, 0.0, self.cx as f64], [0.0, self.fy as f64, self.cy as f64], [0.0, 0.0, 1.0]]
    }
}

impl Pose {
    /// World-to-camera rotation: its rows are the camera's right, down and forward axes in the world.
    pub fn rotation(&self) -> M3 {
        let (t, h) = ((self.tilt_deg as f64).to_radians(), (self.heading_deg as f64).to_radians());
        let forward = [t.sin() * h.cos(), t.sin() * h.sin(), -t.cos()];
        // forward x up, normalised; written out so that a nadir camera (t = 0) keeps its heading.
        let right = [h.sin(), -h.cos(), 0.0];
        let down = cross(forward, right);
        let r = (self.roll_deg as f64).to_radians();
        let (c, s) = (r.cos(), r.sin());
        let rolled_right = [0, 1, 2].map(|k| c * right[k] + s * down[k]);
        let rolled_down = [0, 1, 2].map(|k| -s * right[k] + c * down[k]);
        [rolled_right, rolled_down, forward]
    }

    /// World up in the camera frame.
    pub fn up(&self) -> V3 {
        let r = self.rotation();
        [r[0][2], r[1][2], r[2][2]]
    }
}

/// Where the ray through pixel (x, y) meets flat ground `altitude` metres below the camera: the
/// depth along the optical axis, or None when the ray does not go down (at or above the horizon).
pub fn plane_depth(k: &Intrinsics, up: V3, altitude: f64, x: f64, y: f64) -> Option<f64> {
    let d = k.ray(x, y);
    let down_speed = -dot(up, d);
    (down_speed > 1e-6).then(|| altitude / down_speed)
}

/// The homography taking continuous pixel coordinates of frame `a` to those of frame `b` for
/// points on flat ground (`position_m[2] - altitude_m` high), from both frames' poses.
pub fn ground_homography(ka: &Intrinsics, a: &Pose, kb: &Intrinsics, b: &Pose) -> Option<M3> {
    let to_ground = |k: &Intrinsics, p: &Pose| -> Option<M3> {
        let pos = p.position_m?;
        let c = [pos[0] as f64, pos[1] as f64, pos[2] as f64];
        let ground = c[2] - p.altitude_m as f64;
        let r = p.rotation();
        // A ground point (X, Y, ground) projects to K R ([X, Y, ground] - C) = K [r1 r2 t] [X Y 1].
        let t = apply(&r, sub([0.0, 0.0, ground], c));
        let m = [[r[0][0], r[0][1], t[0]], [r[1][0], r[1][1], t[1]], [r[2][0], r[2][1], t[2]]];
        Some(mul(&k.matrix(), &m))
    };
    let ga = to_ground(ka, a)?;
    let gb = to_ground(kb, b)?;
    Some(mul(&gb, &inverse(&ga)?))
}

/// Depth along the optical axis of the flat ground `altitude` below a camera whose up direction
/// is `up`, on the ray (u, v, 1); None when the ray does not meet it (the sky) or meets it beyond
/// `max_range` metres along the ray.
pub(crate) fn flat_ground_depth(up: [f32; 3], altitude: f32, u: f32, v: f32, max_range: f32) -> Option<f32> {
    let down = -(up[0] * u + up[1] * v + up[2]);
    let z = altitude / down;
    (down > 1e-6 && z * (u * u + v * v + 1.0).sqrt() <= max_range).then_some(z)
}

/// Least share of a frame's pixels that must hold both a depth and the pose's flat ground for
/// [`depth_scale_to_pose`] to judge the depth's scale.
pub(crate) const MIN_ANCHOR_SHARE: f32 = 0.05;

/// The median, over the pixels `usable` keeps that have a finite positive depth `z` and whose ray
/// meets the flat ground `altitude` below the pose within `max_range` metres, of (flat-ground depth
/// / depth): the factor that would bring the depth to the pose. None when fewer than
/// [`MIN_ANCHOR_SHARE`] of the pixels count, or when the sizes disagree. `scratch` holds at least
/// `z.len()` values (made once by the caller: the frame loop allocates nothing).
#[allow(clippy::too_many_arguments)]
pub(crate) fn depth_scale_to_pose(
    z: &[f32],
    usable: impl Fn(usize) -> bool,
    ray_u: &[f32],
    ray_v: &[f32],
    up: V3,
    altitude: f32,
    max_range: f32,
    scratch: &mut [f32],
) -> Option<f32> {
    let w = ray_u.len();
    if w * ray_v.len() != z.len() || scratch.len() < z.len() {
        return None;
    }
    let up = up.map(|c| c as f32);
    let mut n = 0;
    for (y, &v) in ray_v.iter().enumerate() {
        for (x, &u) in ray_u.iter().enumerate() {
            let i = y * w + x;
            let d = z[i];
            if !(d.is_finite() && d > 0.0) || !usable(i) {
                continue;
            }
            let Some(flat) = flat_ground_depth(up, altitude, u, v, max_range) else { continue };
            scratch[n] = flat / d;
            n += 1;
        }
    }
    if n == 0 || (n as f32) < MIN_ANCHOR_SHARE * z.len() as f32 {
        return None;
    }
    let (_, median, _) = scratch[..n].select_nth_unstable_by(n / 2, f32::total_cmp);
    median.is_finite().then_some(*median)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_axes_are_orthonormal_and_up_is_consistent() {
        let p = Pose { altitude_m: 50.0, tilt_deg: 40.0, heading_deg: 123.0, roll_deg: 0.0, position_m: None };
        let r = p.rotation();
        for i in 0..3 {
            for j in 0..3 {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot(r[i], r[j]) - want).abs() < 1e-12);
            }
        }
        let up = p.up();
        let t = 40f64.to_radians();
        assert!((up[0]).abs() < 1e-12 && (up[1] + t.sin()).abs() < 1e-12 && (up[2] + t.cos()).abs() < 1e-12);
        // The image centre ray meets the ground at altitude / cos(tilt) along the axis.
        let k = Intrinsics { fx: 300.0, fy: 300.0, cx: 160.0, cy: 120.0 };
        let z = plane_depth(&k, up, 50.0, 159.5, 119.5).unwrap();
        assert!((z - 50.0 / t.cos()).abs() < 1e-9);
    }

    /// A rolled camera sees the nadir point where the roll puts it: with tilt t and roll r, world
    /// up in the camera frame is (-sin t sin r, -sin t cos r, -cos t).
    #[test]
    fn roll_turns_the_image_axes_about_the_optical_axis() {
        let p = Pose { altitude_m: 50.0, tilt_deg: 40.0, heading_deg: 70.0, roll_deg: 8.0, position_m: None };
        let (t, r) = (40f64.to_radians(), 8f64.to_radians());
        let up = p.up();
        let want = [-t.sin() * r.sin(), -t.sin() * r.cos(), -t.cos()];
        assert!((0..3).all(|k| (up[k] - want[k]).abs() < 1e-12), "{up:?} {want:?}");
        let m = p.rotation();
        for i in 0..3 {
            for j in 0..3 {
                assert!((dot(m[i], m[j]) - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn homography_of_identical_poses_is_identity_and_inverts() {
        let k = Intrinsics { fx: 300.0, fy: 300.0, cx: 160.0, cy: 120.0 };
        let a = Pose { altitude_m: 50.0, tilt_deg: 40.0, heading_deg: 10.0, roll_deg: 0.0, position_m: Some([3.0, 4.0, 60.0]) };
        let b = Pose { altitude_m: 48.0, tilt_deg: 42.0, heading_deg: 14.0, roll_deg: 6.0, position_m: Some([5.0, 3.0, 58.0]) };
        let h = ground_homography(&k, &a, &k, &a).unwrap();
        let s = h[2][2];
        for i in 0..3 {
            for j in 0..3 {
                assert!((h[i][j] / s - if i == j { 1.0 } else { 0.0 }).abs() < 1e-9);
            }
        }
        let ab = ground_homography(&k, &a, &k, &b).unwrap();
        let ba = ground_homography(&k, &b, &k, &a).unwrap();
        let id = mul(&ba, &ab);
        for i in 0..3 {
            for j in 0..3 {
                assert!((id[i][j] / id[2][2] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-9);
            }
        }
    }
}
