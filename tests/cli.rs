//! End-to-end tests of the `cshell-batch` binary: the README's default job, each layout and
//! stage end to end, sweeps, `--set`, and batches with a failing job (malformed input is in
//! tests/malformed.rs, killed and timed-out runs in tests/robustness.rs).

mod common;
use common::*;

#[test]
fn readme_commands_are_the_tested_ones() {
    let readme = std::fs::read_to_string(format!("{ROOT}/README.md")).expect("README.md exists");
    assert!(
        readme.contains("cargo run --release -- run jobs/dome02.toml"),
        "README must give the main-job command"
    );
    assert!(
        readme.contains("cargo test"),
        "README must give the test command"
    );
    let ci = std::fs::read_to_string(format!("{ROOT}/.ci/run")).expect(".ci/run exists");
    assert!(
        ci.contains("cargo test"),
        ".ci/run runs the README's test command"
    );
}

#[test]
fn default_job_runs_and_writes_complete_results() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("results");
    let o = run(
        &["run", "jobs/dome02.toml", "--out", out.to_str().unwrap()],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let dir = out.join("dome02");
    for f in [
        "job.toml",
        "flat.json",
        "deployed.json",
        "initial_flat.json",
        "initial_deployed.json",
        "initial_deployment.csv",
        "redeployed.json",
        "redeployment.csv",
        "free_redeployed.json",
        "free_redeployment.csv",
        "optimisation.csv",
        "optimised_design.json",
        "plot_optimisation.svg",
        "stress.json",
        "beams_flat.ply",
        "beams_flat.obj",
        "beams_deployed.ply",
        "beams_deployed.obj",
        "centerlines_flat.obj",
        "centerlines_deployed.obj",
        "stiffness_mode.ply",
        "target_surface.ply",
        "metrics.json",
        "metrics.md",
        "metrics.csv",
        "plot_deployment.svg",
        "plot_target_deviation.svg",
        "plot_von_mises.svg",
        "report.html",
        "log.txt",
        "view_deployed_stress.svg",
        "view_deployed_deviation.svg",
        "view_flat.svg",
        "view_optimisation_stress.svg",
        "view_optimisation_deviation.svg",
        "beams_deployed.glb",
        "beams_initial_deployed.glb",
        "beams_flat.glb",
        "viewer_models.js",
        "viewer/three.min.js",
        "viewer/GLTFLoader.js",
        "viewer/OrbitControls.js",
        "viewer/LICENSE-three.txt",
        "viewer/cshell-viewer.js",
    ] {
        assert!(dir.join(f).is_file(), "missing {f}");
    }
    // The beam meshes read back with an independent PLY parser: 96 segments × 11 centreline
    // vertices × 4 rectangle corners, 84 triangles per segment (10 edges × 8 + 2 caps × 2).
    for state in ["flat", "deployed"] {
        use ply_rs::parser::Parser;
        use ply_rs::ply::DefaultElement;
        let mut f = std::fs::File::open(dir.join(format!("beams_{state}.ply"))).unwrap();
        let ply = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
        assert_eq!(ply.payload["vertex"].len(), 96 * 11 * 4);
        assert_eq!(ply.payload["face"].len(), 96 * 84);
        let props: Vec<&String> = ply.header.elements["vertex"].properties.keys().collect();
        let mut want = vec!["x", "y", "z", "von_mises", "rod_id", "family"];
        if state == "deployed" {
            want.push("target_distance");
        }
        assert_eq!(props, want);
        // The glTF model of the state: the same beams (plus the target surface when deployed).
        let bytes = std::fs::read(dir.join(format!("beams_{state}.glb"))).unwrap();
        let glb = gltf::Glb::from_slice(&bytes).unwrap();
        let doc = gltf::json::Root::from_slice(&glb.json).unwrap();
        let beams = &doc.meshes[0].primitives[0];
        let count = |i: gltf::json::Index<gltf::json::Accessor>| doc.accessors[i.value()].count.0;
        assert_eq!(count(beams.indices.unwrap()), 3 * 96 * 84);
        assert!(beams.attributes.values().all(|&a| count(a) == 96 * 11 * 4));
        assert_eq!(doc.meshes.len(), if state == "deployed" { 2 } else { 1 });
    }
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).unwrap()).unwrap();
    // The default job optimises its design, so it keeps the design's rest state (reference
    // mode): the flat C-shell carries only the small stresses of the reference rest lengths
    // (measured 2.1e-3 of the deployed maximum for the optimised design; clean mode's exactly
    // stress-free flat state is tested in stages::stress).
    let flat_max = metrics["von_mises"]["flat"]["max"].as_f64().unwrap();
    let deployed_max = metrics["von_mises"]["deployed"]["max"].as_f64().unwrap();
    assert!(
        deployed_max > 1.0 && flat_max <= 5e-3 * deployed_max,
        "{flat_max} vs {deployed_max}"
    );
    // The design optimisation (issue 11): J at least halves, the flat-angle bound (0.3 rad)
    // holds, the Table-1 columns are filled, the re-deployment from flat lands on the
    // optimiser's state.
    let obj = metrics["final_objective_percent"].as_f64().unwrap();
    assert!(obj <= 50.0, "Final Obj. {obj} %");
    assert!(metrics["target_fit_percent"].as_f64().unwrap() < 60.0);
    assert!(metrics["final_energy_percent"].as_f64().unwrap() < 100.0);
    assert!(metrics["opt_time_s"].as_f64().unwrap() > 0.0);
    let opt = &metrics["optimisation"];
    assert_eq!(opt["converged"], true, "{opt}");
    assert!(opt["final_flat_soft_min_angle"].as_f64().unwrap() >= 0.3 - 1e-6);
    assert!(opt["redeployment_difference_percent"].as_f64().unwrap() < 1.0);
    // The initial deployment attracts onto the target joints the design file stores (the
    // authors' ω_J = 0.1 setting): it lands on the authors' stored deployed state (measured
    // 1.4e-7 of the bounding-box diagonal, no alignment) and needs no more Newton iterations than
    // the redeployment (measured 120 against 288; 991 without those targets, when rigid sliding
    // along the faceted target was held by the facets alone).
    let initial: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("initial_deployed.json")).unwrap()).unwrap();
    let stored = cshell_batch::import::linkage::read_reference_linkage(Path::new(&format!(
        "{ROOT}/tests/data/dome02/deployed_initial.json.gz"
    )))
    .unwrap();
    let ours: Vec<[f64; 3]> = serde_json::from_value(initial["joint_positions"].clone()).unwrap();
    let theirs: Vec<[f64; 3]> = stored.joints.iter().map(|j| j.pos).collect();
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &theirs {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let diagonal = (0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f64>().sqrt();
    let farthest = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(farthest <= 1e-6 * diagonal, "{farthest} of {diagonal}");
    let redeployed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("redeployed.json")).unwrap()).unwrap();
    let its = |v: &serde_json::Value| v["newton_iterations"].as_u64().unwrap();
    assert!(
        its(&initial) <= its(&redeployed),
        "{} against {}",
        its(&initial),
        its(&redeployed)
    );
    let csv = std::fs::read_to_string(dir.join("optimisation.csv")).unwrap();
    let rows = csv.lines().count() - 1;
    assert_eq!(rows, opt["iterations"].as_u64().unwrap() as usize + 1);
    // The optimised design is a curves file that a later job loads.
    let later = tmp.path().join("later.toml");
    std::fs::write(
        &later,
        format!(
            "name = \"later\"\n[material]\nyoung_modulus = 2100.0\npoisson_ratio = 0.35\ncross_section = {{ shape = \"rectangle\", width = 1.0, thickness = 0.2 }}\n[layout]\nsource = \"curves\"\npath = \"{}\"\n",
            dir.join("optimised_design.json").display()
        ),
    )
    .unwrap();
    let later_out = tmp.path().join("later-results");
    let o_later = run(
        &[
            "run",
            later.to_str().unwrap(),
            "--out",
            later_out.to_str().unwrap(),
        ],
        Path::new(ROOT),
    );
    assert!(o_later.status.success(), "stderr: {}", stderr(&o_later));
    let later_flat: serde_json::Value =
        serde_json::from_slice(&std::fs::read(later_out.join("later").join("flat.json")).unwrap())
            .unwrap();
    let optimised_flat: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("flat.json")).unwrap()).unwrap();
    assert_eq!(later_flat["q"], optimised_flat["q"]);
    check_cut_sheets(&dir, &metrics);
    // The plots are SVG; the report shows them and links only to files that exist.
    for plot in [
        "plot_deployment",
        "plot_optimisation",
        "plot_target_deviation",
        "plot_von_mises",
        "view_deployed_stress",
        "view_deployed_deviation",
        "view_flat",
        "view_optimisation_stress",
        "view_optimisation_deviation",
    ] {
        let text = std::fs::read_to_string(dir.join(format!("{plot}.svg"))).unwrap();
        roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{plot}: {e}"));
    }
    let report = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let links: Vec<&str> = report
        .split("href=\"")
        .chain(report.split("src=\"").skip(1))
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    for needed in [
        "plot_deployment.svg",
        "stress.json",
        "cut_sheet_01.svg",
        "metrics.json",
        "view_deployed_stress.svg",
        "view_optimisation_deviation.svg",
        "viewer_models.js",
        "viewer/three.min.js",
    ] {
        assert!(
            links.contains(&needed),
            "report.html does not link {needed}"
        );
    }
    for link in &links {
        assert!(
            dir.join(link).is_file(),
            "report.html links the missing {link}"
        );
    }
    assert!(report.contains("<td>dome02</td><td>56</td><td>16</td><td>304</td>"));
    // The stage table adds up: the optimise stage's parts (the initial deployment, holding
    // Sim. Time, and the optimisation, holding Opt. Time) within it, the stages within the
    // job's wall time.
    let stages = metrics["stages"].as_object().unwrap();
    let optimise = &stages["optimise"];
    let parts = optimise["parts"].as_array().unwrap();
    let part = |name: &str| {
        parts
            .iter()
            .find(|p| p["name"] == name)
            .unwrap_or_else(|| panic!("no part {name}: {parts:?}"))["wall_time_s"]
            .as_f64()
            .unwrap()
    };
    assert!(part("initial deployment") >= metrics["sim_time_s"].as_f64().unwrap());
    assert!(part("optimisation") >= metrics["opt_time_s"].as_f64().unwrap());
    let parts_sum: f64 = parts
        .iter()
        .map(|p| p["wall_time_s"].as_f64().unwrap())
        .sum();
    assert!(parts_sum <= optimise["wall_time_s"].as_f64().unwrap());
    let stages_sum: f64 = stages
        .values()
        .map(|s| s["wall_time_s"].as_f64().unwrap())
        .sum();
    assert!(stages_sum <= metrics["wall_time_s"].as_f64().unwrap());
    assert!(report.contains("the job's wall time"));
    // dome02 deploys as a bowl in its coordinates (its rim above its middle): the views and
    // the 3D viewer show it standing on its rim, as the shell stands.
    let models = std::fs::read_to_string(dir.join("viewer_models.js")).unwrap();
    assert!(
        models.contains("\"turnedOver\":true"),
        "dome02 is not turned over"
    );
    // The cut sheets are shown as thumbnails, and the key numbers in plain words.
    assert!(report.contains("<h2>Cut sheets</h2>"));
    assert!(report.contains("<img src=\"cut_sheet_01.svg\""));
    assert!(report.contains("Tgt. Fit. = the largest distance"));
    assert_eq!(metrics["num_joints"], 56);
    assert_eq!(metrics["num_rods"], 16);
    assert_eq!(metrics["num_segments"], 96);
    assert_eq!(metrics["n_q"], 304);
    assert_eq!(metrics["complete"], true);
    // Nothing but the results folder is left behind (no staging folders, no checkpoint).
    let entries: Vec<_> = std::fs::read_dir(&out).unwrap().collect();
    assert_eq!(entries.len(), 1, "{entries:?}");
    assert!(stdout(&o).contains("dome02"));

    // A second run skips the job: the results are complete and nothing changed.
    let o2 = run(
        &["run", "jobs/dome02.toml", "--out", out.to_str().unwrap()],
        Path::new(ROOT),
    );
    assert!(o2.status.success());
    assert!(stdout(&o2).contains("skipped"), "{}", stdout(&o2));
    // --force reruns it.
    let o3 = run(
        &[
            "run",
            "jobs/dome02.toml",
            "--out",
            out.to_str().unwrap(),
            "--force",
        ],
        Path::new(ROOT),
    );
    assert!(o3.status.success());
    assert!(stdout(&o3).contains("done"), "{}", stdout(&o3));

    // `table` assembles the Table-1 columns from the results folder.
    let csv = tmp.path().join("table.csv");
    let t = run(
        &[
            "table",
            out.to_str().unwrap(),
            "--csv",
            csv.to_str().unwrap(),
        ],
        Path::new(ROOT),
    );
    assert!(t.status.success(), "{}", stderr(&t));
    let md = stdout(&t);
    let lines: Vec<&str> = md.lines().collect();
    for column in [
        "Model",
        "#J",
        "#R",
        "n_q",
        "Sim. Time",
        "Opt. Time",
        "Tgt. Fit. (%)",
        "Final En. (%)",
        "Final Obj. (%)",
        "max σ_vM",
        "median σ_vM",
        "Tgt. dev. mean (%)",
        "Tgt. dev. max (%)",
    ] {
        assert!(
            lines[0].contains(&format!("| {column} |")),
            "{column}: {}",
            lines[0]
        );
    }
    let row: Vec<&str> = lines[2].split('|').map(str::trim).collect();
    assert_eq!(&row[1..5], ["dome02", "56", "16", "304"]);
    // The default job optimises: Opt. Time, Tgt. Fit., Final En. and Final Obj. are filled.
    assert!(
        row[6].ends_with(" s") || row[6].contains(':'),
        "Opt. Time {}",
        row[6]
    );
    for (column, value) in ["Tgt. Fit.", "Final En.", "Final Obj."]
        .iter()
        .zip(&row[7..10])
    {
        let v: f64 = value.parse().unwrap_or_else(|_| panic!("{column} {value}"));
        assert!(v > 0.0 && v < 100.0, "{column} {v}");
    }
    assert!(
        row[5].ends_with(" s") || row[5].contains(':'),
        "Sim. Time {}",
        row[5]
    );
    assert!(row[10].parse::<f64>().unwrap() > 1.0);
    let csv = std::fs::read_to_string(&csv).unwrap();
    assert!(csv.starts_with("model,num_joints,num_rods,n_q,sim_time_s,opt_time_s,"));
    assert!(csv.lines().nth(1).unwrap().starts_with("dome02,56,16,304,"));
    // Each results folder once: the job folder named beside its root is not a second row, and
    // the same job in another folder under the root is told apart by its folder.
    let copy = out.join("copy/dome02");
    std::fs::create_dir_all(&copy).unwrap();
    std::fs::copy(dir.join("metrics.json"), copy.join("metrics.json")).unwrap();
    let t = run(
        &["table", out.to_str().unwrap(), dir.to_str().unwrap()],
        Path::new(ROOT),
    );
    assert!(t.status.success(), "{}", stderr(&t));
    let rows: Vec<String> = stdout(&t)
        .lines()
        .skip(2)
        .map(|l| l.split('|').nth(1).unwrap_or("").trim().to_string())
        .collect();
    assert_eq!(rows.len(), 2, "{rows:?}");
    assert!(rows.iter().all(|r| r.starts_with("dome02 (")), "{rows:?}");
    assert!(rows.iter().any(|r| r.contains("copy")), "{rows:?}");
    std::fs::remove_dir_all(out.join("copy")).unwrap();
    // `compare` takes a job's folder as well as a results root, and counts what it prints.
    let c = run(
        &["compare", dir.to_str().unwrap(), dir.to_str().unwrap()],
        Path::new(ROOT),
    );
    assert!(c.status.success(), "{}", stderr(&c));
    // The job's own tables agree with it.
    let own = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(own, csv);
    let t = run(
        &["table", tmp.path().join("nothing").to_str().unwrap()],
        Path::new(ROOT),
    );
    assert!(!t.status.success());
    assert!(stderr(&t).contains("nothing"), "{}", stderr(&t));
}

