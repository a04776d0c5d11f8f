//! The linkage equilibrium problem for the Newton solver (docs/design/MATH.md §7.1): variables in
//! average-angle form (§5), elastic energy plus an optional attraction (§6.2), the lumped mass
//! metric `AᵀJᵀMJA` (§7.3), bounds `len ≥ 0.01·initial_min_rest_length` (§4.8), and the fixed
//! variable lists of the flat / pinned / attracted modes.

use nalgebra::Vector3;

use super::attraction::Attraction;
use super::average::AverageAngleSystem;
use super::model::{Linkage, LinkageError, LinkageState};
use crate::solve::{Problem, SavedState, SymmetricPattern};

/// Which variables an equilibrium solve fixes (§7.1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolveMode {
    /// Flat equilibrium: `(p, ω)` of the central joint.
    Flat,
    /// Deployment without attraction: the central joint's `(p, ω)` and ᾱ.
    Pinned,
    /// Deployment with attraction: ᾱ only.
    Attracted,
}

/// A linkage as a [`Problem`] in average-angle variables.
pub struct LinkageProblem {
    linkage: Linkage,
    avg: AverageAngleSystem,
    attraction: Option<Attraction>,
    x_avg: Vec<f64>,
    x_ja: Vec<f64>,
    g_ja: Vec<f64>,
    h_ja: Vec<f64>,
    lower: Vec<f64>,
    /// The last `set_vars` gave an invalid state: energy is +∞ until a valid one is set.
    invalid: bool,
    /// Whether `h_ja` holds the linkage Hessian (joint-angle form, no attraction) at the
    /// current state, computed by [`Problem::energy_gradient`] for the Hessian that follows.
    hessian_current: bool,
    positions: Vec<Vector3<f64>>,
}

impl LinkageProblem {
    /// Wraps `linkage` with all joints except `free_joints` actuated; `attraction` (if any)
    /// acts on the joint positions. Fails if fewer than two joints are actuated.
    pub fn new(
        linkage: Linkage,
        free_joints: &[usize],
        attraction: Option<Attraction>,
    ) -> Result<Self, LinkageError> {
        let mut avg =
            AverageAngleSystem::new(linkage.layout(), free_joints, linkage.hessian_pattern())
                .ok_or_else(|| {
                    LinkageError::Invalid("need at least two actuated joints".into())
                })??;
        let n = linkage.num_dofs();
        let mut x_avg = vec![0.0; n];
        avg.to_average(linkage.dofs(), &mut x_avg);
        let mut lower = vec![f64::NEG_INFINITY; n];
        let bound = 0.01 * linkage.initial_min_rest_length();
        for &o in &linkage.layout().joint_offset {
            lower[o + 7] = bound;
            lower[o + 8] = bound;
        }
        let nnz = linkage.hessian_pattern().nnz();
        let mut p = LinkageProblem {
            positions: linkage.joint_positions(),
            linkage,
            avg,
            attraction,
            x_avg,
            x_ja: vec![0.0; n],
            g_ja: vec![0.0; n],
            h_ja: vec![0.0; nnz],
            lower,
            invalid: false,
            hessian_current: false,
        };
        p.refresh_attraction();
        Ok(p)
    }

    /// The wrapped linkage.
    pub fn linkage(&self) -> &Linkage {
        &self.linkage
    }

    /// Unwraps the linkage.
    pub fn into_linkage(self) -> Linkage {
        self.linkage
    }

    /// The average-angle system.
    pub fn average_angle_system(&self) -> &AverageAngleSystem {
        &self.avg
    }

    /// Fixed variables of a solve mode; the central joint is computed on the current state.
    pub fn fixed_vars(&self, mode: SolveMode) -> Vec<usize> {
        let o = self.linkage.layout().joint_offset[self.linkage.central_joint()];
        let central: Vec<usize> = (o..o + 6).collect();
        let avg = self.avg.average_angle_dof();
        match mode {
            SolveMode::Flat => central,
            SolveMode::Pinned => {
                let mut v = central;
                v.push(avg);
                v.sort_unstable();
                v
            }
            SolveMode::Attracted => vec![avg],
        }
    }

