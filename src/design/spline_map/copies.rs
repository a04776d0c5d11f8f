//! Curves that are rigid copies of other curves (a radially symmetric design: 22 copies of each
//! of the torus's two curve families). Rest curvatures and lengths do not change under a
//! rotation plus translation of a curve's joints (its interior control points are offsets along
//! the chord normals, which turn with it), so a copy's block of `p` equals its source's, and
//! its Jacobian block is the source's with the joint columns turned by the rotation. Only the
//! sources then pay for the forward-mode duals, which are the spline map's whole cost.
//!
//! Copies are found once on a design (`SplineMap::detect_rigid_copies`); every evaluation
//! checks again, on `q` itself, that each copy still is one and evaluates any curve that is
//! not, so a design that loses its symmetry is only slower, never wrong.

use super::SplineMap;

/// Curve `c` as a rigid copy of curve `source`: `z_c(joint k) = R·z_source(joint k) + t` and
/// equal offsets, slot by slot.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct RigidCopy {
    pub(super) source: usize,
    pub(super) rotation: [[f64; 2]; 2],
    pub(super) translation: [f64; 2],
    /// Local slots (x, y) of each distinct joint in the source and in the copy.
    pub(super) joint_slots: Vec<([usize; 2], [usize; 2])>,
    /// Local slots of each interior control-point offset in the source and in the copy.
    pub(super) offset_slots: Vec<(usize, usize)>,
}

/// A copy must hold to this fraction of the coordinates' magnitude (round-off of an exactly
/// symmetric design is ~1e−15 of it).
const COPY_TOLERANCE: f64 = 1e-11;

impl SplineMap {
    /// Records, for every curve, an earlier curve it is a rigid copy of at the design `q`
    /// (same segment and control-point counts, joints related by one rotation and translation,
    /// equal offsets). Returns the number of copies found. Calling it again replaces them.
    pub fn detect_rigid_copies(&mut self, q: &[f64]) -> usize {
        self.copies = vec![None; self.curves.len()];
        if self.check_q(q).is_err() {
            return 0;
        }
        for c in 0..self.curves.len() {
            for s in 0..c {
                if self.copies[s].is_some() {
                    continue;
                }
                if let Some(copy) = self.rigid_copy_of(s, c, q) {
                    self.copies[c] = Some(copy);
                    break;
                }
            }
        }
        self.copies.iter().filter(|c| c.is_some()).count()
    }

    /// Whether curve `c` is, at `q`, the copy recorded for it (and which).
    pub(super) fn copy_at(&self, c: usize, q: &[f64]) -> Option<&RigidCopy> {
        let copy = self.copies.get(c)?.as_ref()?;
        self.copy_holds(c, copy, q).then_some(copy)
    }

