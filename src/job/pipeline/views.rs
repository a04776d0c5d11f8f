//! The design views of a job: static SVG views of its flat and deployed states coloured by
//! stress, distance to the target and family (with `output.plots`), glTF models of the states
//! (with `output.meshes`) and the report's interactive view of those models (with
//! `output.report` and `output.viewer`).

use std::path::Path;

use nalgebra::Vector3;

use crate::export::colour::{linear, ColourMap, ColourScale};
use crate::export::glb::{glb_bytes, GlbMaterial, GlbMesh, FAMILY, TARGET_DISTANCE, VON_MISES};
use crate::export::mesh::{beam_mesh, BeamFields};
use crate::export::viewer::{
    loader_attribute, models_script, ViewerField, ViewerModel, MODELS_SCRIPT, VIEWER_ASSETS,
};
use crate::export::views::{
    figure_svg, stands_turned_over, BeamColouring, Figure, Legend, Panel, Projection, Scene,
};
use crate::geom::mesh::TriMesh;
use crate::job::manifest::{Job, StressState};
use crate::job::outcome::{InStage, IoContext, JobFailure, Stage, StageError};
use crate::job::pipeline::write_file;
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::stress::LinkageStress;

/// Which state a view shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewState {
    Flat,
    Deployed,
    /// With `[optimise]`: the initial design's deployed state.
    InitialDeployed,
}

impl ViewState {
    fn key(self) -> &'static str {
        match self {
            ViewState::Flat => "flat",
            ViewState::Deployed => "deployed",
            ViewState::InitialDeployed => "initial_deployed",
        }
    }

    fn label(self, optimised: bool) -> &'static str {
        match (self, optimised) {
            (ViewState::Flat, _) => "flat",
            (ViewState::Deployed, false) => "deployed",
            (ViewState::Deployed, true) => "optimised, deployed",
            (ViewState::InitialDeployed, _) => "initial design, deployed",
        }
    }
}

/// One state with its fields.
pub struct StateView<'a> {
    pub state: ViewState,
    pub linkage: &'a Linkage,
    pub stress: &'a LinkageStress,
    /// Per segment, per centreline vertex: distance to the target surface (deployed states).
    pub target_distance: Option<Vec<Vec<f64>>>,
}

/// What the views stage wrote, for the report.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DesignViews {
    /// `(file, caption)` of every SVG view.
    pub figures: Vec<(String, String)>,
    /// The `.glb` files of the interactive view, when it was written.
    pub viewer_models: Option<Vec<String>>,
}

/// What the views draw beside the states.
pub struct ViewContext<'a> {
    pub target: Option<&'a TriMesh>,
    /// A flatten job's target joints on the surface.
    pub flatten_targets: Option<&'a [Vector3<f64>]>,
}

/// The mechanics' states with their fields, as the pipeline holds them.
pub struct StateInputs<'a> {
    pub states: &'a [(StressState, Linkage)],
    /// Per state.
    pub stresses: &'a [LinkageStress],
    /// Per state: per segment, per centreline vertex, the distance to the target.
    pub distances: &'a [Option<Vec<Vec<f64>>>],
    /// With `[optimise]`: the initial design's deployed state and its distances.
    pub initial_deployed: Option<(&'a Linkage, Option<Vec<Vec<f64>>>)>,
}

/// Evaluates the initial design's stresses (with `[optimise]`) and writes the design views of
/// all states ([`write_design_views`]).
pub fn write_state_views(
    job: &Job,
    material: &Material,
    rods: &[usize],
    inputs: StateInputs,
    context: &ViewContext,
    dir: &Path,
) -> Result<DesignViews, JobFailure> {
    let initial = match inputs.initial_deployed {
        Some((linkage, distances)) => {
            let stresses = crate::job::pipeline::stress::state_stresses(
                job,
                material,
                rods,
                &[(StressState::Deployed, linkage.clone())],
            )?;
            stresses.into_iter().next().map(|s| (linkage, s, distances))
        }
        None => None,
    };
    let mut views: Vec<StateView> = inputs
        .states
        .iter()
        .zip(inputs.stresses)
        .zip(inputs.distances)
        .map(|(((state, linkage), stress), distances)| StateView {
            state: match state {
                StressState::Flat => ViewState::Flat,
                StressState::Deployed => ViewState::Deployed,
            },
            linkage,
            stress,
            target_distance: distances.clone(),
        })
        .collect();
    if let Some((linkage, stress, distances)) = &initial {
        views.push(StateView {
            state: ViewState::InitialDeployed,
            linkage,
            stress,
            target_distance: distances.clone(),
        });
    }
    write_design_views(job, material, rods, &views, context, dir)
}

