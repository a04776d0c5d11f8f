//! Reproduction of the reference deployments (VALIDATION.md §6) with timings against the
//! reference solver's runs re-measured on this host kind
//! (tests/data/peer_runs/timings-same-host.json), a profile of where our time goes, and a check
//! that the results are those of the recorded baseline (tests/data/deploy_baseline: joints and
//! energies within 1e−9 relative) and bit-identical with one and two threads. Heavy: run with
//! `scripts/reproduce-deployments.sh` (release build, `--ignored`). dome02 is also checked in the
//! regular suite (`stages::deploy` tests and `tests/cli.rs`).
//!
//! `WRITE_DEPLOY_BASELINE=1` rewrites the baseline from the current build instead of comparing
//! (`DEPLOY_BASELINE_SOURCE` names that build in the files). The stored one was written from
//! c736872, the last build before the work of issue 16, with only its timing instrumentation.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use cshell_batch::geom::align::aligned_deviation;
use cshell_batch::geom::mesh::{bbox_diagonal, TriMesh};
use cshell_batch::import::linkage::read_reference_linkage;
use cshell_batch::import::read_json;
use cshell_batch::solve::continuation::Prediction;
use cshell_batch::stages::deploy::{
    deploy, DeployOptions, DeployProfile, DeployResult, RigidHandling,
};

fn data(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(p)
}

/// The reference solver's deployment wall times and Newton iterations re-measured on this host
/// kind: the median of its runs of `model`.
fn same_host_reference(model: &str) -> (f64, u64, Vec<String>, String) {
    let t: serde_json::Value = read_json(&data("peer_runs/timings-same-host.json")).unwrap();
    let runs: Vec<&serde_json::Value> = t["runs"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["model"] == model)
        .collect();
    assert!(!runs.is_empty(), "no same-host reference run of {model}");
    let times: Vec<f64> = runs
        .iter()
        .map(|r| r["deploy_wall_s"].as_f64().unwrap())
        .collect();
    let iters = runs[0]["newton_iters_total"].as_u64().unwrap();
    let per_step = runs[0]["newton_iters_per_step"]
        .as_array()
        .map(|a| a.iter().map(|v| v.to_string()).collect())
        .unwrap_or_default();
    (
        median(times),
        iters,
        per_step,
        t["host"].as_str().unwrap_or("").to_string(),
    )
}

/// Median, the mean of the middle two for an even count.
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One line of the per-phase profile: milliseconds per Newton iteration of each phase of the
/// continuation, then the set-up and pre-solve in milliseconds.
fn print_profile(model: &str, result: &DeployResult) {
    let DeployProfile {
        setup,
        presolve,
        continuation: c,
    } = result.profile;
    let its = result.newton_iterations.max(1) as f64;
    let per_it = |d: std::time::Duration| d.as_secs_f64() * 1e3 / its;
    let n = &c.newton;
    let named = n.total + c.prediction + c.state_saves;
    let wall = std::time::Duration::from_secs_f64(result.wall_time_s);
    let outside = wall.saturating_sub(named);
    println!(
        "| {model} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.1} | {:.1} |",
        result.newton_iterations,
        per_it(wall),
        per_it(n.frame_updates),
        per_it(n.evaluation),
        per_it(n.assembly),
        per_it(n.factorisation),
        per_it(n.solve),
        per_it(n.line_search),
        per_it(n.norm_estimates + n.symbolic),
        per_it(c.prediction),
        per_it(c.state_saves),
        per_it(n.other() + outside),
        setup.as_secs_f64() * 1e3,
        presolve.total.as_secs_f64() * 1e3,
    );
}

