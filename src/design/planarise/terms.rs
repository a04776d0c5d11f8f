//! The geometric terms of the planarisation objective in the reference normalisation
//! (docs/design/MATH.md §9.4): segment-length preservation `E_len`, the spread of the
//! opening-angle increments `E_α` (unbiased variance), the mean-increment push `E_mean`, the soft
//! boundary pinning `E_bnd` and the flat proximity `E_flat`. The equilibrium term `E_eq` is in
//! `equilibrium`. Every term is a function of the flat joints `c` (2 per joint) and the surface
//! joints `X` (3 per joint) with its exact gradient in both; the chain rule to the surface
//! parameters is the caller's.

use nalgebra::Vector3;

use super::equilibrium::angles::CornerAngle;
use super::topology::PlanarisationTopology;
use crate::geom::network::Family;

type V3 = Vector3<f64>;

/// Weights of the geometric terms (MATH.md §9.9).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometricWeights {
    pub length: f64,
    pub angle_spread: f64,
    pub mean_push: f64,
    pub boundary: f64,
    pub flat: f64,
}

/// Length scales of the reference normalisation, fixed on the initial surface joints:
/// `ℓ_X` = the longest surface polyline among the family-X curves, `ℓ_min = min(ℓ_A, ℓ_B)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LengthScales {
    pub l_a: f64,
    pub l_b: f64,
}

impl LengthScales {
    /// The scales of the surface joints `x`.
    pub fn of(topology: &PlanarisationTopology, x: &[[f64; 3]]) -> Self {
        let mut longest = [0.0_f64; 2];
        for (joints, family) in &topology.curves {
            let length: f64 = joints
                .windows(2)
                .map(|w| (v3(x[w[1]]) - v3(x[w[0]])).norm())
                .sum();
            let slot = family.index();
            longest[slot] = longest[slot].max(length);
        }
        LengthScales {
            l_a: longest[Family::A.index()],
            l_b: longest[Family::B.index()],
        }
    }

    pub fn l_min(&self) -> f64 {
        self.l_a.min(self.l_b)
    }
}

/// Values of the geometric terms.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeometricValues {
    pub length: f64,
    pub angle_spread: f64,
    pub mean_push: f64,
    pub boundary: f64,
    pub flat: f64,
    /// Mean relative segment-length error `mean |(|c_a − c_b| − |X_a − X_b|)| / |X_a − X_b|`
    /// (a diagnostic, not a term).
    pub mean_relative_length_error: f64,
    /// Mean opening-angle increment `mean_j Δα_j` (rad).
    pub mean_increment: f64,
}

impl GeometricValues {
    pub fn total(&self) -> f64 {
        self.length + self.angle_spread + self.mean_push + self.boundary + self.flat
    }
}

/// The geometric terms of one planarisation.
#[derive(Clone, Debug)]
pub struct GeometricTerms {
    topology: PlanarisationTopology,
    weights: GeometricWeights,
    scales: LengthScales,
    flat_start: Vec<[f64; 2]>,
    surface_start: Vec<[f64; 3]>,
}

fn v3(p: [f64; 3]) -> V3 {
    V3::new(p[0], p[1], p[2])
}

fn lift(p: [f64; 2]) -> V3 {
    V3::new(p[0], p[1], 0.0)
}

/// The unsigned angle `atan2(|a×b|, a·b)` between two vectors and its gradients in `a` and `b`
/// (the equilibrium term's corner angle; zero gradients where the vectors are parallel: the
/// angle is not differentiable there).
pub fn angle_and_gradient(a: &V3, b: &V3) -> (f64, V3, V3) {
    match CornerAngle::new(*a, *b) {
        Some(angle) => {
            let (ga, gb) = angle.gradient();
            (angle.value, ga, gb)
        }
        None => (a.cross(b).norm().atan2(a.dot(b)), V3::zeros(), V3::zeros()),
    }
}

impl GeometricTerms {
    /// Terms of `topology` with the starting flat and surface joints (the targets of `E_flat`
    /// and `E_bnd`, and the length scales).
    pub fn new(
        topology: PlanarisationTopology,
        weights: GeometricWeights,
        flat_start: Vec<[f64; 2]>,
        surface_start: Vec<[f64; 3]>,
    ) -> Self {
        let scales = LengthScales::of(&topology, &surface_start);
        GeometricTerms {
            topology,
            weights,
            scales,
            flat_start,
            surface_start,
        }
    }

    pub fn scales(&self) -> LengthScales {
        self.scales
    }

    pub fn topology(&self) -> &PlanarisationTopology {
        &self.topology
    }