    /// Moves to a stored state of the same linkage (variables, rest state and source frames,
    /// e.g. the last accepted equilibrium of a design optimisation, MATH.md §8.8). Fails if
    /// `state` has a different DOF count.
    pub fn restore(&mut self, state: &Linkage) -> Result<(), LinkageError> {
        if state.num_dofs() != self.linkage.num_dofs() {
            return Err(LinkageError::Invalid(format!(
                "cannot restore a state with {} DOFs into a linkage with {}",
                state.num_dofs(),
                self.linkage.num_dofs()
            )));
        }
        self.linkage.clone_from(state);
        self.avg.to_average(self.linkage.dofs(), &mut self.x_avg);
        self.invalid = false;
        self.hessian_current = false;
        self.refresh_attraction();
        Ok(())
    }

    /// Sets the rest parameters `p` (docs/design/MATH.md §1.10) through the frozen rest-length
    /// map; the deformed state stays.
    pub fn set_rest_params(
        &mut self,
        map: &crate::linkage::construct::RestLengthMap,
        p: &[f64],
    ) -> Result<(), LinkageError> {
        self.hessian_current = false;
        self.linkage.set_rest_params(map, p)
    }

    /// Maps a direction of the average-angle variables to joint-angle variables
    /// (`x_ja = A·x_avg`, linear, §5.1).
    pub fn to_joint_angle_direction(&mut self, d_avg: &[f64], out: &mut [f64]) {
        self.avg.to_joint_angle(d_avg, out);
    }

    /// Pulls a joint-angle gradient back to average-angle variables in place (`Aᵀ g`, §5.2).
    pub fn pull_back_gradient(&mut self, g: &mut [f64]) {
        self.avg.pull_back_gradient(g);
    }

    /// Multiplies the attraction's weight by `factor` (no-op without attraction); the Hessian
    /// cache is reset because the attraction changed.
    pub fn scale_attraction(&mut self, factor: f64) {
        if let Some(a) = &mut self.attraction {
            a.scale_weight(factor);
            self.hessian_current = false;
        }
    }

    fn refresh_attraction(&mut self) {
        if let Some(a) = &mut self.attraction {
            for (p, j) in self.positions.iter_mut().zip(self.linkage.joints()) {
                *p = j.position;
            }
            a.update(&self.positions);
        }
    }

    fn attraction_energy(&self) -> f64 {
        self.attraction
            .as_ref()
            .map_or(0.0, |a| a.energy(&self.positions))
    }

    /// The linkage's gradient pass at the current state, with its Hessian into `h_ja` when
    /// `with_hessian`: writes the full gradient (attraction included, in average-angle
    /// variables) to `g` and returns the elastic energy, or fills `g` with NaN and returns
    /// `None` at an invalid state. A pass without the Hessian leaves `h_ja` as it was (still
    /// the Hessian of this state if `hessian_current` says so).
    fn gradient_pass(&mut self, g: &mut [f64], with_hessian: bool) -> Option<f64> {
        let elastic = if self.invalid {
            None
        } else if with_hessian {
            self.linkage
                .energy_gradient_hessian(&mut self.g_ja, &mut self.h_ja)
                .ok()
        } else {
            self.linkage.energy_gradient(&mut self.g_ja).ok()
        };
        match elastic {
            Some(e) => {
                self.hessian_current |= with_hessian;
                self.finish_gradient(g);
                Some(e)
            }
            None => {
                g.fill(f64::NAN);
                None
            }
        }
    }

    /// Adds the attraction gradient to `g_ja`, pulls it back to average-angle variables and
    /// writes it to `g`.
    fn finish_gradient(&mut self, g: &mut [f64]) {
        if let Some(a) = &self.attraction {
            for (j, &o) in self.linkage.layout().joint_offset.iter().enumerate() {
                let gp = a.gradient(j, &self.positions[j]);
                for c in 0..3 {
                    self.g_ja[o + c] += gp[c];
                }
            }
        }
        self.avg.pull_back_gradient(&mut self.g_ja);
        g.copy_from_slice(&self.g_ja);
    }
}

impl Problem for LinkageProblem {
    fn num_vars(&self) -> usize {
        self.x_avg.len()
    }

    fn vars(&self) -> &[f64] {
        &self.x_avg
    }

