//! Source-frame Hessian of the DER (docs/design/MATH.md §2.8) and the sinks it is scattered into.
//!
//! Per bending/twisting stencil the Hessian is `Σ f''·∇q∇qᵀ + f'·∇²q` over the intermediate
//! quantities `q` = corner curvatures `κ_k^{(c)}` and twist `m`. The second derivatives used here
//! are exact for the path-dependent energy *at the source frame*:
//!
//! * `∇²(s·kb)` for a fixed vector `s` is differentiated in closed form from its gradient;
//! * the material directors depend on their edge through the time-parallel transport; its
//!   second-order Taylor term at the source gives, for a fixed `s ⊥ t`,
//!   `∇²_e(s·d) = [−(s·d)(I − t tᵀ) + sym((s×t)(d×t)ᵀ)]/l²` (with `sym(XYᵀ) = ½(XYᵀ + YXᵀ)`),
//!   and the product rule adds `(kb dᵀ + d kbᵀ)/l²`;
//! * the Hessian of the reference twist is the symmetric part of the Jacobian of its §2.7
//!   gradient `(kb/(2l_a), kb/(2l_b))`: the remaining (holonomy) part of the exact gradient,
//!   `Λ_j`, has an antisymmetric Jacobian `−[t_j]_×/(2 l_j²)` at the source, so it only cancels
//!   the antisymmetric part.
//!
//! These claims are checked against a forward-mode AD oracle of the full path-dependent energy.

use nalgebra::{Matrix3, SMatrix, Vector3};

use super::energy::{map_hessian, sigma_grad, Local, Mat8, Vec8};
use super::frame::skew;
use super::{BendingModel, ElasticRod};

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;
type Mat6 = SMatrix<f64, 6, 6>;

/// Receiver of Hessian entries. Every stencil block is emitted entry by entry, *both triangles*,
/// including structural zeros, so the set of `(row, col)` pairs never changes between calls: a
/// caller can map them once to slots of a fixed sparse (e.g. CSC) pattern and then accumulate
/// without allocation, or keep only `row >= col` for a lower-triangle store.
pub trait HessianSink {
    /// Accumulate `value` into entry `(row, col)`.
    fn add(&mut self, row: usize, col: usize, value: f64);
}

/// Dense row-major `n × n` accumulator (for tests and small problems).
#[derive(Debug, Clone)]
pub struct DenseSink {
    /// Dimension.
    pub n: usize,
    /// Row-major entries.
    pub data: Vec<f64>,
}

impl DenseSink {
    /// Zero matrix of dimension `n`.
    pub fn new(n: usize) -> Self {
        DenseSink {
            n,
            data: vec![0.0; n * n],
        }
    }

    /// Entry `(i, j)`.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.data[i * self.n + j]
    }
}

impl HessianSink for DenseSink {
    fn add(&mut self, row: usize, col: usize, value: f64) {
        self.data[row * self.n + col] += value;
    }
}

/// Unsorted triplet list `(row, col, value)` with duplicates (to be summed by the consumer).
#[derive(Debug, Clone, Default)]
pub struct TripletSink {
    /// The triplets in emission order.
    pub triplets: Vec<(usize, usize, f64)>,
}

impl HessianSink for TripletSink {
    fn add(&mut self, row: usize, col: usize, value: f64) {
        self.triplets.push((row, col, value));
    }
}

/// Scatter a dense local block with local-to-global indices `dofs`.
#[inline]
pub(super) fn scatter<const N: usize, S: HessianSink + ?Sized>(
    sink: &mut S,
    dofs: &[usize; N],
    block: &SMatrix<f64, N, N>,
) {
    for (c, &dc) in dofs.iter().enumerate() {
        for (r, &dr) in dofs.iter().enumerate() {
            sink.add(dr, dc, block[(r, c)]);
        }
    }
}

#[inline]
fn sym3(m: &M3) -> M3 {
    (m + m.transpose()) * 0.5
}

