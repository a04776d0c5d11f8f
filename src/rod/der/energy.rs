//! Energies and exact gradients of the DER, organised per stencil (docs/design/MATH.md §2.5–§2.7).
//!
//! A bending/twisting stencil at interior vertex `i` is first evaluated in *edge variables*
//! `(e_a, e_b, θ_a, θ_b)` with `a = i−1`, `b = i` (8 scalars), then mapped to the 11 vertex
//! variables `(x_{i−1}, x_i, x_{i+1}, θ_{i−1}, θ_i)` by the fixed linear map `e_a = x_i − x_{i−1}`,
//! `e_b = x_{i+1} − x_i`.
//!
//! The §2.7 formulas hold at the source frame. Away from it the time-parallel reference frame of
//! edge `j` also rotates about its tangent by an angle with gradient `Λ_j` (see
//! [`super::frame::holonomy_gradient`]); since such a rotation acts exactly like a change of
//! `θ_j` on every quantity of the stencil (material frame and reference twist), the exact
//! gradient of the path-dependent energy is the §2.7 one plus `(∂E/∂θ_j) Λ_j` on `e_j`.

use nalgebra::{SMatrix, SVector, Vector2, Vector3};

use super::frame::holonomy_gradient;
use super::{BendingModel, ElasticRod};

type V3 = Vector3<f64>;
pub(super) type Vec8 = SVector<f64, 8>;
pub(super) type Mat8 = SMatrix<f64, 8, 8>;
/// Gradient of one bending/twisting stencil in its 11 local DOFs.
pub type Vec11 = SVector<f64, 11>;
/// Hessian of one bending/twisting stencil in its 11 local DOFs.
pub type Mat11 = SMatrix<f64, 11, 11>;

/// Stretching stencil of edge `j`: local DOFs `(x_j, x_{j+1})`.
#[derive(Debug, Clone)]
pub struct StretchStencil {
    /// Rod DOF indices of the 6 local variables.
    pub dofs: [usize; 6],
    /// Stretching energy of the edge.
    pub energy: f64,
    /// Local gradient.
    pub gradient: SVector<f64, 6>,
    /// Local Hessian (zero unless requested).
    pub hessian: SMatrix<f64, 6, 6>,
}

/// Bending + twisting stencil of interior vertex `i`: local DOFs
/// `(x_{i−1}, x_i, x_{i+1}, θ_{i−1}, θ_i)`.
#[derive(Debug, Clone)]
pub struct BendTwistStencil {
    /// Rod DOF indices of the 11 local variables.
    pub dofs: [usize; 11],
    /// Bending energy of the vertex.
    pub bend_energy: f64,
    /// Twisting energy of the vertex.
    pub twist_energy: f64,
    /// Local gradient (exact for the path-dependent energy, also away from the source).
    pub gradient: Vec11,
    /// Local Hessian, exact at the source frame (zero unless requested).
    pub hessian: Mat11,
}

/// All per-stencil quantities of an interior vertex, in edge variables.
pub(super) struct Local {
    pub ta: V3,
    pub tb: V3,
    pub la: f64,
    pub lb: f64,
    pub chi: f64,
    /// `t̃ = (t_a + t_b)/χ`.
    pub tt: V3,
    pub kb: V3,
    pub d1: [V3; 2],
    pub d2: [V3; 2],
    /// Per-corner material curvatures `κ^{(c)}`, `c = 0` (edge a), `1` (edge b).
    pub kappa: [Vector2<f64>; 2],
    /// `dkappa[c][k]` = spatial gradient of `κ_k^{(c)}` in edge variables.
    pub dkappa: [[Vec8; 2]; 2],
    /// Twist `m = θ_b − θ_a + m^ref`.
    pub m: f64,
    /// Spatial gradient of `m`.
    pub dm: Vec8,
    /// Rest data of the stencil.
    pub rest_len: [f64; 2],
    pub lbar: f64,
    pub kbar: Vector2<f64>,
    pub mbar: f64,
    pub bk: Vector2<f64>,
    pub beta: f64,
    /// Holonomy gradients `Λ_a`, `Λ_b` (zero at the source frame).
    pub hol: [V3; 2],
}