/// Compares `result` with the recorded baseline of `model` (joints relative to their bounding-box
/// diagonal, energies relative), or writes the baseline with `WRITE_DEPLOY_BASELINE=1`.
fn check_baseline(model: &str, result: &DeployResult) {
    let path = data(&format!("deploy_baseline/{model}.json"));
    let per_step: Vec<usize> = result.steps.iter().map(|s| s.iterations).collect();
    if std::env::var_os("WRITE_DEPLOY_BASELINE").is_some() {
        let record = serde_json::json!({
            // Which build wrote it (e.g. the commit), from `DEPLOY_BASELINE_SOURCE`.
            "source": std::env::var("DEPLOY_BASELINE_SOURCE").unwrap_or_else(|_| "unrecorded".into()),
            "model": model,
            "joint_positions": result.joint_positions,
            "elastic_energy": result.elastic_energy.total(),
            "attraction_energy": result.attraction_energy,
            "newton_iterations_per_step": per_step,
        });
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, serde_json::to_string(&record).unwrap()).unwrap();
        println!("baseline {model}: written to {}", path.display());
        return;
    }
    let base: serde_json::Value = read_json(&path).unwrap();
    let joints: Vec<Vector3<f64>> = base["joint_positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let c: Vec<f64> = p
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            Vector3::new(c[0], c[1], c[2])
        })
        .collect();
    let diag = bbox_diagonal(&joints);
    let worst = result
        .joint_positions
        .iter()
        .zip(&joints)
        .map(|(a, b)| (Vector3::new(a[0], a[1], a[2]) - b).norm())
        .fold(0.0_f64, f64::max);
    let base_steps: Vec<usize> = base["newton_iterations_per_step"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let e0 = base["elastic_energy"].as_f64().unwrap();
    let a0 = base["attraction_energy"].as_f64().unwrap();
    let e = result.elastic_energy.total();
    let de = (e - e0).abs() / e0.abs();
    let da = (result.attraction_energy - a0).abs() / (e0.abs() + a0.abs());
    println!(
        "baseline {model}: joints {:.2e} of the bbox diagonal, elastic energy {de:.2e}, attraction {da:.2e} (relative); per-step iterations then: {}",
        worst / diag,
        base["newton_iterations_per_step"]
    );
    if std::env::var_os("DEPLOY_BASELINE_REPORT_ONLY").is_some() {
        return;
    }
    assert!(
        worst / diag < 1e-9,
        "{model}: joints moved by {:.2e} of the bbox diagonal",
        worst / diag
    );
    assert!(
        de < 1e-9 && da < 1e-9,
        "{model}: energies moved: {de:.2e}, {da:.2e}"
    );
    assert_eq!(
        per_step, base_steps,
        "{model}: Newton iterations per step differ from the baseline"
    );
}