/// A polygon of a cut path `M x,y L x,y … Z`.
fn parse_path(d: &str) -> Vec<[f64; 2]> {
    d.split_whitespace()
        .filter(|t| *t != "Z")
        .map(|t| {
            let (x, y) = t.trim_start_matches(['M', 'L']).split_once(',').unwrap();
            [x.parse().unwrap(), y.parse().unwrap()]
        })
        .collect()
}

/// Whether two polygons come closer than `gap` or one lies inside the other (brute force over
/// every pair of edges, an oracle independent of the nesting code). Crossing and touching
/// edges are closer than any positive gap.
fn polygons_touch(a: &[[f64; 2]], b: &[[f64; 2]], gap: f64) -> bool {
    let edges = |p: &[[f64; 2]]| {
        (0..p.len())
            .map(|i| (p[i], p[(i + 1) % p.len()]))
            .collect::<Vec<_>>()
    };
    // Distance of point p to the segment uv.
    let dist = |p: [f64; 2], u: [f64; 2], v: [f64; 2]| {
        let (dx, dy) = (v[0] - u[0], v[1] - u[1]);
        let t = (((p[0] - u[0]) * dx + (p[1] - u[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
        (p[0] - u[0] - t * dx).hypot(p[1] - u[1] - t * dy)
    };
    let cross = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    };
    for (p, q) in edges(a) {
        for (r, s) in edges(b) {
            let crossing =
                cross(p, q, r) * cross(p, q, s) < 0.0 && cross(r, s, p) * cross(r, s, q) < 0.0;
            let near = dist(p, r, s)
                .min(dist(q, r, s))
                .min(dist(r, p, q))
                .min(dist(s, p, q));
            if crossing || near < gap {
                return true;
            }
        }
    }
    let inside = |pt: [f64; 2], poly: &[[f64; 2]]| {
        edges(poly)
            .iter()
            .filter(|(u, v)| {
                (u[1] > pt[1]) != (v[1] > pt[1])
                    && pt[0] < u[0] + (pt[1] - u[1]) * (v[0] - u[0]) / (v[1] - u[1])
            })
            .count()
            % 2
            == 1
    };
    inside(a[0], b) || inside(b[0], a)
}

/// The laser-cut SVGs of the default job: well-formed XML in millimetres, the two Inkscape
/// layers, every beam once with a hole per joint, and no two outlines on a sheet overlapping.
fn check_cut_sheets(dir: &Path, metrics: &serde_json::Value) {
    const INKSCAPE: &str = "http://www.inkscape.org/namespaces/inkscape";
    let files: Vec<String> = metrics["cut"]["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    assert_eq!(files.last().unwrap(), "cut_layout.svg");
    assert_eq!(
        files.len(),
        metrics["cut"]["sheets"].as_u64().unwrap() as usize + 1
    );
    let mut beams_seen = Vec::new();
    let mut holes = 0;
    for file in &files {
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        let doc = roxmltree::Document::parse(&text).unwrap_or_else(|e| panic!("{file}: {e}"));
        let svg = doc.root_element();
        assert_eq!(svg.tag_name().name(), "svg");
        let mm = |key: &str| -> f64 {
            let v = svg.attribute(key).unwrap();
            v.strip_suffix("mm")
                .unwrap_or_else(|| panic!("{file}: {key}={v} not in mm"))
                .parse()
                .unwrap()
        };
        let (w, h) = (mm("width"), mm("height"));
        let view: Vec<f64> = svg
            .attribute("viewBox")
            .unwrap()
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect();
        assert!(
            (view[2] - w).abs() < 1e-6 && (view[3] - h).abs() < 1e-6,
            "{file}: one unit = 1 mm"
        );
        let layer = |name: &str| {
            svg.children()
                .find(|n| {
                    n.attribute((INKSCAPE, "groupmode")) == Some("layer")
                        && n.attribute((INKSCAPE, "label")) == Some(name)
                })
                .unwrap_or_else(|| panic!("{file}: no {name} layer"))
        };
        let engrave = layer("engrave");
        assert!(engrave.descendants().any(|n| n.has_tag_name("text")));
        let mut outlines: Vec<(String, Vec<[f64; 2]>)> = Vec::new();
        for beam in layer("cut").children().filter(|n| n.is_element()) {
            let id = beam.attribute("id").unwrap().to_string();
            for n in beam.children().filter(|n| n.is_element()) {
                match n.tag_name().name() {
                    "path" => outlines.push((id.clone(), parse_path(n.attribute("d").unwrap()))),
                    "circle" => holes += usize::from(file != "cut_layout.svg"),
                    other => panic!("{file}: unexpected <{other}> in the cut layer"),
                }
            }
            if file != "cut_layout.svg" {
                beams_seen.push(id);
            }
        }
        if file == "cut_layout.svg" {
            continue;
        }
        // The job's margin is 5 mm and its spacing 3 mm (defaults).
        for (id, poly) in &outlines {
            for p in poly {
                let inside = p[0] >= 5.0 - 1e-3
                    && p[0] <= w - 5.0 + 1e-3
                    && p[1] >= 5.0 - 1e-3
                    && p[1] <= h - 5.0 + 1e-3;
                assert!(inside, "{file}: {id} enters the margin at {p:?}");
            }
        }
        for (i, (ia, a)) in outlines.iter().enumerate() {
            for (ib, b) in &outlines[i + 1..] {
                assert!(
                    !polygons_touch(a, b, 3.0 - 1e-3),
                    "{file}: {ia} and {ib} closer than 3 mm"
                );
            }
        }
    }
    assert_eq!(beams_seen.len(), 16, "16 beams on the sheets");
    beams_seen.sort();
    beams_seen.dedup();
    assert_eq!(beams_seen.len(), 16, "every beam exactly once");
    assert_eq!(holes, 2 * 56, "one hole per joint in each of its two beams");
}

/// Runs a `layout.source = "curves"` job on a model's design file and compares its flat.json
/// with the model's stored flat linkage: topology, rod count, per-segment rest lengths and rest
/// κ̄1, and the derived material.
fn check_curves_job(model: &str, width: f64, thickness: f64, rods: usize) {
    let material = MATERIAL
        .replace("width = 1.0", &format!("width = {width}"))
        .replace("thickness = 0.2", &format!("thickness = {thickness}"));
    let ran = RanJob::run(
        "d",
        &format!(
            "name = \"d\"\n{material}\n[layout]\nsource = \"curves\"\npath = \"{}\"\n",
            data(&format!("{model}/cshell_initial.json.gz"))
        ),
    );
    let flat = ran.json("flat.json");
    let reference = cshell_batch::import::linkage::read_reference_linkage(Path::new(&data(
        &format!("{model}/flat_initial.json.gz"),
    )))
    .unwrap();
    assert_eq!(flat["num_rods"].as_u64().unwrap() as usize, rods);
    assert_eq!(reference.num_rods(), rods);
    let segs = flat["segments"].as_array().unwrap();
    assert_eq!(segs.len(), reference.segments.len());
    let ref_rods = reference.rod_of_segment();
    let mut max_rel = 0.0f64;
    for (s, (ours, theirs)) in segs.iter().zip(&reference.segments).enumerate() {
        assert_eq!(
            ours["start_joint"].as_u64().unwrap() as usize,
            theirs.start_joint.unwrap()
        );
        assert_eq!(
            ours["end_joint"].as_u64().unwrap() as usize,
            theirs.end_joint.unwrap()
        );
        assert_eq!(
            ours["rod"].as_u64().unwrap() as usize,
            ref_rods[s],
            "segment {s}"
        );
        let l = ours["rest_length"].as_f64().unwrap();
        let l_ref = reference.per_segment_rest_length[s];
        max_rel = max_rel.max((l - l_ref).abs() / l_ref);
        let kappa = ours["rest_kappa"].as_array().unwrap();
        let nv = theirs.rod.rest_kappas.len();
        assert_eq!(kappa.len(), nv - 2);
        // Curvatures pass through zero: compare relative to the segment's curvature scale.
        let scale = theirs
            .rod
            .rest_kappas
            .iter()
            .map(|k| k[0].abs())
            .fold(1e-3, f64::max);
        for (v, k) in kappa.iter().enumerate() {
            let k_ref = theirs.rod.rest_kappas[v + 1][0];
            max_rel = max_rel.max((k.as_f64().unwrap() - k_ref).abs() / scale);
        }
    }
    // MATH.md §1 was verified to 4e-14 absolute by an independent re-implementation; the issue
    // asks for 1e-10 relative.
    assert!(
        max_rel <= 1e-10,
        "{model}: max relative deviation {max_rel:e}"
    );

    // Derived material against the reference's stored material: EA and B exactly up to
    // round-off (polynomial moments), GJ from our P2 FEM within 5e-5 (VALIDATION.md §2).
    let d = &flat["material"]["derived"];
    let m = &reference.homogeneous_material;
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(
        rel(
            d["stretching_stiffness"].as_f64().unwrap(),
            m.stretching_stiffness
        ) < 1e-12
    );
    assert!(
        rel(
            d["bending_stiffness"][0].as_f64().unwrap(),
            m.bending_stiffness[0]
        ) < 1e-12
    );
    assert!(
        rel(
            d["bending_stiffness"][1].as_f64().unwrap(),
            m.bending_stiffness[1]
        ) < 1e-12
    );
    assert!(
        rel(
            d["twisting_stiffness"].as_f64().unwrap(),
            m.twisting_stiffness
        ) < 5e-5
    );
    assert!(
        rel(
            d["cross_section_height"].as_f64().unwrap(),
            m.cross_section_height
        ) < 1e-12
    );
}

#[test]
fn dome02_curves_job_reproduces_the_reference_rest_state() {
    check_curves_job("dome02", 1.0, 0.2, 16);
}

#[test]
fn shell02_curves_job_reproduces_the_reference_rest_state() {
    // shell02 is made of 156 one-segment curves whose ends meet at joints: 24 rods.
    check_curves_job("shell02", 0.3, 0.2, 24);
}

#[test]
fn surface_section_tessellates_the_saddle() {
    // MATH.md §9.2/§9.8: the saddle net (21 × 21, preprocessed) tessellated 20 × 20 gives
    // 400 vertices and 722 triangles.
    let ran = RanJob::run(
        "s",
        &format!(
            "name = \"s\"\n{MATERIAL}{INLINE_LAYOUT}\n[surface]\npath = \"{}\"\npreprocess = \"saddle\"\n",
            data("saddle/surface_control_points.json.gz")
        ),
    );
    let mesh = ran.json("target_surface.json");
    assert_eq!(mesh["V"].as_array().unwrap().len(), 400);
    assert_eq!(mesh["F"].as_array().unwrap().len(), 722);
    // Preprocessing puts the lowest control point at z = 0 and scales by 2.5: the mesh lies
    // above z = 0 up to the B-spline's convex-hull property.
    let min_z = mesh["V"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v[2].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert!(min_z >= -1e-12, "{min_z}");
    assert_eq!(ran.json("metrics.json")["target_surface"]["faces"], 722);
}

#[test]
fn inline_bilinear_surface_is_a_plane() {
    let ran = RanJob::run(
        "p",
        &format!(
            "name = \"p\"\n{MATERIAL}{INLINE_LAYOUT}\n[surface]\n\
             control_points = [[0.0, 0.0, 1.0], [0.0, 4.0, 1.0], [3.0, 0.0, 1.0], [3.0, 4.0, 1.0]]\n\
             size_u = 2\nsize_v = 2\ndegree_u = 1\ndegree_v = 1\ntessellation = 5\n"
        ),
    );
    let mesh = ran.json("target_surface.json");
    let v = mesh["V"].as_array().unwrap();
    assert_eq!(v.len(), 25);
    assert_eq!(mesh["F"].as_array().unwrap().len(), 32);
    for p in v {
        assert!((p[2].as_f64().unwrap() - 1.0).abs() < 1e-14);
    }
}

/// A surface job: the 4 × 4 dome flattened with a 4 × 4 square grid (the target angle left to
/// the planarisation), deployed with the pop and the weak attraction; its flatten outputs.
#[test]
fn flatten_job_planarises_deploys_and_records_the_figures() {
    let ran = RanJob::run(
        "fl",
        &format!(
            "name = \"fl\"\n{MATERIAL}{FLATTEN_LAYOUT}max_iterations = 300\n{SMALL_SURFACE}\n[deploy]\nsteps = 10\nrigid = \"attract\"\n"
        ),
    );
    let m = ran.json("metrics.json");
    let f = &m["flatten"];
    assert_eq!(f["topology"], "square");
    assert_eq!(f["grid"], serde_json::json!([4, 4]));
    assert_eq!(f["constraints_satisfied"], true);
    assert!(
        f["final_length_error_percent"].as_f64().unwrap()
            < f["initial_length_error_percent"].as_f64().unwrap()
    );
    assert!(f["final_equilibrium"].as_f64().unwrap() < f["initial_equilibrium"].as_f64().unwrap());
    assert!(m["stages"]["flatten"]["wall_time_s"].as_f64().unwrap() > 0.0);
    assert_eq!(m["num_joints"], 16);
    // One interior control point per segment: 2·16 joint coordinates + 24 offsets.
    assert_eq!(m["n_q"], 56);
    let planarised = ran.json("planarised.json");
    assert_eq!(planarised["format"], "cshell-batch-planarised-json/1");
    assert_eq!(planarised["flat_joints"].as_array().unwrap().len(), 16);
    assert_eq!(planarised["curves"].as_array().unwrap().len(), 8);
    // The deployment reached ᾱ_t of the planarisation.
    let deployed = ran.json("deployed.json");
    let angle = deployed["average_angle"].as_f64().unwrap();
    let target = f["target_angle"].as_f64().unwrap();
    assert!((angle - target).abs() < 1e-9, "{angle} vs {target}");
    let dir = ran.tmp.path().join("r").join("fl");
    let csv = std::fs::read_to_string(dir.join("flatten.csv")).unwrap();
    assert!(csv.starts_with("iteration,objective,length_term"));
    assert_eq!(
        csv.lines().count(),
        f["iterations"].as_u64().unwrap() as usize + 2
    );
    let svg = std::fs::read_to_string(dir.join("planarised_flat.svg")).unwrap();
    assert_eq!(svg.matches("<line").count(), 24);
    assert!(dir.join("plot_flatten.svg").is_file());
    let report = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(report.contains("Flatten (planarisation)"));
    assert!(report.contains("plot_flatten.svg"));
    // The flatten view: the surface with its 16 target joints, the planarised layout with its
    // 16 joints and 24 beam segments by family, and the deployed result.
    assert!(report.contains("view_flatten.svg"));
    let view = std::fs::read_to_string(dir.join("view_flatten.svg")).unwrap();
    let doc = roxmltree::Document::parse(&view).unwrap();
    assert_eq!(
        doc.descendants()
            .filter(|n| n.has_tag_name("circle"))
            .count(),
        16 + 16 + 1,
        "target joints, flat joints and the legend's marker"
    );
    assert!(view.contains("planarised layout, top"));
}

/// The flatten job exactly as issue 12 writes it (checks outside the suite write such jobs),
/// from a `jobs/` folder beside `tests/data`: `check` parses it and builds its planarised layout.
#[test]
fn flatten_job_with_the_documented_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let saddle = tmp.path().join("tests/data/saddle");
    std::fs::create_dir_all(&saddle).unwrap();
    std::fs::copy(
        data("saddle/surface_control_points.json.gz"),
        saddle.join("surface_control_points.json.gz"),
    )
    .unwrap();
    std::fs::create_dir_all(tmp.path().join("jobs")).unwrap();
    let job = tmp.path().join("jobs/saddle-square.toml");
    std::fs::write(
        &job,
        r#"name = "saddle-square"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = { shape = "rectangle", width = 1.2, thickness = 0.2 }
[surface]
path = "../tests/data/saddle/surface_control_points.json.gz"   # or inline control_points
preprocess = "saddle"
[layout]
source = "flatten"                # the layout is the planarised one
[flatten]
topology = "square"               # or "rhombus"
grid = [7, 7]                     # joints along u and v
[deploy]
# target_angle may be omitted after flattening: MATH.md §9.8 gives it
steps = 30
rigid = "attract"
[optimise]
w_T = 6e4
w_kappa = 1.6e-3
w_ip = 3e2
epsilon = 0.0245                  # π/128
feature_joints = "boundary"
feature_multiplier = 200
max_iterations = 400
"#,
    )
    .unwrap();
    let o = run(&["check", job.to_str().unwrap()], tmp.path());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("49 joints, 14 rods, 84 segments"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn reference_linkage_job_runs() {
    let ran = RanJob::run(
        "ref",
        &format!(
            "name = \"ref\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n",
            data("dome02/flat_initial.json.gz")
        ),
    );
    let m = ran.json("metrics.json");
    assert_eq!(m["num_joints"], 56);
    assert_eq!(m["num_rods"], 16);
    assert!(m["n_q"].is_null());
}

/// The deploy job exactly as the issue states it (checks outside the suite use these keys),
/// run from the repository root so the relative data path resolves.
#[test]
fn reference_deploy_job_with_the_documented_keys() {
    let tmp = tempfile::tempdir().unwrap();
    let job = tmp.path().join("dome02-deploy.toml");
    std::fs::write(
        &job,
        r#"name = "dome02-deploy"
[layout]
source = "reference"              # linkage JSON from the authors' code (.json or .json.gz)
path = "tests/data/dome02/flat_initial.json.gz"
[deploy]
target_angle = 1.3603544683194606 # absolute average opening angle, radians
steps = 30
rigid = "pin-central-joint"       # or "attract"
grad_tol = 1e-5
"#,
    )
    .unwrap();
    let out = tmp.path().join("r");
    let o = run(
        &["run", job.to_str().unwrap(), "--out", out.to_str().unwrap()],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = out.join("dome02-deploy");
    let deployed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("deployed.json")).unwrap()).unwrap();
    assert!((deployed["average_angle"].as_f64().unwrap() - 1.3603544683194606).abs() < 1e-12);
    let e = deployed["elastic_energy"]["total"].as_f64().unwrap();
    // Stored deployed elastic energy 0.7249671209 (VALIDATION.md §6.2); issue bound 0.5 %.
    assert!((e - 0.7249671209).abs() / 0.7249671209 < 0.005, "{e}");
    for key in ["stretch", "bend", "twist"] {
        assert!(deployed["elastic_energy"][key].as_f64().unwrap() > 0.0);
    }
    assert_eq!(deployed["joint_positions"].as_array().unwrap().len(), 56);
    assert_eq!(deployed["centerlines"].as_array().unwrap().len(), 96);
    assert!(deployed["newton_iterations"].as_u64().unwrap() > 0);
    assert!(deployed["wall_time_s"].as_f64().unwrap() > 0.0);
    let csv = std::fs::read_to_string(dir.join("deployment.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 31,
        "header + 30 steps + final solve"
    );
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).unwrap()).unwrap();
    assert!(metrics["sim_time_s"].as_f64().unwrap() > 0.0);
}

/// `--set` changes a key in every job whose file has its section and records itself in the
/// job's text; one no job takes, a bad value and a swept key are each one clear error.
#[test]
fn set_overrides_a_key_of_every_job_that_has_its_section() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("small.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"small\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.2\nrigid = \"pin-central-joint\"\nsteps = 5\n",
            data("dome02/flat_initial.json.gz")
        ),
    )
    .unwrap();
    let f = file.to_str().unwrap();
    let out = tmp.path().join("r");
    let o = out.to_str().unwrap();
    let r = run(
        &[
            "run",
            f,
            "--out",
            o,
            "--set",
            "deploy.steps=3",
            "--set",
            "deploy.grad_tol=1e-6",
        ],
        tmp.path(),
    );
    assert!(r.status.success(), "{}", stderr(&r));
    let text = std::fs::read_to_string(out.join("small").join("job.toml")).unwrap();
    assert!(
        text.starts_with("# small.toml with --set deploy.steps=3 --set deploy.grad_tol=1e-6\n"),
        "{text}"
    );
    assert!(
        text.contains("steps = 3") && !text.contains("steps = 5"),
        "{text}"
    );
    let rows = || {
        std::fs::read_to_string(out.join("small").join("deployment.csv"))
            .unwrap()
            .lines()
            .count()
    };
    let with_three = rows();
    // The same run without the overrides is another job version: it reruns (not skips), with
    // the file's 5 steps.
    let plain = run(&["run", f, "--out", o], tmp.path());
    assert!(plain.status.success(), "{}", stderr(&plain));
    assert!(!stdout(&plain).contains("skipped"), "{}", stdout(&plain));
    assert_eq!(rows(), with_three + 2);
    let check = run(&["check", f, "--set", "deploy.steps=3"], tmp.path());
    assert!(check.status.success(), "{}", stderr(&check));
    let unused = run(
        &["check", f, "--set", "optimise.max_iterations=3"],
        tmp.path(),
    );
    assert_eq!(unused.status.code(), Some(2));
    assert!(
        stderr(&unused).contains(
            "error: --set optimise.max_iterations: none of the jobs has a [optimise] section"
        ),
        "{}",
        stderr(&unused)
    );
    let bad = run(&["check", f, "--set", "deploy.steps=many"], tmp.path());
    assert!(!bad.status.success());
    assert!(
        stderr(&bad).contains(
            "small.toml: key `deploy.steps`: with --set deploy.steps=many: invalid type: string \"many\""
        ),
        "{}",
        stderr(&bad)
    );
    // A file that cannot be read is reported as such, override or not.
    let missing = tmp.path().join("missing.toml");
    let unread = run(
        &[
            "check",
            missing.to_str().unwrap(),
            "--set",
            "deploy.steps=3",
        ],
        tmp.path(),
    );
    assert!(!unread.status.success());
    assert!(
        stderr(&unread).contains("missing.toml") && !stderr(&unread).contains("none of the jobs"),
        "{}",
        stderr(&unread)
    );
    let malformed = run(&["check", f, "--set", "steps=3"], tmp.path());
    assert_eq!(malformed.status.code(), Some(2));
    assert!(
        stderr(&malformed).contains("expected a dotted key inside a job section"),
        "{}",
        stderr(&malformed)
    );
}

#[test]
fn a_sweep_runs_every_variant_by_shards_and_tables_them() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("sw.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"sw\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.2\nrigid = \"pin-central-joint\"\nstiffness = true\n[sweep]\n\"deploy.target_angle\" = [1.0, 1.1]\n\"deploy.steps\" = [4, 6]\n",
            data("dome02/flat_initial.json.gz")
        ),
    )
    .unwrap();
    let f = file.to_str().unwrap();
    let names = [
        "sw/target_angle=1,steps=4",
        "sw/target_angle=1,steps=6",
        "sw/target_angle=1.1,steps=4",
        "sw/target_angle=1.1,steps=6",
    ];
    let count = names.len();
    // `check` validates and lists every variant.
    let c = run(&["check", f], tmp.path());
    assert!(c.status.success(), "{}", stderr(&c));
    for n in names {
        assert!(
            stdout(&c).contains(&format!("({n}: 56 joints")),
            "{n}: {}",
            stdout(&c)
        );
    }
    assert!(stdout(&c).contains("1 file(s), 4 job(s) checked, 0 invalid"));
    // A plain job with the sweep's name would replace the folder of its variants.
    let plain = tmp.path().join("plain.toml");
    std::fs::write(
        &plain,
        format!(
            "name = \"sw\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n",
            data("dome02/flat_initial.json.gz")
        ),
    )
    .unwrap();
    let clash = run(&["check", f, plain.to_str().unwrap()], tmp.path());
    assert!(!clash.status.success());
    assert!(
        stderr(&clash)
            .contains("plain.toml: key `name`: job name `sw` is the name of the sweep in"),
        "{}",
        stderr(&clash)
    );

    // Two shards share the sorted list round robin; together they run every variant once.
    let out = tmp.path().join("r");
    let o = out.to_str().unwrap();
    let first = run(&["run", f, "--out", o, "--shard", "1/2"], tmp.path());
    assert!(first.status.success(), "{}", stderr(&first));
    for (k, n) in names.iter().enumerate() {
        assert_eq!(
            out.join(n).join("metrics.json").is_file(),
            k % 2 == 0,
            "{n}"
        );
    }
    let pending = run(&["status", f, "--out", o], tmp.path());
    assert!(!pending.status.success());
    assert!(
        stdout(&pending).contains("4 job(s): 2 done, 2 not done"),
        "{}",
        stdout(&pending)
    );
    let second = run(&["run", f, "--out", o, "--shard", "2/2"], tmp.path());
    assert!(second.status.success(), "{}", stderr(&second));
    let status = run(&["status", f, "--out", o], tmp.path());
    assert!(status.status.success(), "{}", stdout(&status));
    assert!(stdout(&status).contains("4 job(s): 4 done, 0 not done"));
    // Everything is up to date now: a full run skips all.
    let again = run(&["run", f, "--out", o], tmp.path());
    assert_eq!(
        stdout(&again).matches("skipped").count(),
        count,
        "{}",
        stdout(&again)
    );
    let bad = run(&["run", f, "--out", o, "--shard", "3/2"], tmp.path());
    assert!(!bad.status.success());
    assert!(stderr(&bad).contains("expected I/N"), "{}", stderr(&bad));

    // Each variant records its values; its job.toml is the job with them.
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join(names[3]).join("metrics.json")).unwrap())
            .unwrap();
    assert_eq!(m["job"], names[3]);
    assert_eq!(m["sweep"]["name"], "sw");
    assert_eq!(m["sweep"]["values"]["deploy.target_angle"], 1.1);
    assert_eq!(m["sweep"]["values"]["deploy.steps"], 6);
    // `deploy.stiffness`: the lowest mode of H v = μ M v of the deployed state.
    let k = &m["stiffness"];
    assert_eq!(k["state"], "deployed");
    assert_eq!(k["converged"], true, "{k}");
    assert!(k["mu"].as_f64().unwrap() > 0.0, "{k}");
    // Its mode shape: the deployed beams with the mode's displacement per vertex, the largest 1.
    {
        use ply_rs::parser::Parser;
        use ply_rs::ply::{DefaultElement, Property};
        let mut f = std::fs::File::open(out.join(names[3]).join("stiffness_mode.ply")).unwrap();
        let ply = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
        let vertices = &ply.payload["vertex"];
        let beams = std::fs::read(out.join(names[3]).join("beams_deployed.ply")).unwrap();
        assert!(!vertices.is_empty());
        assert!(String::from_utf8_lossy(&beams[..200])
            .contains(&format!("element vertex {}\n", vertices.len())));
        let float = |p: &Property| match p {
            Property::Float(v) => f64::from(*v),
            other => panic!("{other:?}"),
        };
        let largest = vertices
            .iter()
            .map(|v| {
                let d = [&v["mode_x"], &v["mode_y"], &v["mode_z"]].map(float);
                (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
            })
            .fold(0.0_f64, f64::max);
        assert!((largest - 1.0).abs() < 1e-6, "{largest}");
    }
    let deployed: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join(names[3]).join("deployed.json")).unwrap())
            .unwrap();
    assert!(
        (deployed["average_angle"].as_f64().unwrap() - 1.1).abs() < 1e-9,
        "{}",
        deployed["average_angle"]
    );
    let job_toml = std::fs::read_to_string(out.join(names[3]).join("job.toml")).unwrap();
    assert!(job_toml.contains("target_angle = 1.1"), "{job_toml}");
    assert!(!job_toml.contains("[sweep]"));

    // The table has one row per variant and the swept keys as columns.
    let t = run(&["table", o], tmp.path());
    assert!(t.status.success(), "{}", stderr(&t));
    let table = stdout(&t);
    let lines: Vec<&str> = table.lines().collect();
    assert!(
        lines[0].starts_with("| Model | deploy.steps | deploy.target_angle | #J |"),
        "{}",
        lines[0]
    );
    assert_eq!(lines.len(), 2 + count);
    assert!(
        lines[2 + 3].starts_with(&format!("| {} | 6 | 1.1 | 56 |", names[3])),
        "{}",
        lines[5]
    );

    // The same sweep run at once, two jobs at a time, gives the same records.
    let other = tmp.path().join("r2");
    let all = run(
        &["run", f, "--out", other.to_str().unwrap(), "--jobs", "2"],
        tmp.path(),
    );
    assert!(all.status.success(), "{}", stderr(&all));
    let cmp = run(&["compare", o, other.to_str().unwrap()], tmp.path());
    assert!(cmp.status.success(), "{}{}", stdout(&cmp), stderr(&cmp));

    // The Slurm script of the sweep: an array of 4 tasks, each running its shard.
    let slurm_out = tmp.path().join("r3");
    let s = run(
        &[
            "slurm",
            f,
            "--out",
            slurm_out.to_str().unwrap(),
            "--tasks",
            "4",
            "--time",
            "10:00",
        ],
        tmp.path(),
    );
    assert!(s.status.success(), "{}", stderr(&s));
    assert!(
        stdout(&s).contains("(4 job(s) in 4 array task(s))"),
        "{}",
        stdout(&s)
    );
    let script = std::fs::read_to_string(slurm_out.join(".slurm/cshell-batch.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=1-4\n"), "{script}");
    assert!(script.contains("#SBATCH --time=10:00\n"), "{script}");
    assert!(script.contains("--shard \"$SLURM_ARRAY_TASK_ID/4\""));
    assert!(slurm_out.join(".slurm/logs").is_dir());
}

