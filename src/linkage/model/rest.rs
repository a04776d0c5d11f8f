//! The linkage's design rest parameters and their derivatives, for the adjoint gradient of the
//! design optimisation (docs/design/MATH.md §1.10, §1.11, §8.6).
//!
//! `p = [κ̄1 at vertices 1..S−1 of every segment, in segment order; L_s of every segment]`
//! (§1.10). The rods' edge rest lengths follow from the segment lengths through the frozen
//! [`RestLengthMap`] (§1.11), so `∂E/∂L = mapᵀ ∂E/∂ē`. The joint-angle barrier and the
//! attraction do not depend on `p`.
//!
//! The mixed product `(∂²E/∂p∂x)ᵀ w` for a direction `w` of the linkage variables is one
//! directional pass: with `v(x)` the rod variables, `∇_x E·w = ∇_v E·(J w)` and `J = ∂v/∂x` does
//! not depend on `p`, so the product is the rods' mixed product `(∂²E/∂p∂v)ᵀ (J w)` mapped to
//! `p`. Like the rods' own derivatives it is exact at the updated source frame (call
//! [`Linkage::begin_iteration`] first, as every converged Newton solve has).

use nalgebra::Vector2;

use super::*;
use crate::linkage::construct::RestLengthMap;

impl Linkage {
    /// Number of rest parameters `Σ_s (nv_s − 2) + n_s`.
    pub fn num_rest_params(&self) -> usize {
        self.state
            .segments
            .iter()
            .map(|s| s.rod.num_vertices() - 2 + 1)
            .sum()
    }

    /// Offset of segment `s`'s first κ̄1 value in `p`, and the offset of the lengths block.
    fn rest_offsets(&self) -> (Vec<usize>, usize) {
        let mut offsets = Vec::with_capacity(self.state.segments.len());
        let mut o = 0;
        for s in &self.state.segments {
            offsets.push(o);
            o += s.rod.num_vertices() - 2;
        }
        (offsets, o)
    }

    /// The frozen rest-length map of this linkage, with the controllers chosen by the
    /// segments' current rest lengths (for a linkage built from a design or stored by the
    /// authors' code these are the construction-time lengths, which reproduces its map).
    pub fn rest_length_map(&self) -> Option<RestLengthMap> {
        let ends: Vec<_> = self.state.segments.iter().map(|s| s.ends).collect();
        let edges: Vec<usize> = self
            .state
            .segments
            .iter()
            .map(|s| s.rod.num_edges())
            .collect();
        let lengths: Vec<f64> = self.state.segments.iter().map(|s| s.rest_length).collect();
        RestLengthMap::new(&ends, &edges, self.state.joints.len(), &lengths)
    }

