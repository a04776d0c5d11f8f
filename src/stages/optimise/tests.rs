//! The optimise stage on dome02: the objective halved under the flat-angle bound, the
//! attraction schedule's stages, checkpoint/resume bit for bit, the branch checks and the SQP
//! method.
use super::design_problem_tests::dome02_inputs;
use super::*;

#[allow(clippy::too_many_arguments)]
fn run(
    schedule: &[f64],
    weights: Option<crate::design::optimise::ObjectiveWeights>,
    pgtol_relative: f64,
    max_iterations: usize,
    checkpoint_every: usize,
    epsilon: Option<f64>,
    resume: Option<OptimiseCheckpoint>,
    checkpoints: &mut Vec<OptimiseCheckpoint>,
) -> OptimiseResult {
    let mut d = dome02_inputs();
    d.settings.min_flat_angle = epsilon;
    if let Some(w) = weights {
        d.settings.weights = w;
    }
    let options = OptimiseOptions {
        settings: d.settings,
        optimiser: OptimiserOptions {
            max_iterations,
            pgtol_relative,
            ..OptimiserOptions::default()
        },
        checkpoint_every,
        attraction_schedule: schedule.to_vec(),
        ..OptimiseOptions::default()
    };
    let input = OptimiseInput {
        design: &d.design,
        spline: d.spline,
        flat: d.flat,
        deployed: d.deployed,
        target_angle: d.target_angle,
        target: d.target,
        check_intersections: true,
        redeploy: None,
    };
    optimise(
        input,
        &options,
        resume,
        &mut |c| checkpoints.push(c.clone()),
        &mut |r| {
            if r.iteration % 25 != 0 {
                return;
            }
            println!(
                "it {:4} J {:.6} E {:.5} T {:.5} ip {:.5} κ {:.5} fit {:.2}% ᾱ {:.5} αmin {:?} pg {:.2e} newton {} t {:.1}s",
                r.iteration,
                r.terms.objective,
                r.terms.energy_term,
                r.terms.target_term,
                r.terms.laplacian_term,
                r.terms.curvature_term,
                r.target_fit_percent,
                r.terms.average_angle,
                r.terms.flat_soft_min_angle,
                r.projected_gradient_norm,
                r.terms.deployed_newton_iterations,
                r.wall_time_s
            )
        },
    )
    .unwrap()
}

/// The default job's weights (the authors' tower examples' w_T and w_κ, MATH.md §8.10).
fn default_job_weights() -> crate::design::optimise::ObjectiveWeights {
    crate::design::optimise::ObjectiveWeights {
        target: 1e6,
        laplacian: 1e3,
        curvature: 1e-2,
        flat_energy: 0.0,
        rest_length: 0.0,
    }
}

/// dome02 with the default job's weights and a flat-angle bound ε = 0.3 rad (the initial
/// soft minimum is 0.357): J at least halves (measured 48.5 %, with the energy at 77.7 % and
/// the largest target deviation at 49.9 % of the initial), and the bound holds at the end.
#[test]
fn dome02_optimisation_halves_the_objective_and_keeps_the_flat_angle_bound() {
    let mut checkpoints = Vec::new();
    let result = run(
        &[],
        Some(default_job_weights()),
        1e-3,
        400,
        1000,
        Some(0.3),
        None,
        &mut checkpoints,
    );
    println!(
        "status {:?}, {} iterations, {} evaluations ({} failed), {:.1} s; Final Obj {:.1}%, Final En {:.1}%, Tgt Fit {:.1}%",
        result.status,
        result.iterations,
        result.evaluations,
        result.failed_evaluations,
        result.wall_time_s,
        result.final_objective_percent(),
        result.final_energy_percent(),
        result.target_fit_percent()
    );
    assert!(result.status.is_converged(), "{:?}", result.status);
    assert!(result.final_objective_percent() <= 50.0);
    assert!(result.target_fit_percent() < 60.0);
    let alpha_min = result.last().terms.flat_soft_min_angle.unwrap();
    assert!(alpha_min >= 0.3 - 1e-6, "soft-min flat angle {alpha_min}");
    assert!(checkpoints.is_empty());
}

