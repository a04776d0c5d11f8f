//! Settings of the design optimisation (docs/design/MATH.md §8.1–§8.5, §8.8, §8.10): the
//! objective weights, the target term, the weak attraction of the deployed state inside the
//! optimiser, the flat-angle constraint, the design variables and the re-solve settings.

use nalgebra::Vector3;

use crate::design::reduce::Symmetry;
use crate::geom::mesh::TriMesh;
use crate::solve::options::{count_in, non_negative, positive, unit_weight, OptionError};

/// Weights of `J` in the reference form (MATH.md §8.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectiveWeights {
    /// `w_T`: target fitting.
    pub target: f64,
    /// `w_ip`: control-point Laplacian `R_ip` (§8.3).
    pub laplacian: f64,
    /// `w_κ`: rest-curvature smoothing `R_κ` (§8.4).
    pub curvature: f64,
    /// `γ`: share of the flat state's elastic energy (0 in every published C-shell example).
    pub flat_energy: f64,
    /// `w_rl`: total rest length (0 in every published C-shell example).
    pub rest_length: f64,
}

impl ObjectiveWeights {
    /// The torus example's weights (MATH.md §8.10), a good start for ring-like designs.
    pub const TORUS: ObjectiveWeights = ObjectiveWeights {
        target: 1e4,
        laplacian: 1e3,
        curvature: 9e-3,
        flat_energy: 0.0,
        rest_length: 0.0,
    };
}

impl Default for ObjectiveWeights {
    /// The torus example's weights: the authors' set-up object's own defaults when none are
    /// given (w_κ = w_rl = 1) are not what a user wants.
    fn default() -> Self {
        ObjectiveWeights::TORUS
    }
}

/// The data of the target-fitting term `T` (MATH.md §6.1, §8.2): the target mesh, the target
/// joint positions and which joints are feature joints. Its weights `ω_J` and `μ` are
/// [`DesignSettings`] (`target_joint_weight`, `feature_multiplier`).
#[derive(Clone, Debug)]
pub struct TargetTerm {
    pub mesh: TriMesh,
    /// `x̂_j` for every joint.
    pub joints: Vec<Vector3<f64>>,
    /// Per joint: whether it is a feature joint.
    pub features: Vec<bool>,
}

impl TargetTerm {
    /// Checks the term against a design of `num_joints` joints. The option names are the job
    /// keys the data come from.
    pub fn validate(&self, num_joints: usize) -> Result<(), OptionError> {
        if self.joints.len() != num_joints {
            return Err(OptionError::new(
                "target_joints",
                format!(
                    "{} target joints for {num_joints} joints",
                    self.joints.len()
                ),
            ));
        }
        if self.features.len() != num_joints {
            return Err(OptionError::new(
                "feature_joints",
                format!(
                    "{} feature flags for {num_joints} joints",
                    self.features.len()
                ),
            ));
        }
        if self.mesh.faces().is_empty() {
            return Err(OptionError::new(
                "target surface",
                "the target mesh has no faces",
            ));
        }
        Ok(())
    }
}

/// Everything the design optimisation needs besides the design, its equilibria and the target
/// data: the one home of these settings' defaults and ranges (a job file's `[optimise]` keys map
/// onto them, and a library caller gets the same defaults from [`Default`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DesignSettings {
    pub weights: ObjectiveWeights,
    /// `ω_J ∈ [0, 1]` of the target term (the authors' constructor default 0.1).
    pub target_joint_weight: f64,
    /// `μ ≥ 0`: multiplier of the feature joints in the target term.
    pub feature_multiplier: f64,
    /// Weak attraction of the deployed state inside the optimiser: `w_a` (MATH.md §6.2, 1e−4).
    pub attraction_weight: f64,
    /// `ω_J` of that attraction (0.1).
    pub attraction_joint_weight: f64,
    /// Lower bound `ε` of the flat soft-minimum joint angle (rad); `None` = no constraint.
    pub min_flat_angle: Option<f64>,
    /// Factor `minArea` of the flat-quad non-inversion constraint (§8.5): every quad of the
    /// joint grid keeps a triangulation with both areas ≥ `minArea·ℓ_A·ℓ_B/(2·n_quads)`;
    /// `None` = no constraint.
    pub min_area: Option<f64>,
    /// Smoothing `s` of the soft minimum (0.01, §8.5).
    pub soft_min_smoothing: f64,
    /// Whether the target average angle `ᾱ_t` is a design variable.
    pub optimise_angle: bool,
    /// Bounds of `ᾱ_t` (rad).
    pub angle_bounds: [f64; 2],
    /// Symmetric reduction `q = S·r + b` (§8.7).
    pub symmetry: Symmetry,
    /// Gradient tolerance of the deployed re-solves.
    pub grad_tol: f64,
    /// Gradient tolerance of the flat re-solves (the reference's flat re-solve: 1e−7).
    pub flat_grad_tol: f64,
    /// Newton iteration cap of every re-solve (50, §8.8).
    pub newton_iterations: usize,
    /// Newton iteration cap of the set-up solves, which move the given states to the
    /// optimiser's attraction and rest state.
    pub setup_newton_iterations: usize,
    /// Whether re-solves start from the first-order prediction (§8.8).
    pub prediction: bool,
}