    /// The rest parameters `p`.
    pub fn rest_params(&self) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.num_rest_params());
        for s in &self.state.segments {
            let k = s.rod.rest_kappas();
            p.extend(k[1..k.len() - 1].iter().map(|k| k.x));
        }
        p.extend(self.state.segments.iter().map(|s| s.rest_length));
        p
    }

    /// Sets the rest parameters: κ̄1 per interior vertex (κ̄2 stays 0), the segment lengths
    /// and, through `map`, every edge rest length. The deformed state is unchanged.
    pub fn set_rest_params(&mut self, map: &RestLengthMap, p: &[f64]) -> Result<(), LinkageError> {
        check_len("rest parameters", self.num_rest_params(), p.len())?;
        let (offsets, lengths_at) = self.rest_offsets();
        let lengths = &p[lengths_at..];
        for (si, seg) in self.state.segments.iter_mut().enumerate() {
            let nv = seg.rod.num_vertices();
            let ne = seg.rod.num_edges();
            let rest: Vec<f64> = (0..ne)
                .map(|e| map.terms(si, e).iter().map(|&(c, w)| w * lengths[c]).sum())
                .collect();
            let mut kappa = seg.rod.rest_kappas().to_vec();
            for (i, k) in kappa.iter_mut().enumerate().take(nv - 1).skip(1) {
                *k = Vector2::new(p[offsets[si] + i - 1], 0.0);
            }
            let rod_err = |source| LinkageError::Rod {
                segment: si,
                source,
            };
            seg.rod.set_rest_lengths(&rest).map_err(rod_err)?;
            seg.rod.set_rest_kappas(&kappa).map_err(rod_err)?;
            seg.rest_length = lengths[si];
        }
        Ok(())
    }

    /// Scatters one segment's rod rest-parameter derivative (`[ē_0.., κ̄1_1..]`, the rod's
    /// layout) into the linkage's `p` layout.
    fn scatter_rest(
        map: &RestLengthMap,
        si: usize,
        rod: &ElasticRod,
        rod_d: &[f64],
        kappa_at: usize,
        lengths_at: usize,
        out: &mut [f64],
    ) {
        let ne = rod.num_edges();
        for (e, d) in rod_d[..ne].iter().enumerate() {
            for &(c, w) in map.terms(si, e) {
                out[lengths_at + c] += w * d;
            }
        }
        for i in 1..rod.num_vertices() - 1 {
            out[kappa_at + i - 1] += rod_d[rod.rest_kappa_param(i)];
        }
    }

    /// `∂E/∂p` at the current state (`out` overwritten).
    pub fn rest_gradient(&self, map: &RestLengthMap, out: &mut [f64]) -> Result<(), LinkageError> {
        check_len("rest gradient", self.num_rest_params(), out.len())?;
        self.sum_rest_derivatives(map, out, |_, rod, d| rod.rest_gradient_into(d))
    }

    /// The rod-variable direction `J w` of segment `si` for a direction `w` of the linkage
    /// variables (joint-angle form), with the terminal Jacobians of its ends at the current
    /// state.
    fn rod_direction(&self, si: usize, w: &[f64]) -> Vec<f64> {
        let seg = &self.state.segments[si];
        let m = &self.structure.maps[si];
        let nv = seg.rod.num_vertices();
        let (st, su, sv, _) = seg.rod.source_frame();
        let terminal: Vec<Option<TerminalDerivatives>> = seg
            .ends
            .iter()
            .enumerate()
            .map(|(k, end)| {
                end.map(|end| {
                    let (_, te) = terminal_indices(nv, k);
                    let jd = joint_duals(&self.state.joints[end.joint]);
                    terminal_derivatives(&jd, &end, (&st[te], &su[te], &sv[te]))
                })
            })
            .collect();
        m.rod_dofs
            .iter()
            .map(|role| match *role {
                RodDof::Free(a) => w[m.local_to_global[a]],
                RodDof::Terminal(e, row) => match (m.end_base[e], &terminal[e]) {
                    (Some(base), Some(td)) => (0..JOINT_COLS)
                        .map(|c| td.jac[row][c] * w[m.local_to_global[base + c]])
                        .sum(),
                    _ => 0.0,
                },
            })
            .collect()
    }

    /// `(∂²E/∂p∂x)ᵀ w` for a direction `w` of the linkage variables (joint-angle form);
    /// `out` overwritten.
    pub fn rest_mixed_vjp(
        &self,
        map: &RestLengthMap,
        w: &[f64],
        out: &mut [f64],
    ) -> Result<(), LinkageError> {
        check_len("direction", self.structure.layout.num_dofs, w.len())?;
        check_len("mixed product", self.num_rest_params(), out.len())?;
        self.sum_rest_derivatives(map, out, |si, rod, d| {
            rod.mixed_vjp(&self.rod_direction(si, w), d)
        })
    }

    /// Evaluates `derive` (one rod's derivative with respect to its rest parameters) for every
    /// segment in parallel and sums them into `out` in segment order (deterministic for any
    /// number of threads).
    fn sum_rest_derivatives(
        &self,
        map: &RestLengthMap,
        out: &mut [f64],
        derive: impl Fn(usize, &ElasticRod, &mut [f64]) -> Result<(), DerError> + Sync,
    ) -> Result<(), LinkageError> {
        let (offsets, lengths_at) = self.rest_offsets();
        let per_segment: Vec<Result<Vec<f64>, LinkageError>> = self
            .state
            .segments
            .par_iter()
            .enumerate()
            .map(|(si, seg)| {
                let mut d = vec![0.0; seg.rod.num_rest_params()];
                derive(si, &seg.rod, &mut d).map_err(|source| LinkageError::Rod {
                    segment: si,
                    source,
                })?;
                Ok(d)
            })
            .collect();
        out.fill(0.0);
        for (si, d) in per_segment.into_iter().enumerate() {
            let rod = &self.state.segments[si].rod;
            Self::scatter_rest(map, si, rod, &d?, offsets[si], lengths_at, out);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::load;
    use super::*;
    use crate::testing::Lcg;

    /// The deployed dome02 state at its updated source frame, with its rest-length map.
    fn deployed_dome() -> (Linkage, RestLengthMap) {
        let (_, mut l) = load("dome02", "deployed_initial");
        l.begin_iteration().unwrap();
        let map = l.rest_length_map().unwrap();
        (l, map)
    }

    #[test]
    fn rest_params_round_trip_and_reproduce_the_stored_rest_lengths() {
        let (mut l, map) = deployed_dome();
        let p = l.rest_params();
        assert_eq!(
            p.len(),
            96 * 9 + 96,
            "MATH.md §1.10: 960 entries for dome02"
        );
        let before: Vec<Vec<f64>> = l
            .state
            .segments
            .iter()
            .map(|s| s.rod.rest_lengths().to_vec())
            .collect();
        let e0 = l.energy();
        l.set_rest_params(&map, &p).unwrap();
        for (s, b) in l.state.segments.iter().zip(&before) {
            for (x, y) in s.rod.rest_lengths().iter().zip(b) {
                assert!((x - y).abs() <= 1e-14 * y.abs(), "{x} vs {y}");
            }
        }
        assert!((l.energy() - e0).abs() <= 1e-12 * e0);
        assert_eq!(l.rest_params(), p);
    }

    /// `∂E/∂p` against central differences of the energy, on every κ̄1 of two segments and a
    /// spread of segment lengths (step 1e−6; the error is O(h²) plus round-off).
    #[test]
    fn rest_gradient_matches_finite_differences() {
        let (mut l, map) = deployed_dome();
        let p0 = l.rest_params();
        let mut g = vec![0.0; p0.len()];
        l.rest_gradient(&map, &mut g).unwrap();
        let nk = 96 * 9;
        let picks: Vec<usize> = (0..18).chain((0..96).step_by(7).map(|s| nk + s)).collect();
        let h = 1e-6;
        let mut worst = 0.0f64;
        let scale = g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for &i in &picks {
            let mut p = p0.clone();
            p[i] = p0[i] + h;
            l.set_rest_params(&map, &p).unwrap();
            let ep = l.energy();
            p[i] = p0[i] - h;
            l.set_rest_params(&map, &p).unwrap();
            let em = l.energy();
            let fd = (ep - em) / (2.0 * h);
            worst = worst.max((fd - g[i]).abs() / scale);
        }
        l.set_rest_params(&map, &p0).unwrap();
        eprintln!("rest gradient vs FD: worst relative error {worst:.3e}");
        assert!(worst < 1e-6, "relative error {worst:.3e}");
    }

    /// `(∂²E/∂p∂x)ᵀ w · dp` against the central difference of `∇_x E · w` along `dp`, for random
    /// directions of every linkage variable and rest parameter.
    #[test]
    fn rest_mixed_product_matches_finite_differences() {
        let (mut l, map) = deployed_dome();
        let n = l.num_dofs();
        let p0 = l.rest_params();
        let w = Lcg::new(7).vec(n);
        let mut dp = Lcg::new(11).vec(p0.len());
        // Comparable relative perturbations: curvatures ~0.05, lengths ~8.
        for (d, p) in dp.iter_mut().zip(&p0) {
            *d *= p.abs().max(1e-2);
        }
        let mut vjp = vec![0.0; p0.len()];
        l.rest_mixed_vjp(&map, &w, &mut vjp).unwrap();
        let analytic: f64 = vjp.iter().zip(&dp).map(|(a, b)| a * b).sum();
        let directional = |l: &mut Linkage, t: f64| -> f64 {
            let p: Vec<f64> = p0.iter().zip(&dp).map(|(p, d)| p + t * d).collect();
            l.set_rest_params(&map, &p).unwrap();
            let mut g = vec![0.0; n];
            l.energy_gradient(&mut g).unwrap();
            g.iter().zip(&w).map(|(a, b)| a * b).sum()
        };
        let h = 1e-6;
        let fd = (directional(&mut l, h) - directional(&mut l, -h)) / (2.0 * h);
        let rel = (fd - analytic).abs() / analytic.abs().max(1e-300);
        eprintln!("mixed product vs FD: {analytic:.12e} vs {fd:.12e}, relative {rel:.3e}");
        assert!(
            rel < 1e-6,
            "analytic {analytic:.12e}, fd {fd:.12e}, rel {rel:.3e}"
        );
    }
}
