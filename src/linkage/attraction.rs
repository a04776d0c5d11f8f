//! Surface attraction / target fitting `T` on the joint positions (docs/design/MATH.md §6):
//!
//! `T = (w / l0²) · ½ [ Σ_j W_j |p_j − x̂_j|² + Σ_j W_s |p_j − P(p_j)|² ]`,
//!
//! with `W_j = ω_J μ_j / (3(n_f μ + n_nf))`, `W_s = (1 − ω_J)/(3 nJ)` and, for the attraction
//! used in equilibrium solves, the extra prefactor `E·A·ΣL_s` (§6.2). Closest points are
//! recomputed at every state ([`Attraction::update`]), the Hessian is the region-dependent
//! `W_j I + W_s (I − ∂P/∂p)` of §6.4.

use nalgebra::{Matrix3, Vector3};

use crate::geom::mesh::{ClosestPointTree, MeshClosestPoint, TriMesh};

type V3 = Vector3<f64>;

/// Parameters of `T`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttractionParams {
    /// Weight `w` (`w_a` for the attraction, `w_T` for target fitting).
    pub weight: f64,
    /// `ω_J ∈ [0, 1]`: share of the joint-position term.
    pub joint_weight: f64,
    /// `μ`: multiplier of feature joints.
    pub feature_multiplier: f64,
    /// Length scale `l0` (bounding-box diagonal, §6.2).
    pub l0: f64,
    /// Extra prefactor (`E·A·ΣL_s` for the attraction, 1 for target fitting).
    pub prefactor: f64,
}

/// The attraction term with its mesh, targets and current closest points.
#[derive(Clone, Debug)]
pub struct Attraction {
    tree: ClosestPointTree,
    targets: Vec<V3>,
    w_joint: Vec<f64>,
    w_surf: f64,
    /// `prefactor · w / l0²`.
    scale: f64,
    closest: Vec<MeshClosestPoint>,
}

impl Attraction {
    /// `targets[j]` = x̂_j, `features[j]` = whether joint j is a feature joint. Returns `None`
    /// if the lengths disagree, there are no joints or `l0 ≤ 0`.
    pub fn new(
        mesh: TriMesh,
        targets: Vec<V3>,
        features: &[bool],
        params: AttractionParams,
    ) -> Option<Self> {
        let nj = targets.len();
        if nj == 0 || features.len() != nj || params.l0 <= 0.0 || !params.l0.is_finite() {
            return None;
        }
        let nf = features.iter().filter(|&&f| f).count() as f64;
        let nnf = nj as f64 - nf;
        let denom = 3.0 * (nf * params.feature_multiplier + nnf);
        let w_joint = features
            .iter()
            .map(|&f| {
                let mu = if f { params.feature_multiplier } else { 1.0 };
                params.joint_weight * mu / denom
            })
            .collect();
        let w_surf = (1.0 - params.joint_weight) / (3.0 * nj as f64);
        let tree = ClosestPointTree::new(mesh);
        let closest = targets.iter().map(|t| tree.closest_point(t)).collect();
        Some(Attraction {
            tree,
            targets,
            w_joint,
            w_surf,
            scale: params.prefactor * params.weight / (params.l0 * params.l0),
            closest,
        })
    }

    /// Recomputes the closest points of the joint positions (every state, §6.3).
    pub fn update(&mut self, positions: &[V3]) {
        use rayon::prelude::*;
        let tree = &self.tree;
        self.closest
            .par_iter_mut()
            .zip(positions.par_iter())
            .for_each(|(c, p)| *c = tree.closest_point_near(p, Some(c.face)));
    }

    /// Multiplies the weight `w` by `factor` (a deployment that settles with a weaker attraction
    /// than it started with keeps its targets, closest points and `l0`).
    pub fn scale_weight(&mut self, factor: f64) {
        self.scale *= factor;
    }

    /// Current closest points.
    pub fn closest_points(&self) -> &[MeshClosestPoint] {
        &self.closest
    }

    /// Value at `positions` (closest points from the last [`Self::update`]).
    pub fn energy(&self, positions: &[V3]) -> f64 {
        let mut s = 0.0;
        for (j, p) in positions.iter().enumerate() {
            s += self.w_joint[j] * (p - self.targets[j]).norm_squared()
                + self.w_surf * (p - self.closest[j].point).norm_squared();
        }
        0.5 * self.scale * s
    }

    /// Gradient with respect to joint `j`'s position.
    pub fn gradient(&self, j: usize, p: &V3) -> V3 {
        ((p - self.targets[j]) * self.w_joint[j] + (p - self.closest[j].point) * self.w_surf)
            * self.scale
    }