/// An attraction schedule: its stages, its rows, and resumed runs from a checkpoint in
/// either stage repeating the uninterrupted run bit for bit.
#[test]
fn an_attraction_schedule_runs_its_stages_and_resumes_in_any_of_them() {
    let w = Some(default_job_weights());
    // dome02's working weight is 1e−4: a first stage pulled ten times harder.
    let schedule = [1e-3];
    let mut none = Vec::new();
    let full = run(&schedule, w, 1e-3, 6, 1000, Some(0.3), None, &mut none);
    assert_eq!(full.stages.len(), 2);
    assert_eq!(full.stages[0].0, 1e-3);
    assert_eq!(full.stages[1].0, 1e-4);
    // Row 0 is the initial design at the working weight, row 1 the first stage's start
    // (the same design settled under the stronger pull: closer to the target).
    assert_eq!(full.rows[0].iteration, 0);
    assert_eq!(full.rows[1].iteration, 0);
    assert!(full.rows[1].max_deviation < full.rows[0].max_deviation);
    assert!(full
        .rows
        .windows(2)
        .all(|r| r[0].iteration <= r[1].iteration));
    assert!(
        full.iterations > 6,
        "both stages iterate: {}",
        full.iterations
    );
    let mut checkpoints = Vec::new();
    let chunked = run(&schedule, w, 1e-3, 6, 4, Some(0.3), None, &mut checkpoints);
    assert!(checkpoints.iter().any(|c| c.stage == 0));
    assert!(checkpoints.iter().any(|c| c.stage == 1));
    let mut runs = vec![chunked];
    for stage in [0, 1] {
        let c = checkpoints.iter().find(|c| c.stage == stage).unwrap();
        let text = serde_json::to_string(c).unwrap();
        let restored: OptimiseCheckpoint = serde_json::from_str(&text).unwrap();
        let mut later = Vec::new();
        let resumed = run(
            &schedule,
            w,
            1e-3,
            6,
            4,
            Some(0.3),
            Some(restored),
            &mut later,
        );
        assert!(resumed.resumed);
        runs.push(resumed);
    }
    for r in &runs {
        assert_eq!(r.rows.len(), full.rows.len());
        for (a, b) in r.rows.iter().zip(&full.rows) {
            assert_eq!(a.iteration, b.iteration);
            assert_eq!(a.terms.objective.to_bits(), b.terms.objective.to_bits());
        }
        assert_eq!(r.design.q, full.design.q);
        assert_eq!(r.stages, full.stages);
        assert_eq!(r.evaluations, full.evaluations);
    }
}

/// A run cut into checkpointed chunks, and a run resumed from a checkpoint that went through
/// JSON (as a killed job's rerun reads it), repeat the uninterrupted run bit for bit.
#[test]
fn checkpointed_and_resumed_runs_repeat_the_uninterrupted_run() {
    let w = Some(default_job_weights());
    let mut none = Vec::new();
    let full = run(&[], w, 1e-3, 12, 1000, Some(0.3), None, &mut none);
    let mut checkpoints = Vec::new();
    let chunked = run(&[], w, 1e-3, 12, 5, Some(0.3), None, &mut checkpoints);
    assert_eq!(
        checkpoints.len(),
        2,
        "checkpoints after iterations 5 and 10"
    );
    let text = serde_json::to_string(&checkpoints[0]).unwrap();
    let restored: OptimiseCheckpoint = serde_json::from_str(&text).unwrap();
    assert_eq!(restored, checkpoints[0]);
    let mut later = Vec::new();
    let resumed = run(&[], w, 1e-3, 12, 5, Some(0.3), Some(restored), &mut later);
    assert!(resumed.resumed);
    for r in [&chunked, &resumed] {
        assert_eq!(r.rows.len(), full.rows.len());
        for (a, b) in r.rows.iter().zip(&full.rows) {
            assert_eq!(a.iteration, b.iteration);
            assert_eq!(a.terms.objective.to_bits(), b.terms.objective.to_bits());
            assert_eq!(a.max_deviation.to_bits(), b.max_deviation.to_bits());
        }
        assert_eq!(r.design.q, full.design.q);
        assert_eq!(r.target_angle.to_bits(), full.target_angle.to_bits());
        assert_eq!(r.status, full.status);
    }
}
#[test]
#[ignore]
fn dome02_weight_study() {
    use crate::design::optimise::ObjectiveWeights;
    for (t, ip, k) in [
        (1e5, 1e2, 9e-3),
        (1e5, 1e3, 9e-3),
        (1e6, 1e3, 1e-2),
        (3e4, 1e2, 1e-3),
    ] {
        let w = ObjectiveWeights {
            target: t,
            laplacian: ip,
            curvature: k,
            flat_energy: 0.0,
            rest_length: 0.0,
        };
        let mut c = Vec::new();
        let r = run(&[], Some(w), 1e-3, 400, 1000, Some(0.3), None, &mut c);
        println!(
            "STUDY w_T {t:e} w_ip {ip:e} w_k {k:e}: {:?} its {} evals {} ({} failed) {:.1}s Obj {:.1}% En {:.1}% Fit {:.1}% αmin {:?} ᾱ {:.4}",
            r.status, r.iterations, r.evaluations, r.failed_evaluations, r.wall_time_s,
            r.final_objective_percent(), r.final_energy_percent(), r.target_fit_percent(),
            r.last().terms.flat_soft_min_angle, r.target_angle
        );
    }
}

