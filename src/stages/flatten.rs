//! The flatten stage (docs/design/MATH.md §9): a target B-spline surface and a grid-like
//! topology to the flat C-shell layout whose deployment approximates the surface — the
//! planarisation's start (§9.6), the planarisation itself (§9.4–§9.7), and the C-shell design it
//! gives (§9.8: one interior control point per segment, the target joints and the target angle
//! `ᾱ_t`). No I/O.

use nalgebra::Vector3;
use thiserror::Error;

use crate::design::planarise::constraints::FlatConstraints;
use crate::design::planarise::equilibrium::{EquilibriumOptions, EquilibriumTerm};
use crate::design::planarise::init::{
    perturb, rhombus_start, square_start, surface_joints, InitError, PlanarStart,
};
use crate::design::planarise::problem::PlanarisationProblem;
use crate::design::planarise::run::{planarise, PlanarisationResult, PlanariseError};
use crate::design::planarise::terms::{
    angle_and_gradient, GeometricTerms, GeometricWeights, LengthScales,
};
use crate::design::planarise::topology::{PlanarisationTopology, TopologyError};
use crate::geom::bspline::{BSplineError, BSplineSurface};
use crate::geom::layout::{regular_grid, rhombus_grid, rhombus_lattice, RegularGrid, RhombusGrid};
use crate::geom::network::{CurveNetwork, NetworkError, PlanarDesign};
use crate::rod::der::RodMaterial;
use crate::rod::material::Material;
use crate::solve::optimise::OptimiserOptions;
use crate::solve::options::{count_in, OptionError};

/// The curve network laid over the surface (paper Fig. 13).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FlattenTopology {
    /// Curves along the u and v isolines: `grid = [n_u, n_v]` joints.
    Square,
    /// Curves along the isolines turned by π/4: the lattice points `(a, b)`, `a + b` even, of an
    /// `n_u × n_v` lattice (`grid = [n_u, n_v]` lattice points along u and v).
    Rhombus,
}

/// Which weights convention the job's planarisation weights are in (MATH.md §9.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WeightConvention {
    /// The paper's Eq. 6–11: `E_len` and `E_bnd` sum over the segments and the boundary joints
    /// and are scaled by the average deployed polyline length `l̄0`.
    Paper,
    /// The authors' code: means over the segments and the curve ends, scaled by `ℓ_min`.
    Reference,
}

/// Where the deployment's and the design optimisation's target joints come from (MATH.md §9.8).
/// The default is `Planarised` (ours): with the reference's `Initial` the saddle-square job's
/// optimisation stops after 14 iterations (line search failed, Tgt. Fit. 46 %), because the
/// planarisation lets interior joints slide along the surface away from their grid points and
/// the target term then pulls them back against the layout (docs/validation.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FlattenTargets {
    /// The surface joints of the unperturbed uv grid (the reference's behaviour).
    Initial,
    /// The planarised surface joints `S(u*, v*)`.
    Planarised,
}

/// Which surface parameters stay fixed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FlattenPin {
    None,
    /// The joint whose initial surface point is highest (the authors' double-bump example).
    Highest,
}

/// The planarisation weights `w_len, w_α, w_mean, w_eq, w_bnd, w_flat` (MATH.md §9.9).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FlattenWeights {
    pub length: f64,
    pub angle_spread: f64,
    pub mean_push: f64,
    pub equilibrium: f64,
    pub boundary: f64,
    pub flat: f64,
}

impl FlattenWeights {
    /// The paper's defaults (§6.2: w_len 5·10³, w_α 5, w_eq 10⁻², w_bnd 5), with no mean push and
    /// a tiny flat proximity that only fixes the layout's in-plane rigid motion (ours).
    pub const PAPER: FlattenWeights = FlattenWeights {
        length: 5e3,
        angle_spread: 5.0,
        mean_push: 0.0,
        equilibrium: 1e-2,
        boundary: 5.0,
        flat: 1e-5,
    };
}

