//! Robustness of long unattended runs: killed batches, thread-count independence, time limits
//! and a flat pre-solve that stops at its cap.

mod common;
use common::*;

/// deployed.json does not depend on the number of threads: the assembly reduces in a fixed
/// order. Everything but the measured wall time must be bit-identical.
#[test]
fn deployment_is_identical_for_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let mut outputs = Vec::new();
    for threads in ["1", "2"] {
        let out = tmp.path().join(format!("r{threads}"));
        let o = Command::new(BIN)
            .args([
                "run",
                "jobs/reference/dome02-deploy.toml",
                "--out",
                out.to_str().unwrap(),
            ])
            .current_dir(ROOT)
            .env("RUST_LOG", "warn")
            .env("RAYON_NUM_THREADS", threads)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let mut v: serde_json::Value = serde_json::from_slice(
            &std::fs::read(out.join("dome02-deploy/deployed.json")).unwrap(),
        )
        .unwrap();
        v.as_object_mut().unwrap().remove("wall_time_s");
        outputs.push(serde_json::to_string(&v).unwrap());
    }
    assert!(
        outputs[0] == outputs[1],
        "deployed.json differs between 1 and 2 threads"
    );
}

/// A batch killed (SIGKILL) in the middle of a design optimisation, then run again: the job
/// that had finished is skipped, the killed one leaves no results folder but its staging
/// folder, which the rerun removes (its process is provably gone), and the optimisation resumes
/// from its checkpoint to the uninterrupted run's result: the same rows in optimisation.csv
/// (wall times aside) and the same optimised design.
#[test]
fn a_killed_batch_skips_finished_jobs_clears_its_staging_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let job = tmp.path().join("resume.toml");
    std::fs::write(
        &job,
        format!(
            "name = \"resume\"\n[material]\nyoung_modulus = 2100.0\npoisson_ratio = 0.35\ncross_section = {{ shape = \"rectangle\", width = 1.0, thickness = 0.2 }}\n[layout]\nsource = \"curves\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.3603544683194604\nrigid = \"attract\"\nattraction_weight = 1e-4\njoint_weight = 0.1\n[optimise]\nw_T = 1e6\nw_ip = 1e3\nw_kappa = 1e-2\nepsilon = 0.3\nmax_iterations = 40\ncheckpoint_every = 5\n[output]\nmeshes = false\nplots = false\nreport = false\n",
            data("dome02/cshell_initial.json.gz")
        ),
    )
    .unwrap();
    let whole = tmp.path().join("whole");
    let o = run(
        &[
            "run",
            job.to_str().unwrap(),
            "--out",
            whole.to_str().unwrap(),
        ],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "stderr: {}", stderr(&o));

    // A quick job that sorts before the optimisation: it has finished when the kill comes.
    let first = tmp.path().join("first.toml");
    std::fs::write(
        &first,
        format!("name = \"a-first\"\n{MATERIAL}{INLINE_LAYOUT}[output]\nmeshes = false\nplots = false\nreport = false\n"),
    )
    .unwrap();
    let killed = tmp.path().join("killed");
    let batch = [
        "run",
        first.to_str().unwrap(),
        job.to_str().unwrap(),
        "--out",
        killed.to_str().unwrap(),
    ];
    let mut child = Command::new(bin())
        .args(batch)
        .current_dir(ROOT)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let checkpoint = killed.join("resume.optimise-checkpoint.json");
    let started = std::time::Instant::now();
    let mut seen = false;
    while started.elapsed() < std::time::Duration::from_secs(300) {
        if let Ok(text) = std::fs::read(&checkpoint) {
            let v: serde_json::Value = serde_json::from_slice(&text).unwrap();
            if v["checkpoint"]["optimiser"]["iterations"].as_u64().unwrap() >= 10 {
                seen = true;
                break;
            }
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the job ended before a checkpoint"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(seen, "no checkpoint after 10 iterations");
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(
        !killed.join("resume").exists(),
        "a killed job leaves no results"
    );
    assert!(killed.join("a-first/metrics.json").is_file());
    let staging = |dir: &Path| -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .filter(|n| n.starts_with(".resume.partial-"))
            .collect()
    };
    assert_eq!(staging(&killed).len(), 1, "the killed job's staging folder");

    let o = run(&batch, Path::new(ROOT));
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    assert!(
        stdout(&o).contains("a-first") && stdout(&o).contains("skipped"),
        "the finished job is skipped: {}",
        stdout(&o)
    );
    assert!(
        staging(&killed).is_empty(),
        "the stale staging folder is removed"
    );
    assert!(
        !checkpoint.exists(),
        "the finished job removes its checkpoint"
    );
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(killed.join("resume").join("metrics.json")).unwrap())
            .unwrap();
    assert_eq!(metrics["optimisation"]["resumed"], true);
    let without_time = |dir: &Path| -> Vec<String> {
        std::fs::read_to_string(dir.join("optimisation.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_eq!(
        without_time(&killed.join("resume")),
        without_time(&whole.join("resume"))
    );
    let design = |dir: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.join("optimised_design.json")).unwrap()).unwrap()
    };
    assert_eq!(
        design(&killed.join("resume")),
        design(&whole.join("resume"))
    );
    // The deployed states too (the optimiser's, and the optimised design deployed again).
    for file in [
        "deployed.json",
        "redeployed.json",
        "free_redeployed.json",
        "initial_deployed.json",
    ] {
        assert!(
            computed(&killed.join("resume").join(file))
                == computed(&whole.join("resume").join(file)),
            "{file} differs from the uninterrupted run's"
        );
    }
}