/// Writes the job's design views; see the module docs.
fn write_design_views(
    job: &Job,
    material: &Material,
    rods: &[usize],
    states: &[StateView],
    context: &ViewContext,
    dir: &Path,
) -> Result<DesignViews, JobFailure> {
    let mut out = DesignViews::default();
    // Every 3D view of the job, static or interactive, shows the shell the way its deployed
    // state stands.
    let turned_over = states
        .iter()
        .find(|v| v.state == ViewState::Deployed)
        .is_some_and(|d| stands_turned_over(&joints(d.linkage)));
    if job.output.plots {
        for (file, caption, svg) in figures(job, states, context, turned_over) {
            write_file(dir, &file, svg.as_bytes())?;
            out.figures.push((file, caption));
        }
    }
    if !job.output.meshes {
        return Ok(out);
    }
    let optimised = states.iter().any(|s| s.state == ViewState::InitialDeployed);
    // The deployed states (initial and optimised) share their colour scales, so that switching
    // between them in the viewer compares like with like; the flat state, whose stresses are
    // orders of magnitude smaller, has its own.
    let deployed: Vec<&StateView> = states
        .iter()
        .filter(|s| s.state != ViewState::Flat)
        .collect();
    let deployed_scales = (
        stress_scale(deployed.iter().copied()),
        distance_scale(job, deployed.iter().copied()),
    );
    let mut models = Vec::new();
    // The viewer's order: the result first.
    for state in [
        ViewState::Deployed,
        ViewState::InitialDeployed,
        ViewState::Flat,
    ] {
        let Some(view) = states.iter().find(|s| s.state == state) else {
            continue;
        };
        let scales = match state {
            ViewState::Flat => (stress_scale([view]), distance_scale(job, [view])),
            _ => deployed_scales.clone(),
        };
        let model = state_model(
            job,
            material,
            rods,
            view,
            &scales,
            context.target,
            optimised,
        )?;
        write_file(dir, &model.file, &model.glb)?;
        models.push(ViewerModel {
            turned_over: turned_over && state != ViewState::Flat,
            ..model
        });
    }
    if job.output.report && job.output.viewer && !models.is_empty() {
        for (file, bytes) in VIEWER_ASSETS {
            let path = dir.join(file);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)
                    .io_context(|| format!("cannot create {}", parent.display()))?;
            }
            write_file(dir, file, bytes)?;
        }
        write_file(dir, MODELS_SCRIPT, models_script(&models).as_bytes())?;
        out.viewer_models = Some(models.into_iter().map(|m| m.file).collect());
    }
    Ok(out)
}

/// Family of every segment (B when it hangs on its joints as rod B).
fn families(linkage: &Linkage) -> Vec<u8> {
    linkage
        .segments()
        .iter()
        .map(|s| u8::from(s.is_family_b()))
        .collect()
}

fn joints(linkage: &Linkage) -> Vec<[f64; 3]> {
    linkage
        .joints()
        .iter()
        .map(|j| [j.position.x, j.position.y, j.position.z])
        .collect()
}

/// Per segment, per centreline vertex: the von Mises stress.
fn stress_values(stress: &LinkageStress) -> Vec<Vec<f64>> {
    stress
        .segments
        .iter()
        .map(|s| s.vertices.iter().map(|v| v.von_mises).collect())
        .collect()
}

fn stress_scale<'a>(views: impl IntoIterator<Item = &'a StateView<'a>>) -> ColourScale {
    let values: Vec<f64> = views
        .into_iter()
        .flat_map(|v| v.stress.reported_von_mises())
        .collect();
    ColourScale::covering(ColourMap::Viridis, &values, "von Mises stress (MPa)")
}

fn distance_scale<'a>(
    job: &Job,
    views: impl IntoIterator<Item = &'a StateView<'a>>,
) -> ColourScale {
    let values: Vec<f64> = views
        .into_iter()
        .filter_map(|v| v.target_distance.as_ref())
        .flatten()
        .flatten()
        .copied()
        .collect();
    let mut scale = ColourScale::covering(
        ColourMap::Plasma,
        &values,
        format!("distance to the target surface ({})", job.units.name()),
    );
    // Distances start at zero: a fit is judged against it.
    scale.min = 0.0;
    scale
}