    fn rigid_copy_of(&self, s: usize, c: usize, q: &[f64]) -> Option<RigidCopy> {
        let (a, b) = (&self.curves[s], &self.curves[c]);
        if a.segments.len() != b.segments.len()
            || a.local_vars.len() != b.local_vars.len()
            || a.segments
                .iter()
                .zip(&b.segments)
                .any(|(x, y)| x.offsets.len() != y.offsets.len())
        {
            return None;
        }
        // Joints in curve order (a closed curve's first joint once). The correspondence must be
        // one to one: a joint the source revisits must be revisited by the copy at the same
        // place, or some copy slot would go unchecked.
        let mut joint_slots: Vec<([usize; 2], [usize; 2])> = Vec::new();
        let mut one_to_one = true;
        let mut push = |pair: ([usize; 2], [usize; 2])| match joint_slots
            .iter()
            .find(|p| p.0 == pair.0 || p.1 == pair.1)
        {
            Some(p) => one_to_one &= *p == pair,
            None => joint_slots.push(pair),
        };
        for (x, y) in a.segments.iter().zip(&b.segments) {
            push((x.start, y.start));
            push((x.end, y.end));
        }
        if !one_to_one {
            return None;
        }
        let offset_slots: Vec<(usize, usize)> = a
            .segments
            .iter()
            .zip(&b.segments)
            .flat_map(|(x, y)| x.offsets.iter().copied().zip(y.offsets.iter().copied()))
            .collect();
        let point = |curve: &super::CurveLayout, slots: [usize; 2]| {
            [q[curve.local_vars[slots[0]]], q[curve.local_vars[slots[1]]]]
        };
        // 2D Procrustes (rotation only): centroids, then the angle of the cross-covariance.
        let n = joint_slots.len() as f64;
        let (mut ca, mut cb) = ([0.0; 2], [0.0; 2]);
        for &(sa, sb) in &joint_slots {
            let (pa, pb) = (point(a, sa), point(b, sb));
            for k in 0..2 {
                ca[k] += pa[k] / n;
                cb[k] += pb[k] / n;
            }
        }
        let (mut dot, mut cross) = (0.0, 0.0);
        for &(sa, sb) in &joint_slots {
            let (pa, pb) = (point(a, sa), point(b, sb));
            let (u, v) = (
                [pa[0] - ca[0], pa[1] - ca[1]],
                [pb[0] - cb[0], pb[1] - cb[1]],
            );
            dot += u[0] * v[0] + u[1] * v[1];
            cross += u[0] * v[1] - u[1] * v[0];
        }
        let angle = cross.atan2(dot);
        let (sin, cos) = angle.sin_cos();
        let rotation = [[cos, -sin], [sin, cos]];
        let translation = [
            cb[0] - (cos * ca[0] - sin * ca[1]),
            cb[1] - (sin * ca[0] + cos * ca[1]),
        ];
        let copy = RigidCopy {
            source: s,
            rotation,
            translation,
            joint_slots,
            offset_slots,
        };
        self.copy_holds(c, &copy, q).then_some(copy)
    }

    /// Whether curve `c` is the copy `copy` at `q`, to [`COPY_TOLERANCE`].
    fn copy_holds(&self, c: usize, copy: &RigidCopy, q: &[f64]) -> bool {
        let (src, dst) = (&self.curves[copy.source], &self.curves[c]);
        let scale = copy
            .joint_slots
            .iter()
            .flat_map(|&(sa, _)| sa.map(|i| q[src.local_vars[i]].abs()))
            .fold(1.0_f64, f64::max);
        let tol = COPY_TOLERANCE * scale;
        let r = &copy.rotation;
        let joints_hold = copy.joint_slots.iter().all(|&(sa, sb)| {
            let p = [q[src.local_vars[sa[0]]], q[src.local_vars[sa[1]]]];
            let image = [
                r[0][0] * p[0] + r[0][1] * p[1] + copy.translation[0],
                r[1][0] * p[0] + r[1][1] * p[1] + copy.translation[1],
            ];
            (image[0] - q[dst.local_vars[sb[0]]]).abs() <= tol
                && (image[1] - q[dst.local_vars[sb[1]]]).abs() <= tol
        });
        joints_hold
            && copy
                .offset_slots
                .iter()
                .all(|&(oa, ob)| (q[src.local_vars[oa]] - q[dst.local_vars[ob]]).abs() <= tol)
    }

    /// The Jacobian block of a copy from its source's (`rows × d`, row-major over local slots):
    /// with `z_src = Rᵀ(z_copy − t)` at a joint, `∂p/∂z_copy = ∂p/∂z_src · Rᵀ`.
    pub(super) fn copy_block(copy: &RigidCopy, source_block: &[f64], d: usize) -> Vec<f64> {
        let rows = source_block.len() / d.max(1);
        let r = &copy.rotation;
        let mut block = vec![0.0; source_block.len()];
        for i in 0..rows {
            let src = &source_block[i * d..(i + 1) * d];
            let dst = &mut block[i * d..(i + 1) * d];
            for &(sa, sb) in &copy.joint_slots {
                let (jx, jy) = (src[sa[0]], src[sa[1]]);
                dst[sb[0]] = jx * r[0][0] + jy * r[0][1];
                dst[sb[1]] = jx * r[1][0] + jy * r[1][1];
            }
            for &(oa, ob) in &copy.offset_slots {
                dst[ob] = src[oa];
            }
        }
        block
    }
}

#[cfg(test)]
impl SplineMap {
    /// Whether curve `c` is used as a rigid copy at `q`.
    pub(crate) fn copy_at_for_tests(&self, c: usize, q: &[f64]) -> bool {
        self.copy_at(c, q).is_some()
    }
}