/// Gradient of `σ = s·kb` for a fixed vector `s`, in edge variables (θ entries zero).
#[inline]
#[allow(clippy::too_many_arguments)] // plain geometric scalars, called before `Local` exists
pub(super) fn sigma_grad(
    loc_ta: &V3,
    loc_tb: &V3,
    la: f64,
    lb: f64,
    chi: f64,
    tt: &V3,
    kb: &V3,
    s: &V3,
) -> Vec8 {
    let sigma = s.dot(kb);
    let ga = (loc_tb.cross(s) * (2.0 / chi) - tt * sigma) / la;
    let gb = (-loc_ta.cross(s) * (2.0 / chi) - tt * sigma) / lb;
    let mut g = Vec8::zeros();
    g.fixed_rows_mut::<3>(0).copy_from(&ga);
    g.fixed_rows_mut::<3>(3).copy_from(&gb);
    g
}

/// Coefficients of the bending energy as a function of the corner curvatures: energy,
/// first derivatives `∂E/∂κ_k^{(c)}`.
pub(super) struct BendCoeffs {
    pub energy: f64,
    pub d: [[f64; 2]; 2],
}

impl ElasticRod {
    /// Evaluate all local quantities of the stencil at interior vertex `i` (1 ≤ i ≤ nv−2).
    pub(super) fn local(&self, i: usize) -> Local {
        let (a, b) = (i - 1, i);
        let ta = self.tan[a];
        let tb = self.tan[b];
        let la = self.len[a];
        let lb = self.len[b];
        let chi = 1.0 + ta.dot(&tb);
        let tt = (ta + tb) / chi;
        let kb = self.kb[i];
        let d1 = [self.d1[a], self.d1[b]];
        let d2 = [self.d2[a], self.d2[b]];
        let mut kappa = [Vector2::zeros(); 2];
        let mut dkappa = [[Vec8::zeros(); 2]; 2];
        for c in 0..2 {
            kappa[c] = Vector2::new(kb.dot(&d2[c]), -kb.dot(&d1[c]));
            // The spatial frame derivative −t(ṫ·d)/l does not enter: kb ⊥ t.
            let mut g1 = sigma_grad(&ta, &tb, la, lb, chi, &tt, &kb, &d2[c]);
            let mut g2 = -sigma_grad(&ta, &tb, la, lb, chi, &tt, &kb, &d1[c]);
            // ∂κ1/∂θ_c = κ2, ∂κ2/∂θ_c = −κ1.
            g1[6 + c] = kappa[c].y;
            g2[6 + c] = -kappa[c].x;
            dkappa[c] = [g1, g2];
        }
        let m = self.theta[b] - self.theta[a] + self.ref_twist[i];
        let mut dm = Vec8::zeros();
        dm.fixed_rows_mut::<3>(0).copy_from(&(kb / (2.0 * la)));
        dm.fixed_rows_mut::<3>(3).copy_from(&(kb / (2.0 * lb)));
        dm[6] = -1.0;
        dm[7] = 1.0;
        let rest_len = [self.rest_len[a], self.rest_len[b]];
        Local {
            ta,
            tb,
            la,
            lb,
            chi,
            tt,
            kb,
            d1,
            d2,
            kappa,
            dkappa,
            m,
            dm,
            rest_len,
            lbar: rest_len[0] + rest_len[1],
            kbar: self.rest_kappa[i],
            mbar: self.rest_twist[i],
            bk: self.bend_k[i],
            beta: self.twist_k[i],
            hol: [
                holonomy_gradient(&self.src_t[a], &ta, la),
                holonomy_gradient(&self.src_t[b], &tb, lb),
            ],
        }
    }

    /// Bending energy and its first derivatives with respect to the corner curvatures.
    /// For Bergou 2010 the derivative of the averaged curvature is split equally over corners.
    pub(super) fn bend_coeffs(&self, loc: &Local) -> BendCoeffs {
        let l2 = loc.lbar * loc.lbar;
        let mut energy = 0.0;
        let mut d = [[0.0; 2]; 2];
        match self.model {
            BendingModel::Bergou2008 => {
                for c in 0..2 {
                    let w = loc.rest_len[c] / l2;
                    for k in 0..2 {
                        let dk = loc.kappa[c][k] - loc.kbar[k];
                        energy += w * loc.bk[k] * dk * dk;
                        d[c][k] = 2.0 * w * loc.bk[k] * dk;
                    }
                }
            }
            BendingModel::Bergou2010 => {
                for k in 0..2 {
                    let kavg = 0.5 * (loc.kappa[0][k] + loc.kappa[1][k]);
                    let dk = kavg - loc.kbar[k];
                    energy += loc.bk[k] * dk * dk / loc.lbar;
                    let g = loc.bk[k] * dk / loc.lbar; // = ½ · 2B(κ−κ̄)/L̄ per corner
                    d[0][k] = g;
                    d[1][k] = g;
                }
            }
        }
        BendCoeffs { energy, d }
    }