/// Options of the flatten stage.
#[derive(Clone, Debug, PartialEq)]
pub struct FlattenOptions {
    pub topology: FlattenTopology,
    /// Joints (square) or lattice points (rhombus) along u and v.
    pub grid: [usize; 2],
    pub weights: FlattenWeights,
    pub convention: WeightConvention,
    /// Quad non-inversion bound `factorArea` (§9.5).
    pub factor_area: f64,
    /// Seed of the start's perturbation (§9.6).
    pub seed: u64,
    pub pin: FlattenPin,
    pub max_iterations: usize,
    /// Relative objective change that stops the optimiser (over `ftol_iterations` iterations).
    pub ftol: f64,
    pub ftol_iterations: usize,
    /// Interior control points per segment of the resulting design (§9.8: 1).
    pub interior_control_points: usize,
    /// Added to the mean joint angle of the planarised surface joints to give `ᾱ_t` (§9.8).
    pub angle_offset: f64,
    pub targets: FlattenTargets,
}

impl FlattenOptions {
    pub const DEFAULT_FACTOR_AREA: f64 = 0.02;
    pub const DEFAULT_SEED: u64 = 1123;
    pub const DEFAULT_MAX_ITERATIONS: usize = 1000;
    pub const MAX_ITERATIONS: usize = 1_000_000;
    /// The reference's saddle settings (§9.7).
    pub const DEFAULT_FTOL: f64 = 1e-9;
    pub const DEFAULT_FTOL_ITERATIONS: usize = 5;
    pub const DEFAULT_ANGLE_OFFSET: f64 = 0.1;
    pub const MIN_GRID: usize = 2;
    pub const MAX_GRID: usize = 200;

    /// The documented defaults for a topology and grid.
    pub fn new(topology: FlattenTopology, grid: [usize; 2]) -> Self {
        FlattenOptions {
            topology,
            grid,
            weights: FlattenWeights::PAPER,
            convention: WeightConvention::Paper,
            factor_area: Self::DEFAULT_FACTOR_AREA,
            seed: Self::DEFAULT_SEED,
            pin: FlattenPin::None,
            max_iterations: Self::DEFAULT_MAX_ITERATIONS,
            ftol: Self::DEFAULT_FTOL,
            ftol_iterations: Self::DEFAULT_FTOL_ITERATIONS,
            interior_control_points: 1,
            angle_offset: Self::DEFAULT_ANGLE_OFFSET,
            targets: FlattenTargets::Planarised,
        }
    }

    /// Checks every option against its range.
    pub fn validate(&self) -> Result<(), OptionError> {
        for (name, n) in [("grid", self.grid[0]), ("grid", self.grid[1])] {
            count_in(name, n, Self::MIN_GRID, Self::MAX_GRID)?;
        }
        let w = self.weights;
        for (name, v) in [
            ("w_len", w.length),
            ("w_alpha", w.angle_spread),
            ("w_mean", w.mean_push),
            ("w_eq", w.equilibrium),
            ("w_bnd", w.boundary),
            ("w_flat", w.flat),
            ("factor_area", self.factor_area),
            ("angle_offset", self.angle_offset.abs()),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(OptionError::new(
                    name,
                    format!("expected a finite number ≥ 0, found {v}"),
                ));
            }
        }
        if w.length <= 0.0 {
            return Err(OptionError::new(
                "w_len",
                "the length term must be on (w_len > 0): without it the flat layout has no size",
            ));
        }
        count_in(
            "max_iterations",
            self.max_iterations,
            1,
            Self::MAX_ITERATIONS,
        )?;
        count_in("ftol_iterations", self.ftol_iterations, 1, 1000)?;
        count_in(
            "interior_control_points",
            self.interior_control_points,
            0,
            20,
        )?;
        if !(self.ftol.is_finite() && self.ftol > 0.0) {
            return Err(OptionError::new(
                "ftol",
                format!("expected a positive number, found {}", self.ftol),
            ));
        }
        Ok(())
    }
}