/// Runs `args` with `RAYON_NUM_THREADS` set, expecting success.
fn run_with_threads(args: &[&str], threads: &str) {
    let o = Command::new(bin())
        .args(args)
        .current_dir(ROOT)
        .env("RUST_LOG", "warn")
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .unwrap();
    assert!(o.status.success(), "{threads} threads: {}", stderr(&o));
}

/// A JSON result with the measured times taken out (every key ending in `_s`, as `compare`
/// has it: wall times, the stages' start times, the optimiser's per-phase times; milliseconds
/// per evaluation, and the machine record), so that only computed figures are compared.
fn computed(path: &Path) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(map) => {
                map.retain(|k, _| {
                    !k.ends_with("_s") && !["machine", "ms_per_evaluation"].contains(&k.as_str())
                });
                map.values_mut().for_each(strip);
            }
            serde_json::Value::Array(items) => items.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    strip(&mut v);
    v
}

/// The design optimisation and the planarisation give bit-identical results on one and on two
/// threads, as the deployment does: every parallel reduction runs in a fixed order.
#[test]
fn optimise_and_flatten_are_identical_for_one_and_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let optimise = tmp.path().join("opt.toml");
    std::fs::write(
        &optimise,
        format!(
            "name = \"opt\"\n{MATERIAL}[layout]\nsource = \"curves\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.3603544683194604\nrigid = \"attract\"\nattraction_weight = 1e-4\njoint_weight = 0.1\n[optimise]\nw_T = 1e6\nw_ip = 1e3\nw_kappa = 1e-2\nepsilon = 0.3\nmax_iterations = 8\n[output]\nmeshes = false\nplots = false\nreport = false\n",
            data("dome02/cshell_initial.json.gz")
        ),
    )
    .unwrap();
    let flatten = tmp.path().join("fl.toml");
    std::fs::write(
        &flatten,
        format!(
            "name = \"fl\"\n{MATERIAL}{FLATTEN_LAYOUT}max_iterations = 150\n{SMALL_SURFACE}\n[output]\nmeshes = false\nplots = false\nreport = false\n"
        ),
    )
    .unwrap();
    let mut results = Vec::new();
    for threads in ["1", "2"] {
        let out = tmp.path().join(format!("r{threads}"));
        let args = [
            "run",
            optimise.to_str().unwrap(),
            flatten.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        run_with_threads(&args, threads);
        // The last column of both CSVs is a wall time.
        let strip_last_column = |file: &str| -> Vec<String> {
            std::fs::read_to_string(out.join(file))
                .unwrap()
                .lines()
                .map(|l| l.rsplit_once(',').map_or(l, |(head, _)| head).to_string())
                .collect()
        };
        results.push((
            computed(&out.join("opt/metrics.json")),
            computed(&out.join("opt/optimised_design.json")),
            computed(&out.join("opt/deployed.json")),
            strip_last_column("opt/optimisation.csv"),
            computed(&out.join("fl/metrics.json")),
            computed(&out.join("fl/planarised.json")),
            strip_last_column("fl/flatten.csv"),
        ));
    }
    let (one, two) = (&results[0], &results[1]);
    assert!(one.0 == two.0, "optimise: metrics.json differs");
    assert!(one.1 == two.1, "optimise: optimised_design.json differs");
    assert!(one.2 == two.2, "optimise: deployed.json differs");
    assert_eq!(one.3, two.3, "optimise: optimisation.csv differs");
    assert!(one.4 == two.4, "flatten: metrics.json differs");
    assert!(one.5 == two.5, "flatten: planarised.json differs");
    assert_eq!(one.6, two.6, "flatten: flatten.csv differs");
}

/// A job for the pre-solve case: the authors' dome02 flat state attracted to its stored
/// deployed joints, with `extra` deploy keys.
fn attracted_dome02(name: &str, extra: &str) -> String {
    format!(
        "name = \"{name}\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.3603544683194606\nsteps = 30\nrigid = \"attract\"\nattraction_weight = 1e-5\ntarget_joints = \"{}\"\ngrad_tol = 1e-5\n{extra}[output]\nmeshes = false\nplots = false\nreport = false\n",
        data("dome02/flat_initial.json.gz"),
        data("dome02/deployed_initial.json.gz"),
    )
}