    /// Twisting energy of a stencil and `∂E_t/∂m`.
    pub(super) fn twist_coeffs(loc: &Local) -> (f64, f64) {
        let dm = loc.m - loc.mbar;
        (
            loc.beta * dm * dm / loc.lbar,
            2.0 * loc.beta * dm / loc.lbar,
        )
    }

    /// Add `(∂E/∂θ_c) Λ_c` to the `e_c` block: the exact path-dependent gradient.
    #[inline]
    pub(super) fn add_holonomy(loc: &Local, g: &mut Vec8) {
        for c in 0..2 {
            let gt = g[6 + c];
            let mut blk = g.fixed_rows_mut::<3>(3 * c);
            blk += loc.hol[c] * gt;
        }
    }

    /// Rod DOF indices of the bending/twisting stencil at vertex `i`.
    pub(super) fn stencil_dofs(&self, i: usize) -> [usize; 11] {
        let nt = 3 * self.num_vertices();
        let mut d = [0usize; 11];
        for k in 0..9 {
            d[k] = 3 * (i - 1) + k;
        }
        d[9] = nt + i - 1;
        d[10] = nt + i;
        d
    }

    /// Energy and edge-variable gradient (exact, path-dependent) of the stencil at vertex `i`.
    pub(super) fn stencil_grad8(&self, loc: &Local) -> (f64, f64, Vec8) {
        let bc = self.bend_coeffs(loc);
        let (et, dt) = Self::twist_coeffs(loc);
        let mut g = loc.dm * dt;
        for c in 0..2 {
            for k in 0..2 {
                g += loc.dkappa[c][k] * bc.d[c][k];
            }
        }
        Self::add_holonomy(loc, &mut g);
        (bc.energy, et, g)
    }

    /// Bending/twisting stencil at interior vertex `i` (1 ≤ i ≤ nv−2): energies, exact gradient
    /// and, if `with_hessian`, the Hessian at the source frame. Read-only, so stencils can be
    /// evaluated in parallel; no heap allocation.
    pub fn bend_twist_stencil(&self, i: usize, with_hessian: bool) -> BendTwistStencil {
        let loc = self.local(i);
        let (eb, et, g8) = self.stencil_grad8(&loc);
        let hessian = if with_hessian {
            map_hessian(&self.stencil_hess8(&loc))
        } else {
            Mat11::zeros()
        };
        BendTwistStencil {
            dofs: self.stencil_dofs(i),
            bend_energy: eb,
            twist_energy: et,
            gradient: map_gradient(&g8),
            hessian,
        }
    }

