//! Drawing on RGB8 pictures for people (overlays, legends, scale bars): pixels, a 3x5 font at 2x
//! with an outline that reads on any ground, circles, and label placement that avoids overlaps.
//! Never in the frame loop of flight code: these allocate and are slow by design.

/// One 3x5 glyph: each row's three bits, high bit left. Digits, lower-case letters (upper case
/// drawn the same), `. : - / ( ) % #` and space; anything else is a box.
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_lowercase() {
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
        'a' => [2, 5, 7, 5, 5],
        'b' => [6, 5, 6, 5, 6],
        'c' => [3, 4, 4, 4, 3],
        'd' => [6, 5, 5, 5, 6],
        'e' => [7, 4, 6, 4, 7],
        'f' => [7, 4, 6, 4, 4],
        'g' => [3, 4, 5, 5, 3],
        'h' => [5, 5, 7, 5, 5],
        'i' => [7, 2, 2, 2, 7],
        'j' => [1, 1, 1, 5, 2],
        'k' => [5, 5, 6, 5, 5],
        'l' => [4, 4, 4, 4, 7],
        'm' => [5, 7, 7, 5, 5],
        'n' => [6, 5, 5, 5, 5],
        'o' => [2, 5, 5, 5, 2],
        'p' => [6, 5, 6, 4, 4],
        'q' => [2, 5, 5, 6, 3],
        'r' => [6, 5, 6, 5, 5],
        's' => [3, 4, 2, 1, 6],
        't' => [7, 2, 2, 2, 2],
        'u' => [5, 5, 5, 5, 7],
        'v' => [5, 5, 5, 5, 2],
        'w' => [5, 5, 7, 7, 5],
        'x' => [5, 5, 2, 5, 5],
        'y' => [5, 5, 2, 2, 2],
        'z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        ':' => [0, 2, 0, 2, 0],
        '-' => [0, 0, 7, 0, 0],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        '#' => [5, 7, 5, 7, 5],
        ' ' => [0; 5],
        _ => [7, 5, 5, 5, 7],
    }
}

/// Width in pixels of `s` as [`text`] draws it.
pub fn text_width(s: &str) -> i64 {
    s.chars().count() as i64 * 8 - 2
}

/// Height in pixels of a line of [`text`].
pub const TEXT_HEIGHT: i64 = 10;

/// Sets one pixel, if inside.
pub fn put(img: &mut [u8], h: usize, w: usize, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
        let i = (y as usize * w + x as usize) * 3;
        img[i..i + 3].copy_from_slice(&c);
    }
}

/// Text with its top-left at (x, y), 2x scaled, with a dark outline.
pub fn text(img: &mut [u8], h: usize, w: usize, x: i64, y: i64, s: &str, c: [u8; 3]) {
    for pass in 0..2 {
        for (k, ch) in s.chars().enumerate() {
            for (row, bits) in glyph(ch).iter().enumerate() {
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

/// A filled rectangle `[x0, x1) x [y0, y1)`.
pub fn fill(img: &mut [u8], h: usize, w: usize, (x0, y0, x1, y1): (i64, i64, i64, i64), c: [u8; 3]) {
    for y in y0..y1 {
        for x in x0..x1 {
            put(img, h, w, x, y, c);
        }
    }
}

/// A circle of radius `r` (two pixels thick) about (cx, cy).
pub fn circle(img: &mut [u8], h: usize, w: usize, cx: f32, cy: f32, r: f32, c: [u8; 3]) {
    let steps = ((r * 8.0).ceil() as usize).clamp(16, 4096);
    for k in 0..steps {
        let a = k as f32 / steps as f32 * std::f32::consts::TAU;
        for t in [-0.5f32, 0.5] {
            let (x, y) = (cx + (r + t) * a.cos(), cy + (r + t) * a.sin());
            put(img, h, w, x.floor() as i64, y.floor() as i64, c);
        }
    }
}

/// Places labels without overlaps: each label tries positions around its anchor and takes the
/// first that is inside the picture and clear of the labels placed before it.
#[derive(Default)]
pub struct Labels {
    placed: Vec<(i64, i64, i64, i64)>,
}

impl Labels {
    /// Where to draw `s` near the anchor (x, y), at least `gap` pixels from it; None when every
    /// position overlaps another label or leaves the picture (the label is then better left out).
    pub fn place(&mut self, (h, w): (usize, usize), x: i64, y: i64, gap: i64, s: &str) -> Option<(i64, i64)> {
        let (tw, th) = (text_width(s), TEXT_HEIGHT);
        let g = gap.max(2);
        let tries = [
            (x + g, y - g - th),
            (x + g, y + g),
            (x - g - tw, y - g - th),
            (x - g - tw, y + g),
            (x - tw / 2, y + g + 2),
            (x - tw / 2, y - g - th - 2),
        ];
        for (lx, ly) in tries {
            let rect = (lx - 1, ly - 1, lx + tw + 1, ly + th + 1);
            let inside = rect.0 >= 0 && rect.1 >= 0 && rect.2 <= w as i64 && rect.3 <= h as i64;
            let clear = self.placed.iter().all(|p| rect.2 <= p.0 || p.2 <= rect.0 || rect.3 <= p.1 || p.3 <= rect.1);
            if inside && clear {
                self.placed.push(rect);
                return Some((lx, ly));
            }
        }
        None
    }

    /// Marks a rectangle as taken (a legend).
    pub fn reserve(&mut self, rect: (i64, i64, i64, i64)) {
        self.placed.push(rect);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_never_overlap_and_stay_inside() {
        let (h, w) = (120, 160);
        let mut l = Labels::default();
        let mut rects = vec![];
        for k in 0..12 {
            if let Some((x, y)) = l.place((h, w), 60 + k, 60, 3, "1 2.5m") {
                rects.push((x, y, x + text_width("1 2.5m"), y + TEXT_HEIGHT));
            }
        }
        assert!(rects.len() >= 4 && rects.len() < 12, "{} placed: {rects:?}", rects.len());
        for (i, a) in rects.iter().enumerate() {
            assert!(a.0 >= 0 && a.1 >= 0 && a.2 <= w as i64 && a.3 <= h as i64);
            for b in &rects[i + 1..] {
                assert!(a.2 <= b.0 || b.2 <= a.0 || a.3 <= b.1 || b.3 <= a.1, "{a:?} {b:?}");
            }
        }
    }
}