/// Hessian of `σ = s·kb` for a fixed `s` with respect to `(e_a, e_b)`.
fn sigma_hessian(loc: &Local, s: &V3) -> Mat6 {
    let (ta, tb, la, lb, chi, tt) = (&loc.ta, &loc.tb, loc.la, loc.lb, loc.chi, &loc.tt);
    let g = sigma_grad(ta, tb, la, lb, chi, tt, &loc.kb, s);
    let ga: V3 = g.fixed_rows::<3>(0).into_owned();
    let gb: V3 = g.fixed_rows::<3>(3).into_owned();
    let sigma = s.dot(&loc.kb);
    let ca = ta.cross(s);
    let cb = tb.cross(s);
    let id = M3::identity();
    let pa = id - ta * ta.transpose();
    let pb = id - tb * tb.transpose();
    let c2 = 2.0 / (chi * chi);
    // ∂g_a/∂e_a
    let haa = -ga * ta.transpose() / la
        + (-(cb * (tb.transpose() * pa)) * (c2 / la)
            - tt * ga.transpose()
            - (id - tt * tb.transpose()) * pa * (sigma / (la * chi)))
            / la;
    // ∂g_a/∂e_b
    let hab = (-(skew(s) * pb) * (2.0 / (chi * lb))
        - (cb * (ta.transpose() * pb)) * (c2 / lb)
        - tt * gb.transpose()
        - (id - tt * ta.transpose()) * pb * (sigma / (lb * chi)))
        / la;
    // ∂g_b/∂e_b
    let hbb = -gb * tb.transpose() / lb
        + ((ca * (ta.transpose() * pb)) * (c2 / lb)
            - tt * gb.transpose()
            - (id - tt * ta.transpose()) * pb * (sigma / (lb * chi)))
            / lb;
    let mut h = Mat6::zeros();
    h.fixed_view_mut::<3, 3>(0, 0).copy_from(&sym3(&haa));
    h.fixed_view_mut::<3, 3>(0, 3).copy_from(&hab);
    h.fixed_view_mut::<3, 3>(3, 0).copy_from(&hab.transpose());
    h.fixed_view_mut::<3, 3>(3, 3).copy_from(&sym3(&hbb));
    h
}

/// The part of `∇²(kb·d)` (block `e_c e_c`) that comes from `d` being a director of corner edge
/// `c`: the transport's second-order term plus the product-rule cross term (at the source).
fn director_terms(loc: &Local, c: usize, d: &V3) -> M3 {
    let (t, l) = if c == 0 {
        (loc.ta, loc.la)
    } else {
        (loc.tb, loc.lb)
    };
    let kb = loc.kb;
    let p = M3::identity() - t * t.transpose();
    let kt = kb.cross(&t);
    let dt = d.cross(&t);
    let frame = -p * kb.dot(d) + (kt * dt.transpose() + dt * kt.transpose()) * 0.5;
    let cross = kb * d.transpose() + d * kb.transpose();
    (frame + cross) / (l * l)
}

impl ElasticRod {
    /// `Σ_{c,k} w[c][k] ∇²κ_k^{(c)}` in edge variables, at the source frame.
    ///
    /// Every piece of `∇²(kb·d)` is linear in `d`, and `κ1 = kb·d2`, `κ2 = −kb·d1`, so the weighted
    /// sum needs one `sigma_hessian` with `Σ_c (w_c1 d2_c − w_c2 d1_c)` instead of four.
    fn weighted_kappa_hessian(loc: &Local, w: &[[f64; 2]; 2]) -> Mat8 {
        let sc = [
            loc.d2[0] * w[0][0] - loc.d1[0] * w[0][1],
            loc.d2[1] * w[1][0] - loc.d1[1] * w[1][1],
        ];
        let mut h = Mat8::zeros();
        h.fixed_view_mut::<6, 6>(0, 0)
            .copy_from(&sigma_hessian(loc, &(sc[0] + sc[1])));
        for c in 0..2 {
            let mut blk = h.fixed_view_mut::<3, 3>(3 * c, 3 * c);
            blk += director_terms(loc, c, &sc[c]);
            let th = 6 + c;
            // ∂κ1/∂θ = κ2 and ∂κ2/∂θ = −κ1 hold identically, so the mixed second derivatives
            // are the (spatial) gradients of κ2 and −κ1, and ∂²κ/∂θ² = −κ.
            for r in 0..6 {
                let v = w[c][0] * loc.dkappa[c][1][r] - w[c][1] * loc.dkappa[c][0][r];
                h[(r, th)] += v;
                h[(th, r)] += v;
            }
            h[(th, th)] -= w[c][0] * loc.kappa[c].x + w[c][1] * loc.kappa[c].y;
        }
        h
    }

