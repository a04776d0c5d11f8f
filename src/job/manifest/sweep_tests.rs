use std::path::Path;

use super::*;

/// A complete small job: an inline curve network deployed to an angle (no files needed).
const BASE: &str = r#"name = "small"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = { shape = "rectangle", width = 1.0, thickness = 0.2 }
[layout]
source = "curves"
joints = [[0.0, 0.0], [10.0, 0.0], [3.0, 8.0], [13.0, 8.0]]
curves = [[0, 1], [2, 3], [0, 2], [1, 3]]
families = ["A", "A", "B", "B"]
interior_control_points = 1
[deploy]
target_angle = 1.2
steps = 10
"#;

fn jobs(sweep: &str) -> Result<Vec<Job>, JobError> {
    parse_jobs(Path::new("sweep.toml"), &format!("{BASE}{sweep}"))
}

fn names(jobs: &[Job]) -> Vec<&str> {
    jobs.iter().map(|j| j.name.as_str()).collect()
}

#[test]
fn a_file_without_a_sweep_is_one_job() {
    let jobs = jobs("").unwrap();
    assert_eq!(names(&jobs), ["small"]);
    assert!(jobs[0].sweep.is_none());
    assert_eq!(jobs[0].text, BASE);
}

#[test]
fn the_product_of_two_lists_in_odometer_order() {
    let jobs =
        jobs("[sweep]\n\"deploy.target_angle\" = [1.1, 1.3]\n\"deploy.steps\" = [10, 20, 30]\n")
            .unwrap();
    assert_eq!(
        names(&jobs),
        [
            "small/target_angle=1.1,steps=10",
            "small/target_angle=1.1,steps=20",
            "small/target_angle=1.1,steps=30",
            "small/target_angle=1.3,steps=10",
            "small/target_angle=1.3,steps=20",
            "small/target_angle=1.3,steps=30",
        ]
    );
    // Each variant is the job with its values, as a parse of its own text shows.
    let last = &jobs[5];
    let deploy = last.deploy.as_ref().unwrap();
    assert_eq!(deploy.target_angle, Some(1.3));
    assert_eq!(deploy.steps, 30);
    let point = last.sweep.as_ref().unwrap();
    assert_eq!(point.base, "small");
    assert_eq!(point.index, 5);
    assert_eq!(point.values[0].key, "deploy.target_angle");
    assert_eq!(point.values[1].value, toml::Value::Integer(30));
    let reparsed = parse_job(Path::new("sweep.toml"), &last.text).unwrap();
    assert_eq!(reparsed.deploy, last.deploy);
    // Texts differ per variant (each variant's hash is its own).
    assert_ne!(jobs[0].text, jobs[1].text);
}

#[test]
fn zip_pairs_the_lists_and_needs_one_length() {
    let jobs = jobs(
        "[sweep]\nmode = \"zip\"\n\"deploy.target_angle\" = [1.1, 1.3]\n\"deploy.steps\" = [10, 20]\n",
    )
    .unwrap();
    assert_eq!(
        names(&jobs),
        [
            "small/target_angle=1.1,steps=10",
            "small/target_angle=1.3,steps=20"
        ]
    );
    let e = parse_jobs(
        Path::new("sweep.toml"),
        &format!(
            "{BASE}[sweep]\nmode = \"zip\"\n\"deploy.target_angle\" = [1.1, 1.3]\n\"deploy.steps\" = [10]\n"
        ),
    )
    .unwrap_err();
    assert_eq!(e.key.as_deref(), Some("sweep.deploy.steps"));
    assert!(e.message.contains("`deploy.steps` has 1"), "{e}");
    assert_eq!(e.location.map(|l| l.0), Some(BASE.lines().count() + 4));
}

#[test]
fn nested_and_quoted_paths_are_the_same_sweep() {
    let quoted = jobs("[sweep]\n\"deploy.target_angle\" = [1.1, 1.3]\n").unwrap();
    let nested = jobs("[sweep]\ndeploy.target_angle = [1.1, 1.3]\n").unwrap();
    assert_eq!(names(&quoted), names(&nested));
    assert_eq!(quoted[1].deploy, nested[1].deploy);
}

#[test]
fn numbers_read_short_and_tables_by_their_strings() {
    let jobs = jobs(concat!(
        "[sweep]\n",
        "\"material.young_modulus\" = [6e4, 2100.0, 0.0245]\n",
        "\"material.cross_section\" = [\n",
        "  { shape = \"rectangle\", width = 1.0, thickness = 0.2 },\n",
        "  { shape = \"ellipse\", semi_axis_a = 0.6, semi_axis_b = 0.1 },\n",
        "]\n",
    ))
    .unwrap();
    assert_eq!(
        names(&jobs)[..4],
        [
            "small/young_modulus=6e4,cross_section=rectangle",
            "small/young_modulus=6e4,cross_section=ellipse",
            "small/young_modulus=2100,cross_section=rectangle",
            "small/young_modulus=2100,cross_section=ellipse",
        ]
    );
    assert_eq!(
        names(&jobs)[4],
        "small/young_modulus=0.0245,cross_section=rectangle"
    );
}

