//! Malformed input: every broken job file, and every broken data file a job names, gives one
//! clear error line (the file, and the key or line where there is one), a non-zero exit and no
//! results. The lines are kept in tests/data/malformed_errors.txt so that no message changes
//! unnoticed.

mod common;
use common::*;

/// Every malformed job: (file name, body, text the error line must contain).
fn malformed_jobs() -> Vec<(&'static str, String, &'static str)> {
    let curves_path = data("dome02/cshell_initial.json.gz");
    vec![
        (
            "unknown_top_key",
            format!("name = \"x\"\ncolour = \"red\"\n{MATERIAL}{INLINE_LAYOUT}"),
            "colour",
        ),
        (
            "attract_without_target",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}[deploy]\ntarget_angle = 1.2\nrigid = \"attract\"\n"),
            "needs a target surface",
        ),
        (
            "section_given_twice",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}[material]\nyoung_modulus = 1.0\n"),
            "key `material`: duplicate key",
        ),
        (
            "unknown_material_key",
            format!("name = \"x\"\n{}\nhardness = 3\n{INLINE_LAYOUT}", MATERIAL.trim_end()),
            "hardness",
        ),
        (
            "wrong_type",
            format!(
                "name = \"x\"\n[material]\nyoung_modulus = \"stiff\"\npoisson_ratio = 0.35\n{INLINE_LAYOUT}"
            ),
            "young_modulus",
        ),
        (
            "syntax_error",
            format!("name = \"x\n{MATERIAL}{INLINE_LAYOUT}"),
            ":1:",
        ),
        (
            "missing_layout",
            format!("name = \"x\"\n{MATERIAL}"),
            "layout",
        ),
        (
            "missing_file",
            format!("name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\npath = \"no/such/file.json\"\n"),
            "layout.path",
        ),
        (
            "negative_modulus",
            format!("name = \"x\"\n{}{INLINE_LAYOUT}", MATERIAL.replace("2100.0", "-5.0")),
            "material.young_modulus",
        ),
        (
            "poisson_too_large",
            format!("name = \"x\"\n{}{INLINE_LAYOUT}", MATERIAL.replace("0.35", "0.7")),
            "material.poisson_ratio",
        ),
        (
            "nan_value",
            format!("name = \"x\"\n{}{INLINE_LAYOUT}", MATERIAL.replace("width = 1.0", "width = nan")),
            "material.cross_section.width",
        ),
        (
            "infinite_value",
            format!("name = \"x\"\n{}{INLINE_LAYOUT}", MATERIAL.replace("2100.0", "inf")),
            "material.young_modulus",
        ),
        (
            "empty_layout",
            format!("name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\njoints = []\ncurves = []\nfamilies = []\n"),
            "layout.curves",
        ),
        (
            "one_joint_curve",
            format!(
                "name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\njoints = [[0.0, 0.0], [1.0, 0.0]]\ncurves = [[0, 1], [1]]\nfamilies = [\"A\", \"B\"]\n"
            ),
            "layout.curves[1]",
        ),
        (
            "joint_out_of_range",
            format!(
                "name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\njoints = [[0.0, 0.0], [1.0, 0.0]]\ncurves = [[0, 7]]\nfamilies = [\"A\"]\n"
            ),
            "layout.curves[0]",
        ),
        (
            // Two A curves cross between joints: the planar layout cannot be cut flat.
            "self_intersecting",
            format!(
                "name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\n\
                 joints = [[0.0, 0.0], [10.0, 10.0], [0.0, 10.0], [10.0, 0.0]]\n\
                 curves = [[0, 1], [2, 3], [0, 2], [1, 3]]\n\
                 families = [\"A\", \"A\", \"B\", \"B\"]\n"
            ),
            "intersects itself",
        ),
        (
            "unknown_source",
            format!("name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"magic\"\n"),
            "layout.source",
        ),
        (
            "key_of_other_source",
            format!("name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"curves\"\npath = \"{curves_path}\"\nrows = 4\n"),
            "layout.rows",
        ),
        (
            "grid_one_row",
            format!("name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"grid\"\nrows = 1\ncolumns = 4\nspacing = 5.0\n"),
            "layout.rows",
        ),
        (
            "zero_spacing",
            format!("name = \"x\"\n{MATERIAL}\n[layout]\nsource = \"grid\"\nrows = 3\ncolumns = 4\nspacing = 0.0\n"),
            "layout.spacing",
        ),
        (
            "subdivision_too_small",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}subdivision = 2\n"),
            "layout.subdivision",
        ),
        (
            "flatten_without_flatten_layout",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[flatten]\ntopology = \"square\"\ngrid = [7, 7]\n"),
            "flatten",
        ),
        (
            "flatten_without_surface",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}"),
            "surface",
        ),
        (
            "flatten_unknown_topology",
            format!("name = \"x\"\n{MATERIAL}{}{SMALL_SURFACE}", FLATTEN_LAYOUT.replace("\"square\"", "\"hexagon\"")),
            "flatten.topology",
        ),
        (
            "flatten_grid_of_three",
            format!("name = \"x\"\n{MATERIAL}{}{SMALL_SURFACE}", FLATTEN_LAYOUT.replace("[4, 4]", "[4, 4, 4]")),
            "flatten.grid",
        ),
        (
            "flatten_grid_too_small",
            format!("name = \"x\"\n{MATERIAL}{}{SMALL_SURFACE}", FLATTEN_LAYOUT.replace("[4, 4]", "[1, 4]")),
            "flatten.grid[0]",
        ),
        (
            "flatten_rhombus_too_small",
            format!("name = \"x\"\n{MATERIAL}{}{SMALL_SURFACE}", FLATTEN_LAYOUT.replace("\"square\"", "\"rhombus\"").replace("[4, 4]", "[2, 4]")),
            "flatten.grid",
        ),
        (
            "flatten_negative_weight",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}w_eq = -1.0\n{SMALL_SURFACE}"),
            "flatten.w_eq",
        ),
        (
            "flatten_with_target_joint_file",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}{SMALL_SURFACE}\n[deploy]\nrigid = \"attract\"\ntarget_joints = \"{}\"\n", data("dome02/deployed_initial.json.gz")),
            "deploy.target_joints",
        ),
        (
            "flatten_bad_knots",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}{SMALL_SURFACE}knots_u = [0.0, 0.0, 0.0, 1.0, 1.0, 1.0]\n"),
            "surface.knots_u",
        ),
        (
            "flatten_degenerate_net",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}{LINE_SURFACE}"),
            "surface.control_points",
        ),
        (
            "flatten_grid_does_not_fit",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}{COLLAPSED_EDGE_SURFACE}"),
            "flatten.grid",
        ),
        (
            "optimise_zero_max_step",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\nmax_step = 0.0\n"),
            "optimise.max_step",
        ),
        (
            "unknown_surface_generator",
            format!("name = \"x\"\n{MATERIAL}{FLATTEN_LAYOUT}\n[surface]\ngenerator = \"triple-bumps\"\n"),
            "surface.generator",
        ),
        (
            "optimise_without_deploy",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[optimise]\nw_T = 1e4\n"),
            "optimise",
        ),
        (
            "optimise_unknown_key",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\nw_t = 1e4\n"),
            "optimise",
        ),
        (
            "optimise_negative_weight",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\nw_ip = -1.0\n"),
            "optimise.w_ip",
        ),
        (
            "optimise_bad_symmetry",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\nsymmetry = \"radial:1\"\n"),
            "optimise.symmetry",
        ),
        (
            "optimise_bad_features",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\nfeature_joints = [0, -3]\n"),
            "optimise.feature_joints[1]",
        ),
        (
            "optimise_bad_epsilon",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\nepsilon = 4.0\n"),
            "optimise.epsilon",
        ),
        (
            "optimise_bad_pgtol",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\n[optimise]\npgtol = 1.5\n"),
            "optimise.pgtol",
        ),
        (
            "optimise_clean_rest_state",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}rest_state = \"clean\"\n[deploy]\ntarget_angle = 1.2\n[optimise]\nw_T = 1e4\n"),
            "layout.rest_state",
        ),
        (
            "optimise_reference_without_fit",
            format!("name = \"x\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.2\n[optimise]\nw_T = 1e4\n", data("dome02/flat_initial.json.gz")),
            "layout.source",
        ),
        (
            "layout_bad_design",
            format!("name = \"x\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\ndesign = \"guess\"\n", data("dome02/flat_initial.json.gz")),
            "layout.design",
        ),
        (
            "layout_fit_control_points_without_fit",
            format!("name = \"x\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\ninterior_control_points = 2\n", data("dome02/flat_initial.json.gz")),
            "layout.interior_control_points",
        ),
        (
            "stress_unknown_state",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[stress]\nstates = [\"bent\"]\n"),
            "stress.states",
        ),
        (
            "stress_deployed_without_deploy",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[stress]\nstates = [\"deployed\"]\n"),
            "stress.states",
        ),
        (
            "bad_name",
            format!("name = \"../escape\"\n{MATERIAL}{INLINE_LAYOUT}"),
            "name",
        ),
        (
            "unknown_shape",
            format!("name = \"x\"\n{}{INLINE_LAYOUT}", MATERIAL.replace("rectangle", "hexagon")),
            "material.cross_section.shape",
        ),
        (
            "missing_material",
            format!("name = \"x\"\n{INLINE_LAYOUT}"),
            "material",
        ),
        (
            "deploy_angle_out_of_range",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 4.0\n"),
            "deploy.target_angle",
        ),
        (
            "deploy_weight_without_attract",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[deploy]\ntarget_angle = 1.2\nattraction_weight = 1e-4\n"),
            "deploy.attraction_weight",
        ),
        (
            "surface_size_mismatch",
            format!(
                "name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[surface]\ncontrol_points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]\nsize_u = 2\nsize_v = 2\n"
            ),
            "surface.control_points",
        ),
        (
            "surface_bad_degree",
            format!(
                "name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[surface]\npath = \"{}\"\ndegree_u = 9\n",
                data("saddle/surface_control_points.json.gz")
            ),
            "surface.degree_u",
        ),
        (
            "mobius_pole_inside_the_layout",
            format!(
                "name = \"x\"\n{MATERIAL}[layout]\nsource = \"grid\"\nrows = 3\ncolumns = 3\nspacing = 5.0\n\
                 [layout.mobius]\na = [1.0, 0.0]\nb = [0.0, 0.0]\nc = [1.0, 0.0]\nd = [-5.0, 0.0]\n"
            ),
            "layout.mobius",
        ),
        (
            "material_missing_young_modulus",
            format!(
                "name = \"x\"\n{}{INLINE_LAYOUT}",
                MATERIAL.replace("young_modulus = 2100.0\n", "")
            ),
            "material.young_modulus",
        ),
        (
            "cut_sheet_not_a_pair",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[cut]\nsheet = [600.0]\n"),
            "cut.sheet",
        ),
        (
            "cut_sheet_too_small",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[cut]\nsheet = [60.0, 40.0]\n"),
            "cut.sheet",
        ),
        (
            "unknown_rest_state",
            format!("name = \"x\"\n{MATERIAL}{}", INLINE_LAYOUT.replace("interior_control_points = 1", "interior_control_points = 1\nrest_state = \"relaxed\"")),
            "layout.rest_state",
        ),
        (
            "cut_unknown_nesting",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[cut]\nnesting = \"tetris\"\n"),
            "cut.nesting",
        ),
        (
            "cut_zero_spacing",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[cut]\nspacing = 0.0\n"),
            "cut.spacing",
        ),
        (
            "cut_narrowing_joints",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}\n[cut]\njoint_widening = 0.5\n"),
            "cut.joint_widening",
        ),
        (
            "wrong_family",
            format!("name = \"x\"\n{MATERIAL}{}", INLINE_LAYOUT.replace("\"B\", \"B\"", "\"B\", \"C\"")),
            "layout.families[3]",
        ),
        (
            "sweep_wrong_value",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}{SWEEP_DEPLOY}[sweep]\n\"deploy.target_angle\" = [1.1, \"wide\"]\n"),
            "sweep.deploy.target_angle",
        ),
        (
            "sweep_unknown_key",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}{SWEEP_DEPLOY}[sweep]\n\"deploy.target_angel\" = [1.1]\n"),
            "sweep.deploy.target_angel",
        ),
        (
            "sweep_not_a_section",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}{SWEEP_DEPLOY}[sweep]\n\"deplo.steps\" = [10]\n"),
            "sweep.deplo.steps",
        ),
        (
            "sweep_zip_lengths",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}{SWEEP_DEPLOY}[sweep]\nmode = \"zip\"\n\"deploy.target_angle\" = [1.1, 1.2]\n\"deploy.steps\" = [10]\n"),
            "sweep.deploy.steps",
        ),
        (
            "sweep_refused_value",
            format!("name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}{SWEEP_DEPLOY}[sweep]\n\"material.poisson_ratio\" = [0.35, 0.7]\n"),
            "sweep.material.poisson_ratio",
        ),
    ]
}

