//! Ray intersection of the primitives every v2 object is made of. Rays need not be unit length:
//! every routine returns the ray parameter `t` of the entry point and the outward unit normal
//! there, or None.

use super::math::{add, cross, dot, norm, scale, sub, V3};

/// One primitive (fields as each variant's line says).
#[allow(missing_docs)]
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// A box yawed about z: centre (x, y), half extents `ha` along the unit axis (c, s) and `hb`
    /// across it, from z0 to z1.
    Box { x: f64, y: f64, ha: f64, hb: f64, c: f64, s: f64, z0: f64, z1: f64 },
    /// A gable roof over a yawed rectangle (frame as [`Shape::Box`]): eaves at z0, ridge along the
    /// axis, `rise` metres above the eaves.
    Gable { x: f64, y: f64, ha: f64, hb: f64, c: f64, s: f64, z0: f64, rise: f64 },
    /// A hip roof: four slopes of the same pitch (`rise` over `hb`), a ridge when `ha > hb`.
    Hip { x: f64, y: f64, ha: f64, hb: f64, c: f64, s: f64, z0: f64, rise: f64 },
    /// A shed (mono-pitch) roof rising `rise` from the -b side to the +b side.
    Shed { x: f64, y: f64, ha: f64, hb: f64, c: f64, s: f64, z0: f64, rise: f64 },
    /// A truncated pyramid over a yawed rectangle (frame as [`Shape::Box`]): its top face is the
    /// base inset by `inset` on every side (a car's cabin).
    Frustum { x: f64, y: f64, ha: f64, hb: f64, c: f64, s: f64, z0: f64, z1: f64, inset: f64 },
    /// An axis-aligned spheroid: centre, horizontal and vertical semi-axes.
    Ellipsoid { c: V3, r: f64, rz: f64 },
    /// An upright cone: base centre (x, y, z0), base radius, height (apex at z0 + h).
    Cone { x: f64, y: f64, z0: f64, r: f64, h: f64 },
    /// A segment from `a` to `b` swept by a sphere of radius `r`.
    Capsule { a: V3, b: V3, r: f64 },
    /// An upright capped cylinder.
    Cylinder { x: f64, y: f64, r: f64, z0: f64, z1: f64 },
}

impl Shape {
    /// Bounding box (lo, hi).
    pub fn bounds(&self) -> (V3, V3) {
        let yawed = |x: f64, y: f64, ha: f64, hb: f64, c: f64, s: f64| {
            let ex = ha * c.abs() + hb * s.abs();
            let ey = ha * s.abs() + hb * c.abs();
            (x - ex, x + ex, y - ey, y + ey)
        };
        match *self {
            Shape::Box { x, y, ha, hb, c, s, z0, z1 } => {
                let (x0, x1, y0, y1) = yawed(x, y, ha, hb, c, s);
                ([x0, y0, z0], [x1, y1, z1])
            }
            Shape::Frustum { x, y, ha, hb, c, s, z0, z1, .. } => {
                let (x0, x1, y0, y1) = yawed(x, y, ha, hb, c, s);
                ([x0, y0, z0], [x1, y1, z1])
            }
            Shape::Gable { x, y, ha, hb, c, s, z0, rise }
            | Shape::Hip { x, y, ha, hb, c, s, z0, rise }
            | Shape::Shed { x, y, ha, hb, c, s, z0, rise } => {
                let (x0, x1, y0, y1) = yawed(x, y, ha, hb, c, s);
                ([x0, y0, z0], [x1, y1, z0 + rise])
            }
            Shape::Ellipsoid { c, r, rz } => ([c[0] - r, c[1] - r, c[2] - rz], [c[0] + r, c[1] + r, c[2] + rz]),
            Shape::Cone { x, y, z0, r, h } => ([x - r, y - r, z0], [x + r, y + r, z0 + h]),
            Shape::Capsule { a, b, r } => {
                ([a[0].min(b[0]) - r, a[1].min(b[1]) - r, a[2].min(b[2]) - r], [a[0].max(b[0]) + r, a[1].max(b[1]) + r, a[2].max(b[2]) + r])
            }
            Shape::Cylinder { x, y, r, z0, z1 } => ([x - r, y - r, z0], [x + r, y + r, z1]),
        }
    }