const VIEWS: [Projection; 3] = [Projection::Top, Projection::Front, Projection::Oblique];

/// One SVG figure: `(file, caption, svg)`.
type FigureFile = (String, String, String);

/// The SVG figures the states allow: `(file, caption, svg)`.
fn figures(
    job: &Job,
    states: &[StateView],
    context: &ViewContext,
    turned_over: bool,
) -> Vec<FigureFile> {
    let find = |s: ViewState| states.iter().find(|v| v.state == s);
    let (flat, deployed, initial) = (
        find(ViewState::Flat),
        find(ViewState::Deployed),
        find(ViewState::InitialDeployed),
    );
    let optimised = initial.is_some();
    let mut out = Vec::new();
    if let Some(d) = deployed {
        deployed_figures(job, d, optimised, context, turned_over, &mut out);
    }
    if let Some(f) = flat {
        out.push(flat_figure(&job.name, f));
    }
    if let (Some(i), Some(d)) = (initial, deployed) {
        optimisation_figures(job, [i, d], context, turned_over, &mut out);
    }
    if let (Some(targets), Some(surface), Some(f), Some(d)) =
        (context.flatten_targets, context.target, flat, deployed)
    {
        out.push(flatten_figure(
            &job.name,
            targets,
            surface,
            [f, d],
            turned_over,
        ));
    }
    out
}

/// A figure with one row per `(label, scene)`, each in the top, front and oblique views.
fn three_views(
    title: String,
    rows: Vec<(&str, &Scene)>,
    legend: Legend,
    turned_over: bool,
) -> String {
    figure_svg(&Figure {
        title,
        rows: rows
            .into_iter()
            .map(|(label, scene)| {
                VIEWS
                    .iter()
                    .enumerate()
                    .map(|(c, &p)| Panel {
                        caption: if label.is_empty() {
                            p.name().to_string()
                        } else {
                            format!("{label}, {}", p.name())
                        },
                        scene,
                        projection: p,
                        frame: c,
                        turned_over,
                    })
                    .collect()
            })
            .collect(),
        legend,
    })
}

/// The beams of a state coloured by von Mises stress.
fn stress_scene(v: &StateView) -> Scene<'static> {
    Scene {
        polylines: v.linkage.centerline_polylines(),
        colouring: BeamColouring::Values(stress_values(v.stress)),
        joints: Vec::new(),
        surface: None,
        surface_opacity: 0.0,
    }
}

/// The beams of a state coloured by their distance to the target, over the faint target
/// surface (for states with distances).
fn distance_scene<'a>(v: &StateView, context: &ViewContext<'a>) -> Option<Scene<'a>> {
    v.target_distance.as_ref().map(|d| Scene {
        polylines: v.linkage.centerline_polylines(),
        colouring: BeamColouring::Values(d.clone()),
        joints: Vec::new(),
        surface: context.target,
        surface_opacity: 0.2,
    })
}

/// The deployed state by stress and, with a target, by distance to it.
fn deployed_figures(
    job: &Job,
    d: &StateView,
    optimised: bool,
    context: &ViewContext,
    turned_over: bool,
    out: &mut Vec<FigureFile>,
) {
    let name = &job.name;
    let scale = stress_scale([d]);
    let scene = stress_scene(d);
    out.push((
        "view_deployed_stress.svg".to_string(),
        format!(
            "{name}: the {} beams coloured by von Mises stress (top, front, oblique views; the colour range is that of the reported vertices)",
            d.state.label(optimised)
        ),
        three_views(
            format!("{name}: {} state, von Mises stress", d.state.label(optimised)),
            vec![("", &scene)],
            Legend::Scale(scale),
            turned_over,
        ),
    ));
    if let Some(scene) = distance_scene(d, context) {
        out.push((
            "view_deployed_deviation.svg".to_string(),
            format!(
                "{name}: the {} beams coloured by the distance of their centrelines to the target surface (drawn faintly)",
                d.state.label(optimised)
            ),
            three_views(
                format!("{name}: {} state, distance to the target", d.state.label(optimised)),
                vec![("", &scene)],
                Legend::Scale(distance_scale(job, [d])),
                turned_over,
            ),
        ));
    }
}