#[test]
fn malformed_jobs_give_one_clear_error_and_no_results() {
    let tmp = tempfile::tempdir().unwrap();
    let mut cases = malformed_jobs();
    cases.extend(malformed_data_files(tmp.path()));
    assert!(cases.len() >= 60);
    // Every error line, with the temporary folder and the repository replaced by placeholders:
    // compared with tests/data/malformed_errors.txt so that no message changes unnoticed
    // (`UPDATE_MALFORMED_SNAPSHOT=1` rewrites it, e.g. with `CSHELL_BATCH_BIN` set to a
    // previous build to check that a refactoring kept every message).
    let mut lines = Vec::new();
    for (name, body, needle) in cases {
        let file = tmp.path().join(format!("{name}.toml"));
        std::fs::write(&file, &body).unwrap();
        let out = tmp.path().join(format!("results-{name}"));
        let o = run(
            &[
                "run",
                file.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            tmp.path(),
        );
        assert!(!o.status.success(), "{name}: must fail");
        let err = stderr(&o);
        let error_lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(
            error_lines.len(),
            1,
            "{name}: one error line expected, got:\n{err}"
        );
        let line = error_lines[0];
        lines.push(format!(
            "{name}\t{}",
            line.replace(tmp.path().to_str().unwrap(), "<tmp>")
                .replace(ROOT, "<root>")
        ));
        assert!(
            line.contains(&format!("{name}.toml")),
            "{name}: error names the file: {line}"
        );
        assert!(
            line.contains(needle),
            "{name}: error mentions `{needle}`: {line}"
        );
        // The error points at a place: `file:line:col`, or names the key.
        let after = line.split(&format!("{name}.toml")).nth(1).unwrap_or("");
        let has_line = after.starts_with(':')
            && after[1..]
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_digit());
        assert!(
            has_line || line.contains("key `"),
            "{name}: error gives a line or a key: {line}"
        );
        // No results for the failed job.
        let job_dir = out.join("x");
        assert!(
            !job_dir.exists() || std::fs::read_dir(&job_dir).unwrap().next().is_none(),
            "{name}: left files in {}",
            job_dir.display()
        );
        // `check` rejects it too (a sheet too small for the beams included: the beams of the
        // design as given are checked before any stage).
        let c = run(&["check", file.to_str().unwrap()], tmp.path());
        assert!(!c.status.success(), "{name}: check must fail");
    }
    let snapshot = Path::new(ROOT).join("tests/data/malformed_errors.txt");
    let text = lines.join("\n") + "\n";
    if std::env::var_os("UPDATE_MALFORMED_SNAPSHOT").is_some() {
        std::fs::write(&snapshot, &text).unwrap();
    }
    let recorded = std::fs::read_to_string(&snapshot).unwrap();
    for (got, want) in text.lines().zip(recorded.lines()) {
        assert_eq!(got, want, "an error message changed");
    }
    assert_eq!(text.lines().count(), recorded.lines().count());
}