    /// The entry of the ray `o + t d` (t > 0) into the shape.
    #[inline]
    pub fn hit(&self, o: V3, d: V3) -> Option<(f64, V3)> {
        match *self {
            Shape::Box { x, y, ha, hb, c, s, z0, z1 } => {
                let (lo, ld) = local(o, d, x, y, c, s);
                slab(lo, ld, [-ha, -hb, z0], [ha, hb, z1]).map(|(t, n)| (t, world_normal(n, c, s)))
            }
            Shape::Gable { x, y, ha, hb, c, s, z0, rise } => {
                let (lo, ld) = local(o, d, x, y, c, s);
                let k = rise / hb;
                let planes = [
                    (norm([0.0, k, 1.0]), z0 + rise),
                    (norm([0.0, -k, 1.0]), z0 + rise),
                    ([1.0, 0.0, 0.0], ha),
                    ([-1.0, 0.0, 0.0], ha),
                    ([0.0, 0.0, -1.0], -z0),
                ];
                let planes = planes.map(|(n, c0)| (n, c0 * if n[2] > 0.0 { n[2] } else { 1.0 }));
                convex(&planes, lo, ld).map(|(t, n)| (t, world_normal(n, c, s)))
            }
            Shape::Hip { x, y, ha, hb, c, s, z0, rise } => {
                let (lo, ld) = local(o, d, x, y, c, s);
                let k = rise / hb;
                // z - z0 <= k (hb - |v|) and <= k (ha - |u|).
                let ny = norm([0.0, k, 1.0]);
                let nx = norm([k, 0.0, 1.0]);
                let planes = [
                    (ny, ny[2] * (z0 + k * hb)),
                    ([0.0, -ny[1], ny[2]], ny[2] * (z0 + k * hb)),
                    (nx, nx[2] * (z0 + k * ha)),
                    ([-nx[0], 0.0, nx[2]], nx[2] * (z0 + k * ha)),
                    ([0.0, 0.0, -1.0], -z0),
                ];
                convex(&planes, lo, ld).map(|(t, n)| (t, world_normal(n, c, s)))
            }
            Shape::Shed { x, y, ha, hb, c, s, z0, rise } => {
                let (lo, ld) = local(o, d, x, y, c, s);
                // z <= z0 + rise (v + hb) / (2 hb).
                let k = rise / (2.0 * hb);
                let n = norm([0.0, -k, 1.0]);
                let planes = [
                    (n, n[2] * (z0 + k * hb)),
                    ([1.0, 0.0, 0.0], ha),
                    ([-1.0, 0.0, 0.0], ha),
                    ([0.0, 1.0, 0.0], hb),
                    ([0.0, -1.0, 0.0], hb),
                    ([0.0, 0.0, -1.0], -z0),
                ];
                convex(&planes, lo, ld).map(|(t, n)| (t, world_normal(n, c, s)))
            }
            Shape::Frustum { x, y, ha, hb, c, s, z0, z1, inset } => {
                let (lo, ld) = local(o, d, x, y, c, s);
                let k = inset / (z1 - z0);
                let side = |a: f64, b: f64, half: f64| {
                    let n = norm([a, b, k]);
                    (n, n[0].abs().max(n[1].abs()) * (half + k * z0) / (a.abs() + b.abs()))
                };
                let planes = [
                    side(1.0, 0.0, ha),
                    side(-1.0, 0.0, ha),
                    side(0.0, 1.0, hb),
                    side(0.0, -1.0, hb),
                    ([0.0, 0.0, 1.0], z1),
                    ([0.0, 0.0, -1.0], -z0),
                ];
                convex(&planes, lo, ld).map(|(t, n)| (t, world_normal(n, c, s)))
            }
            Shape::Ellipsoid { c, r, rz } => {
                // Scale z so the spheroid is a unit sphere.
                let q = r / rz;
                let oc = [(o[0] - c[0]) / r, (o[1] - c[1]) / r, (o[2] - c[2]) * q / r];
                let dd = [d[0] / r, d[1] / r, d[2] * q / r];
                let t = sphere(oc, dd)?;
                let p = add(oc, scale(dd, t));
                Some((t, norm([p[0], p[1], p[2] * q])))
            }
            Shape::Cone { x, y, z0, r, h } => cone(o, d, x, y, z0, r, h),
            Shape::Capsule { a, b, r } => capsule(o, d, a, b, r),
            Shape::Cylinder { x, y, r, z0, z1 } => cylinder(o, d, x, y, r, z0, z1),
        }
    }
}

