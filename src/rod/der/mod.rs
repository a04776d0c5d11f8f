//! Discrete elastic rod (DER) with a curved rest state (docs/design/MATH.md §2): a centreline
//! polyline plus one material angle per edge, a time-parallel reference frame with a hidden source
//! frame, stretching / bending (Bergou 2008 per-corner by default, Bergou 2010 optional) / twisting
//! energies with analytic gradient, source-frame Hessian, rest-quantity derivatives and the
//! lumped mass matrix.
//!
//! Stand-alone DOF order: `[x_0, …, x_{nv−1} (3 each), θ_0, …, θ_{ne−1}]`.
//!
//! Work is organised per *stencil* (one per edge for stretching, one per interior vertex for
//! bending + twisting) on fixed-size arrays, so assembly is linear, allocation-free and every
//! stencil can be evaluated independently (in parallel) by a caller such as the linkage.

// The stencil code indexes corners `c`, components `k` and local DOFs exactly as the formulas
// of docs/design/MATH.md §2 do; iterator rewrites would obscure that correspondence.
#![allow(clippy::needless_range_loop)]

mod energy;
pub mod frame;
mod hessian;
mod rest;

#[cfg(test)]
mod autodiff;
#[cfg(test)]
mod tests;

pub use energy::{BendTwistStencil, Mat11, StretchStencil, Vec11};
pub use hessian::{DenseSink, HessianSink, TripletSink};

use nalgebra::{Matrix3, Vector2, Vector3};
use thiserror::Error;

use frame::{curvature_binormal, parallel_transport, reference_twist, rest_directors};

type V3 = Vector3<f64>;

/// Errors of the rod layer (all caused by invalid input; nothing here panics on user data).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DerError {
    /// A rod needs at least three vertices (one interior vertex).
    #[error("a rod needs at least 3 vertices, got {0}")]
    TooFewVertices(usize),
    /// A slice did not have the length implied by the rod size.
    #[error("{what}: expected {expected} values, got {got}")]
    LengthMismatch {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// The rest polyline has a zero-length (or non-finite) edge, so no rest frame exists.
    #[error("rest polyline edge {0} has zero or non-finite length")]
    DegenerateRestEdge(usize),
    /// An input value was NaN or infinite.
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
}

/// Which discrete bending energy to use (docs/design/MATH.md §2.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BendingModel {
    /// Per-corner material curvatures, each weighted by its edge's rest length (reference default).
    #[default]
    Bergou2008,
    /// Vertex-averaged material curvature.
    Bergou2010,
}

/// Elastic moduli of one edge (or a homogeneous rod): `stretch = E·A`, `bend = (B1, B2)` with `B1`
/// multiplying the first curvature component, `twist = G·J`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RodMaterial {
    /// Stretching stiffness `E·A`.
    pub stretch: f64,
    /// Bending stiffnesses `(B1, B2)` in the material frame.
    pub bend: [f64; 2],
    /// Twisting stiffness `G·J`.
    pub twist: f64,
}

/// How stiffnesses are assigned to edges and vertices.
#[derive(Debug, Clone, Copy)]
pub enum Stiffness<'a> {
    /// The same material everywhere.
    Homogeneous(RodMaterial),
    /// One material per edge; vertex values are the rest-length-weighted means (docs/design/MATH.md
    /// §2.6).
    PerEdge(&'a [RodMaterial]),
}