/// Why a surface could not be flattened; `key()` names the option it is about.
#[derive(Debug, Error)]
pub enum FlattenError {
    #[error(transparent)]
    InvalidOption(#[from] OptionError),
    #[error("the {topology:?} topology cannot be built on a {n_u} × {n_v} grid: {reason}")]
    Topology {
        topology: FlattenTopology,
        n_u: usize,
        n_v: usize,
        reason: String,
    },
    #[error("surface: {0}")]
    Surface(#[from] BSplineError),
    #[error("the grid does not fit the surface: {0}")]
    Start(String),
    #[error("the planarisation cannot be set up: {0}")]
    Setup(String),
    #[error("planarisation: {0}")]
    Planarise(#[from] PlanariseError),
    #[error("the planarised layout does not form a C-shell design: {0}")]
    Design(#[from] NetworkError),
}

impl FlattenError {
    /// The option the error is about.
    pub fn option(&self) -> &str {
        match self {
            FlattenError::InvalidOption(e) => e.option,
            FlattenError::Topology { .. } | FlattenError::Start(_) => "grid",
            FlattenError::Surface(_) => "surface",
            FlattenError::Setup(_) | FlattenError::Planarise(_) | FlattenError::Design(_) => {
                "flatten"
            }
        }
    }
}

/// What the flatten stage produced.
#[derive(Clone, Debug)]
pub struct Flattened {
    pub planarisation: PlanarisationResult,
    /// The C-shell design of the planarised layout (straight segments with zero offsets).
    pub design: PlanarDesign,
    /// The perturbed start (flat joints and surface parameters).
    pub start: PlanarStart,
    /// Surface joints of the unperturbed uv grid.
    pub grid_surface_joints: Vec<[f64; 3]>,
    /// The design optimisation's target joints (per [`FlattenOptions::targets`]).
    pub target_joints: Vec<Vector3<f64>>,
    /// `ᾱ_t = mean_j α_j(S(u*, v*)) + angle_offset` (rad).
    pub target_angle: f64,
    /// Mean joint angle of the flat layout `c*` (rad).
    pub flat_mean_angle: f64,
    /// Joints whose surface parameters were fixed.
    pub pinned: Vec<usize>,
    /// The weights as applied in the reference convention of the terms.
    pub applied_weights: FlattenWeights,
}

/// A topology's curve network and, for the rhombus start, the lattice point of each joint.
type TopologyNetwork = (CurveNetwork, Option<Vec<[usize; 2]>>);

/// The grid network of a topology (interior control points as given) and, for the start, the
/// rhombus lattice of its joints.
fn topology_network(options: &FlattenOptions) -> Result<TopologyNetwork, FlattenError> {
    let [n_u, n_v] = options.grid;
    let fail = |reason: String| FlattenError::Topology {
        topology: options.topology,
        n_u,
        n_v,
        reason,
    };
    Ok(match options.topology {
        FlattenTopology::Square => {
            let design = regular_grid(&RegularGrid {
                n_u,
                n_v,
                interior_control_points: options.interior_control_points,
                ..RegularGrid::default()
            })
            .map_err(|e| fail(e.to_string()))?;
            (design.network, None)
        }
        FlattenTopology::Rhombus => {
            let (n_x, n_y) = (n_u - 1, n_v - 1);
            let design = rhombus_grid(&RhombusGrid {
                n_x,
                n_y,
                spacing_x: 1.0,
                spacing_y: 1.0,
                interior_control_points: options.interior_control_points,
            })
            .map_err(|e| fail(e.to_string()))?;
            (design.network, Some(rhombus_lattice(n_x, n_y)))
        }
    })
}

/// The weights in the terms' (reference) convention. The paper's sums become means times their
/// counts, and its `l̄0` (mean surface polyline length) the terms' `ℓ_min`.
fn applied_weights(
    options: &FlattenOptions,
    topology: &PlanarisationTopology,
    geometric_l_min: f64,
    surface_start: &[[f64; 3]],
) -> FlattenWeights {
    let w = options.weights;
    if options.convention == WeightConvention::Reference {
        return w;
    }
    let lengths: Vec<f64> = topology
        .curves
        .iter()
        .map(|(joints, _)| {
            joints
                .windows(2)
                .map(|s| {
                    (Vector3::from(surface_start[s[1]]) - Vector3::from(surface_start[s[0]])).norm()
                })
                .sum()
        })
        .collect();
    let l0 = lengths.iter().sum::<f64>() / lengths.len().max(1) as f64;
    let ratio = (geometric_l_min / l0).powi(2);
    FlattenWeights {
        // (w/(2 l̄0²))·Σ_s d² = (w'/ℓ_min²)·¼·mean_s d²  ⇒  w' = w·2·N_s·ℓ_min²/l̄0².
        length: w.length * 2.0 * topology.segments.len() as f64 * ratio,
        // (w/(2 l0²))·Σ_b |·|² = (w'/ℓ_min²)·½·mean_b |·|²  ⇒  w' = w·N_b·ℓ_min²/l0².
        boundary: w.boundary * topology.curve_ends.len() as f64 * ratio,
        ..w
    }
}

/// Mean joint angle `α_j` (§9.3) of a configuration.
fn mean_joint_angle(topology: &PlanarisationTopology, x: &[[f64; 3]]) -> f64 {
    let p = |j: usize| Vector3::from(x[j]);
    let sum: f64 = (0..topology.num_joints)
        .map(|j| {
            let [(a0, a1), (b0, b1)] = topology.angle_edges(j);
            angle_and_gradient(&(p(a1) - p(a0)), &(p(b1) - p(b0))).0
        })
        .sum();
    sum / topology.num_joints.max(1) as f64
}

/// Rejects starts the terms cannot use: a surface polyline segment of (near) zero length or a
/// surface that is degenerate at a joint.
fn check_start(
    topology: &PlanarisationTopology,
    surface: &BSplineSurface,
    start: &PlanarStart,
    x: &[[f64; 3]],
) -> Result<(), FlattenError> {
    let diag = {
        let (lo, hi) = x.iter().fold(
            (
                Vector3::repeat(f64::INFINITY),
                Vector3::repeat(f64::NEG_INFINITY),
            ),
            |(lo, hi), p| (lo.inf(&Vector3::from(*p)), hi.sup(&Vector3::from(*p))),
        );
        (hi - lo).norm()
    };
    if !(diag > 0.0 && diag.is_finite()) {
        return Err(FlattenError::Start(
            "all surface joints coincide: the control net is degenerate".into(),
        ));
    }
    for &[a, b] in &topology.segments {
        let length = (Vector3::from(x[b]) - Vector3::from(x[a])).norm();
        if length < 1e-9 * diag {
            return Err(FlattenError::Start(format!(
                "joints {a} and {b} land on the same surface point (uv {:?} and {:?}): the surface collapses there",
                start.uv[a], start.uv[b]
            )));
        }
    }
    let ((u0, u1), (v0, v1)) = surface.domain();
    for (j, p) in start.uv.iter().enumerate() {
        let s = surface.evaluate(u0 + p[0] * (u1 - u0), v0 + p[1] * (v1 - v0))?;
        let area = s.du.cross(&s.dv).norm() * (u1 - u0) * (v1 - v0);
        if area.is_nan() || area <= 1e-12 * diag * diag {
            return Err(FlattenError::Start(format!(
                "the surface is degenerate at joint {j} (uv {:?}): its parameter derivatives are parallel",
                start.uv[j]
            )));
        }
    }
    Ok(())
}

/// The planarisation problem of a flatten run before it is solved, with what the design is
/// built from afterwards.
pub(crate) struct PreparedFlatten {
    pub(crate) problem: PlanarisationProblem,
    topology: PlanarisationTopology,
    network: CurveNetwork,
    start: PlanarStart,
    grid_surface_joints: Vec<[f64; 3]>,
    pinned: Vec<usize>,
    applied: FlattenWeights,
}

/// Builds the topology, the seeded start, the terms and constraints of a flatten run.
pub(crate) fn prepare(
    surface: &BSplineSurface,
    material: &Material,
    options: &FlattenOptions,
) -> Result<PreparedFlatten, FlattenError> {
    options.validate()?;
    let [n_u, n_v] = options.grid;
    let (network, lattice) = topology_network(options)?;
    let topology = PlanarisationTopology::from_network(&network).map_err(|e: TopologyError| {
        FlattenError::Topology {
            topology: options.topology,
            n_u,
            n_v,
            reason: e.to_string(),
        }
    })?;
    let start = match &lattice {
        None => square_start(&topology, surface, n_u, n_v),
        Some(lattice) => rhombus_start(&topology, surface, lattice, n_u - 1, n_v - 1),
    }
    .map_err(|e| match e {
        InitError::Surface(s) => FlattenError::Surface(s),
        InitError::Invalid(s) => FlattenError::Start(s),
    })?;
    let grid_surface_joints = surface_joints(surface, &start.uv)?;
    check_start(&topology, surface, &start, &grid_surface_joints)?;
    let pinned = match options.pin {
        FlattenPin::None => Vec::new(),
        FlattenPin::Highest => {
            let top = (0..grid_surface_joints.len())
                .max_by(|&a, &b| grid_surface_joints[a][2].total_cmp(&grid_surface_joints[b][2]))
                .unwrap_or(0);
            vec![top]
        }
    };
    let mut perturbed = start.clone();
    perturb(&mut perturbed, options.seed, &pinned);
    let surface_start = surface_joints(surface, &perturbed.uv)?;

    // The length scales are fixed on the start's surface joints; the weights converted with them.
    let scales = LengthScales::of(&topology, &surface_start);
    let applied = applied_weights(options, &topology, scales.l_min(), &surface_start);
    let geometric = GeometricTerms::new(
        topology.clone(),
        GeometricWeights {
            length: applied.length,
            angle_spread: applied.angle_spread,
            mean_push: applied.mean_push,
            boundary: applied.boundary,
            flat: applied.flat,
        },
        perturbed.flat.clone(),
        surface_start,
    );
    let constraints = FlatConstraints::new(
        topology.quads.clone(),
        &perturbed.flat,
        options.factor_area,
        scales.l_a,
        scales.l_b,
    );
    let equilibrium = if applied.equilibrium > 0.0 {
        let rod = RodMaterial {
            stretch: material.stretching_stiffness,
            bend: material.bending_stiffness,
            twist: material.twisting_stiffness,
        };
        let curves = topology.curves.iter().map(|(j, _)| j.clone()).collect();
        Some(
            EquilibriumTerm::new(
                topology.num_joints,
                curves,
                topology.quads.clone(),
                rod,
                applied.equilibrium,
                EquilibriumOptions::default(),
            )
            .map_err(|e| FlattenError::Setup(e.to_string()))?,
        )
    } else {
        None
    };
    let problem = PlanarisationProblem::new(
        surface.clone(),
        geometric,
        constraints,
        equilibrium,
        &perturbed,
        pinned.clone(),
    )
    .map_err(|e| FlattenError::Setup(e.to_string()))?;
    Ok(PreparedFlatten {
        problem,
        topology,
        network,
        start: perturbed,
        grid_surface_joints,
        pinned,
        applied,
    })
}

/// Flattens `surface` with the topology of `options` for a C-shell of `material`; `progress`
/// sees the iteration and objective of every accepted planarisation iterate.
pub fn flatten(
    surface: &BSplineSurface,
    material: &Material,
    options: &FlattenOptions,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<Flattened, FlattenError> {
    let PreparedFlatten {
        mut problem,
        topology,
        network,
        start,
        grid_surface_joints,
        pinned,
        applied,
    } = prepare(surface, material, options)?;
    let optimiser = OptimiserOptions {
        max_iterations: options.max_iterations,
        ftol: options.ftol,
        ftol_against_start: true,
        ftol_iters: options.ftol_iterations,
        pgtol_relative: 1e-7,
        memory: 30,
        ..OptimiserOptions::default()
    };
    let planarisation = planarise(&mut problem, &optimiser, progress)?;

    let mut q: Vec<f64> = planarisation
        .flat
        .iter()
        .flat_map(|p| [p[0], p[1]])
        .collect();
    q.extend(std::iter::repeat_n(0.0, network.num_offsets()));
    let design = PlanarDesign::new(network, q)?;
    let target_joints = match options.targets {
        FlattenTargets::Initial => &grid_surface_joints,
        FlattenTargets::Planarised => &planarisation.surface_joints,
    }
    .iter()
    .map(|p| Vector3::from(*p))
    .collect();
    let target_angle =
        mean_joint_angle(&topology, &planarisation.surface_joints) + options.angle_offset;
    let flat_lifted: Vec<[f64; 3]> = planarisation
        .flat
        .iter()
        .map(|p| [p[0], p[1], 0.0])
        .collect();
    let flat_mean_angle = mean_joint_angle(&topology, &flat_lifted);
    Ok(Flattened {
        planarisation,
        design,
        start,
        grid_surface_joints,
        target_joints,
        target_angle,
        flat_mean_angle,
        pinned,
        applied_weights: applied,
    })
}

#[cfg(test)]
#[path = "flatten_tests.rs"]
mod tests;