    /// Hessian of the reference twist in edge variables at the source frame.
    fn twist_hessian(loc: &Local) -> Mat8 {
        let (ta, tb, la, lb, chi, kb) = (&loc.ta, &loc.tb, loc.la, loc.lb, loc.chi, &loc.kb);
        let ka = (-skew(tb) * (2.0 / chi) - kb * loc.tt.transpose()) / la;
        let kbm = (skew(ta) * (2.0 / chi) - kb * loc.tt.transpose()) / lb;
        let jaa = ka / (2.0 * la) - kb * ta.transpose() / (2.0 * la * la);
        let jab = kbm / (2.0 * la);
        let jba = ka / (2.0 * lb);
        let jbb = kbm / (2.0 * lb) - kb * tb.transpose() / (2.0 * lb * lb);
        let mut h = Mat8::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&sym3(&jaa));
        let off = (jab + jba.transpose()) * 0.5;
        h.fixed_view_mut::<3, 3>(0, 3).copy_from(&off);
        h.fixed_view_mut::<3, 3>(3, 0).copy_from(&off.transpose());
        h.fixed_view_mut::<3, 3>(3, 3).copy_from(&sym3(&jbb));
        h
    }

    /// Edge-variable Hessian of the bending/twisting stencil (exact at the source frame).
    pub(super) fn stencil_hess8(&self, loc: &Local) -> Mat8 {
        let bc = self.bend_coeffs(loc);
        let (_, dt) = Self::twist_coeffs(loc);
        let mut h = (loc.dm * loc.dm.transpose()) * (2.0 * loc.beta / loc.lbar)
            + Self::twist_hessian(loc) * dt;
        h += Self::weighted_kappa_hessian(loc, &bc.d);
        match self.model {
            BendingModel::Bergou2008 => {
                let l2 = loc.lbar * loc.lbar;
                for c in 0..2 {
                    let w = loc.rest_len[c] / l2;
                    for k in 0..2 {
                        let g: &Vec8 = &loc.dkappa[c][k];
                        h += (g * g.transpose()) * (2.0 * w * loc.bk[k]);
                    }
                }
            }
            BendingModel::Bergou2010 => {
                for k in 0..2 {
                    let g = (loc.dkappa[0][k] + loc.dkappa[1][k]) * 0.5;
                    h += (g * g.transpose()) * (2.0 * loc.bk[k] / loc.lbar);
                }
            }
        }
        h
    }

    /// Scatter the full Hessian (both triangles, fixed entry set) into `sink`. Exact only at the
    /// source frame, i.e. right after [`ElasticRod::update_source_frame`] (docs/design/MATH.md
    /// §2.10 rule 2).
    pub fn hessian_into<S: HessianSink + ?Sized>(&self, sink: &mut S) {
        for j in 0..self.num_edges() {
            let s = self.stretch_stencil(j, true);
            scatter(sink, &s.dofs, &s.hessian);
        }
        for i in 1..self.num_vertices() - 1 {
            let loc = self.local(i);
            let h = map_hessian(&self.stencil_hess8(&loc));
            scatter(sink, &self.stencil_dofs(i), &h);
        }
    }

    /// One pass over all stencils: returns the energy, overwrites `grad` (length `num_dofs()`)
    /// with the exact gradient and scatters the source-frame Hessian into `sink`. Cheaper than
    /// separate calls because each stencil's geometry is evaluated once.
    pub fn energy_gradient_hessian<S: HessianSink + ?Sized>(
        &self,
        grad: &mut [f64],
        sink: &mut S,
    ) -> Result<f64, super::DerError> {
        super::check_len("gradient output", self.num_dofs(), grad.len())?;
        if self.has_invalid_rest_lengths() {
            return Ok(f64::INFINITY);
        }
        grad.fill(0.0);
        let mut energy = 0.0;
        for j in 0..self.num_edges() {
            let s = self.stretch_stencil(j, true);
            energy += s.energy;
            for (q, &d) in s.dofs.iter().enumerate() {
                grad[d] += s.gradient[q];
            }
            scatter(sink, &s.dofs, &s.hessian);
        }
        for i in 1..self.num_vertices() - 1 {
            let loc = self.local(i);
            let (eb, et, g8) = self.stencil_grad8(&loc);
            energy += eb + et;
            let g = super::energy::map_gradient(&g8);
            let dofs = self.stencil_dofs(i);
            for (q, &d) in dofs.iter().enumerate() {
                grad[d] += g[q];
            }
            scatter(sink, &dofs, &map_hessian(&self.stencil_hess8(&loc)));
        }
        Ok(energy)
    }

    /// Dense Hessian (for tests and small rods).
    pub fn hessian_dense(&self) -> DenseSink {
        let mut s = DenseSink::new(self.num_dofs());
        self.hessian_into(&mut s);
        s
    }
}
