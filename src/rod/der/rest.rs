//! Derivatives with respect to the rest quantities used as design parameters (docs/design/MATH.md
//! §2.7): the rest lengths `ē_j` and the first rest-curvature components `κ̄1_i`.
//!
//! Rest-parameter layout `p = [ē_0, …, ē_{ne−1}, κ̄1_1, …, κ̄1_{nv−2}]` (`ne + nv − 2` values).
//! Stiffnesses are treated as constants (with per-edge materials their vertex means depend on
//! `ē`; C-shells use one material, so that dependence is not differentiated).

use super::energy::{map_gradient, Vec8};
use super::hessian::HessianSink;
use super::{check_len, BendingModel, DerError, ElasticRod};

/// Sink computing `out += (∂²E/∂v∂p) dp` from mixed entries `(dof, rest index, value)`.
struct JvpSink<'a> {
    dp: &'a [f64],
    out: &'a mut [f64],
}

impl HessianSink for JvpSink<'_> {
    fn add(&mut self, row: usize, col: usize, value: f64) {
        self.out[row] += value * self.dp[col];
    }
}

/// Sink computing `out += (∂²E/∂p∂v) w`.
struct VjpSink<'a> {
    w: &'a [f64],
    out: &'a mut [f64],
}

impl HessianSink for VjpSink<'_> {
    fn add(&mut self, row: usize, col: usize, value: f64) {
        self.out[col] += value * self.w[row];
    }
}

impl ElasticRod {
    /// Number of rest parameters `ne + nv − 2`.
    pub fn num_rest_params(&self) -> usize {
        self.num_edges() + self.num_vertices() - 2
    }

    /// Index of `κ̄1_i` (interior vertex `i`) in the rest-parameter vector.
    pub fn rest_kappa_param(&self, i: usize) -> usize {
        self.num_edges() + i - 1
    }

    /// The rest-parameter vector `p` (see module docs).
    pub fn rest_params(&self) -> Vec<f64> {
        let mut p = self.rest_len.clone();
        p.extend((1..self.num_vertices() - 1).map(|i| self.rest_kappa[i].x));
        p
    }