/// Issue 15, item 1: the attracted flat pre-solve of dome02 takes 85 Newton iterations; capped
/// at 40 it stops short of its tolerance. That stop is only a warning (in deployed.json and
/// metrics.json): the opening steps go on from where it stopped (the first one with a second
/// round of its cap) and reach the same deployed state as the uncapped run.
#[test]
fn a_flat_presolve_stopped_at_its_cap_is_a_starting_guess() {
    let tmp = tempfile::tempdir().unwrap();
    let capped = tmp.path().join("capped.toml");
    let plain = tmp.path().join("plain.toml");
    std::fs::write(
        &capped,
        attracted_dome02("capped", "newton_iters_per_step = 40\n"),
    )
    .unwrap();
    std::fs::write(&plain, attracted_dome02("plain", "")).unwrap();
    let out = tmp.path().join("r");
    let o = run(
        &[
            "run",
            capped.to_str().unwrap(),
            plain.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let json = |p: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join(p)).unwrap()).unwrap()
    };
    let (c, p) = (json("capped/deployed.json"), json("plain/deployed.json"));
    assert_eq!(c["flat_presolve_iterations"], 40);
    let warning = c["presolve_warning"].as_str().expect("a pre-solve warning");
    assert!(
        warning.starts_with("flat pre-solve stopped at its cap after 40 Newton iterations"),
        "{warning}"
    );
    assert!(p.get("presolve_warning").is_none());
    let warnings = json("capped/metrics.json")["warnings"].clone();
    assert_eq!(
        warnings,
        serde_json::json!([format!("deployment: {warning}")])
    );
    assert!(json("plain/metrics.json").get("warnings").is_none());
    let csv = std::fs::read_to_string(out.join("capped/deployment.csv")).unwrap();
    // Step 1 went on from where the pre-solve stopped, past one round of its cap.
    let first_step: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert!(
        first_step[4].parse::<usize>().unwrap() > 40,
        "step 1: {csv}"
    );
    // The same equilibrium: joints within 1e-8 of the bounding-box diagonal.
    let joints = |v: &serde_json::Value| -> Vec<[f64; 3]> {
        serde_json::from_value(v["joint_positions"].clone()).unwrap()
    };
    let (a, b) = (joints(&c), joints(&p));
    let mut lo = [f64::MAX; 3];
    let mut hi = [f64::MIN; 3];
    for q in &b {
        for k in 0..3 {
            lo[k] = lo[k].min(q[k]);
            hi[k] = hi[k].max(q[k]);
        }
    }
    let diagonal = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    let largest = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (0..3).map(|k| (x[k] - y[k]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(largest < 1e-8 * diagonal, "{largest} of {diagonal}");
}

/// `--timeout`: a job past its limit fails with one clear line (the limit and what it was
/// doing), a `timed_out` status record and no results; the other jobs of the batch run. A limit
/// that is not a positive number is refused.
#[test]
fn a_job_past_its_timeout_fails_without_results() {
    let tmp = tempfile::tempdir().unwrap();
    // 300 steps: far longer than the limit (~50 s here), so the limit is reached however fast
    // the machine; the quick job takes milliseconds, far below it.
    let slow = tmp.path().join("slow.toml");
    std::fs::write(
        &slow,
        attracted_dome02("slow", "").replace("steps = 30", "steps = 300"),
    )
    .unwrap();
    let quick = tmp.path().join("quick.toml");
    std::fs::write(
        &quick,
        format!("name = \"quick\"\n{MATERIAL}{INLINE_LAYOUT}[output]\nmeshes = false\nplots = false\nreport = false\n"),
    )
    .unwrap();
    let out = tmp.path().join("r");
    let o = run(
        &[
            "run",
            slow.to_str().unwrap(),
            quick.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--timeout",
            "2",
        ],
        tmp.path(),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].contains("slow.toml")
            && lines[0]
                .contains("job `slow` exceeded the wall-time limit of 2 s (--timeout) during ")
            && lines[0].ends_with("; no results written"),
        "{}",
        lines[0]
    );
    let status: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("slow.status.json")).unwrap()).unwrap();
    assert_eq!(status["failure"]["kind"], "timed_out");
    assert!(out.join("slow.error.log").is_file());
    assert!(out.join("quick/metrics.json").is_file());
    let mut left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    left.sort();
    assert_eq!(left, ["quick", "slow.error.log", "slow.status.json"]);

    for bad in ["0", "-3", "soon", "inf"] {
        let o = run(
            &["run", quick.to_str().unwrap(), &format!("--timeout={bad}")],
            tmp.path(),
        );
        assert_eq!(o.status.code(), Some(2), "--timeout {bad}");
        assert!(
            stderr(&o).contains("expected a number of seconds above 0"),
            "--timeout {bad}: {}",
            stderr(&o)
        );
    }
}
