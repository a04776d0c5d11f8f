//! The per-segment kernels of the linkage evaluation: set a rod's state from the joints, its
//! terminal derivatives, its energy, gradient and local Hessian, and the pull-back of the rod
//! Hessian to the segment's linkage variables.

use super::*;

/// Sets one rod's state from the DOF vector and its joints.
pub(super) fn set_segment_state(
    seg: &mut Segment,
    w: &mut SegmentWork,
    d: &crate::linkage::dofs::SegmentDofs,
    joints: &[JointState],
    x: &[f64],
) -> Result<(), DerError> {
    let nv = seg.rod.num_vertices();
    for v in d.free_vertices() {
        let o = d.vertex_dof(v, 0);
        w.positions[v] = V3::new(x[o], x[o + 1], x[o + 2]);
    }
    for e in d.free_edges() {
        w.thetas[e] = x[d.edge_dof(e)];
    }
    for (k, end) in seg.ends.iter().enumerate() {
        let Some(end) = end else { continue };
        let j = &joints[end.joint];
        let (tail, tip) = terminal_positions(j, end);
        let (tv, te) = terminal_indices(nv, k);
        w.positions[tv] = tail;
        w.positions[tv + 1] = tip;
        // Tangent exactly as the rod computes it, so the transported frame is bit-identical.
        let e = tip - tail;
        let t = e / e.norm();
        let (st, su, sv, _) = seg.rod.source_frame();
        w.thetas[te] = terminal_theta(
            &t,
            &j.normal(),
            end.sigma,
            (&st[te], &su[te], &sv[te]),
            seg.rod.source_thetas()[te],
        );
    }
    seg.rod.set_state(&w.positions, &w.thetas)
}

/// Terminal derivatives of both ends at the current state.
pub(super) fn compute_terminal(seg: &Segment, w: &mut SegmentWork, duals: &[JointDuals]) {
    let nv = seg.rod.num_vertices();
    let (st, su, sv, _) = seg.rod.source_frame();
    for (k, end) in seg.ends.iter().enumerate() {
        w.terminal[k] = end.map(|end| {
            let (_, te) = terminal_indices(nv, k);
            terminal_derivatives(&duals[end.joint], &end, (&st[te], &su[te], &sv[te]))
        });
    }
}

/// One segment: energy parts, local gradient `Jᵀ g` and optionally the local Hessian values
/// (into `vals`, at `m.entries`).
pub(super) fn evaluate_segment(
    seg: &Segment,
    w: &mut SegmentWork,
    vals: &mut [f64],
    m: &SegmentMap,
    hessian: bool,
) {
    let rod = &seg.rod;
    let nr = rod.num_dofs();
    if rod.has_invalid_rest_lengths() {
        // ē ≤ 0 makes the energy +∞ (§2.6); derivatives are meaningless then.
        w.energy = EnergyBreakdown {
            stretch: f64::INFINITY,
            ..EnergyBreakdown::default()
        };
        w.rod_grad.fill(0.0);
        vals.fill(0.0);
    } else if hessian {
        with_scratch(nr, m, |rod_hess, local| {
            w.energy = rod_stencils(rod, &mut w.rod_grad, Some(rod_hess));
            pull_back_hessian(rod_hess, local, &w.terminal, Some(&w.rod_grad), m, nr);
            gather_local(local, m, vals);
        });
    } else {
        w.energy = rod_stencils(rod, &mut w.rod_grad, None);
    }
    w.local_grad.fill(0.0);
    for (r, role) in m.rod_dofs.iter().enumerate() {
        let g = w.rod_grad[r];
        match *role {
            RodDof::Free(a) => w.local_grad[a] += g,
            RodDof::Terminal(e, row) => {
                if let (Some(base), Some(td)) = (m.end_base[e], &w.terminal[e]) {
                    for c in 0..JOINT_COLS {
                        w.local_grad[base + c] += td.jac[row][c] * g;
                    }
                }
            }
        }
    }
}

