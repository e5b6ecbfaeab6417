//! Exact Euclidean distance transform in linear time (Felzenszwalb & Huttenlocher, "Distance
//! Transforms of Sampled Functions", 2012): one pass of the 1-D lower envelope of parabolas down
//! every column, then along every row.
//!
//! The map is padded by a ring of feature pixels, so the frame's edge counts as unsafe: beyond it
//! nothing is known, and a site's clearance must not run off the picture.

/// Buffers for maps of one size, made once.
pub struct Edt {
    height: usize,
    width: usize,
    /// Padded `(height + 2) x (width + 2)` squared distances.
    grid: Vec<f32>,
    /// Per padded column, the row of the nearest feature seen so far in a sweep.
    last: Vec<i32>,
    line: Vec<f32>,
    out: Vec<f32>,
    v: Vec<usize>,
    z: Vec<f32>,
}

impl Edt {
    /// Buffers for `height x width` maps.
    pub fn new(height: usize, width: usize) -> Edt {
        let n = (height + 2).max(width + 2);
        Edt {
            height,
            width,
            grid: vec![0.0; (height + 2) * (width + 2)],
            last: vec![0; width + 2],
            line: vec![0.0; n],
            out: vec![0.0; n],
            v: vec![0; n],
            z: vec![0.0; n + 1],
        }
    }

    /// Writes into `dist` (`height x width`) the distance from every pixel centre to the nearest
    /// pixel centre where `feature` is true, the ring just outside the frame included (so an edge
    /// pixel is at most 1 from a feature).
    pub fn run(&mut self, feature: impl Fn(usize) -> bool, dist: &mut [f32]) {
        self.run_rows(feature, dist, 1);
    }

    /// As [`Edt::run`], but the last pass only for every `step`-th row (from row 0); the others
    /// are left as they were and can be filled later, one at a time, by [`Edt::row`].
    pub fn run_rows(&mut self, feature: impl Fn(usize) -> bool, dist: &mut [f32], step: usize) {
        let (h, w) = (self.height, self.width);
        let pw = w + 2;
        debug_assert_eq!(dist.len(), h * w);
        // Columns: the 1-D transform of a 0 / infinity column is the squared distance to the
        // nearest feature in it, found by one sweep down and one up (all columns at once, row by
        // row, for the cache). The ring puts a feature at both ends of every column.
        self.last.fill(0);
        for y in 1..h + 2 {
            let row = &mut self.grid[y * pw..(y + 1) * pw];
            for (x, (g, last)) in row.iter_mut().zip(self.last.iter_mut()).enumerate() {
                let is_feature = y == h + 1 || x == 0 || x == w + 1 || feature((y - 1) * w + (x - 1));
                if is_feature {
                    *last = y as i32;
                }
                let d = (y as i32 - *last) as f32;
                *g = d * d;
            }
        }
        self.grid[..pw].fill(0.0);
        self.last.fill((h + 1) as i32);
        for y in (1..h + 1).rev() {
            let row = &mut self.grid[y * pw..(y + 1) * pw];
            for (g, last) in row.iter_mut().zip(self.last.iter_mut()) {
                if *g == 0.0 {
                    *last = y as i32;
                }
                let d = (*last - y as i32) as f32;
                *g = g.min(d * d);
            }
        }
        for r in (0..h).step_by(step.max(1)) {
            self.row(r, dist);
        }
    }

    /// Fills row `r` of `dist` from the column distances of the last run.
    pub fn row(&mut self, r: usize, dist: &mut [f32]) {
        let (w, pw, y) = (self.width, self.width + 2, r + 1);
        self.line[..pw].copy_from_slice(&self.grid[y * pw..(y + 1) * pw]);
        lower_envelope(&self.line[..pw], &mut self.out[..pw], &mut self.v, &mut self.z);
        for x in 1..=w {
            dist[r * w + (x - 1)] = self.out[x].sqrt();
        }
    }
}

/// `d[q] = min_p (q - p)^2 + f[p]`, exactly, in O(n). The `f` are squared distances, integers
/// below 2^24 for map sides up to 4096, so the f32 arithmetic is exact but for the breakpoints'
/// last bit.
fn lower_envelope(f: &[f32], d: &mut [f32], v: &mut [usize], z: &mut [f32]) {
    let n = f.len();
    let mut k = 0usize;
    v[0] = 0;
    z[0] = f32::NEG_INFINITY;
    z[1] = f32::INFINITY;
    // Where the parabolas rooted at q and p (q > p) cross.
    let cross = |q: usize, p: usize| -> f32 {
        let (qf, pf) = (q as f32, p as f32);
        ((f[q] + qf * qf) - (f[p] + pf * pf)) / (2.0 * (qf - pf))
    };
    for q in 1..n {
        let mut s = cross(q, v[k]);
        while s <= z[k] {
            // k > 0 here: z[0] is -inf, and s is finite.
            k -= 1;
            s = cross(q, v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f32::INFINITY;
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f32 - p as f32;
        *dq = dx * dx + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(mask: &[bool], h: usize, w: usize) -> Vec<f32> {
        let mut out = vec![0.0; h * w];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                // The ring outside the frame: distance to the nearest edge, plus one.
                let mut best = [x + 1, w as i64 - x, y + 1, h as i64 - y].into_iter().min().unwrap() as f32;
                for yy in 0..h as i64 {
                    for xx in 0..w as i64 {
                        if mask[(yy * w as i64 + xx) as usize] {
                            best = best.min((((x - xx).pow(2) + (y - yy).pow(2)) as f32).sqrt());
                        }
                    }
                }
                out[(y * w as i64 + x) as usize] = best;
            }
        }
        out
    }

    #[test]
    fn equals_brute_force_on_random_maps() {
        let mut state = 12345u64;
        for (h, w, density) in [(1, 1, 0), (1, 9, 10), (7, 1, 10), (13, 17, 3), (20, 31, 50), (16, 16, 100), (9, 40, 1)] {
            let mask: Vec<bool> = (0..h * w)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    ((state >> 33) % 100) < density
                })
                .collect();
            let mut edt = Edt::new(h, w);
            let mut dist = vec![0.0; h * w];
            edt.run(|i| mask[i], &mut dist);
            let want = brute(&mask, h, w);
            for i in 0..h * w {
                assert!((dist[i] - want[i]).abs() < 1e-4, "{h}x{w} density {density} pixel {i}: {} vs {}", dist[i], want[i]);
            }
        }
    }
}
