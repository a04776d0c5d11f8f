//! A serialisable snapshot of a linkage's state: variables, rest parameters, joint source frames
//! and rod source frames. Restoring it onto a linkage of the same topology gives back the same
//! state bit for bit, so a design optimisation can checkpoint its accepted equilibria and a
//! resumed run warm-starts exactly where the killed one was (docs/design/MATH.md §8.8, §2.10:
//! the state depends on the source frames, not on the variables alone).

use serde::{Deserialize, Serialize};

use super::*;
use crate::linkage::construct::RestLengthMap;

/// A rod's source frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct RodSource {
    tangents: Vec<[f64; 3]>,
    u: Vec<[f64; 3]>,
    v: Vec<[f64; 3]>,
    thetas: Vec<f64>,
    twists: Vec<f64>,
}

/// The state of a linkage (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkageSnapshot {
    dofs: Vec<f64>,
    rest: Vec<f64>,
    /// Per joint `(t_s, n_s)`.
    joint_sources: Vec<[[f64; 3]; 2]>,
    rods: Vec<RodSource>,
}

fn arr(v: &V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn vec3(a: &[f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

impl Linkage {
    /// The current state as a snapshot.
    pub fn snapshot(&self) -> LinkageSnapshot {
        LinkageSnapshot {
            dofs: self.state.dofs.clone(),
            rest: self.rest_params(),
            joint_sources: self
                .state
                .joints
                .iter()
                .map(|j| [arr(&j.source_t), arr(&j.source_normal)])
                .collect(),
            rods: self
                .state
                .segments
                .iter()
                .map(|s| {
                    let (t, u, v, twists) = s.rod.source_frame();
                    RodSource {
                        tangents: t.iter().map(arr).collect(),
                        u: u.iter().map(arr).collect(),
                        v: v.iter().map(arr).collect(),
                        thetas: s.rod.source_thetas().to_vec(),
                        twists: twists.to_vec(),
                    }
                })
                .collect(),
        }
    }

    /// Restores a snapshot taken from a linkage of the same topology (rest lengths through
    /// `map`, as [`Linkage::set_rest_params`]). Fails on any size mismatch, leaving the state
    /// unspecified but valid to overwrite.
    pub fn restore_snapshot(
        &mut self,
        map: &RestLengthMap,
        snapshot: &LinkageSnapshot,
    ) -> Result<(), LinkageError> {
        check_len(
            "snapshot joints",
            self.state.joints.len(),
            snapshot.joint_sources.len(),
        )?;
        check_len(
            "snapshot rods",
            self.state.segments.len(),
            snapshot.rods.len(),
        )?;
        check_len(
            "snapshot dofs",
            self.structure.layout.num_dofs,
            snapshot.dofs.len(),
        )?;
        self.set_rest_params(map, &snapshot.rest)?;
        for (j, [t, n]) in self.state.joints.iter_mut().zip(&snapshot.joint_sources) {
            j.source_t = vec3(t);
            j.source_normal = vec3(n);
        }
        for (si, (seg, src)) in self
            .state
            .segments
            .iter_mut()
            .zip(&snapshot.rods)
            .enumerate()
        {
            let v3s = |a: &[[f64; 3]]| a.iter().map(vec3).collect::<Vec<_>>();
            seg.rod
                .set_source_frame(
                    &v3s(&src.tangents),
                    &v3s(&src.u),
                    &v3s(&src.v),
                    &src.thetas,
                    &src.twists,
                )
                .map_err(|source| LinkageError::Rod {
                    segment: si,
                    source,
                })?;
        }
        self.set_dofs(&snapshot.dofs)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{load, perturbed};
    use super::*;

    /// A state reached by several source-frame updates, restored onto the freshly loaded linkage,
    /// has the same energy, gradient and variables bit for bit, also after a JSON round trip.
    #[test]
    fn snapshot_restores_the_state_bit_for_bit() {
        let (_, original) = load("dome02", "deployed_initial");
        let mut moved = original.clone();
        for seed in 0..3 {
            let x = perturbed(&moved, 40 + seed, 1e-3);
            moved.set_dofs(&x).unwrap();
            moved.begin_iteration().unwrap();
        }
        let map = moved.rest_length_map().unwrap();
        let text = serde_json::to_string(&moved.snapshot()).unwrap();
        let snapshot: LinkageSnapshot = serde_json::from_str(&text).unwrap();
        let mut restored = original;
        restored.restore_snapshot(&map, &snapshot).unwrap();
        assert_eq!(restored.dofs(), moved.dofs());
        assert_eq!(restored.energy().to_bits(), moved.energy().to_bits());
        let n = moved.num_dofs();
        let (mut g1, mut g2) = (vec![0.0; n], vec![0.0; n]);
        moved.energy_gradient(&mut g1).unwrap();
        restored.energy_gradient(&mut g2).unwrap();
        assert_eq!(g1, g2);
    }
}