    /// Joint angle `α_j` of a configuration given as 3D points (§9.3), with its gradient as
    /// `(joint, ∂α/∂X_joint)` contributions.
    fn joint_angle(&self, j: usize, pos: &dyn Fn(usize) -> V3) -> (f64, [(usize, V3); 4]) {
        let [(a0, a1), (b0, b1)] = self.topology.angle_edges(j);
        let (ea, eb) = (pos(a1) - pos(a0), pos(b1) - pos(b0));
        let (angle, ga, gb) = angle_and_gradient(&ea, &eb);
        (angle, [(a1, ga), (a0, -ga), (b1, gb), (b0, -gb)])
    }

    /// The terms at flat joints `c` and surface joints `x`; their gradients are added into
    /// `grad_c` (2 per joint) and `grad_x` (3 per joint).
    pub fn evaluate(
        &self,
        c: &[[f64; 2]],
        x: &[[f64; 3]],
        grad_c: &mut [f64],
        grad_x: &mut [f64],
    ) -> GeometricValues {
        let w = self.weights;
        let l_min2 = self.scales.l_min().powi(2);
        let mut values = GeometricValues::default();

        // E_len = (w_len/ℓ_min²)·¼·mean_s (|c_a − c_b| − |X_a − X_b|)².
        let segments = &self.topology.segments;
        let scale = w.length / l_min2 * 0.25 / segments.len() as f64;
        let mut relative = 0.0;
        for &[a, b] in segments {
            let (dc, dx) = (lift(c[b]) - lift(c[a]), v3(x[b]) - v3(x[a]));
            let (lc, lx) = (dc.norm(), dx.norm());
            let diff = lc - lx;
            values.length += scale * diff * diff;
            relative += diff.abs() / lx.max(f64::MIN_POSITIVE);
            if lc > 0.0 {
                let g = dc * (2.0 * scale * diff / lc);
                for k in 0..2 {
                    grad_c[2 * b + k] += g[k];
                    grad_c[2 * a + k] -= g[k];
                }
            }
            if lx > 0.0 {
                let g = dx * (-2.0 * scale * diff / lx);
                for k in 0..3 {
                    grad_x[3 * b + k] += g[k];
                    grad_x[3 * a + k] -= g[k];
                }
            }
        }
        values.mean_relative_length_error = relative / segments.len() as f64;

        // Δα_j = α_j(X) − α_j(c); E_α = w_α·½·Var_j (unbiased), E_mean = w·exp(−|mean|/0.5).
        let nj = self.topology.num_joints;
        let surface = |j: usize| v3(x[j]);
        let flat = |j: usize| lift(c[j]);
        let mut increments = Vec::with_capacity(nj);
        let mut partials = Vec::with_capacity(nj);
        for j in 0..nj {
            let (ax, gx) = self.joint_angle(j, &surface);
            let (ac, gc) = self.joint_angle(j, &flat);
            increments.push(ax - ac);
            partials.push((gx, gc));
        }
        let mean = increments.iter().sum::<f64>() / nj as f64;
        values.mean_increment = mean;
        let mut d_increment = vec![0.0; nj];
        if nj > 1 {
            let var = increments.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (nj - 1) as f64;
            values.angle_spread = w.angle_spread * 0.5 * var;
            for (g, d) in d_increment.iter_mut().zip(&increments) {
                // Σ (d − m) = 0, so the mean's own dependence drops out.
                *g += w.angle_spread * (d - mean) / (nj - 1) as f64;
            }
        }
        let push = (-mean.abs() / 0.5).exp();
        values.mean_push = w.mean_push * push;
        let d_mean = -w.mean_push * push * mean.signum() / 0.5 / nj as f64;
        for g in &mut d_increment {
            *g += d_mean;
        }
        for ((gx, gc), &g) in partials.iter().zip(&d_increment) {
            for (j, v) in gx {
                for k in 0..3 {
                    grad_x[3 * j + k] += g * v[k];
                }
            }
            for (j, v) in gc {
                for k in 0..2 {
                    grad_c[2 * j + k] -= g * v[k];
                }
            }
        }

        // E_bnd = (w_bnd/ℓ_min²)·½·mean_b |X_b − X_b⁰|² over curve-end joints.
        let ends = &self.topology.curve_ends;
        let scale = w.boundary / l_min2 * 0.5 / ends.len().max(1) as f64;
        for &b in ends {
            for k in 0..3 {
                let d = x[b][k] - self.surface_start[b][k];
                values.boundary += scale * d * d;
                grad_x[3 * b + k] += 2.0 * scale * d;
            }
        }

        // E_flat = (w_flat/ℓ_min²)·½·mean_j |c_j − c_j⁰|².
        let scale = w.flat / l_min2 * 0.5 / nj as f64;
        for j in 0..nj {
            for k in 0..2 {
                let d = c[j][k] - self.flat_start[j][k];
                values.flat += scale * d * d;
                grad_c[2 * j + k] += 2.0 * scale * d;
            }
        }
        values
    }
}
