//! Range checks of stage options, shared by the stages (which check the options they are
//! given, so a library user or a sweep that builds options without a job file gets the same
//! checks) and the job manifest (which maps an [`OptionError`] onto the TOML key
//! `<section>.<option>`). Each option's default and range have this one home.

use thiserror::Error;

/// An option outside its valid range. `option` is the option's field name, which is also its
/// key in the job file's section.
#[derive(Clone, Debug, PartialEq, Error)]
#[error("invalid option {option}: {reason}")]
pub struct OptionError {
    pub option: &'static str,
    pub reason: String,
}

impl OptionError {
    pub fn new(option: &'static str, reason: impl Into<String>) -> Self {
        OptionError {
            option,
            reason: reason.into(),
        }
    }
}

/// `v` must be finite and positive.
pub fn positive(option: &'static str, v: f64) -> Result<f64, OptionError> {
    if !v.is_finite() {
        Err(OptionError::new(
            option,
            format!("expected a finite number, found {v}"),
        ))
    } else if v > 0.0 {
        Ok(v)
    } else {
        Err(OptionError::new(
            option,
            format!("expected a positive number, found {v}"),
        ))
    }
}

/// `v` must lie in `min..=max`.
pub fn count_in(
    option: &'static str,
    v: usize,
    min: usize,
    max: usize,
) -> Result<usize, OptionError> {
    if v < min || v > max {
        Err(OptionError::new(
            option,
            format!("expected an integer from {min} to {max}, found {v}"),
        ))
    } else {
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_match_the_manifest_wording() {
        assert_eq!(
            positive("grad_tol", -1.0).unwrap_err().reason,
            "expected a positive number, found -1"
        );
        assert_eq!(
            positive("grad_tol", f64::NAN).unwrap_err().reason,
            "expected a finite number, found NaN"
        );
        let e = count_in("steps", 0, 1, 100_000).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid option steps: expected an integer from 1 to 100000, found 0"
        );
        assert_eq!(count_in("steps", 5, 1, 10), Ok(5));
    }

    /// Library users get the same checks as job files: each stage refuses options out of
    /// range before doing any work, naming the option.
    #[test]
    fn stage_options_are_checked_where_they_are_used() {
        use crate::design::spline_map::SplineMapOptions;
        use crate::solve::continuation::{ContinuationOptions, Prediction};
        use crate::solve::NewtonOptions;
        use crate::stages::cut::{CutOptions, Nesting};
        use crate::stages::deploy::{DeployOptions, RigidHandling};
        use crate::stages::layout::LayoutOptions;

        let deploy = DeployOptions {
            target_angle: 1.0,
            steps: DeployOptions::DEFAULT_STEPS,
            rigid: RigidHandling::PinCentralJoint,
            grad_tol: DeployOptions::DEFAULT_GRAD_TOL,
            grad_tol_final: DeployOptions::DEFAULT_GRAD_TOL,
            newton_iters_per_step: DeployOptions::DEFAULT_NEWTON_ITERS_PER_STEP,
            newton_iters_final: DeployOptions::DEFAULT_NEWTON_ITERS_FINAL,
            prediction: Prediction::FirstOrder,
            pop_weight: None,
            stiffness: false,
        };
        assert_eq!(deploy.validate(), Ok(()));
        let bad = |d: DeployOptions| d.validate().unwrap_err().option;
        assert_eq!(
            bad(DeployOptions {
                steps: 0,
                ..deploy.clone()
            }),
            "steps"
        );
        assert_eq!(
            bad(DeployOptions {
                target_angle: 4.0,
                ..deploy.clone()
            }),
            "target_angle"
        );
        assert_eq!(
            bad(DeployOptions {
                grad_tol: f64::NAN,
                ..deploy.clone()
            }),
            "grad_tol"
        );
        let mesh = crate::geom::mesh::TriMesh::from_arrays(
            &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            &[[0, 1, 2]],
        )
        .unwrap();
        let attract = |weight: f64, joint_weight: f64| DeployOptions {
            rigid: RigidHandling::Attract {
                mesh: mesh.clone(),
                weight,
                targets: None,
                joint_weight,
            },
            ..deploy.clone()
        };
        assert_eq!(attract(1e-5, 0.0).validate(), Ok(()));
        assert_eq!(bad(attract(-1.0, 0.0)), "attraction_weight");
        assert_eq!(bad(attract(1e-5, 1.5)), "joint_weight");
        // A joint weight without target joints has nothing to attract to.
        assert_eq!(bad(attract(1e-5, 0.5)), "joint_weight");

        let cut = CutOptions {
            mm_per_unit: 10.0,
            beam_width: 10.0,
            joint_widening: CutOptions::DEFAULT_JOINT_WIDENING,
            hole_diameter: CutOptions::DEFAULT_HOLE_DIAMETER,
            sheet: CutOptions::DEFAULT_SHEET,
            margin: CutOptions::DEFAULT_MARGIN,
            spacing: CutOptions::DEFAULT_SPACING,
            label_height: 4.0,
            nesting: Nesting::Skyline,
        };
        assert_eq!(cut.validate(), Ok(()));
        let e = CutOptions {
            margin: 300.0,
            ..cut
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.option, "margin");
        assert_eq!(e.reason, "300 mm leaves no room on a 600 × 400 mm sheet");
        let e = CutOptions {
            joint_widening: 0.5,
            ..cut
        };
        assert_eq!(e.validate().unwrap_err().option, "joint_widening");
        assert_eq!(
            CutOptions {
                spacing: 0.0,
                ..cut
            }
            .validate()
            .unwrap_err()
            .option,
            "spacing"
        );

        let layout = |subdivision, mult| LayoutOptions {
            spline: SplineMapOptions { subdivision, mult },
            check_intersections: true,
        };
        assert_eq!(layout(10, 5).validate(), Ok(()));
        assert_eq!(layout(2, 5).validate().unwrap_err().option, "subdivision");
        assert_eq!(layout(10, 0).validate().unwrap_err().option, "mult");

        let newton = NewtonOptions::default();
        let cont = ContinuationOptions {
            steps: 0,
            step_newton: newton.clone(),
            final_newton: newton,
            prediction: Prediction::None,
            start_is_equilibrium: true,
        };
        assert!(cont.validate().is_err());
    }
}