/// dome02's optimisation with the given method, branch policy and redeployment, otherwise as
/// [`run`] (the default job's weights, ε = 0.3, pgtol 1e−3).
fn run_with(
    tune: impl FnOnce(&mut OptimiseOptions),
    redeploy: Option<Box<Redeploy<'static>>>,
    resume: Option<OptimiseCheckpoint>,
    checkpoints: &mut Vec<OptimiseCheckpoint>,
) -> OptimiseResult {
    let mut d = dome02_inputs();
    d.settings.min_flat_angle = Some(0.3);
    d.settings.weights = default_job_weights();
    let mut options = OptimiseOptions {
        settings: d.settings,
        optimiser: OptimiserOptions {
            pgtol_relative: 1e-3,
            ..OptimiserOptions::default()
        },
        ..OptimiseOptions::default()
    };
    tune(&mut options);
    let input = OptimiseInput {
        design: &d.design,
        spline: d.spline,
        flat: d.flat,
        deployed: d.deployed,
        target_angle: d.target_angle,
        target: d.target,
        check_intersections: true,
        redeploy,
    };
    optimise(
        input,
        &options,
        resume,
        &mut |c| checkpoints.push(c.clone()),
        &mut |_| {},
    )
    .unwrap()
}

/// dome02's deployment from flat as its set-up deploys it (pinned at the central joint, 30
/// steps), for a design and target angle: a redeployment whose rigid placement differs from
/// the optimiser's attracted state, so that a branch check adopts it.
fn dome02_redeployment() -> Box<Redeploy<'static>> {
    use crate::design::spline_map::SplineMapOptions;
    use crate::stages::deploy::{deploy, linkage_from_design, DeployOptions};
    let material = crate::testing::dome02_material();
    // The design file's spline settings (dome02_inputs would deploy the design once more).
    let file = crate::import::cshell::read_cshell_design(&crate::testing::test_data(
        "dome02/cshell_initial.json.gz",
    ))
    .unwrap();
    let spline = SplineMapOptions {
        subdivision: file.subdivision,
        mult: file.mult,
    };
    Box::new(move |design: &PlanarDesign, angle: f64| {
        let flat = flat_design_from_planar(
            design.clone(),
            &LayoutOptions {
                spline,
                check_intersections: true,
            },
        )
        .map_err(|e| e.to_string())?;
        let linkage = linkage_from_design(&flat, &material).map_err(|e| e.to_string())?;
        let opts = DeployOptions::reference_pinned(angle, 30);
        deploy(linkage, &opts, &mut |_| {})
            .map(|r| r.linkage)
            .map_err(|e| e.to_string())
    })
}