    fn set_vars(&mut self, x: &[f64]) {
        self.hessian_current = false;
        self.x_avg.copy_from_slice(x);
        self.avg.to_joint_angle(x, &mut self.x_ja);
        self.invalid = self.linkage.set_dofs(&self.x_ja).is_err();
        if !self.invalid {
            self.refresh_attraction();
        }
    }

    /// The variables and the linkage's state: its joint and rod source frames change at every
    /// [`Problem::begin_iteration`], and the variables are relative to them.
    fn save_state(&self) -> SavedState {
        let state_and_validity = (self.linkage.save_state(), self.invalid);
        SavedState::new(self.x_avg.clone(), Some(Box::new(state_and_validity)))
    }

    fn restore_state(&mut self, state: &SavedState) {
        let Some((saved, invalid)) = state.extra::<(LinkageState, bool)>() else {
            self.set_vars(state.vars());
            return;
        };
        self.hessian_current = false;
        self.invalid = *invalid || self.linkage.restore_state(saved).is_err();
        self.x_avg.copy_from_slice(state.vars());
        self.x_ja.copy_from_slice(self.linkage.dofs());
        if !self.invalid {
            self.refresh_attraction();
        }
    }

    fn begin_iteration(&mut self) {
        self.hessian_current = false;
        if self.invalid {
            return;
        }
        if self.linkage.begin_iteration().is_err() {
            self.invalid = true;
            return;
        }
        // ω entries became 0: re-read the variables.
        let x = self.linkage.dofs().to_vec();
        self.avg.to_average(&x, &mut self.x_avg);
        self.refresh_attraction();
    }

    fn energy(&mut self) -> f64 {
        if self.invalid {
            return f64::INFINITY;
        }
        self.linkage.energy() + self.attraction_energy()
    }

    fn gradient(&mut self, g: &mut [f64]) {
        self.gradient_pass(g, false);
    }

    /// One pass for energy, gradient and the linkage Hessian: the rod stencils give all three
    /// at once, and the solver asks for the Hessian next unless this point is converged (once
    /// per solve), so this costs less than separate gradient and Hessian passes.
    fn energy_gradient(&mut self, g: &mut [f64]) -> f64 {
        self.gradient_pass(g, true)
            .map_or(f64::INFINITY, |e| e + self.attraction_energy())
    }

    /// The gradient pass alone (about a tenth of the pass with the Hessian): the solver expects
    /// this point to be converged.
    fn energy_gradient_without_hessian(&mut self, g: &mut [f64]) -> f64 {
        self.gradient_pass(g, false)
            .map_or(f64::INFINITY, |e| e + self.attraction_energy())
    }

    fn hessian_pattern(&self) -> &SymmetricPattern {
        self.avg.pattern()
    }

    fn hessian_values(&mut self, values: &mut [f64]) {
        if self.invalid
            || (!self.hessian_current
                && self
                    .linkage
                    .energy_gradient_hessian(&mut self.g_ja, &mut self.h_ja)
                    .is_err())
        {
            values.fill(f64::NAN);
            return;
        }
        // The attraction blocks are added into h_ja itself, so it no longer holds the bare
        // linkage Hessian.
        self.hessian_current = false;
        if let Some(a) = &self.attraction {
            for j in 0..self.linkage.joints().len() {
                let hb = a.hessian(j);
                let slots = self.linkage.joint_block_slots(j);
                for r in 0..3 {
                    for c in r..3 {
                        self.h_ja[slots[r][c]] += hb[(r, c)];
                    }
                }
            }
        }
        self.avg.transform_matrix(&self.h_ja, values);
    }

    fn metric_values(&mut self, values: &mut [f64]) {
        // h_ja is the scratch of the mass matrix too.
        self.hessian_current = false;
        if self.linkage.mass_values(&mut self.h_ja).is_err() {
            return;
        }
        self.avg.transform_matrix(&self.h_ja, values);
    }

    fn lower_bounds(&self) -> Option<&[f64]> {
        Some(&self.lower)
    }

    fn characteristic_length(&self) -> f64 {
        self.linkage.min_segment_rest_length()
    }