#[test]
fn batch_with_a_broken_job_finishes_the_others_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let jobs = tmp.path().join("jobs");
    std::fs::create_dir_all(&jobs).unwrap();
    let good = |n: &str| format!("name = \"{n}\"\n{MATERIAL}{INLINE_LAYOUT}");
    std::fs::write(jobs.join("a.toml"), good("a")).unwrap();
    std::fs::write(
        jobs.join("b.toml"),
        format!(
            "name = \"b\"\n{}{INLINE_LAYOUT}",
            MATERIAL.replace("0.35", "0.9")
        ),
    )
    .unwrap();
    std::fs::write(jobs.join("c.toml"), good("c")).unwrap();
    let out = tmp.path().join("results");
    let args = [
        "run",
        jobs.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--jobs",
        "2",
    ];
    let o = run(&args, tmp.path());
    assert!(!o.status.success(), "a failed job makes the batch fail");
    let err = stderr(&o);
    assert!(err.contains("1 of 3 job(s) failed: b"), "{err}");
    assert!(out.join("a/metrics.json").is_file());
    assert!(out.join("c/metrics.json").is_file());
    assert!(!out.join("b").exists());

    // Rerun: a and c are skipped, b still fails.
    let o2 = run(&args, tmp.path());
    assert!(!o2.status.success());
    let summary = stdout(&o2);
    let status_of = |job: &str| -> String {
        summary
            .lines()
            .find(|l| l.split_whitespace().next() == Some(job))
            .and_then(|l| l.split_whitespace().nth(1))
            .unwrap_or("")
            .to_string()
    };
    assert_eq!(status_of("a"), "skipped", "{summary}");
    assert_eq!(status_of("c"), "skipped", "{summary}");
    assert_eq!(status_of("b"), "FAILED", "{summary}");

    // Changing a job file reruns that job only.
    std::fs::write(jobs.join("c.toml"), good("c") + "\n# edited\n").unwrap();
    let o3 = run(&args, tmp.path());
    let summary = stdout(&o3);
    assert!(
        summary
            .lines()
            .any(|l| l.starts_with("c ") && l.contains("done")),
        "{summary}"
    );
}