/// One discrete elastic rod: DOFs, rest state, stiffnesses, source frame and derived caches.
///
/// All derived quantities (lengths, tangents, reference and material frames, curvature
/// binormals, reference twists) are cached and refreshed by every state setter, so energy and
/// derivative evaluations are read-only (`&self`) and may run in parallel over stencils.
#[derive(Debug, Clone)]
pub struct ElasticRod {
    // DOFs
    pub(crate) x: Vec<V3>,
    pub(crate) theta: Vec<f64>,
    // rest state
    pub(crate) rest_len: Vec<f64>,
    pub(crate) rest_kappa: Vec<Vector2<f64>>,
    pub(crate) rest_twist: Vec<f64>,
    rest_d1: Vec<V3>,
    rest_d2: Vec<V3>,
    // stiffnesses and densities
    pub(crate) stretch_k: Vec<f64>,
    pub(crate) bend_k: Vec<Vector2<f64>>,
    pub(crate) twist_k: Vec<f64>,
    pub(crate) density: Vec<f64>,
    pub(crate) model: BendingModel,
    // hidden source frame
    pub(crate) src_t: Vec<V3>,
    src_u: Vec<V3>,
    src_v: Vec<V3>,
    src_theta: Vec<f64>,
    src_twist: Vec<f64>,
    // caches derived from DOFs + source frame
    pub(crate) len: Vec<f64>,
    pub(crate) tan: Vec<V3>,
    ref_u: Vec<V3>,
    ref_v: Vec<V3>,
    pub(crate) d1: Vec<V3>,
    pub(crate) d2: Vec<V3>,
    pub(crate) kb: Vec<V3>,
    pub(crate) ref_twist: Vec<f64>,
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), DerError> {
    if expected == got {
        Ok(())
    } else {
        Err(DerError::LengthMismatch {
            what,
            expected,
            got,
        })
    }
}

fn check_finite(what: &'static str, vals: impl IntoIterator<Item = f64>) -> Result<(), DerError> {
    if vals.into_iter().all(f64::is_finite) {
        Ok(())
    } else {
        Err(DerError::NonFinite(what))
    }
}

impl ElasticRod {
    /// Rod whose rest state is the polyline `rest_points` with all rest angles 0 (the C-shell case):
    /// rest lengths, rest directors (§2.3) and rest curvatures are taken from it, the rest twist
    /// is 0, and the deformed state starts at the rest state.
    pub fn new(rest_points: &[V3], stiffness: Stiffness<'_>) -> Result<Self, DerError> {
        let ne = rest_points.len().saturating_sub(1);
        Self::from_rest_state(rest_points, &vec![0.0; ne], stiffness)
    }

