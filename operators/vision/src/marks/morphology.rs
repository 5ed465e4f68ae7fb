//! Binary masks as rows of 64-bit words over a local window, with the two operations the
//! renderer needs: the square dilation of eq. 3.17 (separable: a row pass of shifted ORs, then
//! a column pass of ORed rows) and the exact Euclidean distance transform of Felzenszwalb and
//! Huttenlocher ("Distance Transforms of Sampled Functions", Theory of Computing 8, 2012) for the
//! label point of a non-convex mask.

/// A bit per pixel over the window `[x0, x0 + width) × [y0, y0 + height)` of the image
/// (coordinates may start left of or above the image).
#[derive(Clone, Debug, Default)]
pub struct BitWindow {
    pub x0: i64,
    pub y0: i64,
    pub width: usize,
    pub height: usize,
    words_per_row: usize,
    bits: Vec<u64>,
}

impl BitWindow {
    /// An empty window, reusing `self`'s memory.
    pub fn reset(&mut self, x0: i64, y0: i64, width: usize, height: usize) {
        self.x0 = x0;
        self.y0 = y0;
        self.width = width;
        self.height = height;
        self.words_per_row = width.div_ceil(64).max(1);
        self.bits.clear();
        self.bits.resize(self.words_per_row * height, 0);
    }

    fn row(&self, y: usize) -> &[u64] {
        &self.bits[y * self.words_per_row..(y + 1) * self.words_per_row]
    }

    fn row_mut(&mut self, y: usize) -> &mut [u64] {
        &mut self.bits[y * self.words_per_row..(y + 1) * self.words_per_row]
    }

    /// Sets image pixels `[x_start, x_end)` of image row `y` (clipped to the window).
    pub fn set_span(&mut self, y: i64, x_start: i64, x_end: i64) {
        let ly = y - self.y0;
        if ly < 0 || ly >= self.height as i64 {
            return;
        }
        let a = (x_start - self.x0).max(0) as usize;
        let b = ((x_end - self.x0).max(0) as usize).min(self.width);
        if a >= b {
            return;
        }
        let row = self.row_mut(ly as usize);
        let (wa, wb) = (a / 64, (b - 1) / 64);
        for (w, word) in row.iter_mut().enumerate().take(wb + 1).skip(wa) {
            let lo = if w == wa { a % 64 } else { 0 };
            let hi = if w == wb { (b - 1) % 64 + 1 } else { 64 };
            let mask = if hi - lo == 64 { u64::MAX } else { ((1u64 << (hi - lo)) - 1) << lo };
            *word |= mask;
        }
    }

    /// Whether image pixel (x, y) is set.
    pub fn get(&self, x: i64, y: i64) -> bool {
        let (lx, ly) = (x - self.x0, y - self.y0);
        if lx < 0 || ly < 0 || lx >= self.width as i64 || ly >= self.height as i64 {
            return false;
        }
        self.row(ly as usize)[lx as usize / 64] >> (lx as usize % 64) & 1 == 1
    }

    /// `out = self` dilated by a `k`×`k` square anchored at its centre as OpenCV's `dilate`
    /// anchors it: a pixel is set when any pixel at offsets `-⌊k/2⌋ ..= k-1-⌊k/2⌋` (in x and y)
    /// from it is. `out` must have this window's shape.
    pub fn dilate_into(&self, k: usize, out: &mut BitWindow, scratch: &mut Vec<u64>) {
        let before = (k / 2) as i64;
        let after = k as i64 - 1 - before;
        let n = self.words_per_row;
        scratch.clear();
        scratch.resize(n * self.height, 0);
        // Row pass: bit x gets bit x + o of the source, o in -before..=after.
        for y in 0..self.height {
            let src = self.row(y);
            let dst = &mut scratch[y * n..(y + 1) * n];
            for o in -before..=after {
                or_shifted(dst, src, o);
            }
            if !self.width.is_multiple_of(64) {
                dst[n - 1] &= (1u64 << (self.width % 64)) - 1;
            }
        }
        // Column pass.
        for y in 0..self.height {
            let lo = (y as i64 - before).max(0) as usize;
            let hi = ((y as i64 + after) as usize).min(self.height - 1);
            let dst = out.row_mut(y);
            dst.fill(0);
            for yy in lo..=hi {
                for (d, s) in dst.iter_mut().zip(&scratch[yy * n..(yy + 1) * n]) {
                    *d |= *s;
                }
            }
        }
    }

    /// Calls `pixel(x, y)` for every pixel set in `self` and not in `minus`, inside
    /// `[0, width) × [0, height)` of the image.
    pub fn for_each_difference(
        &self,
        minus: &BitWindow,
        width: usize,
        height: usize,
        mut pixel: impl FnMut(usize, usize),
    ) {
        for ly in 0..self.height {
            let y = self.y0 + ly as i64;
            if y < 0 || y >= height as i64 {
                continue;
            }
            for (w, (&a, &b)) in self.row(ly).iter().zip(minus.row(ly)).enumerate() {
                let mut bits = a & !b;
                while bits != 0 {
                    let bit = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let x = self.x0 + (w * 64 + bit) as i64;
                    if x >= 0 && x < width as i64 {
                        pixel(x as usize, y as usize);
                    }
                }
            }
        }
    }