#[test]
fn duplicate_job_names_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("one.toml");
    let b = tmp.path().join("two.toml");
    let body = format!("name = \"same\"\n{MATERIAL}{INLINE_LAYOUT}");
    std::fs::write(&a, &body).unwrap();
    std::fs::write(&b, &body).unwrap();
    let out: PathBuf = tmp.path().join("r");
    let o = run(
        &[
            "run",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        tmp.path(),
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("already used"), "{}", stderr(&o));
    assert!(out.join("same/metrics.json").is_file());
}

/// The `[output]` switches: each optional artifact can be turned off, and a job without
/// `[deploy]` or a target surface gets no deployment or deviation plot and n/a in its table.
#[test]
fn output_switches_and_flat_only_jobs() {
    let all_on = RanJob::run(
        "flat_only",
        &format!("name = \"flat_only\"\n{MATERIAL}{INLINE_LAYOUT}\n[stress]\n[cut]\n"),
    );
    let dir = all_on.tmp.path().join("r/flat_only");
    for f in [
        "cut_sheet_01.svg",
        "cut_layout.svg",
        "plot_von_mises.svg",
        "report.html",
        "beams_flat.ply",
    ] {
        assert!(dir.join(f).is_file(), "missing {f}");
    }
    for f in [
        "plot_deployment.svg",
        "plot_target_deviation.svg",
        "deployed.json",
    ] {
        assert!(!dir.join(f).exists(), "unexpected {f}");
    }
    let metrics = all_on.json("metrics.json");
    assert!(metrics["target_deviation"].is_null() && metrics["sim_time_s"].is_null());
    let md = std::fs::read_to_string(dir.join("metrics.md")).unwrap();
    assert!(md.contains("| flat_only | 4 | 4 |"), "{md}");

    let all_off = RanJob::run(
        "quiet",
        &format!(
            "name = \"quiet\"\n{MATERIAL}{INLINE_LAYOUT}\n[cut]\n[output]\nmeshes = false\ncut_sheets = false\nplots = false\nreport = false\n"
        ),
    );
    let dir = all_off.tmp.path().join("r/quiet");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    files.sort();
    assert_eq!(
        files,
        [
            "flat.json",
            "job.toml",
            "log.txt",
            "metrics.csv",
            "metrics.json",
            "metrics.md",
            "status.json"
        ]
    );
}