    fn displacement_norm(&self, d: &[f64]) -> f64 {
        // The average-angle map is linear, so a step maps like a point (no allocation-free
        // path needed here: this is called at most once per Newton iteration).
        let mut avg = self.avg.clone();
        let mut dj = vec![0.0; d.len()];
        avg.to_joint_angle(d, &mut dj);
        self.linkage.vertex_displacement_norm(&dj)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linkage::model::tests::{load, perturbed, sample_dofs};
    use crate::solve::{NewtonOptions, NewtonSolver};

    /// Average-angle gradient and Hessian against central differences in the transformed
    /// variables (same steps and tolerances as the joint-angle tests), including ᾱ and the
    /// cumulative α̃ slots.
    #[test]
    fn average_angle_derivatives_match_finite_differences() {
        let (_, l) = load("dome02", "deployed_initial");
        let x = perturbed(&l, 13, 1e-3);
        let mut l = l;
        l.set_dofs(&x).unwrap();
        let mut p = LinkageProblem::new(l, &[], None).unwrap();
        p.begin_iteration();
        let x = p.vars().to_vec();
        let n = x.len();
        let mut g = vec![0.0; n];
        p.gradient(&mut g);
        let pat = p.hessian_pattern().clone();
        let mut hv = vec![0.0; pat.nnz()];
        p.hessian_values(&mut hv);
        let avg_dof = p.average_angle_system().average_angle_dof();
        let lay = p.linkage().layout().clone();
        let mut idx = sample_dofs(p.linkage());
        idx.extend([
            avg_dof,
            lay.alpha_dof(0),
            lay.alpha_dof(1),
            lay.alpha_dof(30),
        ]);
        let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let h = 1e-6;
        let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
        let mut col = vec![0.0; n];
        let (mut worst_g, mut worst_h) = (0.0f64, 0.0f64);
        for &i in &idx {
            let mut xp = x.clone();
            xp[i] += h;
            p.set_vars(&xp);
            let ep = p.energy();
            p.gradient(&mut gp);
            xp[i] -= 2.0 * h;
            p.set_vars(&xp);
            let em = p.energy();
            p.gradient(&mut gm);
            let fd = (ep - em) / (2.0 * h);
            let eg = (fd - g[i]).abs() / gmax;
            worst_g = worst_g.max(eg);
            assert!(eg < 1e-6, "g[{i}] {} vs {fd}", g[i]);
            pat.column(&hv, i, &mut col);
            let scale = col.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for r in 0..n {
                let fdh = (gp[r] - gm[r]) / (2.0 * h);
                let e = (fdh - col[r]).abs() / scale;
                worst_h = worst_h.max(e);
                assert!(e < 1e-5, "H[{r},{i}] {} vs {fdh}", col[r]);
            }
        }
        println!("average-angle FD: gradient {worst_g:e}, Hessian {worst_h:e}");
    }

    /// A saved state survives Newton iterations elsewhere: after a perturbation and several
    /// `begin_iteration`s (which move the source frames the variables are relative to), restoring
    /// gives back the very same energy, gradient and joint positions, while setting the saved
    /// variables alone does not.
    #[test]
    fn a_restored_state_is_the_saved_one_after_frame_updates() {
        let (_, l) = load("dome02", "deployed_initial");
        let mut p = LinkageProblem::new(l, &[], None).unwrap();
        p.begin_iteration();
        let saved = p.save_state();
        let energy = p.energy();
        let mut g0 = vec![0.0; p.num_vars()];
        p.gradient(&mut g0);
        let joints = p.linkage().joint_positions();
        // Wander off: perturbed variables and frame updates, as a failing solve does.
        for k in 0..3 {
            let mut x = p.vars().to_vec();
            for (i, v) in x.iter_mut().enumerate() {
                *v += 1e-3 * (((i * 7 + k * 13) % 11) as f64 - 5.0) / 5.0;
            }
            p.set_vars(&x);
            p.begin_iteration();
        }
        p.set_vars(saved.vars());
        let mixed = p.energy();
        p.restore_state(&saved);
        let mut g = vec![0.0; p.num_vars()];
        p.gradient(&mut g);
        assert_eq!(p.energy(), energy);
        assert_eq!(g, g0);
        assert_eq!(p.linkage().joint_positions(), joints);
        assert_eq!(p.vars(), saved.vars());
        // The variables alone land elsewhere (they are relative to the moved frames).
        assert!(mixed != energy, "{mixed} vs {energy}");
    }

    /// `AᵀMA` agrees with `(Av)ᵀ M (Av)` for random v (exact identity up to round-off).
    #[test]
    fn average_angle_metric_is_the_congruence() {
        let (_, l) = load("dome02", "flat_initial");
        let mut p = LinkageProblem::new(l, &[], None).unwrap();
        let n = p.num_vars();
        let mut rng = crate::linkage::model::tests::Lcg::new(9);
        let v: Vec<f64> = (0..n).map(|_| rng.next()).collect();
        let mut ma = vec![0.0; p.hessian_pattern().nnz()];
        p.metric_values(&mut ma);
        let mut mv = vec![0.0; n];
        p.hessian_pattern().sym_matvec(&ma, &v, &mut mv);
        let q_avg: f64 = v.iter().zip(&mv).map(|(a, b)| a * b).sum();
        let mut av = vec![0.0; n];
        let mut avg = p.average_angle_system().clone();
        avg.to_joint_angle(&v, &mut av);
        let mut m = vec![0.0; p.linkage().hessian_pattern().nnz()];
        let mut l = p.into_linkage();
        l.mass_values(&mut m).unwrap();
        let mut mav = vec![0.0; n];
        l.hessian_pattern().sym_matvec(&m, &av, &mut mav);
        let q: f64 = av.iter().zip(&mav).map(|(a, b)| a * b).sum();
        println!("vᵀAᵀMAv = {q_avg:.15e}, (Av)ᵀM(Av) = {q:.15e}");
        assert!((q - q_avg).abs() < 1e-12 * q.abs());
    }

    /// docs/design/VALIDATION.md §5: the stored flat state is a pinned-mode equilibrium: a solve at
    /// gradTol 1e−7 takes 0 Newton iterations (dome02).
    #[test]
    fn stored_flat_state_is_an_equilibrium() {
        let (r, l) = load("dome02", "flat_initial");
        assert_eq!(l.central_joint(), r.derived.as_ref().unwrap().central_joint);
        let mut p = LinkageProblem::new(l, &[], None).unwrap();
        assert_eq!(p.average_angle_system().average_angle_dof(), 3285);
        let fixed = p.fixed_vars(SolveMode::Pinned);
        let opts = NewtonOptions {
            grad_tol: 1e-7,
            ..NewtonOptions::default()
        };
        let report = NewtonSolver::new().solve(&mut p, &fixed, &opts).unwrap();
        println!(
            "dome02 flat pinned: {} iterations, |g_free| = {:e}, status {:?}",
            report.iterations, report.free_gradient_norm, report.status
        );
        assert!(report.converged());
        assert_eq!(report.iterations, 0);
    }

    /// A linkage problem whose gradient-only evaluations can be refused (then the full pass with
    /// the Hessian runs, as before the skip existed) and are counted.
    struct Counted {
        inner: LinkageProblem,
        allow_skip: bool,
        skips: usize,
        /// Whether the last evaluation skipped the Hessian, and how often one was asked for then.
        skipped_last: bool,
        wrong_guesses: usize,
    }

    impl Problem for Counted {
        fn num_vars(&self) -> usize {
            self.inner.num_vars()
        }
        fn vars(&self) -> &[f64] {
            self.inner.vars()
        }
        fn set_vars(&mut self, x: &[f64]) {
            self.skipped_last = false;
            self.inner.set_vars(x)
        }
        fn begin_iteration(&mut self) {
            self.skipped_last = false;
            self.inner.begin_iteration()
        }
        fn energy(&mut self) -> f64 {
            self.inner.energy()
        }
        fn gradient(&mut self, g: &mut [f64]) {
            self.inner.gradient(g)
        }
        fn energy_gradient(&mut self, g: &mut [f64]) -> f64 {
            self.skipped_last = false;
            self.inner.energy_gradient(g)
        }
        fn energy_gradient_without_hessian(&mut self, g: &mut [f64]) -> f64 {
            if self.allow_skip {
                self.skips += 1;
                self.skipped_last = true;
                self.inner.energy_gradient_without_hessian(g)
            } else {
                self.inner.energy_gradient(g)
            }
        }
        fn hessian_pattern(&self) -> &SymmetricPattern {
            self.inner.hessian_pattern()
        }
        fn hessian_values(&mut self, values: &mut [f64]) {
            if self.skipped_last {
                self.wrong_guesses += 1;
            }
            self.inner.hessian_values(values)
        }
        fn metric_values(&mut self, values: &mut [f64]) {
            self.inner.metric_values(values)
        }
        fn lower_bounds(&self) -> Option<&[f64]> {
            self.inner.lower_bounds()
        }
        fn characteristic_length(&self) -> f64 {
            self.inner.characteristic_length()
        }
        fn save_state(&self) -> SavedState {
            self.inner.save_state()
        }
        fn restore_state(&mut self, state: &SavedState) {
            self.inner.restore_state(state)
        }
        fn displacement_norm(&self, d: &[f64]) -> f64 {
            self.inner.displacement_norm(d)
        }
    }

    /// Skipping the Hessian where the solver expects to stop changes what is computed, never
    /// the iterates: a dome02 opening through its buckling (8 steps of 0.05 rad, with shifted
    /// and negative-curvature iterations) ends bit-identical with and without the skip, and the
    /// skip was taken (including at least one wrong guess, after which the Hessian pass ran).
    #[test]
    fn skipping_the_hessian_at_expected_stops_changes_no_iterate() {
        use crate::solve::continuation::{continue_to, ContinuationOptions, Prediction};
        let run = |allow_skip: bool| {
            let (_, l) = load("dome02", "flat_initial");
            let inner = LinkageProblem::new(l, &[], None).unwrap();
            let fixed = inner.fixed_vars(SolveMode::Pinned);
            let control = inner.average_angle_system().average_angle_dof();
            let mut p = Counted {
                inner,
                allow_skip,
                skips: 0,
                skipped_last: false,
                wrong_guesses: 0,
            };
            let newton = NewtonOptions {
                grad_tol: 1e-5,
                niter: 200,
                under_constrained_patience: 200,
                beta_min: 1e-13,
                ..NewtonOptions::default()
            };
            let opts = ContinuationOptions {
                steps: 8,
                step_newton: newton.clone(),
                final_newton: newton,
                prediction: Prediction::FirstOrder,
                start_is_equilibrium: true,
                perturbation: None,
            };
            let target = p.vars()[control] + 0.4;
            let mut solver = NewtonSolver::new();
            let report = continue_to(
                &mut p,
                &mut solver,
                control,
                target,
                &fixed,
                &opts,
                &mut |_| {},
            )
            .unwrap();
            assert!(report.failure.is_none());
            let per_step: Vec<usize> = report.steps.iter().map(|s| s.iterations).collect();
            (p.vars().to_vec(), per_step, p.skips, p.wrong_guesses)
        };
        let (with, its_with, skips, wrong) = run(true);
        let (without, its_without, _, _) = run(false);
        println!(
            "iterations per step {its_with:?}, {skips} gradient-only evaluations, {wrong} of them \
             followed by a Hessian request"
        );
        assert!(
            wrong >= 1,
            "no wrong guess: the Hessian-after-skip path is untested"
        );
        assert_eq!(its_with, its_without);
        assert!(with
            .iter()
            .zip(&without)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        // Every step ends with a stop; the contraction predicts some of them (a wrong guess
        // costs a gradient pass, about a tenth of the Hessian pass a right one saves).
        assert!(skips >= 4, "only {skips} gradient-only evaluations");
    }

    /// A small pinned deployment step from the flat dome02 state (ᾱ += 0.05) converges with
    /// Newton to gradTol 1e−8: evidence that Hessian, metric and bounds work together.
    #[test]
    fn small_pinned_deployment_step_converges() {
        let (_, l) = load("dome02", "flat_initial");
        let mut p = LinkageProblem::new(l, &[], None).unwrap();
        let fixed = p.fixed_vars(SolveMode::Pinned);
        let mut x = p.vars().to_vec();
        x[p.average_angle_system().average_angle_dof()] += 0.05;
        p.set_vars(&x);
        let opts = NewtonOptions {
            grad_tol: 1e-8,
            niter: 50,
            ..NewtonOptions::default()
        };
        let t = std::time::Instant::now();
        let report = NewtonSolver::new().solve(&mut p, &fixed, &opts).unwrap();
        println!(
            "dome02 ᾱ+0.05 pinned: {} iterations, E = {:e}, |g_free| = {:e}, {:?}, {:.0} ms",
            report.iterations,
            report.energy,
            report.free_gradient_norm,
            report.status,
            t.elapsed().as_secs_f64() * 1e3
        );
        assert!(report.converged());
    }
}

/// Timings of the pieces of one Newton iteration on the reference deployed states, and of the
/// factorisation kinds and patterns the solver could use (release build:
/// `cargo test --release --lib iteration_costs -- --ignored --nocapture`). Each piece is
/// repeated at one state: cache-warm numbers, a lower bound of the in-loop costs.
#[cfg(test)]
mod iteration_costs {
    use super::*;
    use crate::linkage::model::tests::load;
    use crate::solve::sparse::{CholeskyOptions, FactorKind, FillOrdering, SupernodeRelaxation};
    use crate::solve::SparseCholesky;
    use std::time::Instant;

    /// Median wall time of `f` over `reps` calls, in milliseconds.
    fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
        let mut t: Vec<f64> = (0..reps)
            .map(|_| {
                let t0 = Instant::now();
                f();
                t0.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        t.sort_by(|a, b| a.total_cmp(b));
        t[reps / 2]
    }

    /// Analyses `sp` with `kind`, makes `a` positive definite with a metric shift if needed
    /// (the stored states are near, not at, our equilibria), and returns the factor's stored
    /// values and the median numeric factorisation and solve times.
    fn factor_costs(
        sp: &SymmetricPattern,
        a: &mut [f64],
        m: &[f64],
        opts: &CholeskyOptions,
        reps: usize,
    ) -> (usize, f64, f64) {
        let mut chol = SparseCholesky::analyze_with(sp, opts).unwrap();
        let mut shift = 0.0;
        while chol.factorise(sp, a, 1e-14).is_err() {
            shift = if shift == 0.0 { 1e-8 } else { 4.0 * shift };
            for (v, mv) in a.iter_mut().zip(m) {
                *v += shift * mv;
            }
        }
        let t_factor = median_ms(reps, || chol.factorise(sp, a, 1e-14).unwrap());
        let mut rhs = vec![1.0; sp.n()];
        let t_solve = median_ms(reps, || chol.solve_in_place(&mut rhs).unwrap());
        (chol.factor_nnz(), t_factor, t_solve)
    }

    /// Reverse Cuthill–McKee ordering of a symmetric pattern (upper-triangle CSC): breadth-first
    /// from a pseudo-peripheral vertex of each component, neighbours by increasing degree,
    /// reversed. A profile-reducing alternative to AMD, for the ordering comparison.
    fn reverse_cuthill_mckee(sp: &SymmetricPattern) -> Vec<usize> {
        let n = sp.n();
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n];
        for c in 0..n {
            for &r in &sp.row_idx()[sp.col_ptr()[c]..sp.col_ptr()[c + 1]] {
                if r != c {
                    adj[r].push(c);
                    adj[c].push(r);
                }
            }
        }
        let degree: Vec<usize> = adj.iter().map(Vec::len).collect();
        for a in &mut adj {
            a.sort_by_key(|&v| (degree[v], v));
        }
        // Breadth-first levels from `start`: (order, last vertex of the deepest level).
        let bfs = |start: usize, seen: &mut Vec<bool>| {
            let mut order = vec![start];
            seen[start] = true;
            let mut head = 0;
            while head < order.len() {
                let v = order[head];
                head += 1;
                for &w in &adj[v] {
                    if !seen[w] {
                        seen[w] = true;
                        order.push(w);
                    }
                }
            }
            order
        };
        let mut placed = vec![false; n];
        let mut order = Vec::with_capacity(n);
        while order.len() < n {
            let first = (0..n)
                .filter(|&v| !placed[v])
                .min_by_key(|&v| degree[v])
                .expect("a vertex left");
            // Two sweeps towards a pseudo-peripheral start.
            let mut start = first;
            for _ in 0..2 {
                let mut seen = placed.clone();
                let reach = bfs(start, &mut seen);
                start = *reach.last().expect("non-empty");
            }
            let component = bfs(start, &mut placed);
            order.extend(component);
        }
        order.reverse();
        order
    }

    #[test]
    #[ignore = "timing report"]
    fn iteration_costs_on_deployed_states() {
        let reps = 11;
        for model in ["dome02", "shell02", "torus_symmetric", "flower01"] {
            let (_, l) = load(model, "deployed_initial");
            let mut p = LinkageProblem::new(l, &[], None).unwrap();
            p.begin_iteration();
            let x = p.vars().to_vec();
            let n = x.len();
            let pat = p.hessian_pattern().clone();
            let mut g = vec![0.0; n];
            let mut h = vec![0.0; pat.nnz()];
            let mut m = vec![0.0; pat.nnz()];
            let t_set = median_ms(reps, || p.set_vars(&x));
            let t_energy = median_ms(reps, || {
                std::hint::black_box(p.energy());
            });
            let t_grad = median_ms(reps, || p.gradient(&mut g));
            let t_egh = median_ms(reps, || {
                p.set_vars(&x);
                p.energy_gradient(&mut g);
                p.hessian_values(&mut h);
            }) - t_set;
            let t_metric = median_ms(reps, || p.metric_values(&mut m));
            let t_begin = median_ms(reps, || p.begin_iteration());
            println!(
                "{model} (n = {n}): set_vars {t_set:.2} ms, energy {t_energy:.2}, gradient \
                 {t_grad:.2}, energy + gradient + Hessian {t_egh:.2}, metric {t_metric:.2}, \
                 begin_iteration {t_begin:.2}"
            );
            let fixed = p.fixed_vars(SolveMode::Pinned);
            let keep: Vec<bool> = (0..n).map(|i| !fixed.contains(&i)).collect();
            let sub = pat.sub_pattern(&keep).unwrap();
            let sp = sub.pattern();
            let mut ms = vec![0.0; sp.nnz()];
            sub.gather_values(&m, &mut ms);
            let with = |kind, relaxation| CholeskyOptions {
                ordering: FillOrdering::Amd,
                kind,
                relaxation,
            };
            for (name, opts) in [
                (
                    "simplicial",
                    with(FactorKind::Simplicial, SupernodeRelaxation::Default),
                ),
                (
                    "supernodal",
                    with(FactorKind::Supernodal, SupernodeRelaxation::Default),
                ),
                (
                    "supernodal, no relaxation",
                    with(FactorKind::Supernodal, SupernodeRelaxation::Off),
                ),
                (
                    "supernodal, wide relaxation",
                    with(FactorKind::Supernodal, SupernodeRelaxation::Wide),
                ),
                (
                    "reverse Cuthill-McKee ordering, supernodal",
                    CholeskyOptions {
                        ordering: FillOrdering::Custom(reverse_cuthill_mckee(sp)),
                        kind: FactorKind::Supernodal,
                        relaxation: SupernodeRelaxation::Default,
                    },
                ),
            ] {
                let mut a = vec![0.0; sp.nnz()];
                sub.gather_values(&h, &mut a);
                let (nnz_l, t_factor, t_solve) = factor_costs(sp, &mut a, &ms, &opts, reps);
                println!(
                    "  {name}: nnz(L) {nnz_l}, numeric factorisation {t_factor:.2} ms, solve \
                     {t_solve:.2} ms"
                );
            }
            // Fill without the average-angle coupling, for comparison.
            let ja_sub = p.linkage().hessian_pattern().sub_pattern(&keep).unwrap();
            let opts = CholeskyOptions {
                ordering: FillOrdering::Amd,
                kind: FactorKind::Supernodal,
                ..Default::default()
            };
            let ja_chol = SparseCholesky::analyze_with(ja_sub.pattern(), &opts).unwrap();
            println!(
                "  joint-angle pattern (no average-angle coupling): nnz {} vs {}, nnz(L) {}",
                ja_sub.pattern().nnz(),
                sp.nnz(),
                ja_chol.factor_nnz()
            );
        }
    }
}
