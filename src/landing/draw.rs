//! Pictures of sites: circles with rank and radius drawn onto a frame, labels placed so they never
//! run into each other, and a legend (for people, not the loop).

use super::{FrameStatus, Sites};
use crate::picture::{circle, fill, text, text_width, Labels, TEXT_HEIGHT};

const BEST: [u8; 3] = [40, 255, 60];
const CONFIRMED: [u8; 3] = [60, 200, 255];
const OTHER: [u8; 3] = [255, 220, 40];
const WHITE: [u8; 3] = [255, 255, 255];

fn draw_sites(img: &mut [u8], h: usize, w: usize, sites: &Sites, labels: &mut Labels) {
    // Best first, so its label gets the first place.
    for s in &sites.sites {
        let colour = match (s.rank, sites.status) {
            (0, FrameStatus::Confirmed) => CONFIRMED,
            (0, _) => BEST,
            _ => OTHER,
        };
        circle(img, h, w, s.x, s.y, s.radius_px.max(2.0), colour);
        circle(img, h, w, s.x, s.y, 1.5, colour);
        let label = match s.radius_m {
            Some(m) => format!("{} {:.1}m", s.rank + 1, m),
            None => format!("{} {:.0}px", s.rank + 1, s.radius_px),
        };
        // Beside the circle's rim; a label with no free place is left out (its circle stays).
        let gap = (s.radius_px * std::f32::consts::FRAC_1_SQRT_2).clamp(2.0, 40.0) as i64;
        if let Some((x, y)) = labels.place((h, w), s.x as i64, s.y as i64, gap, &label) {
            text(img, h, w, x, y, &label, colour);
        }
    }
}

/// A legend line at the bottom-left: what is drawn and in which colour.
fn legend(img: &mut [u8], h: usize, w: usize, parts: &[(&str, [u8; 3])], labels: &mut Labels) {
    let y = h as i64 - TEXT_HEIGHT - 3;
    let width: i64 = parts.iter().map(|(s, _)| text_width(s) + 8).sum();
    fill(img, h, w, (0, y - 2, (width + 2).min(w as i64), h as i64), [0, 0, 0]);
    labels.reserve((0, y - 2, width + 2, h as i64));
    let mut x = 3;
    for (s, c) in parts {
        text(img, h, w, x, y, s, *c);
        x += text_width(s) + 8;
    }
}

/// `rgb` (`h x w` RGB8) with each site drawn as a circle of its clearance radius, labelled with
/// its rank and radius (metres when known, else pixels); the first site green (blue when
/// confirmed), the others yellow; a legend says so, or says why there is no site.
pub fn overlay(rgb: &[u8], h: usize, w: usize, sites: &Sites) -> Vec<u8> {
    let mut img = rgb.to_vec();
    let mut labels = Labels::default();
    if sites.sites.is_empty() {
        let why = sites.reason().map_or("no site", |r| r.name());
        legend(&mut img, h, w, &[("no site:", WHITE), (why, OTHER)], &mut labels);
    } else {
        let first = if sites.status == FrameStatus::Confirmed { ("confirmed", CONFIRMED) } else { ("best", BEST) };
        legend(&mut img, h, w, &[first, ("other", OTHER)], &mut labels);
    }
    draw_sites(&mut img, h, w, sites, &mut labels);
    img
}

/// The last frame with the path of the first site over the sequence (dots: blue when the frame
/// was confirmed, yellow when a candidate), its final sites, and a legend with the counts.
pub fn summary(rgb: &[u8], h: usize, w: usize, path: &[(f32, f32, FrameStatus)], last: &Sites) -> Vec<u8> {
    let mut img = rgb.to_vec();
    let mut labels = Labels::default();
    let confirmed = path.iter().filter(|p| p.2 == FrameStatus::Confirmed).count();
    let (frames, conf) = (format!("{} frames", path.len()), format!("{confirmed} confirmed"));
    legend(&mut img, h, w, &[(&frames, WHITE), (&conf, CONFIRMED), ("candidate", OTHER)], &mut labels);
    for &(x, y, status) in path {
        let c = if status == FrameStatus::Confirmed { CONFIRMED } else { OTHER };
        for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1), (-1, 0), (0, -1)] {
            crate::picture::put(&mut img, h, w, x as i64 + dx, y as i64 + dy, c);
        }
    }
    draw_sites(&mut img, h, w, last, &mut labels);
    img
}