/// Every job's outcome is typed in `status.json`: inside the results of a finished job, and
/// beside the error log of a failed one, naming the stage, the step, the solver status and
/// the residual when a Newton solve ended it; a job file that does not validate is
/// `invalid_input`. A later successful run removes the failure record.
#[test]
fn job_outcomes_are_written_as_typed_status_records() {
    let tmp = tempfile::tempdir().unwrap();
    let curves = data("dome02/cshell_initial.json.gz");
    let deploy_job = |iters: usize| {
        format!(
            "name = \"d\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\npath = \"{curves}\"\n\
             [deploy]\ntarget_angle = 1.3603544683194604\nsteps = 1\nnewton_iters_per_step = {iters}\n\
             [output]\nmeshes = false\nplots = false\nreport = false\n"
        )
    };
    let job = tmp.path().join("d.toml");
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&job, deploy_job(1)).unwrap();
    std::fs::write(
        &bad,
        format!("name = \"bad\"\n{}", MATERIAL.replace("0.35", "0.9")),
    )
    .unwrap();
    let out = tmp.path().join("r");
    let args = |f: &Path| {
        vec![
            "run".to_string(),
            f.to_str().unwrap().to_string(),
            "--out".to_string(),
            out.to_str().unwrap().to_string(),
        ]
    };
    let o = run(
        &args(&job).iter().map(String::as_str).collect::<Vec<_>>(),
        tmp.path(),
    );
    assert!(
        !o.status.success(),
        "one Newton iteration cannot open dome02 in one step"
    );
    let read = |p: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
    };
    let status = read(&out.join("d.status.json"));
    assert_eq!(status["format"], "cshell-batch-status/1");
    assert_eq!(status["status"], "failed");
    let failure = &status["failure"];
    assert_eq!(failure["kind"], "stage_failed");
    assert_eq!(failure["stage"], "deploy");
    assert_eq!(failure["steps"], 1);
    assert_eq!(failure["solver_status"], "IterationLimit");
    assert!(failure["residual"].as_f64().unwrap() > 0.0);
    assert!(failure["step"].as_u64().unwrap() >= 1);
    let message = failure["message"].as_str().unwrap();
    assert!(
        stderr(&o).contains(message),
        "the record holds the printed error line: {message}"
    );
    assert!(out.join("d.error.log").is_file());
    assert!(!out.join("d").exists());

    let o = run(
        &args(&bad).iter().map(String::as_str).collect::<Vec<_>>(),
        tmp.path(),
    );
    assert!(!o.status.success());
    let status = read(&out.join("bad.status.json"));
    assert_eq!(status["failure"]["kind"], "invalid_input");
    assert!(status["failure"]["stage"].is_null());
    assert!(status["failure"]["message"]
        .as_str()
        .unwrap()
        .contains("poisson_ratio"));

    std::fs::write(&job, deploy_job(500)).unwrap();
    let o = run(
        &args(&job).iter().map(String::as_str).collect::<Vec<_>>(),
        tmp.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let status = read(&out.join("d/status.json"));
    assert_eq!(status["status"], "done");
    assert!(status["failure"].is_null());
    assert!(!out.join("d.status.json").exists());
    assert!(!out.join("d.error.log").exists());
}