/// One pass over a rod's stencils: energy split, gradient (overwritten) and, if requested, the
/// dense source-frame Hessian (accumulated into `hess`, row-major `nr × nr`). The entry set is
/// the one `ElasticRod::hessian_into` emits, which fixed the structural pattern.
pub(super) fn rod_stencils(
    rod: &ElasticRod,
    grad: &mut [f64],
    mut hess: Option<&mut [f64]>,
) -> EnergyBreakdown {
    let nr = rod.num_dofs();
    let with_h = hess.is_some();
    grad.fill(0.0);
    let mut e = EnergyBreakdown::default();
    for j in 0..rod.num_edges() {
        let st = rod.stretch_stencil(j, with_h);
        e.stretch += st.energy;
        for (q, &d) in st.dofs.iter().enumerate() {
            grad[d] += st.gradient[q];
        }
        if let Some(h) = hess.as_deref_mut() {
            for (c, &dc) in st.dofs.iter().enumerate() {
                for (r, &dr) in st.dofs.iter().enumerate() {
                    h[dr * nr + dc] += st.hessian[(r, c)];
                }
            }
        }
    }
    for i in 1..rod.num_vertices() - 1 {
        let bt = rod.bend_twist_stencil(i, with_h);
        e.bend += bt.bend_energy;
        e.twist += bt.twist_energy;
        for (q, &d) in bt.dofs.iter().enumerate() {
            grad[d] += bt.gradient[q];
        }
        if let Some(h) = hess.as_deref_mut() {
            for (c, &dc) in bt.dofs.iter().enumerate() {
                for (r, &dr) in bt.dofs.iter().enumerate() {
                    h[dr * nr + dc] += bt.hessian[(r, c)];
                }
            }
        }
    }
    e
}

/// Dense rod and local Hessian buffers, one pair per thread, allocated only once per thread
/// and kept all zero between uses (see [`with_scratch`]).
struct Scratch {
    rod: Vec<f64>,
    local: Vec<f64>,
    /// Set while a kernel uses the buffers: still set at the next use means that use unwound
    /// (a panic caught by the job guard) before its clean-up, so the buffers are zeroed whole.
    in_use: bool,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = const {
        std::cell::RefCell::new(Scratch {
            rod: Vec::new(),
            local: Vec::new(),
            in_use: false,
        })
    };
}

/// Runs `f` with zeroed dense buffers of sizes `nr²` (rod) and `nl²` (local, `nl` =
/// `m.num_local()`), in which `f` may write only the structural entries of segment map `m`
/// (the rod's CSR entries, the local entries in both triangles).
///
/// Those entries alone are zeroed again afterwards: they are about a third of the two dense
/// buffers (dome02: nr ≈ 43, nl ≈ 47, 32 KB per segment), so this replaces a memset of both
/// buffers per segment, which took a tenth of a Hessian evaluation and evicted the level-1
/// cache the stencils work in.
pub(super) fn with_scratch(nr: usize, m: &SegmentMap, f: impl FnOnce(&mut [f64], &mut [f64])) {
    let nl = m.num_local();
    SCRATCH.with(|s| {
        let mut guard = s.borrow_mut();
        let Scratch { rod, local, in_use } = &mut *guard;
        if *in_use {
            rod.fill(0.0);
            local.fill(0.0);
        }
        if rod.len() < nr * nr {
            rod.resize(nr * nr, 0.0);
        }
        if local.len() < nl * nl {
            local.resize(nl * nl, 0.0);
        }
        *in_use = true;
        let (rod, local) = (&mut rod[..nr * nr], &mut local[..nl * nl]);
        debug_assert!(rod.iter().chain(local.iter()).all(|&v| v == 0.0));
        f(rod, local);
        for i in 0..nr {
            for &j in &m.rod_cols[m.rod_row_ptr[i]..m.rod_row_ptr[i + 1]] {
                rod[i * nr + j as usize] = 0.0;
            }
        }
        for &(a, b) in &m.entries {
            let (a, b) = (a as usize, b as usize);
            local[a * nl + b] = 0.0;
            local[b * nl + a] = 0.0;
        }
        debug_assert!(
            rod.iter().chain(local.iter()).all(|&v| v == 0.0),
            "a segment kernel wrote outside its structural entries"
        );
        *in_use = false;
    });
}

/// Copies the structural entries of a dense local Hessian into the compact buffer.
pub(super) fn gather_local(local: &[f64], m: &SegmentMap, out: &mut [f64]) {
    let nl = m.num_local();
    for (o, &(a, b)) in out.iter_mut().zip(&m.entries) {
        *o = local[a as usize * nl + b as usize];
    }
}

