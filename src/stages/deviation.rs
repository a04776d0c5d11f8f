//! Target deviation (docs/design/MATH.md §11.2): distances of a linkage state to the target
//! surface.
//!
//! Samples are every joint and every centreline vertex except the two vertices at each
//! jointed segment end (the joint-edge vertices, which sit half an edge from the joint and
//! are offset by the layer thickness). Distances are exact closest points on the triangle
//! mesh.

use nalgebra::Vector3;

use crate::geom::mesh::{deviation_statistics, ClosestPointTree, DeviationStats};
use crate::linkage::Linkage;

/// Target deviation of one state.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetDeviation {
    /// `l0_T`: bounding-box diagonal of the target mesh's vertices.
    pub target_bbox_diagonal: f64,
    /// Distances of the joints, then of the centreline samples.
    pub joint_distances: Vec<f64>,
    pub centerline_distances: Vec<f64>,
    /// Over all samples, in length units and in % of `l0_T`.
    pub all: DeviationStats,
    pub all_percent: DeviationStats,
    /// Over the joints only.
    pub joints: DeviationStats,
}

/// Deviation of `linkage` from the mesh of `tree`; `None` for a linkage without joints (or
/// with a non-finite position).
pub fn target_deviation(linkage: &Linkage, tree: &ClosestPointTree) -> Option<TargetDeviation> {
    let mut samples: Vec<Vector3<f64>> = linkage.joints().iter().map(|j| j.position).collect();
    let num_joints = samples.len();
    for seg in linkage.segments() {
        let p = seg.rod.positions();
        let start = if seg.ends[0].is_some() { 2 } else { 0 };
        let end = p.len() - if seg.ends[1].is_some() { 2 } else { 0 };
        samples.extend_from_slice(&p[start.min(end)..end]);
    }
    let distances: Vec<f64> = tree
        .closest_points(&samples)
        .iter()
        .map(|c| c.distance())
        .collect();
    let stats = deviation_statistics(&distances).ok()?;
    let mut joint_distances = distances;
    let centerline_distances = joint_distances.split_off(num_joints);
    let l0 = tree.mesh().bbox_diagonal();
    Some(TargetDeviation {
        target_bbox_diagonal: l0,
        all_percent: stats.scaled(100.0 / l0),
        all: stats,
        joints: deviation_statistics(&joint_distances).ok()?,
        joint_distances,
        centerline_distances,
    })
}

/// Distance to the mesh of `tree` of every centreline vertex of every segment (joint-edge
/// vertices included), per segment: the per-vertex field of the design views and meshes.
pub fn centerline_vertex_distances(linkage: &Linkage, tree: &ClosestPointTree) -> Vec<Vec<f64>> {
    linkage
        .segments()
        .iter()
        .map(|seg| {
            tree.closest_points(seg.rod.positions())
                .iter()
                .map(|c| c.distance())
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::mesh::TriMesh;
    use crate::linkage::model::tests::load;

    /// The percentile convention on a small set: rank p(n−1), linear in between.
    #[test]
    fn statistics_of_a_small_set() {
        let s = deviation_statistics(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((s.min, s.max, s.mean, s.median), (1.0, 4.0, 2.5, 2.5));
        assert!((s.p5 - 1.15).abs() < 1e-12 && (s.p95 - 3.85).abs() < 1e-12);
        assert!((s.std - 1.25f64.sqrt()).abs() < 1e-12);
        assert!(deviation_statistics(&[]).is_err());
    }

    /// The reference models carry the report the authors' tools computed on the same states
    /// (`derived.target_deviation`); the sample set and statistics must reproduce it. The
    /// closest points are exact on both sides, so the agreement is to rounding.
    #[test]
    fn reproduces_the_reference_reports() {
        for (model, state) in [
            ("dome02", "deployed_initial"),
            ("shell02", "deployed_initial"),
            ("flower01", "deployed_initial"),
            ("torus_symmetric", "deployed_initial"),
            ("torus_symmetric", "deployed_optimized"),
        ] {
            let (r, linkage) = load(model, state);
            let mesh =
                TriMesh::from_arrays(&r.target_surface.vertices, &r.target_surface.faces).unwrap();
            let tree = ClosestPointTree::new(mesh);
            let d = target_deviation(&linkage, &tree).unwrap();
            let reference = r
                .derived
                .as_ref()
                .and_then(|d| d.target_deviation.as_ref())
                .unwrap();
            assert_eq!(d.joint_distances.len(), reference.num_joint_samples);
            assert_eq!(
                d.centerline_distances.len(),
                reference.num_centerline_samples
            );
            let l0 = reference.target_bbox_diagonal;
            assert!((d.target_bbox_diagonal - l0).abs() <= 1e-12 * l0);
            let (rep, ours) = (&reference.report, d.all);
            for (key, value, want) in [
                ("mean", ours.mean, rep.mean),
                ("median", ours.median, rep.median),
                ("std", ours.std, rep.std),
                ("min", ours.min, rep.min),
                ("max", ours.max, rep.max),
                ("p5", ours.p5, rep.p5),
                ("p95", ours.p95, rep.p95),
                ("joint mean", d.joints.mean, reference.joint_only_mean),
                ("joint max", d.joints.max, reference.joint_only_max),
            ] {
                assert!(
                    (value - want).abs() <= 1e-9 * l0,
                    "{model} {state} {key}: {value} vs {want}"
                );
            }
        }
    }

    /// The per-vertex field agrees with the deviation's own samples: the same distances at the
    /// same vertices, in the same order, with the joint-edge vertices added.
    #[test]
    fn per_vertex_distances_agree_with_the_deviation_samples() {
        let (r, linkage) = load("dome02", "deployed_initial");
        let mesh =
            TriMesh::from_arrays(&r.target_surface.vertices, &r.target_surface.faces).unwrap();
        let tree = ClosestPointTree::new(mesh);
        let d = target_deviation(&linkage, &tree).unwrap();
        let per_vertex = centerline_vertex_distances(&linkage, &tree);
        assert_eq!(per_vertex.len(), linkage.segments().len());
        let mut samples = Vec::new();
        for (seg, dist) in linkage.segments().iter().zip(&per_vertex) {
            assert_eq!(dist.len(), seg.rod.positions().len());
            let start = if seg.ends[0].is_some() { 2 } else { 0 };
            let end = dist.len() - if seg.ends[1].is_some() { 2 } else { 0 };
            samples.extend_from_slice(&dist[start.min(end)..end]);
        }
        assert_eq!(samples, d.centerline_distances);
    }
}
