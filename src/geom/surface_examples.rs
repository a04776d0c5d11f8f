//! Named target surfaces, generated rather than stored: the double bumps of the authors' example
//! (docs/design/MATH.md §9.2) and a three-bump surface of our own for the paper's 3Bumps rows.

use std::f64::consts::PI;

use nalgebra::Vector3;

/// Control points per direction of the double-bump net: 10 along u (the sector's arc), 7 along v
/// (its radius).
pub const DOUBLE_BUMPS_NET: (usize, usize) = (10, 7);

/// The samples `(x, y, h)` of `h = Σ_i w_i exp(−ε²|x − c_i|²)` (`eps2` = ε²) on a `net.0 × net.1`
/// grid spanning `[0, size.0] × [0, size.1]`, u-major (`index = iu·net.1 + iv`).
fn gaussian_bump_samples(
    net: (usize, usize),
    size: (f64, f64),
    centres: &[(f64, f64)],
    weights: &[f64],
    eps2: f64,
) -> Vec<(f64, f64, f64)> {
    let (n_u, n_v) = net;
    let height = |x: f64, y: f64| -> f64 {
        centres
            .iter()
            .zip(weights)
            .map(|(&(cx, cy), &w)| w * (-eps2 * ((x - cx).powi(2) + (y - cy).powi(2))).exp())
            .sum()
    };
    (0..n_u * n_v)
        .map(|index| {
            let (iu, iv) = (index / n_v, index % n_v);
            let x = size.0 * iu as f64 / (n_u - 1) as f64;
            let y = size.1 * iv as f64 / (n_v - 1) as f64;
            (x, y, height(x, y))
        })
        .collect()
}

/// The double-bump control net (MATH.md §9.2), u-major: heights
/// `10·h/max h` with `h = Σ_i w_i exp(−ε²|x − c_i|²)` (centres `(40/6, 4)` and `(28, 12)`,
/// weights 0.43 and 0.57, `ε = 1/8`) sampled on a 10 × 7 grid of the rectangle `[0, 40] × [0, 20]`,
/// the rectangle then bent onto the annular sector of radii 30 → 50 and angular span π/3
/// (x along the arc, y along the radius), and the net recentred in xy. The normalisation to a
/// unit maximum over the samples is inferred.
pub fn double_bumps_net() -> Vec<Vector3<f64>> {
    let samples = gaussian_bump_samples(
        DOUBLE_BUMPS_NET,
        (40.0, 20.0),
        &[(40.0 / 6.0, 4.0), (28.0, 12.0)],
        &[0.43, 0.57],
        1.0 / 64.0,
    );
    let max_h = samples.iter().map(|s| s.2).fold(0.0_f64, f64::max);
    let mut points: Vec<Vector3<f64>> = samples
        .iter()
        .map(|&(x, y, h)| {
            let radius = 30.0 + y;
            let angle = (x / 40.0 - 0.5) * PI / 3.0;
            Vector3::new(radius * angle.cos(), radius * angle.sin(), 10.0 * h / max_h)
        })
        .collect();
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.x).sum::<f64>() / n;
    let my = points.iter().map(|p| p.y).sum::<f64>() / n;
    for p in &mut points {
        p.x -= mx;
        p.y -= my;
    }
    points
}

/// Control points per direction of the three-bump net (ours): 10 × 10 over a square.
pub const THREE_BUMPS_NET: (usize, usize) = (10, 10);

