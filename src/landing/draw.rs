//! Pictures of sites: circles with rank and radius drawn onto a frame (for people, not the loop).

use super::{FrameStatus, Sites};

/// 3x5 glyphs: digits, '.', 'm', '#', '?'; each row's three bits, high bit left.
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        'm' => [0, 0, 7, 7, 5],
        'p' => [0, 7, 5, 7, 4],
        'x' => [0, 5, 2, 5, 0],
        ' ' => [0; 5],
        _ => [7, 1, 2, 0, 2],
    }
}

fn put(img: &mut [u8], h: usize, w: usize, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
        let i = (y as usize * w + x as usize) * 3;
        img[i..i + 3].copy_from_slice(&c);
    }
}

/// Text at (x, y), 2x scaled, with a dark outline so it reads on any ground.
fn text(img: &mut [u8], h: usize, w: usize, x: i64, y: i64, s: &str, c: [u8; 3]) {
    for pass in 0..2 {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 0 {
                        continue;
                    }
                    for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                        let (px, py) = (x + (k as i64 * 4 + col) * 2 + dx, y + row as i64 * 2 + dy);
                        if pass == 0 {
                            for (oy, ox) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                                put(img, h, w, px + ox, py + oy, [0, 0, 0]);
                            }
                        } else {
                            put(img, h, w, px, py, c);
                        }
                    }
                }
            }
        }
    }
}

fn circle(img: &mut [u8], h: usize, w: usize, cx: f32, cy: f32, r: f32, c: [u8; 3]) {
    let steps = ((r * 8.0).ceil() as usize).clamp(16, 4096);
    for k in 0..steps {
        let a = k as f32 / steps as f32 * std::f32::consts::TAU;
        for t in [-0.5f32, 0.5] {
            let (x, y) = (cx + (r + t) * a.cos(), cy + (r + t) * a.sin());
            put(img, h, w, x.floor() as i64, y.floor() as i64, c);
        }
    }
}

const BEST: [u8; 3] = [40, 255, 60];
const CONFIRMED: [u8; 3] = [60, 200, 255];
const OTHER: [u8; 3] = [255, 220, 40];

/// `rgb` (`h x w` RGB8) with each site drawn as a circle of its clearance radius, labelled with
/// its rank and radius (metres when known, else pixels); the first site green (blue when
/// confirmed), the others yellow.
pub fn overlay(rgb: &[u8], h: usize, w: usize, sites: &Sites) -> Vec<u8> {
    let mut img = rgb.to_vec();
    for s in sites.sites.iter().rev() {
        let colour = match (s.rank, sites.status) {
            (0, FrameStatus::Confirmed) => CONFIRMED,
            (0, _) => BEST,
            _ => OTHER,
        };
        circle(&mut img, h, w, s.x, s.y, s.radius_px.max(2.0), colour);
        circle(&mut img, h, w, s.x, s.y, 1.5, colour);
        let label = match s.radius_m {
            Some(m) => format!("{} {:.1}m", s.rank + 1, m),
            None => format!("{} {:.0}px", s.rank + 1, s.radius_px),
        };
        text(&mut img, h, w, s.x as i64 + 4, s.y as i64 - 12, &label, colour);
    }
    img
}

/// The last frame with the path of the first site over the sequence (dots: green when the frame
/// was confirmed, yellow when a candidate) and its final sites.
pub fn summary(rgb: &[u8], h: usize, w: usize, path: &[(f32, f32, FrameStatus)], last: &Sites) -> Vec<u8> {
    let mut img = overlay(rgb, h, w, last);
    for &(x, y, status) in path {
        let c = if status == FrameStatus::Confirmed { CONFIRMED } else { OTHER };
        for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1), (-1, 0), (0, -1)] {
            put(&mut img, h, w, x as i64 + dx, y as i64 + dy, c);
        }
    }
    let confirmed = path.iter().filter(|p| p.2 == FrameStatus::Confirmed).count();
    text(&mut img, h, w, 4, 4, &format!("{} {}", path.len(), confirmed), [255, 255, 255]);
    img
}