/// Deploys `model` three times, prints accuracy and timing, and checks the bounds:
/// joints within 0.3 % of the stored deployed joint bbox diagonal (after Kabsch), elastic energy
/// within 0.5 %.
fn reproduce(model: &str, attract: bool) {
    let flat = read_reference_linkage(&data(&format!("{model}/flat_initial.json.gz"))).unwrap();
    let stored =
        read_reference_linkage(&data(&format!("{model}/deployed_initial.json.gz"))).unwrap();
    let (peer_time, peer_iters, peer_per_step, host) = same_host_reference(model);
    let target = stored
        .derived
        .as_ref()
        .unwrap()
        .average_actuated_joint_angle;
    let theirs: Vec<Vector3<f64>> = stored
        .joints
        .iter()
        .map(|j| Vector3::new(j.pos[0], j.pos[1], j.pos[2]))
        .collect();
    let rigid = if attract {
        // VALIDATION.md §6.1: w_a = 1e-5, ω_J = 0.5, μ = 1, the deployed file's target surface,
        // target joints = the stored deployed joints.
        RigidHandling::Attract {
            mesh: TriMesh::from_arrays(
                &stored.target_surface.vertices,
                &stored.target_surface.faces,
            )
            .unwrap(),
            weight: 1e-5,
            targets: Some(theirs.clone()),
            joint_weight: 0.5,
        }
    } else {
        RigidHandling::PinCentralJoint
    };
    let opts = DeployOptions {
        target_angle: target,
        steps: 30,
        rigid,
        grad_tol: 1e-5,
        grad_tol_final: 1e-5,
        newton_iters_per_step: 500,
        newton_iters_final: 1000,
        prediction: Prediction::FirstOrder,
        pop_weight: None,
        settle_through: Vec::new(),
        z_perturbation: 0.0,
        perturbation_seed: cshell_batch::stages::deploy::DeployOptions::DEFAULT_PERTURBATION_SEED,
        stiffness: false,
    };
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..3 {
        let linkage = flat.to_linkage().unwrap();
        // On a rayon worker, as the CLI runs a job: the deployment's parallel loops then do
        // not hand their work to the pool and sleep.
        let result = rayon::scope(|_| deploy(linkage, &opts, &mut |_| {})).unwrap();
        times.push(result.wall_time_s);
        last = Some(result);
    }
    // Once more with one thread: the result must be bit-identical.
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| deploy(flat.to_linkage().unwrap(), &opts, &mut |_| {}))
        .unwrap();
    let result = last.unwrap();
    let bits = |r: &DeployResult| -> Vec<u64> {
        r.joint_positions
            .iter()
            .flat_map(|p| p.iter().map(|v| v.to_bits()))
            .collect()
    };
    assert_eq!(
        bits(&single),
        bits(&result),
        "{model}: one and two threads differ"
    );
    assert_eq!(
        single.elastic_energy.total().to_bits(),
        result.elastic_energy.total().to_bits()
    );
    println!("{model}: one thread gives bit-identical joints and energy");
    check_baseline(model, &result);
    if !attract {
        // How far the state is from the exact equilibrium: a tight solve from it.
        use cshell_batch::linkage::problem::{LinkageProblem, SolveMode};
        use cshell_batch::solve::{NewtonOptions, NewtonSolver};
        let mut p = LinkageProblem::new(result.linkage.clone(), &[], None).unwrap();
        let fixed = p.fixed_vars(SolveMode::Pinned);
        let r = NewtonSolver::new()
            .solve(
                &mut p,
                &fixed,
                &NewtonOptions {
                    grad_tol: 1e-11,
                    ..NewtonOptions::default()
                },
            )
            .unwrap();
        let moved = p
            .linkage()
            .joint_positions()
            .iter()
            .zip(&result.joint_positions)
            .map(|(a, b)| (a - Vector3::new(b[0], b[1], b[2])).norm())
            .fold(0.0_f64, f64::max);
        println!(
            "{model}: final |g| {:.2e}; a solve to 1e-11 ({:?}, {} its) moves the joints by {:.2e} of the bbox diagonal and the energy by {:.2e} relative",
            result.final_gradient_norm,
            r.status,
            r.iterations,
            moved / bbox_diagonal(&theirs),
            (p.linkage().energy() - result.elastic_energy.total()).abs() / result.elastic_energy.total()
        );
    }
    println!("reference host: {host}");
    print_profile(model, &result);
    let ours: Vec<Vector3<f64>> = result
        .joint_positions
        .iter()
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .collect();
    let diag = bbox_diagonal(&theirs);
    let (max, rms) = aligned_deviation(&ours, &theirs).unwrap();
    let e_ref = stored.derived.as_ref().unwrap().elastic_energy.total;
    let e = result.elastic_energy.total();
    let t = median(times);
    let max_per_step = result.steps.iter().map(|s| s.iterations).max().unwrap_or(0);
    let per_step: Vec<String> = result
        .steps
        .iter()
        .map(|s| s.iterations.to_string())
        .collect();
    println!(
        "iterations per step {model}: ours {} | reference {}",
        per_step.join(" "),
        peer_per_step.join(" ")
    );
    println!(
        "| {model} | {} | {:.4} | {:.4} | {:.10} | {:.2e} | {} ({}) | {} | {:.3} | {:.2} | {:.1}× |",
        if attract { "attracted" } else { "pinned" },
        100.0 * max / diag,
        100.0 * rms / diag,
        e,
        (e - e_ref).abs() / e_ref,
        result.newton_iterations,
        max_per_step,
        peer_iters,
        t,
        peer_time,
        peer_time / t
    );
    assert!(
        max / diag < 0.003,
        "{model}: joints deviate by {:.4}%",
        100.0 * max / diag
    );
    assert!(
        (e - e_ref).abs() / e_ref < 0.005,
        "{model}: energy {e} vs {e_ref}"
    );
}

#[test]
#[ignore = "heavy: scripts/reproduce-deployments.sh"]
fn dome02_pinned() {
    reproduce("dome02", false);
}

#[test]
#[ignore = "heavy: scripts/reproduce-deployments.sh"]
fn shell02_pinned() {
    reproduce("shell02", false);
}

#[test]
#[ignore = "heavy: scripts/reproduce-deployments.sh"]
fn flower01_pinned() {
    reproduce("flower01", false);
}

#[test]
#[ignore = "heavy: scripts/reproduce-deployments.sh"]
fn torus_symmetric_attracted() {
    reproduce("torus_symmetric", true);
}