    /// Rod whose rest state is the polyline `rest_points` with material angles `rest_theta`
    /// (relative to the rest directors of §2.3): rest curvatures are the corner-averaged material
    /// curvatures and the rest twists `m̄_i = θ̄_i − θ̄_{i−1}` (+ the rest reference twist, 0 for
    /// transported directors), so the rest state has zero energy. Densities are 1, bending model
    /// Bergou 2008, and the deformed state (and source frame) starts at the rest state.
    pub fn from_rest_state(
        rest_points: &[V3],
        rest_theta: &[f64],
        stiffness: Stiffness<'_>,
    ) -> Result<Self, DerError> {
        let nv = rest_points.len();
        if nv < 3 {
            return Err(DerError::TooFewVertices(nv));
        }
        let ne = nv - 1;
        check_len("rest_theta", ne, rest_theta.len())?;
        check_finite(
            "rest_points",
            rest_points.iter().flat_map(|p| [p.x, p.y, p.z]),
        )?;
        check_finite("rest_theta", rest_theta.iter().copied())?;
        let mut rest_len = Vec::with_capacity(ne);
        for j in 0..ne {
            let l = (rest_points[j + 1] - rest_points[j]).norm();
            if l <= 0.0 || !l.is_finite() {
                return Err(DerError::DegenerateRestEdge(j));
            }
            rest_len.push(l);
        }
        let (us, vs) = rest_directors(rest_points).ok_or(DerError::DegenerateRestEdge(0))?;

        let edge_mats: Vec<RodMaterial> = match stiffness {
            Stiffness::Homogeneous(m) => vec![m; ne],
            Stiffness::PerEdge(ms) => {
                check_len("per-edge materials", ne, ms.len())?;
                ms.to_vec()
            }
        };
        check_finite(
            "materials",
            edge_mats
                .iter()
                .flat_map(|m| [m.stretch, m.bend[0], m.bend[1], m.twist]),
        )?;
        let stretch_k: Vec<f64> = edge_mats.iter().map(|m| m.stretch).collect();
        let mut bend_k = vec![Vector2::zeros(); nv];
        let mut twist_k = vec![0.0; nv];
        for i in 0..nv {
            // End vertices carry no bending/twisting term; give them their edge's value so the
            // arrays are meaningful everywhere.
            let (b, g) = if i == 0 {
                (edge_mats[0].bend, edge_mats[0].twist)
            } else if i == nv - 1 {
                (edge_mats[ne - 1].bend, edge_mats[ne - 1].twist)
            } else {
                let (wa, wb) = (rest_len[i - 1], rest_len[i]);
                let (ma, mb) = (&edge_mats[i - 1], &edge_mats[i]);
                let s = wa + wb;
                (
                    [
                        (wa * ma.bend[0] + wb * mb.bend[0]) / s,
                        (wa * ma.bend[1] + wb * mb.bend[1]) / s,
                    ],
                    (wa * ma.twist + wb * mb.twist) / s,
                )
            };
            bend_k[i] = Vector2::new(b[0], b[1]);
            twist_k[i] = g;
        }

        let rest_d1: Vec<V3> = (0..ne)
            .map(|j| us[j] * rest_theta[j].cos() + vs[j] * rest_theta[j].sin())
            .collect();
        let rest_d2: Vec<V3> = (0..ne)
            .map(|j| -us[j] * rest_theta[j].sin() + vs[j] * rest_theta[j].cos())
            .collect();
        let tangents: Vec<V3> = (0..ne)
            .map(|j| (rest_points[j + 1] - rest_points[j]) / rest_len[j])
            .collect();
        let mut rest_kappa = vec![Vector2::zeros(); nv];
        let mut rest_twist = vec![0.0; nv];
        let mut src_twist = vec![0.0; nv];
        for i in 1..nv - 1 {
            let kb = curvature_binormal(&tangents[i - 1], &tangents[i]);
            let ka = Vector2::new(kb.dot(&rest_d2[i - 1]), -kb.dot(&rest_d1[i - 1]));
            let kbb = Vector2::new(kb.dot(&rest_d2[i]), -kb.dot(&rest_d1[i]));
            rest_kappa[i] = (ka + kbb) * 0.5;
            let mref = reference_twist(&tangents[i - 1], &us[i - 1], &tangents[i], &us[i], 0.0);
            src_twist[i] = mref;
            rest_twist[i] = rest_theta[i] - rest_theta[i - 1] + mref;
        }

        let mut rod = ElasticRod {
            x: rest_points.to_vec(),
            theta: rest_theta.to_vec(),
            rest_len,
            rest_kappa,
            rest_twist,
            rest_d1: us.clone(),
            rest_d2: vs.clone(),
            stretch_k,
            bend_k,
            twist_k,
            density: vec![1.0; ne],
            model: BendingModel::Bergou2008,
            src_t: tangents.clone(),
            src_u: us.clone(),
            src_v: vs.clone(),
            src_theta: rest_theta.to_vec(),
            src_twist,
            len: vec![0.0; ne],
            tan: tangents,
            ref_u: us,
            ref_v: vs,
            d1: vec![V3::zeros(); ne],
            d2: vec![V3::zeros(); ne],
            kb: vec![V3::zeros(); nv],
            ref_twist: vec![0.0; nv],
        };
        rod.update_caches();
        Ok(rod)
    }

    /// Number of vertices.
    pub fn num_vertices(&self) -> usize {
        self.x.len()
    }

    /// Number of edges (`nv − 1`).
    pub fn num_edges(&self) -> usize {
        self.theta.len()
    }

    /// Number of stand-alone DOFs (`3 nv + ne`).
    pub fn num_dofs(&self) -> usize {
        3 * self.x.len() + self.theta.len()
    }

    /// Index of `θ_j` in the DOF vector.
    pub fn theta_dof(&self, j: usize) -> usize {
        3 * self.x.len() + j
    }

    /// Bending energy model in use.
    pub fn bending_model(&self) -> BendingModel {
        self.model
    }

    /// Select the bending energy model.
    pub fn set_bending_model(&mut self, model: BendingModel) {
        self.model = model;
    }

    /// Vertex positions.
    pub fn positions(&self) -> &[V3] {
        &self.x
    }

    /// Edge material angles.
    pub fn thetas(&self) -> &[f64] {
        &self.theta
    }

    /// Rest lengths `ē_j`.
    pub fn rest_lengths(&self) -> &[f64] {
        &self.rest_len
    }

    /// Rest curvatures `κ̄_i` (zero at the two end vertices, which carry no bending term).
    pub fn rest_kappas(&self) -> &[Vector2<f64>] {
        &self.rest_kappa
    }

    /// Rest twists `m̄_i`.
    pub fn rest_twists(&self) -> &[f64] {
        &self.rest_twist
    }