    /// Hessian block of joint `j` (region-dependent, region switches ignored).
    pub fn hessian(&self, j: usize) -> Matrix3<f64> {
        (Matrix3::identity() * self.w_joint[j]
            + self.tree.distance_hessian(&self.closest[j]) * self.w_surf)
            * self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linkage::model::tests::load;

    /// docs/design/VALIDATION.md §4 E0 check: dome02 deployed elastic energy + attraction with
    /// w_a = 1e−4, ω_J = 0.1, μ = 1, l0 = the stored bbox diagonal, E·A·ΣL prefactor, mesh and
    /// targets from the cshell record = initE0 = 0.7250370068633527 (the reference reproduces
    /// it to 2e−16; we allow 1e−12 relative for summation-order differences).
    #[test]
    fn e0_of_dome02() {
        let (r, l) = load("dome02", "deployed_initial");
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/dome02/cshell_initial.json.gz"
        );
        let design = crate::import::cshell::read_cshell_design(std::path::Path::new(p)).unwrap();
        let tm = design.target_mesh.unwrap();
        let mesh = TriMesh::from_arrays(&tm.vertices, &tm.faces).unwrap();
        let targets: Vec<V3> = tm
            .target_joints
            .iter()
            .map(|t| V3::new(t[0], t[1], t[2]))
            .collect();
        let sec = l.section();
        let prefactor = sec.young_modulus * sec.area * l.total_segment_rest_length();
        let d = r.derived.as_ref().unwrap();
        let params = AttractionParams {
            weight: 1e-4,
            joint_weight: 0.1,
            feature_multiplier: 1.0,
            l0: d.deformed_bbox_diagonal,
            prefactor,
        };
        let nj = targets.len();
        let mut a = Attraction::new(mesh, targets, &vec![false; nj], params).unwrap();
        let pos = l.joint_positions();
        a.update(&pos);
        let e0 = l.energy() + a.energy(&pos);
        println!(
            "E0 = {e0:.16e} (initE0 0.7250370068633527, design file {:?}); bbox {} vs {}",
            design.init_e0,
            l.bbox_diagonal(),
            d.deformed_bbox_diagonal
        );
        assert!((e0 - 0.7250370068633527).abs() < 1e-12);
        // Our own l0 (bbox of the rod vertices) agrees with the stored one to round-off.
        assert!((l.bbox_diagonal() - d.deformed_bbox_diagonal).abs() < 1e-12);
    }

    /// Gradient and Hessian vs central differences at points away from region boundaries
    /// (a joint lifted off a dome02 face interior; the closest-point region does not change
    /// within the step). h = 1e−6 on O(10) coordinates: error ~1e−10 relative.
    #[test]
    fn derivatives_match_finite_differences() {
        let (_, l) = load("dome02", "deployed_initial");
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/dome02/cshell_initial.json.gz"
        );
        let design = crate::import::cshell::read_cshell_design(std::path::Path::new(p)).unwrap();
        let tm = design.target_mesh.unwrap();
        let mesh = TriMesh::from_arrays(&tm.vertices, &tm.faces).unwrap();
        let targets: Vec<V3> = tm
            .target_joints
            .iter()
            .map(|t| V3::new(t[0], t[1], t[2]))
            .collect();
        let nj = targets.len();
        let mut features = vec![false; nj];
        features[3] = true;
        let params = AttractionParams {
            weight: 1e-2,
            joint_weight: 0.3,
            feature_multiplier: 5.0,
            l0: 7.0,
            prefactor: 2.0,
        };
        let mut a = Attraction::new(mesh, targets, &features, params).unwrap();
        let mut pos = l.joint_positions();
        for p in pos.iter_mut() {
            p.z += 0.5;
        }
        a.update(&pos);
        let mut checked = [0usize; 3];
        let h = 1e-6;
        for j in 0..nj {
            let region = a.closest_points()[j].region;
            let g = a.gradient(j, &pos[j]);
            let hess = a.hessian(j);
            for c in 0..3 {
                let mut pp = pos.clone();
                pp[j][c] += h;
                let mut ap = a.clone();
                ap.update(&pp);
                let mut pm = pos.clone();
                pm[j][c] -= h;
                let mut am = a.clone();
                am.update(&pm);
                if ap.closest_points()[j].region != region
                    || am.closest_points()[j].region != region
                {
                    continue;
                }
                let fd = (ap.energy(&pp) - am.energy(&pm)) / (2.0 * h);
                assert!((fd - g[c]).abs() < 1e-8 * g.norm().max(1e-12), "j{j} c{c}");
                let fdh = (ap.gradient(j, &pp[j]) - am.gradient(j, &pm[j])) / (2.0 * h);
                let col = hess.column(c);
                assert!(
                    (fdh - col).norm() < 1e-6 * hess.norm(),
                    "j{j} c{c} {region:?}: {fdh} vs {col}"
                );
                checked[match region {
                    crate::geom::mesh::Region::Face => 0,
                    crate::geom::mesh::Region::Edge(..) => 1,
                    crate::geom::mesh::Region::Vertex(_) => 2,
                }] += 1;
            }
        }
        println!("attraction FD: checked (face, edge, vertex) = {checked:?}");
        assert!(checked[0] > 0);
    }
}
