//! Exact Euclidean distance transform in linear time (Felzenszwalb & Huttenlocher, "Distance
//! Transforms of Sampled Functions", 2012): one pass of the 1-D lower envelope of parabolas down
//! every column, then along every row.
//!
//! The map is padded by a ring of feature pixels, so the frame's edge counts as unsafe: beyond it
//! nothing is known, and a site's clearance must not run off the picture.

/// Buffers for maps of one size, made once.
#[derive(Default)]
pub struct Edt {
    height: usize,
    width: usize,
    /// Padded `(height + 2) x (width + 2)` squared distances down the columns (integers: exact).
    grid: Vec<i32>,
    /// Per padded column, the row of the nearest feature seen so far in a sweep.
    last: Vec<i32>,
    /// Scratch of the row pass when run on this thread.
    env: Envelope,
}

/// Scratch of one row's lower envelope; one per thread running rows.
#[derive(Default)]
pub struct Envelope {
    out: Vec<i64>,
    v: Vec<usize>,
    /// The envelope's breakpoints as fractions `num / den` (den > 0), exact.
    num: Vec<i64>,
    den: Vec<i64>,
}

impl Envelope {
    /// Scratch for rows of up to `width` pixels (the padding is added here).
    pub fn new(width: usize) -> crate::Result<Envelope> {
        let n = width + 2;
        let what = "distance transform rows";
        Ok(Envelope {
            out: crate::alloc::filled(n, 0, what)?,
            v: crate::alloc::filled(n, 0, what)?,
            num: crate::alloc::filled(n + 1, 0, what)?,
            den: crate::alloc::filled(n + 1, 1, what)?,
        })
    }
}

impl Edt {
    /// Buffers for `height x width` maps; an error when the allocator refuses them.
    pub fn new(height: usize, width: usize) -> crate::Result<Edt> {
        let what = "distance transform";
        Ok(Edt {
            height,
            width,
            grid: crate::alloc::filled((height + 2) * (width + 2), 0, what)?,
            last: crate::alloc::filled(width + 2, 0, what)?,
            env: Envelope::new(width)?,
        })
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
        debug_assert_eq!(dist.len(), self.height * self.width);
        self.columns(feature);
        for r in (0..self.height).step_by(step.max(1)) {
            self.row(r, dist);
        }
    }

    /// The first pass: squared distances down the columns, for [`Edt::row`] / [`Edt::row_with`].
    pub fn columns(&mut self, feature: impl Fn(usize) -> bool) {
        let (h, w) = (self.height, self.width);
        let pw = w + 2;
        // The 1-D transform of a 0 / infinity column is the squared distance to the nearest
        // feature in it, found by one sweep down and one up (all columns at once, row by row,
        // for the cache). The ring puts a feature at both ends of every column and row, so the
        // padding rows and columns are 0.
        let (grid, last) = (&mut self.grid, &mut self.last);
        grid[..pw].fill(0);
        grid[(h + 1) * pw..].fill(0);
        last.fill(0);
        for y in 1..=h {
            let row = &mut grid[y * pw..(y + 1) * pw];
            let base = (y - 1) * w;
            let yi = y as i32;
            for (x, (g, l)) in row[1..=w].iter_mut().zip(&mut last[1..=w]).enumerate() {
                if feature(base + x) {
                    *l = yi;
                }
                let d = yi - *l;
                *g = d * d;
            }
            row[0] = 0;
            row[pw - 1] = 0;
        }
        last.fill((h + 1) as i32);
        for y in (1..=h).rev() {
            let row = &mut grid[y * pw..(y + 1) * pw];
            let yi = y as i32;
            for (g, l) in row[1..=w].iter_mut().zip(&mut last[1..=w]) {
                if *g == 0 {
                    *l = yi;
                }
                let d = *l - yi;
                *g = (*g).min(d * d);
            }
        }
    }

    /// Fills row `r` of `dist` (`height x width`) from the column distances of the last run.
    pub fn row(&mut self, r: usize, dist: &mut [f32]) {
        let w = self.width;
        let mut env = std::mem::take(&mut self.env);
        self.row_with(r, &mut env, &mut dist[r * w..(r + 1) * w]);
        self.env = env;
    }

    /// Row `r`'s distances into `out` (`width` values) with the scratch `env` (rows may run on
    /// several threads at once, each with its own scratch).
    pub fn row_with(&self, r: usize, env: &mut Envelope, out: &mut [f32]) {
        let (w, pw, y) = (self.width, self.width + 2, r + 1);
        let f = &self.grid[y * pw..(y + 1) * pw];
        lower_envelope(f, &mut env.out[..pw], &mut env.v, &mut env.num, &mut env.den);
        for (d, &o) in out[..w].iter_mut().zip(&env.out[1..=w]) {
            *d = (o as f32).sqrt();
        }
    }
}

/// `d[q] = min_p (q - p)^2 + f[p]`, exactly, in O(n) (Felzenszwalb & Huttenlocher's lower
/// envelope of parabolas). The breakpoints are kept as fractions and compared by cross-multiplying
/// in i64, so there is no division and no rounding: `f` (squared distances below 2^25) and the
/// products (below 2^40 for sides up to 4096) are exact.
fn lower_envelope(f: &[i32], d: &mut [i64], v: &mut [usize], num: &mut [i64], den: &mut [i64]) {
    let n = f.len();
    // Parabola p: (x - p)^2 + f[p] = x^2 - 2 p x + hgt(p). Those of q and p (q > p) cross at
    // x = (hgt(q) - hgt(p)) / (2 (q - p)).
    let hgt = |p: usize| f[p] as i64 + (p * p) as i64;
    let mut k = 0usize;
    v[0] = 0;
    for q in 1..n {
        let hq = hgt(q);
        loop {
            let p = v[k];
            let (sn, sd) = (hq - hgt(p), 2 * (q - p) as i64);
            // Parabola v[k] is hidden when the new crossing is at or before its own breakpoint
            // (v[0]'s is minus infinity).
            if k > 0 && sn * den[k] <= num[k] * sd {
                k -= 1;
                continue;
            }
            k += 1;
            v[k] = q;
            (num[k], den[k]) = (sn, sd);
            break;
        }
    }
    let top = k;
    k = 0;
    for (q, dq) in d.iter_mut().enumerate().take(n) {
        // Next breakpoint before q (the last parabola's is plus infinity).
        while k < top && num[k + 1] < q as i64 * den[k + 1] {
            k += 1;
        }
        let p = v[k];
        let dx = q as i64 - p as i64;
        *dq = dx * dx + f[p] as i64;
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
        for (h, w, density) in [
            (1, 1, 0),
            (1, 9, 10),
            (7, 1, 10),
            (13, 17, 3),
            (20, 31, 50),
            (16, 16, 100),
            (9, 40, 1),
            (61, 97, 5),
            (50, 50, 0),
            (33, 70, 40),
        ] {
            let mask: Vec<bool> = (0..h * w)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    ((state >> 33) % 100) < density
                })
                .collect();
            let mut edt = Edt::new(h, w).unwrap();
            let mut dist = vec![0.0; h * w];
            edt.run(|i| mask[i], &mut dist);
            let want = brute(&mask, h, w);
            for i in 0..h * w {
                assert!((dist[i] - want[i]).abs() < 1e-4, "{h}x{w} density {density} pixel {i}: {} vs {}", dist[i], want[i]);
            }
        }
    }
}