    /// Set the rest parameters `p` (rest lengths and `κ̄1`; `κ̄2` is left unchanged).
    pub fn set_rest_params(&mut self, p: &[f64]) -> Result<(), DerError> {
        check_len("rest params", self.num_rest_params(), p.len())?;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(DerError::NonFinite("rest params"));
        }
        let ne = self.num_edges();
        self.rest_len.copy_from_slice(&p[..ne]);
        for i in 1..self.num_vertices() - 1 {
            self.rest_kappa[i].x = p[ne + i - 1];
        }
        Ok(())
    }

    /// `∂E/∂p` written into `out` (overwritten, length `num_rest_params()`).
    pub fn rest_gradient_into(&self, out: &mut [f64]) -> Result<(), DerError> {
        check_len("rest gradient output", self.num_rest_params(), out.len())?;
        out.fill(0.0);
        for j in 0..self.num_edges() {
            let r = self.len[j] / self.rest_len[j];
            out[j] += 0.5 * self.density[j] * self.stretch_k[j] * (1.0 - r * r);
        }
        for i in 1..self.num_vertices() - 1 {
            let loc = self.local(i);
            let (a, b) = (i - 1, i);
            let pk = self.rest_kappa_param(i);
            let l = loc.lbar;
            match self.model {
                BendingModel::Bergou2008 => {
                    for c in 0..2 {
                        let ec = loc.rest_len[c];
                        let eo = loc.rest_len[1 - c];
                        let (jc, jo) = if c == 0 { (a, b) } else { (b, a) };
                        let mut q = 0.0;
                        for k in 0..2 {
                            let dk = loc.kappa[c][k] - loc.kbar[k];
                            q += loc.bk[k] * dk * dk;
                        }
                        out[jc] += (eo - ec) * q / (l * l * l);
                        out[jo] -= 2.0 * ec * q / (l * l * l);
                        out[pk] -= 2.0 * ec * loc.bk.x * (loc.kappa[c].x - loc.kbar.x) / (l * l);
                    }
                }
                BendingModel::Bergou2010 => {
                    let mut q = 0.0;
                    for k in 0..2 {
                        let dk = 0.5 * (loc.kappa[0][k] + loc.kappa[1][k]) - loc.kbar[k];
                        q += loc.bk[k] * dk * dk;
                    }
                    out[a] -= q / (l * l);
                    out[b] -= q / (l * l);
                    let dk1 = 0.5 * (loc.kappa[0].x + loc.kappa[1].x) - loc.kbar.x;
                    out[pk] -= 2.0 * loc.bk.x * dk1 / l;
                }
            }
            let dm = loc.m - loc.mbar;
            let t = loc.beta * dm * dm / (l * l);
            out[a] -= t;
            out[b] -= t;
        }
        Ok(())
    }

    /// `∂E/∂p` as a new vector.
    pub fn rest_gradient(&self) -> Vec<f64> {
        let mut g = vec![0.0; self.num_rest_params()];
        // Length matches by construction.
        let _ = self.rest_gradient_into(&mut g);
        g
    }

    /// Scatter the mixed derivative `∂(∇_v E)/∂p` as entries `(dof, rest index, value)` into
    /// `sink` (fixed entry set: 6 per edge, 3 × 11 per interior vertex). It differentiates the
    /// exact (path-dependent) gradient, so it is valid at any state, not only at the source.
    pub fn mixed_into<S: HessianSink + ?Sized>(&self, sink: &mut S) {
        for j in 0..self.num_edges() {
            let k = self.density[j] * self.stretch_k[j];
            let rb = self.rest_len[j];
            let v = self.tan[j] * (-k * self.len[j] / (rb * rb));
            for q in 0..3 {
                sink.add(3 * j + q, j, -v[q]);
                sink.add(3 * (j + 1) + q, j, v[q]);
            }
        }
        for i in 1..self.num_vertices() - 1 {
            let loc = self.local(i);
            let l = loc.lbar;
            let dofs = self.stencil_dofs(i);
            let cols = [i - 1, i, self.rest_kappa_param(i)];
            // dcoef[r][c][k]: derivative of ∂E/∂κ_k^{(c)} w.r.t. rest parameter r.
            let mut dcoef = [[[0.0; 2]; 2]; 3];
            match self.model {
                BendingModel::Bergou2008 => {
                    for c in 0..2 {
                        let ec = loc.rest_len[c];
                        let eo = loc.rest_len[1 - c];
                        for k in 0..2 {
                            let bd = loc.bk[k] * (loc.kappa[c][k] - loc.kbar[k]);
                            dcoef[c][c][k] += 2.0 * bd * (eo - ec) / (l * l * l);
                            dcoef[1 - c][c][k] -= 4.0 * ec * bd / (l * l * l);
                        }
                        dcoef[2][c][0] = -2.0 * ec * loc.bk.x / (l * l);
                    }
                }
                BendingModel::Bergou2010 => {
                    for k in 0..2 {
                        let dk = 0.5 * (loc.kappa[0][k] + loc.kappa[1][k]) - loc.kbar[k];
                        let v = -loc.bk[k] * dk / (l * l);
                        for c in 0..2 {
                            dcoef[0][c][k] = v;
                            dcoef[1][c][k] = v;
                        }
                    }
                    for c in 0..2 {
                        dcoef[2][c][0] = -loc.bk.x / l;
                    }
                }
            }
            let dtw = -2.0 * loc.beta * (loc.m - loc.mbar) / (l * l);
            let dtwist = [dtw, dtw, 0.0];
            for r in 0..3 {
                let mut g: Vec8 = loc.dm * dtwist[r];
                for c in 0..2 {
                    for k in 0..2 {
                        g += loc.dkappa[c][k] * dcoef[r][c][k];
                    }
                }
                Self::add_holonomy(&loc, &mut g);
                let g11 = map_gradient(&g);
                for (q, &d) in dofs.iter().enumerate() {
                    sink.add(d, cols[r], g11[q]);
                }
            }
        }
    }

    /// Jacobian-vector product `out = (∂(∇_v E)/∂p) dp` (`out` has length `num_dofs()`).
    pub fn mixed_jvp(&self, dp: &[f64], out: &mut [f64]) -> Result<(), DerError> {
        check_len("rest direction", self.num_rest_params(), dp.len())?;
        check_len("jvp output", self.num_dofs(), out.len())?;
        out.fill(0.0);
        self.mixed_into(&mut JvpSink { dp, out });
        Ok(())
    }

    /// Transposed product `out = (∂(∇_v E)/∂p)ᵀ w` (`out` has length `num_rest_params()`),
    /// the form needed by adjoint design gradients.
    pub fn mixed_vjp(&self, w: &[f64], out: &mut [f64]) -> Result<(), DerError> {
        check_len("dof weights", self.num_dofs(), w.len())?;
        check_len("vjp output", self.num_rest_params(), out.len())?;
        out.fill(0.0);
        self.mixed_into(&mut VjpSink { w, out });
        Ok(())
    }
}