    /// Rest directors `(u_j, v_j)` built from the rest polyline (§2.3), before rest angles.
    pub fn rest_directors(&self) -> (&[V3], &[V3]) {
        (&self.rest_d1, &self.rest_d2)
    }

    /// Edge densities `ρ_j` (multiply stretching and mass only).
    pub fn densities(&self) -> &[f64] {
        &self.density
    }

    /// Current edge lengths.
    pub fn lengths(&self) -> &[f64] {
        &self.len
    }

    /// Current unit tangents.
    pub fn tangents(&self) -> &[V3] {
        &self.tan
    }

    /// Current time-parallel reference directors `(u_j, v_j)`.
    pub fn reference_directors(&self) -> (&[V3], &[V3]) {
        (&self.ref_u, &self.ref_v)
    }

    /// Current material directors `(d1_j, d2_j)`.
    pub fn material_directors(&self) -> (&[V3], &[V3]) {
        (&self.d1, &self.d2)
    }

    /// Current (unwrapped) reference twists `m^ref_i` (0 at both ends).
    pub fn reference_twists(&self) -> &[f64] {
        &self.ref_twist
    }

    /// Source angles `θs_j` (used by the linkage to unwrap terminal-edge angles, §4.3).
    pub fn source_thetas(&self) -> &[f64] {
        &self.src_theta
    }

    /// Source frame `(tangents, u, v)` and source reference twists, e.g. for saving a state.
    pub fn source_frame(&self) -> (&[V3], &[V3], &[V3], &[f64]) {
        (&self.src_t, &self.src_u, &self.src_v, &self.src_twist)
    }

    /// Restore a saved source frame (docs/design/MATH.md §2.10 rule 4); caches are refreshed.
    pub fn set_source_frame(
        &mut self,
        tangents: &[V3],
        u: &[V3],
        v: &[V3],
        thetas: &[f64],
        twists: &[f64],
    ) -> Result<(), DerError> {
        let (ne, nv) = (self.num_edges(), self.num_vertices());
        check_len("source tangents", ne, tangents.len())?;
        check_len("source u", ne, u.len())?;
        check_len("source v", ne, v.len())?;
        check_len("source thetas", ne, thetas.len())?;
        check_len("source twists", nv, twists.len())?;
        self.src_t.copy_from_slice(tangents);
        self.src_u.copy_from_slice(u);
        self.src_v.copy_from_slice(v);
        self.src_theta.copy_from_slice(thetas);
        self.src_twist.copy_from_slice(twists);
        self.update_caches();
        Ok(())
    }

    /// Set rest lengths (no guard here: `ē ≤ 0` makes the energy `+∞`, §2.6).
    pub fn set_rest_lengths(&mut self, rest_len: &[f64]) -> Result<(), DerError> {
        check_len("rest lengths", self.num_edges(), rest_len.len())?;
        check_finite("rest lengths", rest_len.iter().copied())?;
        self.rest_len.copy_from_slice(rest_len);
        Ok(())
    }

    /// Set rest curvatures, one 2-vector per vertex (entries at the end vertices are ignored).
    pub fn set_rest_kappas(&mut self, kappa: &[Vector2<f64>]) -> Result<(), DerError> {
        check_len("rest curvatures", self.num_vertices(), kappa.len())?;
        check_finite("rest curvatures", kappa.iter().flat_map(|k| [k.x, k.y]))?;
        self.rest_kappa.copy_from_slice(kappa);
        Ok(())
    }

    /// Set rest twists, one per vertex (entries at the end vertices are ignored).
    pub fn set_rest_twists(&mut self, twist: &[f64]) -> Result<(), DerError> {
        check_len("rest twists", self.num_vertices(), twist.len())?;
        check_finite("rest twists", twist.iter().copied())?;
        self.rest_twist.copy_from_slice(twist);
        Ok(())
    }