    /// The set pixel farthest from any unset pixel (outside the window counts as unset), ties
    /// broken towards `near`: the inner point of a non-convex mask. `None` for an empty window.
    pub fn deepest_point(&self, near: [f64; 2]) -> Option<[i64; 2]> {
        let (w, h) = (self.width, self.height);
        // Squared distance to the nearest unset pixel: 0 on unset pixels, "infinite" on set
        // ones, then the exact 1-D transform along rows and columns.
        const INF: f64 = 1e20;
        let mut f = vec![0.0f64; w * h];
        let mut any = false;
        for y in 0..h {
            for x in 0..w {
                if self.row(y)[x / 64] >> (x % 64) & 1 == 1 {
                    // Pixels on the window's border are one step from the outside.
                    f[y * w + x] = INF;
                    any = true;
                }
            }
        }
        if !any {
            return None;
        }
        let mut line = Vec::new();
        let mut out = Vec::new();
        for y in 0..h {
            line.clear();
            line.push(0.0);
            line.extend_from_slice(&f[y * w..(y + 1) * w]);
            line.push(0.0);
            distance_1d(&line, &mut out);
            f[y * w..(y + 1) * w].copy_from_slice(&out[1..w + 1]);
        }
        for x in 0..w {
            line.clear();
            line.push(0.0);
            line.extend((0..h).map(|y| f[y * w + x]));
            line.push(0.0);
            distance_1d(&line, &mut out);
            for y in 0..h {
                f[y * w + x] = out[y + 1];
            }
        }
        let mut best: Option<(f64, f64, [i64; 2])> = None;
        for y in 0..h {
            for x in 0..w {
                let d = f[y * w + x];
                if d == 0.0 {
                    continue;
                }
                let (ix, iy) = (self.x0 + x as i64, self.y0 + y as i64);
                let near_d = (ix as f64 - near[0]).powi(2) + (iy as f64 - near[1]).powi(2);
                if best.is_none_or(|(bd, bn, _)| d > bd || (d == bd && near_d < bn)) {
                    best = Some((d, near_d, [ix, iy]));
                }
            }
        }
        best.map(|b| b.2)
    }
}

/// `dst |= src` shifted so that bit x of the result is bit x + o of `src` (zeros shifted in).
fn or_shifted(dst: &mut [u64], src: &[u64], o: i64) {
    let n = src.len() as i64;
    let (words, bits) = (o.div_euclid(64), o.rem_euclid(64) as u32);
    for (i, d) in dst.iter_mut().enumerate() {
        let j = i as i64 + words;
        let lo = if (0..n).contains(&j) { src[j as usize] } else { 0 };
        let v = if bits == 0 {
            lo
        } else {
            let hi = if (0..n).contains(&(j + 1)) { src[(j + 1) as usize] } else { 0 };
            (lo >> bits) | (hi << (64 - bits))
        };
        *d |= v;
    }
}

/// The exact 1-D squared distance transform of `f` (lower envelope of parabolas).
fn distance_1d(f: &[f64], out: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f64; n + 1];
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * q as f64 - 2.0 * p as f64);
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0: the new parabola replaces the first.
                v[0] = q;
                z[0] = f64::NEG_INFINITY;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *o = (q as f64 - p as f64).powi(2) + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window_with(x0: i64, y0: i64, w: usize, h: usize, pixels: &[(i64, i64)]) -> BitWindow {
        let mut b = BitWindow::default();
        b.reset(x0, y0, w, h);
        for &(x, y) in pixels {
            b.set_span(y, x, x + 1);
        }
        b
    }

    #[test]
    fn dilation_matches_the_definition_across_word_boundaries() {
        for k in [2usize, 3, 6, 9] {
            let pixels = [(60, 3), (64, 3), (130, 7), (0, 0)];
            let m = window_with(-5, -5, 150, 20, &pixels);
            let mut d = window_with(-5, -5, 150, 20, &[]);
            m.dilate_into(k, &mut d, &mut Vec::new());
            let (before, after) = ((k / 2) as i64, k as i64 - 1 - (k / 2) as i64);
            for y in -5..15 {
                for x in -5..145 {
                    // Set when p + o is a mask pixel for some o in -before..=after (both axes).
                    let truth = pixels.iter().any(|&(px, py)| {
                        (-before..=after).contains(&(px - x)) && (-before..=after).contains(&(py - y))
                    });
                    assert_eq!(d.get(x, y), truth, "k {k} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn the_deepest_point_of_an_l_is_in_its_corner_block() {
        // An L: a 20×4 bar along the bottom and a 4×20 bar up the left side.
        let mut m = BitWindow::default();
        m.reset(0, 0, 20, 20);
        for y in 0..20 {
            m.set_span(y, 0, 4);
        }
        for y in 16..20 {
            m.set_span(y, 0, 20);
        }
        let p = m.deepest_point([7.0, 12.0]).unwrap();
        assert!(m.get(p[0], p[1]), "{p:?} is inside");
        assert!(p[0] < 4 || p[1] >= 16);
        assert!(
            BitWindow { width: 3, height: 3, words_per_row: 1, bits: vec![0; 3], ..Default::default() }
                .deepest_point([0.0, 0.0])
                .is_none()
        );
    }

    #[test]
    fn distance_1d_is_exact() {
        let f = [0.0, 1e20, 1e20, 1e20, 0.0, 1e20];
        let mut out = Vec::new();
        distance_1d(&f, &mut out);
        assert_eq!(out, vec![0.0, 1.0, 4.0, 1.0, 0.0, 1.0]);
    }
}
