//! Reproduction of the reference deployments (VALIDATION.md §6) with timings against the
//! reference solver's runs on the same kind of machine (tests/data/peer_runs). Heavy: run with
//! `scripts/reproduce-deployments.sh` (release build, `--ignored`). dome02 is also checked in the
//! regular suite (`stages::deploy` tests and `tests/cli.rs`).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;

use cshell_batch::geom::align::aligned_deviation;
use cshell_batch::geom::mesh::{bbox_diagonal, TriMesh};
use cshell_batch::import::linkage::read_reference_linkage;
use cshell_batch::import::read_json;
use cshell_batch::solve::continuation::Prediction;
use cshell_batch::stages::deploy::{deploy, DeployOptions, RigidHandling};

fn data(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(p)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Deploys `model` three times, prints accuracy and timing, and checks the bounds:
/// joints within 0.3 % of the stored deployed joint bbox diagonal (after Kabsch), elastic energy
/// within 0.5 %.
fn reproduce(model: &str, attract: bool) {
    let flat = read_reference_linkage(&data(&format!("{model}/flat_initial.json.gz"))).unwrap();
    let stored =
        read_reference_linkage(&data(&format!("{model}/deployed_initial.json.gz"))).unwrap();
    let peer: serde_json::Value = read_json(&data(&format!("peer_runs/{model}.json.gz"))).unwrap();
    let mode = if attract { "AASAL" } else { "AAL" };
    let peer_time = peer["runs"][mode]["deployment_wall_time_s"]
        .as_f64()
        .unwrap();
    let peer_iters = peer["runs"][mode]["newton_iters_total"].as_u64().unwrap();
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
    let result = last.unwrap();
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
    let peer_per_step: Vec<String> = peer["runs"][mode]["newton_iters_per_step"]
        .as_array()
        .map(|a| a.iter().map(|v| v.to_string()).collect())
        .unwrap_or_default();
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
