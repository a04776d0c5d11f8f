//! Pipeline stages. Each takes typed inputs and returns typed results; none does file I/O or
//! prints. Progress is reported through `tracing` and the caller's callback.

pub mod cut;
pub mod deploy;
pub mod deviation;
pub mod flatten;
pub mod layout;
pub mod optimise;
pub mod stress;

#[cfg(test)]
mod tests {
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
            settle_through: Vec::new(),
            z_perturbation: 0.0,
            perturbation_seed: crate::stages::deploy::DeployOptions::DEFAULT_PERTURBATION_SEED,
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
            perturbation: None,
        };
        assert!(cont.validate().is_err());
    }
}
