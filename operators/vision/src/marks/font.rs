//! The digits of mark labels, rasterised once per size with `ab_glyph` from the vendored
//! DejaVu Sans Bold (`fonts/`, Bitstream Vera licence in `fonts/LICENSE-DejaVu`).
//!
//! Label boxes are sized from the glyphs' own outline bounds, not from a text-size helper (whose
//! box and drawn position disagree by a pixel or two), so a number sits centred in its box.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};

/// DejaVu Sans Bold: wide, heavy digits that stay legible small.
static FONT_BYTES: &[u8] = include_bytes!("../../fonts/DejaVuSans-Bold.ttf");

/// One digit's coverage (0..=255) and where it sits relative to the pen on the baseline.
#[derive(Clone, Debug)]
struct Digit {
    width: usize,
    height: usize,
    /// Top-left of the bitmap relative to the pen (x right, y down from the baseline).
    left: i32,
    top: i32,
    advance: f32,
    coverage: Vec<u8>,
}

/// The ten digits at one pixel size.
#[derive(Clone, Debug)]
pub struct DigitFont {
    pub px: f32,
    digits: Vec<Digit>,
    /// Highest top (most negative) and lowest bottom of the digits, from the baseline.
    top: i32,
    bottom: i32,
}

/// Where a number's pixels go, and the box it needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TextSize {
    pub width: u32,
    pub height: u32,
}

impl DigitFont {
    /// The digits at `px` pixels (the em size).
    pub fn new(px: f32) -> DigitFont {
        let font = FontRef::try_from_slice(FONT_BYTES).expect("the vendored font parses");
        let scale = PxScale::from(px);
        let scaled = font.as_scaled(scale);
        let mut digits = Vec::with_capacity(10);
        let (mut top, mut bottom) = (i32::MAX, i32::MIN);
        for c in '0'..='9' {
            let id = font.glyph_id(c);
            let advance = scaled.h_advance(id);
            let glyph = id.with_scale_and_position(scale, point(0.0, 0.0));
            let digit = match font.outline_glyph(glyph) {
                Some(outline) => {
                    let b = outline.px_bounds();
                    let (w, h) = ((b.max.x - b.min.x) as usize, (b.max.y - b.min.y) as usize);
                    let mut coverage = vec![0u8; w * h];
                    outline.draw(|x, y, c| {
                        let (x, y) = (x as usize, y as usize);
                        if x < w && y < h {
                            coverage[y * w + x] = (c.clamp(0.0, 1.0) * 255.0).round() as u8;
                        }
                    });
                    Digit { width: w, height: h, left: b.min.x as i32, top: b.min.y as i32, advance, coverage }
                }
                None => Digit { width: 0, height: 0, left: 0, top: 0, advance, coverage: vec![] },
            };
            top = top.min(digit.top);
            bottom = bottom.max(digit.top + digit.height as i32);
            digits.push(digit);
        }
        DigitFont { px, digits, top, bottom }
    }

    fn digits_of(n: u32) -> impl Iterator<Item = usize> {
        let s = n.to_string();
        s.into_bytes().into_iter().map(|b| (b - b'0') as usize)
    }

    /// The size of `n`'s ink: pen advance of its digits by the digits' common height.
    pub fn measure(&self, n: u32) -> TextSize {
        let width: f32 = Self::digits_of(n).map(|d| self.digits[d].advance).sum();
        TextSize { width: width.ceil() as u32, height: (self.bottom - self.top).max(0) as u32 }
    }

    /// Draws `n` with its ink box's top-left at `at` = (x, y) on `image` (`size` = width,
    /// height), blending `colour` by coverage.
    pub fn draw(&self, n: u32, at: (i64, i64), colour: [u8; 3], image: &mut [[u8; 3]], size: (usize, usize)) {
        let ((x, y), (width, height)) = (at, size);
        let mut pen = x as f32;
        let baseline = y - self.top as i64;
        for d in Self::digits_of(n) {
            let g = &self.digits[d];
            let gx = pen.round() as i64 + g.left as i64;
            let gy = baseline + g.top as i64;
            for row in 0..g.height {
                let py = gy + row as i64;
                if py < 0 || py >= height as i64 {
                    continue;
                }
                for col in 0..g.width {
                    let px = gx + col as i64;
                    let c = g.coverage[row * g.width + col] as u32;
                    if c == 0 || px < 0 || px >= width as i64 {
                        continue;
                    }
                    let dst = &mut image[py as usize * width + px as usize];
                    for k in 0..3 {
                        dst[k] = ((colour[k] as u32 * c + dst[k] as u32 * (255 - c) + 127) / 255) as u8;
                    }
                }
            }
            pen += g.advance;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digits_have_ink_and_numbers_grow_with_their_digits() {
        let font = DigitFont::new(20.0);
        let one = font.measure(7);
        let three = font.measure(123);
        assert!(one.width > 5 && one.height > 10 && one.height <= 20, "{one:?}");
        assert_eq!(three.height, one.height);
        assert!(three.width > 2 * one.width);
        let (w, h) = (40usize, 30usize);
        let mut image = vec![[0u8; 3]; w * h];
        font.draw(8, (5, 5), [255, 255, 255], &mut image, (w, h));
        let ink: Vec<(usize, usize)> = (0..w * h).filter(|&i| image[i][0] > 128).map(|i| (i % w, i / w)).collect();
        assert!(ink.len() > 30);
        // The ink stays in the measured box (give or take the antialiased edge).
        let size = font.measure(8);
        assert!(
            ink.iter().all(|&(x, y)| x + 1 >= 5
                && x <= 5 + size.width as usize
                && y + 1 >= 5
                && y <= 5 + size.height as usize)
        );
    }
}