/// `check` says where the default job's linkage opens: the flat layout's mean angle, the range
/// of `deploy.target_angle` that opens it, and that a target below the flat angle closes it.
#[test]
fn check_prints_the_flat_angle_and_whether_the_target_opens_the_linkage() {
    let o = run(&["check", "jobs/dome02.toml"], Path::new(ROOT));
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("flat mean opening angle 0."), "{out}");
    assert!(out.contains("opens it by"), "{out}");
    // The range's upper end: where the 1 cm wide beams would touch across the shortest
    // segment, π − asin(w/ℓ).
    let upper: f64 = out
        .split("between it and about ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no upper end of the range: {out}"));
    assert!(upper > 2.5 && upper < std::f64::consts::PI, "{upper}");
    let o = run(
        &[
            "check",
            "jobs/dome02.toml",
            "--set",
            "deploy.target_angle=3.1",
        ],
        Path::new(ROOT),
    );
    assert!(
        stdout(&o).contains("its beams would lock before it is reached"),
        "{}",
        stdout(&o)
    );
    let o = run(
        &[
            "check",
            "jobs/dome02.toml",
            "--set",
            "deploy.target_angle=0.5",
        ],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("this job's 0.5000 closes it"),
        "{}",
        stdout(&o)
    );
}

/// A sheet too small for the design's beams fails in `check`, and `run` fails before the
/// deployment (no deployment files, the error on `cut`), not after the optimisation.
#[test]
fn a_sheet_too_small_for_the_beams_fails_before_the_deployment() {
    let tmp = tempfile::tempdir().unwrap();
    let small = ["--set", "cut.sheet=[120.0, 80.0]"];
    let mut args = vec!["check", "jobs/dome02.toml"];
    args.extend(small);
    let o = run(&args, Path::new(ROOT));
    assert!(!o.status.success());
    let err = stderr(&o);
    let sheet_line = std::fs::read_to_string(Path::new(ROOT).join("jobs/dome02.toml"))
        .unwrap()
        .lines()
        .position(|l| l.starts_with("sheet"))
        .unwrap()
        + 1;
    assert!(
        err.contains(&format!("jobs/dome02.toml:{sheet_line}:1: key `cut.sheet`"))
            && err.contains("does not fit"),
        "{err}"
    );
    let out = tmp.path().join("results");
    let mut args = vec!["run", "jobs/dome02.toml", "--out", out.to_str().unwrap()];
    args.extend(small);
    let started = std::time::Instant::now();
    let o = run(&args, Path::new(ROOT));
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("before its deployment"),
        "{}",
        stderr(&o)
    );
    assert!(!out.join("dome02").join("initial_deployed.json").exists());
    assert!(
        started.elapsed().as_secs_f64() < 30.0,
        "failed after {:?}",
        started.elapsed()
    );
}