#[test]
fn a_wrong_value_is_reported_at_its_sweep_entry() {
    let e = jobs("[sweep]\n\"deploy.target_angle\" = [1.1, \"wide\", 1.3]\n").unwrap_err();
    assert_eq!(e.key.as_deref(), Some("sweep.deploy.target_angle"));
    assert!(e.message.starts_with("value 2 of 3 (\"wide\")"), "{e}");
    assert_eq!(e.location, Some((BASE.lines().count() + 2, 1)));
    // A value of the right type that the validator refuses.
    let e = jobs("[sweep]\n\"deploy.steps\" = [10, 0]\n").unwrap_err();
    assert_eq!(e.key.as_deref(), Some("sweep.deploy.steps"));
    assert!(e.message.starts_with("value 2 of 2 (0)"), "{e}");
}

#[test]
fn bad_paths_name_the_sweep_key() {
    for (sweep, key, says) in [
        (
            "\"deplo.target_angle\" = [1.0]",
            "sweep.deplo.target_angle",
            "not a job section",
        ),
        (
            "\"deploy.target_angel\" = [1.0]",
            "sweep.deploy.target_angel",
            "unknown field",
        ),
        ("\"deploy\" = [1.0]", "sweep.deploy", "is a section"),
        ("\"name\" = [\"a\", \"b\"]", "sweep.name", "cannot be swept"),
        (
            "\"deploy.target_angle\" = 1.2",
            "sweep.deploy.target_angle",
            "expected a list",
        ),
        (
            "\"deploy.target_angle\" = []",
            "sweep.deploy.target_angle",
            "non-empty",
        ),
        (
            "\"deploy.target_angle.x\" = [1.0]",
            "sweep.deploy.target_angle.x",
            "not a table",
        ),
        (
            "mode = \"grid\"\n\"deploy.steps\" = [1]",
            "sweep.mode",
            "zip",
        ),
        (
            "\"deploy.steps\" = [1, 2]\ndeploy.steps = [3]",
            "sweep.deploy.steps",
            "overlaps the swept key `deploy.steps`",
        ),
        (
            "\"material.cross_section\" = [{ shape = \"rectangle\", width = 1.0, thickness = 0.2 }]\n\"material.cross_section.width\" = [1.0]",
            "sweep.material.cross_section.width",
            "overlaps",
        ),
        (
            "\"deploy.steps\" = [10, 20, 10]",
            "sweep.deploy.steps",
            "names 10 twice",
        ),
    ] {
        let e = jobs(&format!("[sweep]\n{sweep}\n")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some(key), "{sweep}: {e}");
        assert!(e.message.contains(says), "{sweep}: {e}");
        assert!(e.location.is_some(), "{sweep}: {e}");
        assert!(!e.to_string().contains('\n'));
    }
}

#[test]
fn an_error_outside_the_sweep_points_at_the_file() {
    let text = format!(
        "{}[sweep]\n\"deploy.steps\" = [10, 20]\n",
        BASE.replace("poisson_ratio = 0.35", "poisson_ratio = 0.7")
    );
    let e = parse_jobs(Path::new("sweep.toml"), &text).unwrap_err();
    assert_eq!(e.key.as_deref(), Some("material.poisson_ratio"));
    assert_eq!(e.location.map(|l| l.0), Some(4));
}

#[test]
fn values_that_read_alike_keep_their_names_when_the_list_grows() {
    // A list item on a line of its own does not end the [sweep] table for the locator.
    let e =
        jobs("[sweep]\n\"deploy.steps\" = [\n  10,\n]\n\"deploy.target_angle\" = [\n  [1.0],\n]\n")
            .unwrap_err();
    assert_eq!(e.key.as_deref(), Some("sweep.deploy.target_angle"), "{e}");
    assert_eq!(
        e.location.map(|l| l.0),
        Some(BASE.lines().count() + 5),
        "{e}"
    );
    let rect = |w: f64| format!("{{ shape = \"rectangle\", width = {w}, thickness = 0.2 }}");
    let sweep = |items: &[String]| {
        jobs(&format!(
            "[sweep]\n\"material.cross_section\" = [{}]\n",
            items.join(", ")
        ))
        .unwrap()
    };
    let before = sweep(&[rect(1.0), rect(0.8)]);
    let after = sweep(&[rect(1.0), rect(0.8), rect(0.6)]);
    assert!(
        before[0].name.starts_with("small/cross_section=rectangle-"),
        "{}",
        before[0].name
    );
    assert_ne!(before[0].name, before[1].name);
    assert_eq!(names(&before), names(&after)[..2]);
}