#[inline]
fn local(o: V3, d: V3, x: f64, y: f64, c: f64, s: f64) -> (V3, V3) {
    let (px, py) = (o[0] - x, o[1] - y);
    ([c * px + s * py, -s * px + c * py, o[2]], [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
}

#[inline]
fn world_normal(n: V3, c: f64, s: f64) -> V3 {
    [c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]]
}

/// Entry into an axis-aligned box.
#[inline]
pub fn slab(o: V3, d: V3, lo: V3, hi: V3) -> Option<(f64, V3)> {
    let (mut enter, mut exit, mut axis, mut sign) = (f64::NEG_INFINITY, f64::INFINITY, 0usize, 0.0);
    for k in 0..3 {
        if d[k].abs() < 1e-15 {
            if o[k] < lo[k] || o[k] > hi[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let (mut a, mut b) = ((lo[k] - o[k]) * inv, (hi[k] - o[k]) * inv);
        let mut s = -1.0;
        if a > b {
            std::mem::swap(&mut a, &mut b);
            s = 1.0;
        }
        if a > enter {
            enter = a;
            axis = k;
            sign = s;
        }
        exit = exit.min(b);
    }
    if enter <= exit && enter > 1e-9 {
        let mut n = [0.0; 3];
        n[axis] = sign;
        Some((enter, n))
    } else {
        None
    }
}

/// The parameter range a ray spends inside an axis-aligned box.
#[inline]
pub fn slab_range(o: V3, inv: V3, lo: V3, hi: V3) -> (f64, f64) {
    let (mut enter, mut exit) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        let (a, b) = ((lo[k] - o[k]) * inv[k], (hi[k] - o[k]) * inv[k]);
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        // NaN (0 * inf) comparisons leave the bounds as they were.
        if a > enter {
            enter = a;
        }
        if b < exit {
            exit = b;
        }
    }
    (enter, exit)
}

/// Entry into the convex region `n · p <= c` of every plane.
fn convex(planes: &[(V3, f64)], o: V3, d: V3) -> Option<(f64, V3)> {
    let (mut enter, mut exit, mut normal) = (f64::NEG_INFINITY, f64::INFINITY, [0.0; 3]);
    for &(n, c) in planes {
        let denom = dot(n, d);
        let dist = c - dot(n, o);
        if denom.abs() < 1e-15 {
            if dist < 0.0 {
                return None;
            }
        } else if denom < 0.0 {
            let t = dist / denom;
            if t > enter {
                enter = t;
                normal = n;
            }
        } else {
            exit = exit.min(dist / denom);
        }
    }
    (enter <= exit && enter > 1e-9).then_some((enter, normal))
}

/// Entry into the unit sphere at the origin.
#[inline]
fn sphere(oc: V3, d: V3) -> Option<f64> {
    let a = dot(d, d);
    let b = dot(oc, d);
    let c = dot(oc, oc) - 1.0;
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    (t > 1e-9).then_some(t)
}

fn cone(o: V3, d: V3, x: f64, y: f64, z0: f64, r: f64, h: f64) -> Option<(f64, V3)> {
    // Side: (px^2 + py^2) = (k (apex - z))^2 with k = r / h, z0 <= z <= apex.
    let apex = z0 + h;
    let k = r / h;
    let (px, py, pz) = (o[0] - x, o[1] - y, apex - o[2]);
    let (dx, dy, dz) = (d[0], d[1], -d[2]);
    let k2 = k * k;
    let a = dx * dx + dy * dy - k2 * dz * dz;
    let b = px * dx + py * dy - k2 * pz * dz;
    let c = px * px + py * py - k2 * pz * pz;
    let mut best: Option<(f64, V3)> = None;
    let disc = b * b - a * c;
    if disc >= 0.0 && a.abs() > 1e-15 {
        let sq = disc.sqrt();
        for t in [(-b - sq) / a, (-b + sq) / a] {
            let z = o[2] + t * d[2];
            if t > 1e-9 && z >= z0 && z <= apex && best.is_none_or(|(bt, _)| t < bt) {
                let (qx, qy) = (px + t * dx, py + t * dy);
                let rr = (qx * qx + qy * qy).sqrt().max(1e-9);
                best = Some((t, norm([qx / rr, qy / rr, k])));
            }
        }
    }
    // Base disc.
    if d[2].abs() > 1e-15 {
        let t = (z0 - o[2]) / d[2];
        let (qx, qy) = (px + t * d[0], py + t * d[1]);
        if t > 1e-9 && qx * qx + qy * qy <= r * r && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, [0.0, 0.0, -1.0]));
        }
    }
    best
}

