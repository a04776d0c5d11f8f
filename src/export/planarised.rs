//! The planarised layout of the flatten stage: `planarised.json` (flat joints, surface
//! parameters and joints, targets and the curves) and `planarised_flat.svg` (the flat layout's
//! straight segments and joints, for a look before the design is optimised).

use serde::Serialize;

pub const PLANARISED_FORMAT: &str = "cshell-batch-planarised-json/1";

/// `planarised.json`.
#[derive(Clone, Debug, Serialize)]
pub struct PlanarisedRecord<'a> {
    pub format: &'static str,
    pub units: &'a str,
    pub topology: &'a str,
    pub grid: [usize; 2],
    /// Joint lists of the curves and their families (`"A"`/`"B"`).
    pub curves: Vec<(&'a [usize], &'static str)>,
    /// Planarised flat joints `c*`.
    pub flat_joints: &'a [[f64; 2]],
    /// Unit surface parameters `(u*, v*)` and the surface joints `S(u*, v*)`.
    pub uv: &'a [[f64; 2]],
    pub surface_joints: &'a [[f64; 3]],
    /// Surface joints of the unperturbed uv grid.
    pub grid_surface_joints: &'a [[f64; 3]],
    /// The deployment's and the design optimisation's target joints.
    pub target_joints: Vec<[f64; 3]>,
    /// `ᾱ_t` (rad).
    pub target_angle: f64,
    pub pinned_joints: &'a [usize],
}

/// The flat layout as SVG: one line per segment, a dot per joint, in millimetres (`to_mm` per
/// length unit), y up as in the layout.
pub fn planarised_svg(flat: &[[f64; 2]], segments: &[[usize; 2]], to_mm: f64) -> String {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in flat {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k] * to_mm);
            hi[k] = hi[k].max(p[k] * to_mm);
        }
    }
    if !lo[0].is_finite() {
        (lo, hi) = ([0.0; 2], [1.0; 2]);
    }
    let size = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(f64::MIN_POSITIVE);
    let margin = 0.05 * size;
    let (w, h) = (hi[0] - lo[0] + 2.0 * margin, hi[1] - lo[1] + 2.0 * margin);
    // SVG's y grows downwards: flip about the layout's top.
    let at = |p: [f64; 2]| (p[0] * to_mm - lo[0] + margin, hi[1] - p[1] * to_mm + margin);
    let stroke = 0.004 * size;
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w:.3}mm\" height=\"{h:.3}mm\" viewBox=\"0 0 {w:.3} {h:.3}\">\n<g stroke=\"#1f4e99\" stroke-width=\"{stroke:.4}\" stroke-linecap=\"round\">\n"
    );
    for &[a, b] in segments {
        let ((x1, y1), (x2, y2)) = (at(flat[a]), at(flat[b]));
        svg.push_str(&format!(
            "<line x1=\"{x1:.4}\" y1=\"{y1:.4}\" x2=\"{x2:.4}\" y2=\"{y2:.4}\"/>\n"
        ));
    }
    svg.push_str("</g>\n<g fill=\"#c0392b\">\n");
    for p in flat {
        let (x, y) = at(*p);
        svg.push_str(&format!(
            "<circle cx=\"{x:.4}\" cy=\"{y:.4}\" r=\"{:.4}\"/>\n",
            2.0 * stroke
        ));
    }
    svg.push_str("</g>\n</svg>\n");
    svg
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square's four segments and joints land inside the view box, y flipped.
    #[test]
    fn svg_draws_every_segment_and_joint() {
        let flat = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        let segments = [[0, 1], [1, 2], [2, 3], [3, 0]];
        let svg = planarised_svg(&flat, &segments, 10.0);
        assert_eq!(svg.matches("<line").count(), 4);
        assert_eq!(svg.matches("<circle").count(), 4);
        assert!(svg.contains("viewBox=\"0 0 11.000 11.000\""));
        // Joint (0, 0) is at the bottom left: x = margin, y = size + margin.
        assert!(svg.contains("cx=\"0.5000\" cy=\"10.5000\""));
    }
}