/// Branch checks every 3 accepted iterates: each is recorded with its distance and energies,
/// an adoption (the pinned redeployment lies more than 1 % away) restarts the optimiser from
/// the adopted state, all runs together keep the iteration cap, the end is checked at most
/// [`branch::MAX_FINAL_CHECKS`] times, and a run resumed from a checkpoint taken after a check
/// repeats the uninterrupted one bit for bit.
#[test]
fn branch_checks_adopt_the_redeployed_state_and_resume_bit_for_bit() {
    let tune = |o: &mut OptimiseOptions| {
        o.branch = BranchPolicy::Guided;
        o.branch_every = 3;
        o.optimiser.max_iterations = 8;
        o.checkpoint_every = 2;
    };
    let mut checkpoints = Vec::new();
    let full = run_with(tune, Some(dome02_redeployment()), None, &mut checkpoints);
    assert!(!full.branch_syncs.is_empty());
    for s in &full.branch_syncs {
        let d = s.difference_percent.expect("dome02 redeploys");
        assert_eq!(s.adopted, d > REDEPLOYMENT_TOLERANCE_PERCENT, "{s:?}");
        assert!(s.redeployed_energy.unwrap() > 0.0 && s.tracked_energy > 0.0);
    }
    assert!(
        full.branch_syncs.iter().any(|s| s.adopted),
        "{:?}",
        full.branch_syncs
    );
    let final_checks = full
        .branch_syncs
        .iter()
        .filter(|s| s.iteration >= full.iterations.saturating_sub(8))
        .count();
    assert!(final_checks >= 1);
    assert!(full.iterations <= 8 + 8 * branch::MAX_FINAL_CHECKS);
    // Rows stay in order across the restarts.
    assert!(full
        .rows
        .windows(2)
        .all(|r| r[0].iteration <= r[1].iteration));
    let c = checkpoints
        .iter()
        .find(|c| !c.branch.syncs.is_empty())
        .expect("a checkpoint after a branch check")
        .clone();
    let text = serde_json::to_string(&c).unwrap();
    let restored: OptimiseCheckpoint = serde_json::from_str(&text).unwrap();
    let mut later = Vec::new();
    let resumed = run_with(
        tune,
        Some(dome02_redeployment()),
        Some(restored),
        &mut later,
    );
    assert!(resumed.resumed);
    assert_eq!(resumed.rows.len(), full.rows.len());
    for (a, b) in resumed.rows.iter().zip(&full.rows) {
        assert_eq!(a.iteration, b.iteration);
        assert_eq!(a.terms.objective.to_bits(), b.terms.objective.to_bits());
    }
    assert_eq!(resumed.branch_syncs, full.branch_syncs);
    assert_eq!(resumed.design.q, full.design.q);
}

/// A branch policy without a redeployment is refused, and so is the SQP with branch checks.
#[test]
fn a_branch_policy_needs_a_redeployment() {
    let mut d = dome02_inputs();
    d.settings.weights = default_job_weights();
    let options = OptimiseOptions {
        settings: d.settings,
        branch: BranchPolicy::Free,
        ..OptimiseOptions::default()
    };
    let input = OptimiseInput {
        design: &d.design,
        spline: d.spline,
        flat: d.flat,
        deployed: d.deployed,
        target_angle: d.target_angle,
        target: d.target,
        check_intersections: true,
        redeploy: None,
    };
    let e = optimise(input, &options, None, &mut |_| {}, &mut |_| {}).unwrap_err();
    assert!(e.to_string().contains("branch"), "{e}");
    let sqp = OptimiseOptions {
        method: OptimiseMethod::Sqp,
        ..options
    };
    let e = sqp.validate().unwrap_err();
    assert_eq!(
        e.option,
        if cfg!(feature = "sqp") {
            "branch"
        } else {
            "method"
        }
    );
}

/// The SQP method on dome02 with an attraction schedule: both stages run, J falls, the rows
/// are the accepted iterates in order and the counts add up.
#[cfg(feature = "sqp")]
#[test]
fn the_sqp_method_runs_every_stage_and_lowers_the_objective() {
    let mut none = Vec::new();
    let r = run_with(
        |o| {
            o.method = OptimiseMethod::Sqp;
            o.attraction_schedule = vec![1e-3];
            o.optimiser.max_iterations = 6;
        },
        None,
        None,
        &mut none,
    );
    assert_eq!(r.stages.len(), 2);
    assert!(
        r.final_objective_percent() < 100.0,
        "{}",
        r.final_objective_percent()
    );
    assert!(r.rows.len() >= 3);
    assert!(r.rows.windows(2).all(|w| w[0].iteration < w[1].iteration));
    assert!(r.iterations <= 12 && r.evaluations > r.iterations / 2);
    assert!(none.is_empty(), "the SQP writes no checkpoints");
}