/// A data file of tests/data as its JSON.
fn data_json(path: &str) -> serde_json::Value {
    use std::io::Read;
    let raw = std::fs::read(data(path)).unwrap();
    let mut text = Vec::new();
    flate2::read::GzDecoder::new(&raw[..])
        .read_to_end(&mut text)
        .unwrap();
    serde_json::from_slice(&text).unwrap()
}

fn gzipped(text: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(text).unwrap();
    e.finish().unwrap()
}

/// Broken data files that jobs name (reference linkages, C-shell design files, control nets,
/// target joints): each written into `tmp` beside its job, which names it. (file name, job
/// body, text the error line must contain), as [`malformed_jobs`].
fn malformed_data_files(tmp: &Path) -> Vec<(&'static str, String, &'static str)> {
    let reference = data_json("dome02/flat_initial.json.gz");
    let cshell = data_json("dome02/cshell_initial.json.gz");
    let net = data_json("saddle/surface_control_points.json.gz");
    let with = |value: &serde_json::Value, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = value.clone();
        edit(&mut v);
        gzipped(&serde_json::to_vec(&v).unwrap())
    };
    let reference_job = |file: &Path| {
        format!(
            "name = \"x\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n",
            file.display()
        )
    };
    let curves_job = |file: &Path| {
        format!(
            "name = \"x\"\n{MATERIAL}[layout]\nsource = \"curves\"\npath = \"{}\"\n",
            file.display()
        )
    };
    let surface_job = |file: &Path| {
        format!(
            "name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}[surface]\npath = \"{}\"\n",
            file.display()
        )
    };
    let valid_gz = std::fs::read(data("dome02/flat_initial.json.gz")).unwrap();
    let mut corrupt_gz = valid_gz.clone();
    for b in &mut corrupt_gz[40..400] {
        *b ^= 0x5a;
    }
    let mut nan_text = serde_json::to_string(&reference).unwrap();
    nan_text = nan_text.replacen(
        "\"initial_min_rest_length\":",
        "\"initial_min_rest_length\":NaN,\"x\":",
        1,
    );
    type Job<'a> = &'a dyn Fn(&Path) -> String;
    let cases: Vec<(&'static str, Vec<u8>, Job, &'static str)> = vec![
        (
            "data_truncated_gzip",
            valid_gz[..valid_gz.len() / 2].to_vec(),
            &reference_job,
            "cannot read",
        ),
        (
            "data_corrupt_gzip",
            corrupt_gz,
            &reference_job,
            "cannot read",
        ),
        (
            "data_empty_file",
            Vec::new(),
            &reference_job,
            "not valid JSON",
        ),
        (
            "data_not_json",
            b"joints: 56\n".to_vec(),
            &reference_job,
            "not valid JSON",
        ),
        (
            "data_nan_token",
            nan_text.into_bytes(),
            &reference_job,
            "not valid JSON",
        ),
        (
            "data_reference_wrong_format",
            with(&reference, &|v| v["format"] = "something-else/1".into()),
            &reference_job,
            "format is",
        ),
        (
            "data_reference_missing_joints",
            with(&reference, &|v| {
                v.as_object_mut().unwrap().remove("joints");
            }),
            &reference_job,
            "joints",
        ),
        (
            "data_reference_joint_out_of_range",
            with(&reference, &|v| v["segments"][3]["end_joint"] = 9999.into()),
            &reference_job,
            "9999",
        ),
        (
            "data_reference_no_segments",
            with(&reference, &|v| v["segments"] = serde_json::json!([])),
            &reference_job,
            "segment",
        ),
        (
            "data_reference_wrong_type",
            with(&reference, &|v| v["joints"][0] = "a joint".into()),
            &reference_job,
            "invalid type",
        ),
        (
            "data_curves_bad_family",
            with(&cshell, &|v| v["curvesFamily"][2] = 7.into()),
            &curves_job,
            "curvesFamily[2] = 7",
        ),
        (
            "data_curves_subdivision_too_large",
            with(&cshell, &|v| v["subdivision"] = 1_000_000.into()),
            &curves_job,
            "subdivision is 1000000",
        ),
        (
            "data_curves_too_many_joints",
            with(&cshell, &|v| v["nJ"] = serde_json::json!(u64::MAX)),
            &curves_job,
            "joint entries",
        ),
        (
            "data_curves_dof_length",
            with(&cshell, &|v| {
                v["fullCurvesDoF"].as_array_mut().unwrap().pop();
            }),
            &curves_job,
            "fullCurvesDoF has",
        ),
        (
            "data_net_size_mismatch",
            with(&net, &|v| v["content"]["U"] = 7.into()),
            &surface_job,
            "control points for a",
        ),
        (
            "data_net_huge_size",
            with(&net, &|v| v["content"]["V"] = serde_json::json!(u64::MAX)),
            &surface_job,
            "control points for a",
        ),
        (
            "data_net_negative_size",
            with(&net, &|v| v["content"]["U"] = (-3).into()),
            &surface_job,
            "invalid value",
        ),
        (
            "data_target_joints_not_a_linkage",
            with(&net, &|_| {}),
            &|file: &Path| {
                format!(
                    "name = \"x\"\n[layout]\nsource = \"reference\"\npath = \"{}\"\n[deploy]\ntarget_angle = 1.3\nrigid = \"attract\"\ntarget_joints = \"{}\"\n",
                    data("dome02/flat_initial.json.gz"),
                    file.display()
                )
            },
            "deploy.target_joints",
        ),
    ];
    let mut out: Vec<(&'static str, String, &'static str)> = cases
        .into_iter()
        .map(|(name, bytes, job, needle)| {
            let file = tmp.join(format!("{name}.json.gz"));
            std::fs::write(&file, bytes).unwrap();
            (name, job(&file), needle)
        })
        .collect();
    out.extend(malformed_mesh_files(tmp));
    out
}

