//! Settings of the design optimisation (docs/design/MATH.md §8.1–§8.5, §8.8, §8.10): the
//! objective weights, the target term, the weak attraction of the deployed state inside the
//! optimiser, the flat-angle constraint, the design variables and the re-solve settings.

use nalgebra::Vector3;

use crate::design::reduce::Symmetry;
use crate::geom::mesh::TriMesh;

/// Why settings were refused: the option's name and what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("option `{name}`: {message}")]
pub struct SettingsError {
    pub name: &'static str,
    pub message: String,
}

impl SettingsError {
    fn new(name: &'static str, message: impl Into<String>) -> Self {
        SettingsError {
            name,
            message: message.into(),
        }
    }
}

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

/// The target-fitting term `T` of the objective (MATH.md §6.1, §8.2): its own `ω_J`, `μ` and
/// feature joints, the target mesh and the target joint positions.
#[derive(Clone, Debug)]
pub struct TargetTerm {
    pub mesh: TriMesh,
    /// `x̂_j` for every joint.
    pub joints: Vec<Vector3<f64>>,
    /// `ω_J ∈ [0, 1]` (the authors' constructor default 0.1).
    pub joint_weight: f64,
    /// `μ ≥ 0`: multiplier of the feature joints.
    pub feature_multiplier: f64,
    /// Per joint: whether it is a feature joint.
    pub features: Vec<bool>,
}

/// Everything the design optimisation needs besides the design and its equilibria.
#[derive(Clone, Debug)]
pub struct DesignSettings {
    pub weights: ObjectiveWeights,
    pub target: TargetTerm,
    /// Weak attraction of the deployed state inside the optimiser: `w_a` (MATH.md §6.2, 1e−4).
    pub attraction_weight: f64,
    /// `ω_J` of that attraction (0.1).
    pub attraction_joint_weight: f64,
    /// Lower bound `ε` of the flat soft-minimum joint angle (rad); `None` = no constraint.
    pub min_flat_angle: Option<f64>,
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
    /// ᾱ_t stays inside (0, π) with a margin: a mean opening angle outside it is no scissor
    /// linkage, and the deploy stage refuses it (our choice; the reference bounds it by ±2π).
    pub const DEFAULT_ANGLE_BOUNDS: [f64; 2] = [0.05, std::f64::consts::PI - 0.05];

    /// Settings with the defaults of MATH.md §8 for the given weights and target term.
    pub fn new(weights: ObjectiveWeights, target: TargetTerm) -> Self {
        DesignSettings {
            weights,
            target,
            attraction_weight: Self::DEFAULT_ATTRACTION_WEIGHT,
            attraction_joint_weight: Self::DEFAULT_ATTRACTION_JOINT_WEIGHT,
            min_flat_angle: None,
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

    /// Whether the flat equilibrium must be tracked (constraint or `γ > 0`).
    pub fn needs_flat_state(&self) -> bool {
        self.min_flat_angle.is_some() || self.weights.flat_energy > 0.0
    }

    /// Checks every value against its range.
    pub fn validate(&self, num_joints: usize) -> Result<(), SettingsError> {
        let non_negative = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(SettingsError::new(
                    name,
                    format!("expected a finite number ≥ 0, found {v}"),
                ))
            }
        };
        let positive = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SettingsError::new(
                    name,
                    format!("expected a finite number > 0, found {v}"),
                ))
            }
        };
        let unit = |name: &'static str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(SettingsError::new(
                    name,
                    format!("expected a weight in [0, 1], found {v}"),
                ))
            }
        };
        let w = &self.weights;
        non_negative("w_T", w.target)?;
        non_negative("w_ip", w.laplacian)?;
        non_negative("w_kappa", w.curvature)?;
        unit("gamma", w.flat_energy)?;
        non_negative("w_rl", w.rest_length)?;
        unit("target_joint_weight", self.target.joint_weight)?;
        non_negative("feature_multiplier", self.target.feature_multiplier)?;
        if self.target.joints.len() != num_joints {
            return Err(SettingsError::new(
                "target_joints",
                format!(
                    "{} target joints for {num_joints} joints",
                    self.target.joints.len()
                ),
            ));
        }
        if self.target.features.len() != num_joints {
            return Err(SettingsError::new(
                "feature_joints",
                format!(
                    "{} feature flags for {num_joints} joints",
                    self.target.features.len()
                ),
            ));
        }
        if self.target.mesh.faces().is_empty() {
            return Err(SettingsError::new(
                "target surface",
                "the target mesh has no faces",
            ));
        }
        positive("attraction_weight", self.attraction_weight)?;
        unit("joint_weight", self.attraction_joint_weight)?;
        if let Some(e) = self.min_flat_angle {
            if !(e.is_finite() && e < std::f64::consts::PI) {
                return Err(SettingsError::new(
                    "epsilon",
                    format!("expected an angle below π (rad), found {e}"),
                ));
            }
        }
        positive("soft_min_smoothing", self.soft_min_smoothing)?;
        let [lo, hi] = self.angle_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(SettingsError::new(
                "angle_bounds",
                format!("expected finite bounds lo < hi, found [{lo}, {hi}]"),
            ));
        }
        positive("grad_tol", self.grad_tol)?;
        positive("flat_grad_tol", self.flat_grad_tol)?;
        if self.newton_iterations == 0 || self.setup_newton_iterations == 0 {
            return Err(SettingsError::new(
                "newton_iterations",
                "expected at least one Newton iteration per re-solve",
            ));
        }
        Ok(())
    }
}