/// An optimisation whose optimised design, deployed again from flat with the optimiser's pull,
/// lands elsewhere (the saddle rhombus capped at 10 iterations: measured 19.5 % of the bounding
/// box) finishes "done with warnings": the summary marks it and says why, status.json and
/// metrics.json carry the warning, report.html shows it.
#[test]
fn an_optimisation_whose_redeployment_lands_elsewhere_ends_done_with_warnings() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("results");
    let o = run(
        &[
            "run",
            "jobs/inverse/saddle-rhombus.toml",
            "--out",
            out.to_str().unwrap(),
            "--set",
            "optimise.max_iterations=10",
            "--set",
            "flatten.max_iterations=300",
            "--set",
            "optimise.free_opening=false",
        ],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("done*"), "{text}");
    assert!(text.contains("done with warnings"), "{text}");
    assert!(
        text.contains("lands") && text.contains("redeployed.json"),
        "{text}"
    );
    let dir = out.join("saddle-rhombus");
    let status: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("status.json")).unwrap()).unwrap();
    assert_eq!(status["status"], "done with warnings");
    assert!(status["warnings"].as_array().is_some_and(|w| !w.is_empty()));
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).unwrap()).unwrap();
    assert!(metrics["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains("from the optimised state")));
    let report = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(report.contains("<h2>Warnings</h2>"));
}

/// A job file in `dir` named `name.toml` with an acrylic section and the given layout and
/// target angle.
fn generated_layout_job(dir: &Path, name: &str, layout: &str, target_angle: f64) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!(
            "name = \"{name}\"\nunits = \"cm\"\n{MATERIAL}\n[layout]\n{layout}\n\n[deploy]\ntarget_angle = {target_angle}\nsteps = 10\n"
        ),
    )
    .unwrap();
    path
}