/// A three-bump control net of our own, standing in for the paper's 3Bumps target (Fig. 5),
/// whose surface is not published. Heights `8·h/max h` with
/// `h = Σ_i w_i exp(−ε²|x − c_i|²)`, three bumps at the corners of a triangle (centres
/// `(12, 12)`, `(30, 14)`, `(20, 30)` with weights 1, 0.8, 0.9, `ε = 1/9`), sampled on a 10 × 10
/// grid of the square `[0, 42]²` and recentred in xy. Like the paper's surface it has three
/// separate peaks with saddle-shaped passes between them, so the deployed shell must bend both
/// ways.
pub fn three_bumps_net() -> Vec<Vector3<f64>> {
    let side = 42.0;
    let samples = gaussian_bump_samples(
        THREE_BUMPS_NET,
        (side, side),
        &[(12.0, 12.0), (30.0, 14.0), (20.0, 30.0)],
        &[1.0, 0.8, 0.9],
        1.0 / 81.0,
    );
    let max_h = samples.iter().map(|s| s.2).fold(0.0_f64, f64::max);
    samples
        .iter()
        .map(|&(x, y, h)| Vector3::new(x - side / 2.0, y - side / 2.0, 8.0 * h / max_h))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::bspline::BSplineSurface;

    /// The net is 10 × 7, recentred, its highest point 10 at the larger bump's sample, its arc
    /// spanning π/3 between radii 30 and 50; the bicubic surface over it is smooth and bounded by
    /// the net.
    #[test]
    fn double_bump_net_matches_its_definition() {
        let points = double_bumps_net();
        let (n_u, n_v) = DOUBLE_BUMPS_NET;
        assert_eq!(points.len(), n_u * n_v);
        let n = points.len() as f64;
        let mean_x = points.iter().map(|p| p.x).sum::<f64>() / n;
        let mean_y = points.iter().map(|p| p.y).sum::<f64>() / n;
        assert!(mean_x.abs() < 1e-12 && mean_y.abs() < 1e-12);
        let max_z = points.iter().map(|p| p.z).fold(f64::MIN, f64::max);
        assert!((max_z - 10.0).abs() < 1e-12);
        let min_z = points.iter().map(|p| p.z).fold(f64::MAX, f64::min);
        assert!(min_z > 0.0);
        // Radial distances from the sector's centre: the first row at 30, the last at 50.
        let centre_offset = {
            // Undo the recentring with one known point: the first sample is at radius 30,
            // angle −π/6; the sample at iv = n_v − 1 on the same ray at radius 50.
            let a = points[0];
            let b = points[n_v - 1];
            let dir = (b - a).xy().normalize();
            a.xy() - 30.0 * dir
        };
        for (index, p) in points.iter().enumerate() {
            let iv = index % n_v;
            let r = (p.xy() - centre_offset).norm();
            let expected = 30.0 + 20.0 * iv as f64 / (n_v - 1) as f64;
            assert!((r - expected).abs() < 1e-9, "{index}: {r} vs {expected}");
        }
        let first = points[0].xy() - centre_offset;
        let last = points[(n_u - 1) * n_v].xy() - centre_offset;
        let span = first.angle(&last);
        assert!((span - PI / 3.0).abs() < 1e-12);
        let surface = BSplineSurface::bicubic(n_u, n_v, points.clone()).unwrap();
        let mesh = surface.tessellate(20, 20).unwrap();
        assert!(mesh.vertices().iter().all(|v| v.z <= max_z + 1e-9));
    }

    /// The three-bump net is 10 × 10, centred, its highest sample 8; along the line between two
    /// bump centres the height dips (a pass), so the surface has three separate peaks.
    #[test]
    fn three_bump_net_has_three_peaks() {
        let points = three_bumps_net();
        let (n_u, n_v) = THREE_BUMPS_NET;
        assert_eq!(points.len(), n_u * n_v);
        let max_z = points.iter().map(|p| p.z).fold(f64::MIN, f64::max);
        assert!((max_z - 8.0).abs() < 1e-12);
        let n = points.len() as f64;
        assert!(points.iter().map(|p| p.x).sum::<f64>().abs() / n < 1e-12);
        let surface = BSplineSurface::bicubic(n_u, n_v, points).unwrap();
        let size = 41;
        let mesh = surface.tessellate(size, size).unwrap();
        // Local maxima of the tessellated heights (strictly above their 8 neighbours).
        let z = |i: usize, k: usize| mesh.vertices()[i * size + k].z;
        let mut peaks = 0;
        for i in 1..size - 1 {
            for k in 1..size - 1 {
                let here = z(i, k);
                let higher_than_all = (-1i32..=1).all(|di| {
                    (-1i32..=1).all(|dk| {
                        (di == 0 && dk == 0)
                            || here > z((i as i32 + di) as usize, (k as i32 + dk) as usize)
                    })
                });
                peaks += usize::from(higher_than_all);
            }
        }
        assert_eq!(peaks, 3);
    }
}