    /// Stretching stencil of edge `j`: energy `½ ρ k_s (l/ē − 1)² ē`, gradient and, if requested,
    /// Hessian `ρ k_s [(1/ē − 1/l)(I − t tᵀ) + (1/ē) t tᵀ]` (± blocks).
    pub fn stretch_stencil(&self, j: usize, with_hessian: bool) -> StretchStencil {
        let rb = self.rest_len[j];
        let l = self.len[j];
        let t = self.tan[j];
        let k = self.density[j] * self.stretch_k[j];
        let strain = l / rb - 1.0;
        let energy = 0.5 * k * strain * strain * rb;
        let ge = t * (k * strain);
        let mut gradient = SVector::<f64, 6>::zeros();
        gradient.fixed_rows_mut::<3>(0).copy_from(&(-ge));
        gradient.fixed_rows_mut::<3>(3).copy_from(&ge);
        let mut hessian = SMatrix::<f64, 6, 6>::zeros();
        if with_hessian {
            let ttt = t * t.transpose();
            let h =
                (nalgebra::Matrix3::identity() - ttt) * (k * (1.0 / rb - 1.0 / l)) + ttt * (k / rb);
            hessian.fixed_view_mut::<3, 3>(0, 0).copy_from(&h);
            hessian.fixed_view_mut::<3, 3>(3, 3).copy_from(&h);
            hessian.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-h));
            hessian.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-h));
        }
        let mut dofs = [0usize; 6];
        for (q, d) in dofs.iter_mut().enumerate() {
            *d = 3 * j + q;
        }
        StretchStencil {
            dofs,
            energy,
            gradient,
            hessian,
        }
    }

    /// Stretching energy `E_s` (`+∞` if some `ē ≤ 0`).
    pub fn energy_stretch(&self) -> f64 {
        if self.has_invalid_rest_lengths() {
            return f64::INFINITY;
        }
        (0..self.num_edges())
            .map(|j| {
                let rb = self.rest_len[j];
                let s = self.len[j] / rb - 1.0;
                0.5 * self.density[j] * self.stretch_k[j] * s * s * rb
            })
            .sum()
    }

    /// Bending energy `E_b` of the selected model (`+∞` if some `ē ≤ 0`).
    pub fn energy_bend(&self) -> f64 {
        if self.has_invalid_rest_lengths() {
            return f64::INFINITY;
        }
        (1..self.num_vertices() - 1)
            .map(|i| self.bend_coeffs(&self.local(i)).energy)
            .sum()
    }

    /// Twisting energy `E_t` (`+∞` if some `ē ≤ 0`).
    pub fn energy_twist(&self) -> f64 {
        if self.has_invalid_rest_lengths() {
            return f64::INFINITY;
        }
        (1..self.num_vertices() - 1)
            .map(|i| {
                let rb = self.rest_len[i - 1] + self.rest_len[i];
                let dm = self.theta[i] - self.theta[i - 1] + self.ref_twist[i] - self.rest_twist[i];
                self.twist_k[i] * dm * dm / rb
            })
            .sum()
    }

    /// Total elastic energy `E_s + E_b + E_t` (`+∞` if some `ē ≤ 0`, §2.6).
    pub fn energy(&self) -> f64 {
        self.energy_stretch() + self.energy_bend() + self.energy_twist()
    }

    /// Exact gradient of the path-dependent energy w.r.t. the stand-alone DOFs, written into
    /// `out` (overwritten; length `num_dofs()`). Meaningless if some `ē ≤ 0`.
    pub fn gradient_into(&self, out: &mut [f64]) -> Result<(), super::DerError> {
        super::check_len("gradient output", self.num_dofs(), out.len())?;
        out.fill(0.0);
        for j in 0..self.num_edges() {
            let s = self.stretch_stencil(j, false);
            for (q, &d) in s.dofs.iter().enumerate() {
                out[d] += s.gradient[q];
            }
        }
        for i in 1..self.num_vertices() - 1 {
            let loc = self.local(i);
            let (_, _, g8) = self.stencil_grad8(&loc);
            let g = map_gradient(&g8);
            for (q, &d) in self.stencil_dofs(i).iter().enumerate() {
                out[d] += g[q];
            }
        }
        Ok(())
    }

    /// Exact gradient as a new vector.
    pub fn gradient(&self) -> Vec<f64> {
        let mut g = vec![0.0; self.num_dofs()];
        // Length matches by construction.
        let _ = self.gradient_into(&mut g);
        g
    }
}

/// Map an edge-variable gradient `(e_a, e_b, θ_a, θ_b)` to vertex variables
/// `(x_{i−1}, x_i, x_{i+1}, θ_{i−1}, θ_i)`.
#[inline]
pub(super) fn map_gradient(g8: &Vec8) -> Vec11 {
    let mut g = Vec11::zeros();
    for k in 0..3 {
        g[k] = -g8[k];
        g[3 + k] = g8[k] - g8[3 + k];
        g[6 + k] = g8[3 + k];
    }
    g[9] = g8[6];
    g[10] = g8[7];
    g
}

/// Map an edge-variable Hessian to vertex variables: `Dᵀ H D`, written out by blocks since
/// `D` only has entries ±1 (x-blocks `A = H_aa`, `B = H_ab`, `C = H_bb`).
#[inline]
pub(super) fn map_hessian(h8: &Mat8) -> Mat11 {
    let a = h8.fixed_view::<3, 3>(0, 0).into_owned();
    let b = h8.fixed_view::<3, 3>(0, 3).into_owned();
    let c = h8.fixed_view::<3, 3>(3, 3).into_owned();
    let bt = b.transpose();
    let xx = [
        [a, b - a, -b],
        [bt - a, a - b - bt + c, b - c],
        [-bt, bt - c, c],
    ];
    let ta = h8.fixed_view::<3, 2>(0, 6).into_owned();
    let tb = h8.fixed_view::<3, 2>(3, 6).into_owned();
    let xt = [-ta, ta - tb, tb];
    let mut h = Mat11::zeros();
    for p in 0..3 {
        for q in 0..3 {
            h.fixed_view_mut::<3, 3>(3 * p, 3 * q).copy_from(&xx[p][q]);
        }
        h.fixed_view_mut::<3, 2>(3 * p, 9).copy_from(&xt[p]);
        h.fixed_view_mut::<2, 3>(9, 3 * p)
            .copy_from(&xt[p].transpose());
    }
    h.fixed_view_mut::<2, 2>(9, 9)
        .copy_from(&h8.fixed_view::<2, 2>(6, 6));
    h
}