/// The flat layout from the top, beams by family, with the joints.
fn flat_figure(name: &str, f: &StateView) -> FigureFile {
    let scene = Scene {
        polylines: f.linkage.centerline_polylines(),
        colouring: BeamColouring::Families(families(f.linkage)),
        joints: joints(f.linkage),
        surface: None,
        surface_opacity: 0.0,
    };
    let svg = figure_svg(&Figure {
        title: format!("{name}: flat layout (the cut and assembled state)"),
        rows: vec![vec![Panel {
            caption: "top".to_string(),
            scene: &scene,
            projection: Projection::Top,
            frame: 0,
            turned_over: false,
        }]],
        legend: Legend::Families,
    });
    (
        "view_flat.svg".to_string(),
        format!("{name}: the flat layout, beams coloured by family, with the joints"),
        svg,
    )
}

/// The initial and the optimised design deployed (`[initial, deployed]`), side by side by
/// stress and, with a target, by distance to it (shared colour scales).
fn optimisation_figures(
    job: &Job,
    [i, d]: [&StateView; 2],
    context: &ViewContext,
    turned_over: bool,
    out: &mut Vec<FigureFile>,
) {
    let name = &job.name;
    let scale = stress_scale([i, d]);
    let (si, sd) = (stress_scene(i), stress_scene(d));
    out.push((
        "view_optimisation_stress.svg".to_string(),
        format!("{name}: the initial and the optimised design deployed, by von Mises stress (same views, same colour scale)"),
        three_views(
            format!("{name}: initial and optimised design, von Mises stress"),
            vec![("initial", &si), ("optimised", &sd)],
            Legend::Scale(scale),
            turned_over,
        ),
    ));
    if let (Some(si), Some(sd)) = (distance_scene(i, context), distance_scene(d, context)) {
        out.push((
            "view_optimisation_deviation.svg".to_string(),
            format!("{name}: the initial and the optimised design deployed, by distance to the target surface (same views, same colour scale)"),
            three_views(
                format!("{name}: initial and optimised design, distance to the target"),
                vec![("initial", &si), ("optimised", &sd)],
                Legend::Scale(distance_scale(job, [i, d])),
                turned_over,
            ),
        ));
    }
}

/// A flatten job's story: the target surface with its joints, the planarised flat layout
/// (`[flat, deployed]`) and the deployed result over the surface.
fn flatten_figure(
    name: &str,
    targets: &[Vector3<f64>],
    surface: &TriMesh,
    [f, d]: [&StateView; 2],
    turned_over: bool,
) -> FigureFile {
    let surface_scene = Scene {
        polylines: Vec::new(),
        colouring: BeamColouring::Families(Vec::new()),
        joints: targets.iter().map(|p| [p.x, p.y, p.z]).collect(),
        surface: Some(surface),
        surface_opacity: 0.35,
    };
    let flat_scene = Scene {
        polylines: f.linkage.centerline_polylines(),
        colouring: BeamColouring::Families(families(f.linkage)),
        joints: joints(f.linkage),
        surface: None,
        surface_opacity: 0.0,
    };
    let deployed_scene = Scene {
        polylines: d.linkage.centerline_polylines(),
        colouring: BeamColouring::Families(families(d.linkage)),
        joints: Vec::new(),
        surface: Some(surface),
        surface_opacity: 0.2,
    };
    let svg = figure_svg(&Figure {
        title: format!("{name}: from the surface to the flat layout and back"),
        rows: vec![vec![
            Panel {
                caption: "target surface and joints, oblique".to_string(),
                scene: &surface_scene,
                projection: Projection::Oblique,
                frame: 0,
                turned_over,
            },
            Panel {
                caption: "planarised layout, top".to_string(),
                scene: &flat_scene,
                projection: Projection::Top,
                frame: 1,
                turned_over: false,
            },
            Panel {
                caption: "deployed, oblique".to_string(),
                scene: &deployed_scene,
                projection: Projection::Oblique,
                frame: 0,
                turned_over,
            },
        ]],
        legend: Legend::Families,
    });
    (
        "view_flatten.svg".to_string(),
        format!("{name}: the target surface with its joints, the planarised flat layout and the deployed result"),
        svg,
    )
}

