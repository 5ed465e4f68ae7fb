//! Class id → display colour: the "different RGB values represent distinct semantic
//! information" of §4.2.2, applied to a voxel's winning label rather than averaged (eq. 4.9).

use std::collections::BTreeMap;

/// Colours for class ids: given ones first, otherwise a generated colour that is the same for
/// the same id in every run (hues spaced by the golden angle, so consecutive ids differ).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabelPalette {
    given: BTreeMap<u16, [u8; 3]>,
}

impl LabelPalette {
    /// Only generated colours.
    pub fn generated() -> LabelPalette {
        LabelPalette::default()
    }

    /// Given colours for some ids; others are generated.
    pub fn from_colours(colours: impl IntoIterator<Item = (u16, [u8; 3])>) -> LabelPalette {
        LabelPalette { given: colours.into_iter().collect() }
    }

    pub fn colour(&self, label: u16) -> [u8; 3] {
        if let Some(c) = self.given.get(&label) {
            return *c;
        }
        let hue = (label as f64 * 137.507_764_050_037_85).rem_euclid(360.0);
        let value = if label.is_multiple_of(2) { 0.95 } else { 0.75 };
        hsv_to_rgb(hue, 0.75, value)
    }
}

fn hsv_to_rgb(hue_degrees: f64, saturation: f64, value: f64) -> [u8; 3] {
    let c = value * saturation;
    let h = hue_degrees / 60.0;
    let x = c * (1.0 - (h.rem_euclid(2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = value - c;
    [r, g, b].map(|v| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_colours_are_stable_and_distinct_for_small_ids() {
        let p = LabelPalette::generated();
        let colours: Vec<[u8; 3]> = (0..16).map(|l| p.colour(l)).collect();
        assert_eq!(colours, (0..16).map(|l| p.colour(l)).collect::<Vec<_>>());
        for i in 0..16 {
            for j in i + 1..16 {
                assert_ne!(colours[i], colours[j], "ids {i} and {j}");
            }
        }
    }
}