    /// Makes the current configuration the rest state: rest edge lengths, rest curvatures and
    /// rest twists become the current ones (the rest curvature is the mean of the two corner
    /// curvatures in the current material frames, as §2.3 defines it), so the elastic energy
    /// and its gradient vanish here whenever the two corner curvatures agree, as in a planar
    /// rod whose second director is the plane normal.
    pub fn adopt_current_as_rest(&mut self) {
        let nv = self.num_vertices();
        self.rest_len.copy_from_slice(&self.len);
        for i in 1..nv - 1 {
            let kb = self.kb[i];
            let corner = |j: usize| Vector2::new(kb.dot(&self.d2[j]), -kb.dot(&self.d1[j]));
            self.rest_kappa[i] = (corner(i - 1) + corner(i)) * 0.5;
            self.rest_twist[i] = self.theta[i] - self.theta[i - 1] + self.ref_twist[i];
        }
    }

    /// Set edge densities (0.5 on a joint edge shared by two segments of a rod, else 1; §2.6).
    pub fn set_densities(&mut self, density: &[f64]) -> Result<(), DerError> {
        check_len("densities", self.num_edges(), density.len())?;
        check_finite("densities", density.iter().copied())?;
        self.density.copy_from_slice(density);
        Ok(())
    }

    /// Set per-vertex bending `(B1, B2)` and twisting `G·J` stiffnesses and per-edge `E·A` directly.
    pub fn set_stiffnesses(
        &mut self,
        stretch: &[f64],
        bend: &[Vector2<f64>],
        twist: &[f64],
    ) -> Result<(), DerError> {
        check_len("stretch stiffness", self.num_edges(), stretch.len())?;
        check_len("bend stiffness", self.num_vertices(), bend.len())?;
        check_len("twist stiffness", self.num_vertices(), twist.len())?;
        check_finite(
            "stiffnesses",
            stretch
                .iter()
                .copied()
                .chain(bend.iter().flat_map(|b| [b.x, b.y]))
                .chain(twist.iter().copied()),
        )?;
        self.stretch_k.copy_from_slice(stretch);
        self.bend_k.copy_from_slice(bend);
        self.twist_k.copy_from_slice(twist);
        Ok(())
    }

    /// Per-edge stretching stiffness, per-vertex bending and twisting stiffnesses.
    pub fn stiffnesses(&self) -> (&[f64], &[Vector2<f64>], &[f64]) {
        (&self.stretch_k, &self.bend_k, &self.twist_k)
    }

    /// Set positions and angles; caches (frames relative to the fixed source) are refreshed.
    pub fn set_state(&mut self, x: &[V3], theta: &[f64]) -> Result<(), DerError> {
        check_len("positions", self.num_vertices(), x.len())?;
        check_len("thetas", self.num_edges(), theta.len())?;
        check_finite("positions", x.iter().flat_map(|p| [p.x, p.y, p.z]))?;
        check_finite("thetas", theta.iter().copied())?;
        self.x.copy_from_slice(x);
        self.theta.copy_from_slice(theta);
        self.update_caches();
        Ok(())
    }

    /// Set the state from a stand-alone DOF vector `[x_0..x_{nv−1}, θ_0..θ_{ne−1}]`.
    pub fn set_dofs(&mut self, dofs: &[f64]) -> Result<(), DerError> {
        check_len("dofs", self.num_dofs(), dofs.len())?;
        check_finite("dofs", dofs.iter().copied())?;
        let nv = self.num_vertices();
        for (i, p) in self.x.iter_mut().enumerate() {
            *p = V3::new(dofs[3 * i], dofs[3 * i + 1], dofs[3 * i + 2]);
        }
        self.theta.copy_from_slice(&dofs[3 * nv..]);
        self.update_caches();
        Ok(())
    }

    /// Write the DOF vector into `out` (length `num_dofs()`).
    pub fn dofs_into(&self, out: &mut [f64]) -> Result<(), DerError> {
        check_len("dofs output", self.num_dofs(), out.len())?;
        let nv = self.num_vertices();
        for (i, p) in self.x.iter().enumerate() {
            out[3 * i..3 * i + 3].copy_from_slice(p.as_slice());
        }
        out[3 * nv..].copy_from_slice(&self.theta);
        Ok(())
    }

    /// The DOF vector.
    pub fn dofs(&self) -> Vec<f64> {
        let mut v = vec![0.0; self.num_dofs()];
        // Length is right by construction.
        let nv = self.num_vertices();
        for (i, p) in self.x.iter().enumerate() {
            v[3 * i..3 * i + 3].copy_from_slice(p.as_slice());
        }
        v[3 * nv..].copy_from_slice(&self.theta);
        v
    }