/// The `.glb` model of one state: its beams (stress colours, the fields as custom attributes)
/// and, for a deployed state, the target surface; `scales` are the (stress, distance) colour
/// scales.
fn state_model(
    job: &Job,
    material: &Material,
    rods: &[usize],
    view: &StateView,
    scales: &(ColourScale, ColourScale),
    target: Option<&TriMesh>,
    optimised: bool,
) -> Result<ViewerModel, JobFailure> {
    let fields = BeamFields {
        stress: Some(view.stress),
        target_distance: view.target_distance.as_deref(),
        ..BeamFields::default()
    };
    let invalid = |what: String| JobFailure::stage_bare(Stage::Meshes, StageError::Invalid(what));
    let mesh =
        beam_mesh(view.linkage, &material.boundary_points, rods, &fields).ok_or_else(|| {
            invalid(format!(
                "{}: cannot sweep the {} beams",
                job.file.display(),
                view.state.key()
            ))
        })?;
    let (stress_scale, distance_scale) = scales;
    let von_mises = mesh.von_mises.clone().unwrap_or_default();
    let colours = von_mises
        .iter()
        .map(|&v| linear(stress_scale.colour(v)))
        .collect();
    let mut scalars = vec![(VON_MISES, von_mises.iter().map(|&v| v as f32).collect())];
    let mut described = serde_json::Map::new();
    described.insert(
        format!("_{VON_MISES}"),
        "von Mises stress of the centreline vertex, MPa".into(),
    );
    let mut viewer_fields = vec![ViewerField {
        key: "stress",
        attribute: loader_attribute(VON_MISES),
        label: "von Mises stress".to_string(),
        unit: "MPa".to_string(),
        map: Some(stress_scale.map),
        min: stress_scale.min,
        max: stress_scale.max,
    }];
    if let Some(d) = &mesh.target_distance {
        let scale = distance_scale;
        scalars.push((TARGET_DISTANCE, d.iter().map(|&v| v as f32).collect()));
        described.insert(
            format!("_{TARGET_DISTANCE}"),
            format!(
                "distance of the centreline vertex to the target surface, {}",
                job.units.name()
            )
            .into(),
        );
        viewer_fields.push(ViewerField {
            key: "deviation",
            attribute: loader_attribute(TARGET_DISTANCE),
            label: "distance to the target surface".to_string(),
            unit: job.units.name().to_string(),
            map: Some(scale.map),
            min: scale.min,
            max: scale.max,
        });
    }
    let family: Vec<f32> = mesh
        .family
        .as_ref()
        .map(|f| f.iter().map(|&v| f32::from(v)).collect())
        .unwrap_or_default();
    scalars.push((FAMILY, family));
    described.insert(format!("_{FAMILY}"), "0 = family A, 1 = family B".into());
    viewer_fields.push(ViewerField {
        key: "family",
        attribute: loader_attribute(FAMILY),
        label: "family".to_string(),
        unit: String::new(),
        map: None,
        min: 0.0,
        max: 1.0,
    });
    let beams_name = format!("{} beams", view.state.label(optimised));
    let mut meshes = vec![GlbMesh {
        name: &beams_name,
        positions: &mesh.vertices,
        faces: &mesh.faces,
        colours: Some(colours),
        scalars,
        material: GlbMaterial::Beams,
    }];
    let surface_vertices: Vec<[f64; 3]>;
    if let (Some(t), true) = (target, view.state != ViewState::Flat) {
        surface_vertices = t.vertex_arrays();
        meshes.push(GlbMesh {
            name: "target surface",
            positions: &surface_vertices,
            faces: t.faces(),
            colours: None,
            scalars: Vec::new(),
            material: GlbMaterial::Surface,
        });
    }
    let extras = serde_json::json!({
        "job": job.name,
        "state": view.state.key(),
        "units": job.units.name(),
        "attributes": described,
        "von_mises_range_MPa": [stress_scale.min, stress_scale.max],
    });
    let glb =
        glb_bytes(&meshes, job.units.to_mm() / 1000.0, &extras).in_stage_bare(Stage::Meshes)?;
    Ok(ViewerModel {
        key: view.state.key().to_string(),
        label: view.state.label(optimised).to_string(),
        file: format!("beams_{}.glb", view.state.key()),
        glb,
        fields: viewer_fields,
        turned_over: false,
    })
}
