//! The planarisation's starting point (docs/design/MATH.md §9.6): surface joints on the uv
//! isolines, flat joints on a sheared regular grid (square topology) or a slightly stretched
//! lattice (rhombus topology) sized by the surface polylines, and a seeded perturbation of both.

use nalgebra::Vector3;
use thiserror::Error;

use super::topology::PlanarisationTopology;
use crate::geom::bspline::{BSplineError, BSplineSurface};
use crate::geom::network::Family;

/// Why a start could not be built.
#[derive(Debug, Error)]
pub enum InitError {
    #[error("surface: {0}")]
    Surface(#[from] BSplineError),
    #[error("{0}")]
    Invalid(String),
}

/// A planarisation variable vector's two halves.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarStart {
    /// Flat joints `c`.
    pub flat: Vec<[f64; 2]>,
    /// Surface parameters `(u, v)` in `[0, 1]²`.
    pub uv: Vec<[f64; 2]>,
}

/// Maps unit parameters to the surface's knot domain and evaluates it there.
pub fn surface_point(surface: &BSplineSurface, uv: [f64; 2]) -> Result<[f64; 3], BSplineError> {
    let ((u0, u1), (v0, v1)) = surface.domain();
    let p = surface.point(u0 + uv[0] * (u1 - u0), v0 + uv[1] * (v1 - v0))?;
    Ok([p.x, p.y, p.z])
}

/// Surface joints of unit parameters.
pub fn surface_joints(
    surface: &BSplineSurface,
    uv: &[[f64; 2]],
) -> Result<Vec<[f64; 3]>, BSplineError> {
    uv.iter().map(|&p| surface_point(surface, p)).collect()
}

/// Mean surface polyline length of each family's curves.
fn mean_curve_lengths(topology: &PlanarisationTopology, x: &[[f64; 3]]) -> [f64; 2] {
    let mut sum = [0.0; 2];
    let mut count = [0usize; 2];
    for (joints, family) in &topology.curves {
        let len: f64 = joints
            .windows(2)
            .map(|w| (Vector3::from(x[w[1]]) - Vector3::from(x[w[0]])).norm())
            .sum();
        sum[family.index()] += len;
        count[family.index()] += 1;
    }
    [
        sum[0] / count[0].max(1) as f64,
        sum[1] / count[1].max(1) as f64,
    ]
}

fn centre(points: &mut [[f64; 2]]) {
    let n = points.len().max(1) as f64;
    let cx = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = points.iter().map(|p| p[1]).sum::<f64>() / n;
    for p in points {
        p[0] -= cx;
        p[1] -= cy;
    }
}

/// The shear of the square topology's flat grid: B turns to `(1.5, 1)/√3.25`.
const SHEAR: f64 = 1.5;

/// Square topology (`geom::layout::regular_grid` numbering: joint `(i, k)` = `i·n_v + k`, A
/// curves the rows): uv on the regular grid, flat joints on the grid with total sides `ℓ̄_A`
/// along A and `ℓ̄_B/√(1 + 1.5²)` along B, sheared by `[[1, 1.5], [0, 1]]` and centred, so each
/// B side keeps the length `ℓ̄_B`.
pub fn square_start(
    topology: &PlanarisationTopology,
    surface: &BSplineSurface,
    n_u: usize,
    n_v: usize,
) -> Result<PlanarStart, InitError> {
    if n_u < 2 || n_v < 2 || n_u * n_v != topology.num_joints {
        return Err(InitError::Invalid(format!(
            "a {n_u} × {n_v} grid does not match the {} joints of the topology",
            topology.num_joints
        )));
    }
    if !rows_are_family_a(topology, n_v) {
        return Err(InitError::Invalid(format!(
            "the square start needs the rows i·{n_v} + k (k = 0..{n_v}) as the A curves and the columns as the B curves"
        )));
    }
    let uv: Vec<[f64; 2]> = (0..n_u * n_v)
        .map(|j| {
            let (i, k) = (j / n_v, j % n_v);
            [i as f64 / (n_u - 1) as f64, k as f64 / (n_v - 1) as f64]
        })
        .collect();
    let x = surface_joints(surface, &uv)?;
    let [l_a, l_b] = mean_curve_lengths(topology, &x);
    let side_b = l_b / (1.0 + SHEAR * SHEAR).sqrt();
    let mut flat: Vec<[f64; 2]> = (0..n_u * n_v)
        .map(|j| {
            let (i, k) = (j / n_v, j % n_v);
            let (a, b) = (
                k as f64 * l_a / (n_v - 1) as f64,
                i as f64 * side_b / (n_u - 1) as f64,
            );
            [a + SHEAR * b, b]
        })
        .collect();
    centre(&mut flat);
    Ok(PlanarStart { flat, uv })
}