/// `H_loc = Jᵀ H_rod J (+ Σ_r g_r ∂²v_r if `rod_grad` is given)` from `rod_hess` (dense,
/// row-major) into `lh` (dense, zeroed by the caller), following the segment's
/// [`PullBackPlan`]: free–free entries map by the identity, a free row coupled to an end goes
/// through that end's 7 × 9 terminal Jacobian (written to both triangles), and each end's
/// terminal block becomes `J_eᵀ H_ee J_e`.
pub(super) fn pull_back_hessian(
    rod_hess: &[f64],
    lh: &mut [f64],
    terminal: &[Option<TerminalDerivatives>; 2],
    rod_grad: Option<&[f64]>,
    m: &SegmentMap,
    nr: usize,
) {
    let nl = m.num_local();
    let plan = &m.plan;
    for &(r, l) in &plan.free_free {
        lh[l as usize] += rod_hess[r as usize];
    }
    let ends: [Option<(usize, &[usize; 7], &TerminalDerivatives)>; 2] =
        std::array::from_fn(|e| match (&plan.ends[e], &terminal[e]) {
            (Some((base, rows)), Some(td)) => Some((*base, rows, td)),
            _ => None,
        });
    for (e, end) in ends.iter().enumerate() {
        let Some((base, rows, td)) = end else {
            continue;
        };
        for &(i, a) in &plan.free_terminal[e] {
            let hrow = &rod_hess[i * nr..(i + 1) * nr];
            let mut v = [0.0f64; JOINT_COLS];
            for (t, &r) in rows.iter().enumerate() {
                let h = hrow[r];
                if h != 0.0 {
                    for c in 0..JOINT_COLS {
                        v[c] += h * td.jac[t][c];
                    }
                }
            }
            let row = &mut lh[a * nl + base..a * nl + base + JOINT_COLS];
            for c in 0..JOINT_COLS {
                row[c] += v[c];
            }
            for c in 0..JOINT_COLS {
                lh[(base + c) * nl + a] += v[c];
            }
        }
    }
    // Terminal–terminal blocks J_eᵀ H_ef J_f.
    let block = |e: usize, f: usize, lh: &mut [f64]| {
        let (Some((be, re, te)), Some((bf, rf, tf))) = (ends[e], ends[f]) else {
            return;
        };
        // hj[t][d] = Σ_u H[T_e t][T_f u] J_f[u][d]
        let mut hj = [[0.0f64; JOINT_COLS]; 7];
        for (t, &rt) in re.iter().enumerate() {
            let hrow = &rod_hess[rt * nr..(rt + 1) * nr];
            for (u, &ru) in rf.iter().enumerate() {
                let h = hrow[ru];
                if h != 0.0 {
                    for d in 0..JOINT_COLS {
                        hj[t][d] += h * tf.jac[u][d];
                    }
                }
            }
        }
        for c in 0..JOINT_COLS {
            let mut out = [0.0f64; JOINT_COLS];
            for t in 0..7 {
                let j = te.jac[t][c];
                if j != 0.0 {
                    for d in 0..JOINT_COLS {
                        out[d] += j * hj[t][d];
                    }
                }
            }
            let row = &mut lh[(be + c) * nl + bf..(be + c) * nl + bf + JOINT_COLS];
            for d in 0..JOINT_COLS {
                row[d] += out[d];
            }
            if e != f {
                for d in 0..JOINT_COLS {
                    lh[(bf + d) * nl + be + c] += out[d];
                }
            }
        }
    };
    block(0, 0, lh);
    block(1, 1, lh);
    if plan.ends_coupled {
        block(0, 1, lh);
    }
    if let Some(rod_grad) = rod_grad {
        for (r, role) in m.rod_dofs.iter().enumerate() {
            let RodDof::Terminal(e, row) = *role else {
                continue;
            };
            let (Some(base), Some(td)) = (m.end_base[e], &terminal[e]) else {
                continue;
            };
            let g = rod_grad[r];
            let hq = &td.hess[row];
            for k in 0..6 {
                for l in 0..6 {
                    lh[(base + 3 + k) * nl + base + 3 + l] += g * hq[k][l];
                }
            }
        }
    }
}