    /// Copy the current tangents, reference directors, angles and reference twists into the
    /// source frame (docs/design/MATH.md §2.3). Value and gradient at the current point are
    /// unchanged; the Hessian of `hessian_into` is exact only right after this call.
    pub fn update_source_frame(&mut self) {
        self.src_t.copy_from_slice(&self.tan);
        self.src_u.copy_from_slice(&self.ref_u);
        self.src_v.copy_from_slice(&self.ref_v);
        self.src_theta.copy_from_slice(&self.theta);
        self.src_twist.copy_from_slice(&self.ref_twist);
        // The reference frame is now transported from itself: `parallel_transport` returns it
        // bit-identically, so the caches need no refresh.
    }

    /// Apply the rigid motion `x ↦ R x + t` to positions and to the source and rest frames, so
    /// that energy is invariant and gradients rotate with `R` (a proper rotation is assumed).
    pub fn apply_rigid_motion(&mut self, rotation: &Matrix3<f64>, translation: &V3) {
        for p in &mut self.x {
            *p = rotation * *p + translation;
        }
        for v in self
            .src_t
            .iter_mut()
            .chain(self.src_u.iter_mut())
            .chain(self.src_v.iter_mut())
            .chain(self.rest_d1.iter_mut())
            .chain(self.rest_d2.iter_mut())
        {
            *v = rotation * *v;
        }
        self.update_caches();
    }

    /// Refresh all derived quantities from the DOFs and the source frame (no allocation).
    fn update_caches(&mut self) {
        let ne = self.num_edges();
        let nv = self.num_vertices();
        for j in 0..ne {
            let e = self.x[j + 1] - self.x[j];
            let l = e.norm();
            self.len[j] = l;
            let t = e / l;
            self.tan[j] = t;
            let u = parallel_transport(&self.src_t[j], &t, &self.src_u[j]);
            let v = parallel_transport(&self.src_t[j], &t, &self.src_v[j]);
            self.ref_u[j] = u;
            self.ref_v[j] = v;
            let (s, c) = self.theta[j].sin_cos();
            self.d1[j] = u * c + v * s;
            self.d2[j] = -u * s + v * c;
        }
        self.kb[0] = V3::zeros();
        self.kb[nv - 1] = V3::zeros();
        self.ref_twist[0] = 0.0;
        self.ref_twist[nv - 1] = 0.0;
        for i in 1..nv - 1 {
            self.kb[i] = curvature_binormal(&self.tan[i - 1], &self.tan[i]);
            self.ref_twist[i] = reference_twist(
                &self.tan[i - 1],
                &self.ref_u[i - 1],
                &self.tan[i],
                &self.ref_u[i],
                self.src_twist[i],
            );
        }
    }

    /// `true` if some rest length is `≤ 0` (or NaN): the energy is then `+∞` (§2.6).
    pub fn has_invalid_rest_lengths(&self) -> bool {
        self.rest_len.iter().any(|&l| l <= 0.0 || l.is_nan())
    }

    /// Lumped (diagonal) mass matrix of §2.9: edge `j` adds `½ ρ_j ē_j A` to the three coordinates
    /// of both endpoints and `ρ_j ē_j (I11 + I22)` to `θ_j`. `out` has length `num_dofs()`.
    pub fn lumped_mass_into(
        &self,
        area: f64,
        i11: f64,
        i22: f64,
        out: &mut [f64],
    ) -> Result<(), DerError> {
        check_len("mass output", self.num_dofs(), out.len())?;
        out.fill(0.0);
        let nv = self.num_vertices();
        for j in 0..self.num_edges() {
            let w = self.density[j] * self.rest_len[j];
            let half = 0.5 * w * area;
            for k in 0..3 {
                out[3 * j + k] += half;
                out[3 * (j + 1) + k] += half;
            }
            out[3 * nv + j] += w * (i11 + i22);
        }
        Ok(())
    }

    /// Lumped mass diagonal as a new vector (see [`Self::lumped_mass_into`]).
    pub fn lumped_mass(&self, area: f64, i11: f64, i22: f64) -> Vec<f64> {
        let mut m = vec![0.0; self.num_dofs()];
        // Length matches by construction, so this cannot fail.
        let _ = self.lumped_mass_into(area, i11, i22, &mut m);
        m
    }
}