/// The rhombus layout's stretch (MATH.md §9.6, as found in the reference): y by 1.05, x by
/// `1 + tan²θ·(1 − 1.05²)` with `tan θ = s_y/s_x`, which opens the flat angles away from 90°.
const RHOMBUS_STRETCH: f64 = 1.05;

/// Rhombus topology (`geom::layout::rhombus_grid` lattice `(a, b)`, `a + b` even, given per
/// joint in `lattice`): uv = `(a/n_x, b/n_y)`, so the curves follow the isolines turned by π/4;
/// flat joints on the lattice with half-diagonals `s_x = s_y = ℓ̄/√2` (`ℓ̄` = the mean surface
/// segment length; our choice, the reference's sizing is not documented), stretched as above and
/// centred.
pub fn rhombus_start(
    topology: &PlanarisationTopology,
    surface: &BSplineSurface,
    lattice: &[[usize; 2]],
    n_x: usize,
    n_y: usize,
) -> Result<PlanarStart, InitError> {
    if lattice.len() != topology.num_joints || n_x < 2 || n_y < 2 {
        return Err(InitError::Invalid(format!(
            "{} lattice points for {} joints",
            lattice.len(),
            topology.num_joints
        )));
    }
    let uv: Vec<[f64; 2]> = lattice
        .iter()
        .map(|&[a, b]| [a as f64 / n_x as f64, b as f64 / n_y as f64])
        .collect();
    let x = surface_joints(surface, &uv)?;
    let mean_segment = topology
        .segments
        .iter()
        .map(|&[a, b]| (Vector3::from(x[b]) - Vector3::from(x[a])).norm())
        .sum::<f64>()
        / topology.segments.len().max(1) as f64;
    let s = mean_segment / 2f64.sqrt();
    let tan = 1.0; // s_y / s_x
    let fx = 1.0 + tan * tan * (1.0 - RHOMBUS_STRETCH * RHOMBUS_STRETCH);
    let mut flat: Vec<[f64; 2]> = lattice
        .iter()
        .map(|&[a, b]| [a as f64 * s * fx, b as f64 * s * RHOMBUS_STRETCH])
        .collect();
    centre(&mut flat);
    Ok(PlanarStart { flat, uv })
}

/// PCG-XSH-RR 32-bit generator (O'Neill 2014), seeded; the perturbation's only randomness.
struct Pcg32 {
    state: u64,
    inc: u64,
}

impl Pcg32 {
    fn new(seed: u64) -> Self {
        let mut rng = Pcg32 {
            state: 0,
            inc: (seed << 1) | 1,
        };
        rng.next_u32();
        rng.state = rng.state.wrapping_add(seed);
        rng.next_u32();
        rng
    }

    fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        (f64::from(self.next_u32()) + 0.5) / 4_294_967_296.0
    }

    /// Standard normal (Box–Muller, one value per call).
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The reference perturbation (§9.6): Gaussian noise of standard deviation `10⁻²·mean|c|` on the
/// flat joints and `10⁻³·mean|uv|` on the parameters, where noise that would leave `[0, 1]` is
/// applied with the opposite sign; `pinned` parameters are left alone.
pub fn perturb(start: &mut PlanarStart, seed: u64, pinned: &[usize]) {
    let mut rng = Pcg32::new(seed);
    let n = start.flat.len().max(1) as f64;
    let mean_c = start
        .flat
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
        .sum::<f64>()
        / n;
    let mean_uv = start
        .uv
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
        .sum::<f64>()
        / n;
    for p in &mut start.flat {
        for v in p.iter_mut() {
            *v += 1e-2 * mean_c * rng.normal();
        }
    }
    for (j, p) in start.uv.iter_mut().enumerate() {
        for v in p.iter_mut() {
            let d = 1e-3 * mean_uv * rng.normal();
            if pinned.contains(&j) {
                continue;
            }
            *v = if (0.0..=1.0).contains(&(*v + d)) {
                *v + d
            } else {
                (*v - d).clamp(0.0, 1.0)
            };
        }
    }
}

/// The family of each joint's curves is fixed by the topology; this checks that the square
/// start's rows are the A curves (the numbering `regular_grid` uses).
pub fn rows_are_family_a(topology: &PlanarisationTopology, n_v: usize) -> bool {
    topology.curves.iter().all(|(joints, family)| {
        let row = joints.windows(2).all(|w| w[1] == w[0] + 1);
        let column = joints.windows(2).all(|w| w[1] == w[0] + n_v);
        match family {
            Family::A => row,
            Family::B => column,
        }
    })
}