/// A straight grid (a compatible scissor linkage) deploys, flat, and says why it stays flat;
/// so does a rhombus; a radial layout buckles into a shell and gets no such warning.
#[test]
fn a_planar_deployment_warns_and_names_why() {
    let tmp = tempfile::tempdir().unwrap();
    let grid = generated_layout_job(
        tmp.path(),
        "grid",
        "source = \"grid\"\nrows = 5\ncolumns = 5\nspacing = 5.0",
        1.2,
    );
    let rhombus = generated_layout_job(
        tmp.path(),
        "rhombus",
        "source = \"rhombus\"\nrows = 5\ncolumns = 5\nspacing = 5.0",
        1.8,
    );
    let radial = generated_layout_job(
        tmp.path(),
        "radial",
        "source = \"radial\"\nspokes = 8\nrings = 4\ninner_radius = 5.0\nouter_radius = 20.0",
        1.7,
    );
    let out = tmp.path().join("results");
    let o = run(
        &[
            "run",
            grid.to_str().unwrap(),
            rhombus.to_str().unwrap(),
            radial.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let status = |job: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join(job).join("status.json")).unwrap()).unwrap()
    };
    for job in ["grid", "rhombus"] {
        let s = status(job);
        assert_eq!(s["status"], "done with warnings", "{job}: {s}");
        let warning = s["warnings"][0].as_str().unwrap();
        assert!(
            warning.contains("planar") && warning.contains("compatible linkage"),
            "{job}: {warning}"
        );
    }
    assert_eq!(status("radial")["status"], "done", "{}", status("radial"));
    // A target below the flat angle closes the linkage: said in words.
    let closing = generated_layout_job(
        tmp.path(),
        "closing",
        "source = \"radial\"\nspokes = 8\nrings = 4\ninner_radius = 5.0\nouter_radius = 20.0",
        1.0,
    );
    let o = run(
        &[
            "run",
            closing.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Path::new(ROOT),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = status("closing");
    assert_eq!(s["status"], "done with warnings", "{s}");
    assert!(
        s["warnings"][0]
            .as_str()
            .unwrap()
            .contains("closed the linkage"),
        "{s}"
    );
}

/// `[surface] mesh`: a target given as a triangle mesh (OBJ, PLY), no parametric surface. Made of
/// the same triangles as the tessellated saddle (written with every digit), it gives the same
/// deployment and the same optimised design as the parametric surface, bit for bit; a mesh in
/// another unit is scaled into the job's; flatten, which needs a parametric surface, refuses it.
#[test]
fn a_meshed_target_gives_the_same_design_as_its_surface() {
    let tmp = tempfile::tempdir().unwrap();
    let job = |name: &str, surface: &str| {
        let path = tmp.path().join(format!("{name}.toml"));
        std::fs::write(
            &path,
            format!(
                "name = \"{name}\"\nunits = \"cm\"\n{MATERIAL}[surface]\n{surface}\n[layout]\nsource = \"radial\"\nspokes = 8\nrings = 4\n\
                 inner_radius = 5.0\nouter_radius = 20.0\n[deploy]\ntarget_angle = 1.8\n\
                 steps = 10\nrigid = \"attract\"\n[optimise]\nmax_iterations = 3\n\
                 free_opening = false\n"
            ),
        )
        .unwrap();
        path
    };
    let out = tmp.path().join("results");
    let run_job = |path: &Path| {
        let o = run(
            &[
                "run",
                path.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            tmp.path(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
    };
    run_job(&job(
        "parametric",
        &format!(
            "path = \"{}\"\npreprocess = \"saddle\"",
            data("saddle/surface_control_points.json.gz")
        ),
    ));
    let surface: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("parametric/target_surface.json")).unwrap())
            .unwrap();
    let vertices: Vec<[f64; 3]> = serde_json::from_value(surface["V"].clone()).unwrap();
    let faces: Vec<[usize; 3]> = serde_json::from_value(surface["F"].clone()).unwrap();
    let mut obj = String::from("# the saddle's tessellation\n");
    let mut obj_mm = String::new();
    let mut ply = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\n\
         property double z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        vertices.len(),
        faces.len()
    );
    for v in &vertices {
        obj.push_str(&format!("v {:?} {:?} {:?}\n", v[0], v[1], v[2]));
        obj_mm.push_str(&format!(
            "v {:?} {:?} {:?}\n",
            10.0 * v[0],
            10.0 * v[1],
            10.0 * v[2]
        ));
        ply.push_str(&format!("{:?} {:?} {:?}\n", v[0], v[1], v[2]));
    }
    for f in &faces {
        let face = format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        obj.push_str(&face);
        obj_mm.push_str(&face);
        ply.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    std::fs::write(tmp.path().join("saddle.obj"), obj).unwrap();
    std::fs::write(tmp.path().join("saddle-mm.obj"), obj_mm).unwrap();
    std::fs::write(tmp.path().join("saddle.ply"), ply).unwrap();
    run_job(&job("obj", "mesh = \"saddle.obj\""));
    run_job(&job("ply", "mesh = \"saddle.ply\""));
    let read = |job: &str, file: &str| std::fs::read(out.join(job).join(file)).unwrap();
    for meshed in ["obj", "ply"] {
        assert!(
            read("parametric", "optimised_design.json") == read(meshed, "optimised_design.json"),
            "{meshed}: another optimised design"
        );
        let deployed = |job: &str| {
            let mut v: serde_json::Value =
                serde_json::from_slice(&read(job, "deployed.json")).unwrap();
            v.as_object_mut().unwrap().remove("wall_time_s");
            v
        };
        assert_eq!(deployed("parametric"), deployed(meshed), "{meshed}");
    }
    // In millimetres, declared: the same surface in cm to round-off.
    let o = run(
        &[
            "run",
            job("mm", "mesh = \"saddle-mm.obj\"\nunits = \"mm\"")
                .to_str()
                .unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--set",
            "optimise.max_iterations=0",
        ],
        tmp.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let diagonal = |job: &str| {
        let m: serde_json::Value = serde_json::from_slice(&read(job, "metrics.json")).unwrap();
        m["target_surface"]["bbox_diagonal"].as_f64().unwrap()
    };
    assert!((diagonal("mm") / diagonal("parametric") - 1.0).abs() < 1e-12);
    // flatten needs a parametric surface.
    let flatten = tmp.path().join("flatten.toml");
    std::fs::write(
        &flatten,
        format!(
            "name = \"f\"\n{MATERIAL}[surface]\nmesh = \"saddle.obj\"\n[layout]\nsource = \"flatten\"\n[flatten]\n\
         topology = \"square\"\ngrid = [5, 5]\n"
        ),
    )
    .unwrap();
    let o = run(&["check", flatten.to_str().unwrap()], tmp.path());
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("key `surface.mesh`") && stderr(&o).contains("parametric surface"),
        "{}",
        stderr(&o)
    );
}
