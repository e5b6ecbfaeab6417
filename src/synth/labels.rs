//! HVO labels from exact surface normals, by the SafeUAV paper's rule.
//!
//! With θ the angle between a pixel's surface normal and up: H if θ <= 10°, V if θ >= 70°, else O.
//! Then, by the neighbourhood (a 9x9 window of those first labels; "mostly" = more than half): an O
//! pixel becomes H when θ <= 20° and its neighbourhood is mostly H, or V when θ >= 60° and it is
//! mostly V; an H or V pixel whose neighbourhood is mostly O becomes O. Last, every pixel takes the
//! majority class of its 5x5 window (a tie keeps its class).

/// Class numbers, as in the model files: H, V, O.
pub const H: u8 = 0;
/// Vertical.
pub const V: u8 = 1;
/// Other.
pub const O: u8 = 2;

/// Labels for an `height x width` map of angles from up (degrees); pixels with no surface (NaN)
/// are O.
pub fn hvo(theta_deg: &[f32], height: usize, width: usize) -> Vec<u8> {
    assert_eq!(theta_deg.len(), height * width);
    let first: Vec<u8> = theta_deg
        .iter()
        .map(|&t| match t {
            t if t <= 10.0 => H,
            t if t >= 70.0 => V,
            _ => O,
        })
        .collect();
    let counts = Counts::new(&first, height, width);
    let refined: Vec<u8> = (0..height * width)
        .map(|i| {
            let (y, x) = (i / width, i % width);
            let (n, total) = counts.window(y, x, 4);
            let mostly = |c: u8| 2 * n[c as usize] > total;
            let t = theta_deg[i];
            match first[i] {
                O if t <= 20.0 && mostly(H) => H,
                O if t >= 60.0 && mostly(V) => V,
                H | V if mostly(O) => O,
                c => c,
            }
        })
        .collect();
    let counts = Counts::new(&refined, height, width);
    (0..height * width)
        .map(|i| {
            let (n, _) = counts.window(i / width, i % width, 2);
            let own = refined[i];
            let best = (0..3u8).max_by_key(|&c| (n[c as usize], c == own)).unwrap_or(own);
            if n[best as usize] > n[own as usize] {
                best
            } else {
                own
            }
        })
        .collect()
}

/// Per-class summed-area tables: the class counts of any window in constant time.
struct Counts {
    sums: [Vec<u32>; 3],
    height: usize,
    width: usize,
}

impl Counts {
    fn new(labels: &[u8], height: usize, width: usize) -> Counts {
        let mut sums =
            [vec![0u32; (height + 1) * (width + 1)], vec![0u32; (height + 1) * (width + 1)], vec![0u32; (height + 1) * (width + 1)]];
        for (c, s) in sums.iter_mut().enumerate() {
            for y in 0..height {
                let mut row = 0;
                for x in 0..width {
                    row += u32::from(labels[y * width + x] as usize == c);
                    s[(y + 1) * (width + 1) + x + 1] = s[y * (width + 1) + x + 1] + row;
                }
            }
        }
        Counts { sums, height, width }
    }

    /// Class counts and the pixel count of the window of `radius` around (y, x), cut at the edges.
    fn window(&self, y: usize, x: usize, radius: usize) -> ([u32; 3], u32) {
        let (y0, y1) = (y.saturating_sub(radius), (y + radius + 1).min(self.height));
        let (x0, x1) = (x.saturating_sub(radius), (x + radius + 1).min(self.width));
        let w = self.width + 1;
        let n = [0, 1, 2].map(|c| {
            let s = &self.sums[c];
            s[y1 * w + x1] + s[y0 * w + x0] - s[y0 * w + x1] - s[y1 * w + x0]
        });
        (n, ((y1 - y0) * (x1 - x0)) as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(h: usize, w: usize, f: impl Fn(usize, usize) -> f32) -> Vec<f32> {
        (0..h * w).map(|i| f(i / w, i % w)).collect()
    }

    #[test]
    fn the_thresholds_classify_plain_surfaces() {
        assert!(hvo(&map(12, 12, |_, _| 0.0), 12, 12).iter().all(|&c| c == H));
        assert!(hvo(&map(12, 12, |_, _| 10.0), 12, 12).iter().all(|&c| c == H));
        assert!(hvo(&map(12, 12, |_, _| 90.0), 12, 12).iter().all(|&c| c == V));
        assert!(hvo(&map(12, 12, |_, _| 35.0), 12, 12).iter().all(|&c| c == O));
        assert!(hvo(&map(12, 12, |_, _| 70.0), 12, 12).iter().all(|&c| c == V));
        assert!(hvo(&map(12, 12, |_, _| f32::NAN), 12, 12).iter().all(|&c| c == O));
    }

    #[test]
    fn neighbourhoods_pull_near_thresholds_and_remove_specks() {
        // A 15° strip (O by the first rule) inside flat ground becomes H; one at 40° stays O.
        let strip = |t: f32| map(20, 20, move |_, x| if x == 10 { t } else { 0.0 });
        assert!(hvo(&strip(15.0), 20, 20).iter().all(|&c| c == H));
        assert_eq!(hvo(&strip(40.0), 20, 20)[10 * 20 + 10], H, "one-pixel speck is outvoted by its 5x5 window");
        // A 65° band inside a wall becomes V.
        let wall = map(20, 20, |_, x| if x == 10 { 65.0 } else { 85.0 });
        assert!(hvo(&wall, 20, 20).iter().all(|&c| c == V));
        // A small flat patch in sloped ground is O.
        let patch = map(20, 20, |y, x| if (8..11).contains(&y) && (8..11).contains(&x) { 0.0 } else { 30.0 });
        assert!(hvo(&patch, 20, 20).iter().all(|&c| c == O));
        // Half flat, half wall: both kept, the edge where it was.
        let half = map(20, 20, |_, x| if x < 10 { 0.0 } else { 90.0 });
        let got = hvo(&half, 20, 20);
        assert!((0..20).all(|y| got[y * 20 + 5] == H && got[y * 20 + 15] == V));
    }
}