fn cylinder(o: V3, d: V3, x: f64, y: f64, r: f64, z0: f64, z1: f64) -> Option<(f64, V3)> {
    let (px, py) = (o[0] - x, o[1] - y);
    let a = d[0] * d[0] + d[1] * d[1];
    let mut best: Option<(f64, V3)> = None;
    if a > 1e-15 {
        let b = px * d[0] + py * d[1];
        let c = px * px + py * py - r * r;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            let z = o[2] + t * d[2];
            if t > 1e-9 && z >= z0 && z <= z1 {
                best = Some((t, [(px + t * d[0]) / r, (py + t * d[1]) / r, 0.0]));
            }
        }
    }
    if d[2].abs() > 1e-15 {
        for (zc, nz) in [(z1, 1.0), (z0, -1.0)] {
            let t = (zc - o[2]) / d[2];
            let (qx, qy) = (px + t * d[0], py + t * d[1]);
            if t > 1e-9 && qx * qx + qy * qy <= r * r && best.is_none_or(|(bt, _)| t < bt) && nz * d[2] < 0.0 {
                best = Some((t, [0.0, 0.0, nz]));
            }
        }
    }
    best
}

/// Capsule entry (after Inigo Quilez's formulation).
fn capsule(o: V3, d: V3, a: V3, b: V3, r: f64) -> Option<(f64, V3)> {
    let ba = sub(b, a);
    let oa = sub(o, a);
    let baba = dot(ba, ba);
    let bard = dot(ba, d);
    let baoa = dot(ba, oa);
    let rdoa = dot(d, oa);
    let oaoa = dot(oa, oa);
    let dd = dot(d, d);
    let qa = baba * dd - bard * bard;
    let qb = baba * rdoa - baoa * bard;
    let qc = baba * oaoa - baoa * baoa - r * r * baba;
    let h = qb * qb - qa * qc;
    if h >= 0.0 && qa.abs() > 1e-15 {
        let t = (-qb - h.sqrt()) / qa;
        let y = baoa + t * bard;
        if y > 0.0 && y < baba && t > 1e-9 {
            let p = add(o, scale(d, t));
            let axis = add(a, scale(ba, y / baba));
            return Some((t, norm(sub(p, axis))));
        }
    }
    // The end caps.
    let mut best: Option<(f64, V3)> = None;
    for c in [a, b] {
        let oc = sub(o, c);
        let bq = dot(oc, d);
        let cq = dot(oc, oc) - r * r;
        let hq = bq * bq - dd * cq;
        if hq >= 0.0 {
            let t = (-bq - hq.sqrt()) / dd;
            if t > 1e-9 && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, norm(sub(add(o, scale(d, t)), c))));
            }
        }
    }
    best
}

/// A unit vector perpendicular to `n`.
pub fn tangent(n: V3) -> V3 {
    if n[2].abs() < 0.9 {
        norm(cross([0.0, 0.0, 1.0], n))
    } else {
        norm(cross([1.0, 0.0, 0.0], n))
    }
}