impl DesignSettings {
    /// `w_a` of the deployed state inside the optimiser (MATH.md §6.2).
    pub const DEFAULT_ATTRACTION_WEIGHT: f64 = 1e-4;
    /// `ω_J` of that attraction.
    pub const DEFAULT_ATTRACTION_JOINT_WEIGHT: f64 = 0.1;
    /// `ω_J` of the target term (the authors' constructor default).
    pub const DEFAULT_TARGET_JOINT_WEIGHT: f64 = 0.1;
    pub const DEFAULT_SOFT_MIN_SMOOTHING: f64 = 0.01;
    pub const DEFAULT_NEWTON_ITERATIONS: usize = 50;
    /// Largest Newton iteration cap of a re-solve a job may ask for.
    pub const MAX_NEWTON_ITERATIONS: usize = 1_000_000;
    /// ᾱ_t stays inside (0, π) with a margin: a mean opening angle outside it is no scissor
    /// linkage, and the deploy stage refuses it (our choice; the reference bounds it by ±2π).
    pub const DEFAULT_ANGLE_BOUNDS: [f64; 2] = [0.05, std::f64::consts::PI - 0.05];

    /// Whether the flat equilibrium must be tracked (constraint or `γ > 0`).
    pub fn needs_flat_state(&self) -> bool {
        self.min_flat_angle.is_some() || self.weights.flat_energy > 0.0
    }

    /// Checks every value against its range; the option names are the job keys (the
    /// attraction's are `[deploy]`'s: `attraction_weight`, `joint_weight`, `grad_tol`).
    pub fn validate(&self) -> Result<(), OptionError> {
        let w = &self.weights;
        non_negative("w_T", w.target)?;
        non_negative("w_ip", w.laplacian)?;
        non_negative("w_kappa", w.curvature)?;
        unit_weight("gamma", w.flat_energy)?;
        non_negative("w_rl", w.rest_length)?;
        unit_weight("target_joint_weight", self.target_joint_weight)?;
        non_negative("feature_multiplier", self.feature_multiplier)?;
        positive("attraction_weight", self.attraction_weight)?;
        unit_weight("joint_weight", self.attraction_joint_weight)?;
        if let Some(e) = self.min_flat_angle {
            if !(e.is_finite() && e < std::f64::consts::PI) {
                return Err(OptionError::new(
                    "epsilon",
                    format!("expected an angle below π (rad), found {e}"),
                ));
            }
        }
        if let Some(f) = self.min_area {
            positive("min_area", f)?;
        }
        positive("soft_min_smoothing", self.soft_min_smoothing)?;
        let [lo, hi] = self.angle_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(OptionError::new(
                "angle_bounds",
                format!("expected finite bounds lo < hi, found [{lo}, {hi}]"),
            ));
        }
        positive("grad_tol", self.grad_tol)?;
        positive("flat_grad_tol", self.flat_grad_tol)?;
        count_in(
            "newton_iterations",
            self.newton_iterations,
            1,
            Self::MAX_NEWTON_ITERATIONS,
        )?;
        count_in(
            "setup_newton_iterations",
            self.setup_newton_iterations,
            1,
            Self::MAX_NEWTON_ITERATIONS,
        )?;
        Ok(())
    }
}

impl Default for DesignSettings {
    /// The defaults of MATH.md §8 with the torus example's weights.
    fn default() -> Self {
        DesignSettings {
            weights: ObjectiveWeights::default(),
            target_joint_weight: Self::DEFAULT_TARGET_JOINT_WEIGHT,
            feature_multiplier: 1.0,
            attraction_weight: Self::DEFAULT_ATTRACTION_WEIGHT,
            attraction_joint_weight: Self::DEFAULT_ATTRACTION_JOINT_WEIGHT,
            min_flat_angle: None,
            min_area: None,
            soft_min_smoothing: Self::DEFAULT_SOFT_MIN_SMOOTHING,
            optimise_angle: true,
            angle_bounds: Self::DEFAULT_ANGLE_BOUNDS,
            symmetry: Symmetry::None,
            grad_tol: 1e-5,
            flat_grad_tol: 1e-7,
            newton_iterations: Self::DEFAULT_NEWTON_ITERATIONS,
            setup_newton_iterations: 1000,
            prediction: true,
        }
    }
}