/// Broken target meshes (`[surface] mesh`): (file name with its extension, contents, text the
/// error line must contain).
fn malformed_mesh_files(tmp: &Path) -> Vec<(&'static str, String, &'static str)> {
    let ply_header = |vertices: &str, faces: bool| {
        format!(
            "ply\nformat ascii 1.0\nelement vertex {vertices}\nproperty double x\nproperty double y\nproperty double z\n{}end_header\n0 0 0\n1 0 0\n1 1 0\n{}",
            if faces { "element face 1\nproperty list uchar int vertex_indices\n" } else { "" },
            if faces { "3 0 1 2\n" } else { "" }
        )
    };
    let mut binary_stl = vec![0u8; 80];
    binary_stl.extend_from_slice(&1000u32.to_le_bytes());
    binary_stl.extend_from_slice(&[0xffu8; 50]);
    let cases: Vec<(&'static str, &'static str, Vec<u8>, &'static str)> = vec![
        ("mesh_obj_empty", "obj", Vec::new(), "no triangles"),
        (
            "mesh_obj_truncated_face",
            "obj",
            b"v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2".to_vec(),
            "at least 3 corners",
        ),
        (
            "mesh_obj_nan",
            "obj",
            b"v 0 0 0\nv NaN 0 0\nv 1 1 0\nf 1 2 3\n".to_vec(),
            "non-finite",
        ),
        (
            "mesh_obj_corner_out_of_range",
            "obj",
            b"v 0 0 0\nv 1 0 0\nf 1 2 9\n".to_vec(),
            "names no vertex",
        ),
        (
            "mesh_ply_huge_count",
            "ply",
            ply_header("4000000000", true).into_bytes(),
            "not a readable PLY",
        ),
        (
            "mesh_ply_no_faces",
            "ply",
            ply_header("3", false).into_bytes(),
            "no triangles",
        ),
        (
            "mesh_stl_truncated_binary",
            "stl",
            binary_stl,
            "neither a binary STL",
        ),
        (
            "mesh_stl_open_facet",
            "stl",
            b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n".to_vec(),
            "ends inside a facet",
        ),
        (
            "mesh_wrong_extension",
            "stp",
            b"ISO-10303-21;\n".to_vec(),
            "expected a file ending in .obj",
        ),
    ];
    cases
        .into_iter()
        .map(|(name, extension, bytes, needle)| {
            let file = tmp.join(format!("{name}.{extension}"));
            std::fs::write(&file, bytes).unwrap();
            let job = format!(
                "name = \"x\"\n{MATERIAL}{INLINE_LAYOUT}[surface]\nmesh = \"{}\"\n",
                file.display()
            );
            (name, job, needle)
        })
        .collect()
}
