//! Colour maps of the design views: the static SVG views, the glTF vertex colours and the
//! interactive viewer use these (the viewer receives the anchors with its model data, so the
//! three cannot drift apart).

/// An sRGB colour, 8 bits per channel.
pub type Rgb = [u8; 3];

/// A sequential colour map, piecewise linear between equally spaced anchors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColourMap {
    /// Dark violet → green → yellow: von Mises stress.
    Viridis,
    /// Dark blue → magenta → yellow: distance to the target surface.
    Plasma,
}

/// Samples of viridis at 0, 1/8, …, 1.
const VIRIDIS: [Rgb; 9] = [
    [68, 1, 84],
    [71, 44, 122],
    [59, 81, 139],
    [44, 113, 142],
    [33, 144, 141],
    [39, 173, 129],
    [92, 200, 99],
    [170, 220, 50],
    [253, 231, 37],
];

/// Samples of plasma at 0, 1/7, …, 1.
const PLASMA: [Rgb; 8] = [
    [13, 8, 135],
    [83, 2, 163],
    [139, 10, 165],
    [184, 50, 137],
    [219, 92, 104],
    [244, 136, 73],
    [254, 188, 43],
    [240, 249, 33],
];

/// Family A and family B beams (blue, red).
pub const FAMILY_COLOURS: [Rgb; 2] = [[31, 119, 180], [214, 39, 40]];

/// Joint markers of the flat layout.
pub const JOINT_COLOUR: Rgb = [40, 40, 40];

impl ColourMap {
    /// The anchors, equally spaced over [0, 1].
    pub fn anchors(self) -> &'static [Rgb] {
        match self {
            ColourMap::Viridis => &VIRIDIS,
            ColourMap::Plasma => &PLASMA,
        }
    }

    /// The colour at `t` (clamped to [0, 1]; NaN maps to 0).
    pub fn at(self, t: f64) -> Rgb {
        let a = self.anchors();
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let x = t * (a.len() - 1) as f64;
        let i = (x.floor() as usize).min(a.len() - 2);
        let f = x - i as f64;
        let mix = |c: usize| (a[i][c] as f64 + f * (a[i + 1][c] as f64 - a[i][c] as f64)).round();
        [mix(0) as u8, mix(1) as u8, mix(2) as u8]
    }
}

/// `#rrggbb`.
pub fn hex(c: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Linear sRGB components in [0, 1] (glTF's `COLOR_0` is linear).
pub fn linear(c: Rgb) -> [f32; 3] {
    c.map(|v| {
        let s = v as f64 / 255.0;
        let l = if s <= 0.04045 {
            s / 12.92
        } else {
            ((s + 0.055) / 1.055).powf(2.4)
        };
        l as f32
    })
}

/// A value range drawn with a colour map, with the label of its colour bar.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourScale {
    pub map: ColourMap,
    pub min: f64,
    pub max: f64,
    /// What the values are, with their unit (the colour bar's title).
    pub label: String,
}

impl ColourScale {
    /// The range of the finite `values` (0..1 when there are none; a constant field gets a
    /// range of ±½ around its value so that it shows in the middle of the map).
    pub fn covering<'a>(
        map: ColourMap,
        values: impl IntoIterator<Item = &'a f64>,
        label: impl Into<String>,
    ) -> Self {
        let (mut min, mut max) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in values.into_iter().filter(|v| v.is_finite()) {
            min = min.min(v);
            max = max.max(v);
        }
        if min > max {
            (min, max) = (0.0, 1.0);
        } else if max - min <= 1e-12 * max.abs().max(1e-300) {
            (min, max) = (min - 0.5, max + 0.5);
        }
        ColourScale {
            map,
            min,
            max,
            label: label.into(),
        }
    }

    /// Where `v` lies in the range, in [0, 1].
    pub fn fraction(&self, v: f64) -> f64 {
        ((v - self.min) / (self.max - self.min)).clamp(0.0, 1.0)
    }

    pub fn colour(&self, v: f64) -> Rgb {
        self.map.at(self.fraction(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_hit_their_anchors_and_interpolate_between_them() {
        for map in [ColourMap::Viridis, ColourMap::Plasma] {
            let a = map.anchors();
            let n = a.len() - 1;
            for (i, &c) in a.iter().enumerate() {
                assert_eq!(map.at(i as f64 / n as f64), c);
            }
            assert_eq!(map.at(-1.0), a[0]);
            assert_eq!(map.at(2.0), a[n]);
            assert_eq!(map.at(f64::NAN), a[0]);
            // Half-way between the first two anchors.
            let mid = map.at(0.5 / n as f64);
            for ch in 0..3 {
                let expect = (a[0][ch] as f64 + a[1][ch] as f64) / 2.0;
                assert!((mid[ch] as f64 - expect).abs() <= 0.5 + 1e-9);
            }
        }
    }

    #[test]
    fn scales_cover_their_values() {
        let s = ColourScale::covering(ColourMap::Viridis, &[3.0, f64::NAN, 1.0, 2.0], "x");
        assert_eq!((s.min, s.max), (1.0, 3.0));
        assert_eq!(s.colour(1.0), VIRIDIS[0]);
        assert_eq!(s.colour(3.0), VIRIDIS[8]);
        assert_eq!(s.fraction(2.0), 0.5);
        let flat = ColourScale::covering(ColourMap::Plasma, &[2.0, 2.0], "x");
        assert_eq!((flat.min, flat.max), (1.5, 2.5));
        let empty = ColourScale::covering(ColourMap::Plasma, &[], "x");
        assert_eq!((empty.min, empty.max), (0.0, 1.0));
    }

    #[test]
    fn hex_and_linear_forms() {
        assert_eq!(hex([31, 119, 180]), "#1f77b4");
        assert_eq!(linear([255, 0, 0]), [1.0, 0.0, 0.0]);
        // sRGB 0.5 is about 0.214 linear.
        assert!((linear([128, 128, 128])[0] - 0.2158).abs() < 1e-3);
    }
}
