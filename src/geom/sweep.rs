//! Solid beams: a cross-section outline swept along a rod's centreline with its material frame.

use nalgebra::{Vector2, Vector3};

type V2 = Vector2<f64>;
type V3 = Vector3<f64>;

/// A triangle mesh swept along a centreline.
#[derive(Clone, Debug, PartialEq)]
pub struct SweptMesh {
    pub vertices: Vec<V3>,
    pub faces: Vec<[usize; 3]>,
    /// For every mesh vertex, the centreline vertex whose ring it belongs to.
    pub centerline_vertex: Vec<usize>,
}

/// Sweeps `outline` (a simple polygon in `(d1, d2)` section coordinates, either orientation)
/// along `centerline` (`n ≥ 2` points) with the per-edge material directors `d1`, `d2`
/// (`n − 1` each). At a vertex the frame is the normalised mean of its edges' frames,
/// re-orthogonalised to the mean tangent. The result is closed: side quads split into two
/// triangles, and both ends capped by an ear-clipping triangulation of the outline.
/// Returns `None` for degenerate input (fewer than 2 points or 3 outline points, or
/// mismatched lengths).
pub fn sweep_section(centerline: &[V3], d1: &[V3], d2: &[V3], outline: &[V2]) -> Option<SweptMesh> {
    let n = centerline.len();
    let k = outline.len();
    if n < 2 || k < 3 || d1.len() != n - 1 || d2.len() != n - 1 {
        return None;
    }
    // Counter-clockwise outline, so that every ring has the same orientation.
    let mut outline = outline.to_vec();
    if signed_area(&outline) < 0.0 {
        outline.reverse();
    }
    let mut vertices = Vec::with_capacity(n * k);
    let mut centerline_vertex = Vec::with_capacity(n * k);
    for i in 0..n {
        let (a, b) = (i.saturating_sub(1), i.min(n - 2));
        let t = ((centerline[b + 1] - centerline[b]).normalize()
            + (centerline[a + 1] - centerline[a]).normalize())
        .normalize();
        let e1 = d1[a] + d1[b];
        let e1 = (e1 - t * t.dot(&e1)).normalize();
        let mut e2 = t.cross(&e1);
        if e2.dot(&(d2[a] + d2[b])) < 0.0 {
            e2 = -e2;
        }
        for p in &outline {
            vertices.push(centerline[i] + e1 * p.x + e2 * p.y);
            centerline_vertex.push(i);
        }
    }
    let mut faces = Vec::with_capacity(2 * k * (n - 1) + 2 * (k - 2));
    for i in 0..n - 1 {
        let (r0, r1) = (i * k, (i + 1) * k);
        for j in 0..k {
            let jn = (j + 1) % k;
            faces.push([r0 + j, r0 + jn, r1 + jn]);
            faces.push([r0 + j, r1 + jn, r1 + j]);
        }
    }
    let cap = ear_clip(&outline)?;
    let last = (n - 1) * k;
    for [a, b, c] in &cap {
        faces.push([*a, *c, *b]);
        faces.push([last + a, last + b, last + c]);
    }
    Some(SweptMesh {
        vertices,
        faces,
        centerline_vertex,
    })
}

fn signed_area(p: &[V2]) -> f64 {
    let n = p.len();
    0.5 * (0..n)
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
}

fn cross(o: V2, a: V2, b: V2) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Ear-clipping triangulation of a simple counter-clockwise polygon (indices into it).
fn ear_clip(p: &[V2]) -> Option<Vec<[usize; 3]>> {
    let mut idx: Vec<usize> = (0..p.len()).collect();
    let mut out = Vec::with_capacity(p.len() - 2);
    while idx.len() > 3 {
        let m = idx.len();
        let ear = (0..m).find(|&i| {
            let (a, b, c) = (idx[(i + m - 1) % m], idx[i], idx[(i + 1) % m]);
            if cross(p[a], p[b], p[c]) <= 0.0 {
                return false; // reflex or degenerate corner
            }
            // No other vertex inside the candidate triangle.
            idx.iter().all(|&q| {
                q == a
                    || q == b
                    || q == c
                    || cross(p[a], p[b], p[q]) < 0.0
                    || cross(p[b], p[c], p[q]) < 0.0
                    || cross(p[c], p[a], p[q]) < 0.0
            })
        })?;
        let (a, b, c) = (idx[(ear + m - 1) % m], idx[ear], idx[(ear + 1) % m]);
        out.push([a, b, c]);
        idx.remove(ear);
    }
    out.push([idx[0], idx[1], idx[2]]);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight beam along x with a 2 × 1 rectangle: 4·n vertices, a closed surface (every
    /// edge shared by exactly two faces), its volume (divergence theorem) the prism's.
    #[test]
    fn straight_rectangular_beam_is_a_closed_prism() {
        let n = 5;
        let line: Vec<V3> = (0..n).map(|i| V3::new(i as f64, 0.0, 0.0)).collect();
        let d1 = vec![V3::y(); n - 1];
        let d2 = vec![V3::z(); n - 1];
        let rect = [
            V2::new(-1.0, -0.5),
            V2::new(1.0, -0.5),
            V2::new(1.0, 0.5),
            V2::new(-1.0, 0.5),
        ];
        let m = sweep_section(&line, &d1, &d2, &rect).unwrap();
        assert_eq!(m.vertices.len(), 4 * n);
        assert_eq!(m.faces.len(), 2 * 4 * (n - 1) + 2 * 2);
        let mut edges = std::collections::HashMap::new();
        for f in &m.faces {
            for e in 0..3 {
                let (a, b) = (f[e], f[(e + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2), "not closed");
        let volume: f64 = m
            .faces
            .iter()
            .map(|f| {
                let (a, b, c) = (m.vertices[f[0]], m.vertices[f[1]], m.vertices[f[2]]);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        assert!(
            (volume.abs() - 2.0 * 1.0 * (n - 1) as f64).abs() < 1e-12,
            "{volume}"
        );
    }

    /// The L outline (non-convex) triangulates into n − 2 triangles covering its area.
    #[test]
    fn ear_clipping_covers_a_non_convex_outline() {
        let l = [
            V2::new(0.0, 0.0),
            V2::new(3.0, 0.0),
            V2::new(3.0, 1.0),
            V2::new(1.0, 1.0),
            V2::new(1.0, 2.0),
            V2::new(0.0, 2.0),
        ];
        let t = ear_clip(&l).unwrap();
        assert_eq!(t.len(), 4);
        let area: f64 = t
            .iter()
            .map(|&[a, b, c]| 0.5 * cross(l[a], l[b], l[c]))
            .sum();
        assert!((area - signed_area(&l)).abs() < 1e-12 && (area - 4.0).abs() < 1e-12);
    }
}
