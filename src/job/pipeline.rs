//! Runs one validated job: builds its inputs from files, calls the stages, writes the results.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::design::spline_map::SplineMapOptions;
use crate::export::atomic::{write_atomic, write_json_atomic};
use crate::export::design_json::{design_json, MaterialOut};
use crate::export::metrics::{
    CutMetrics, DeviationMetrics, Machine, Metrics, StageMetrics, StressMetrics, SurfaceMetrics,
    METRICS_FORMAT,
};
use crate::geom::bspline::{preprocess_saddle, BSplineSurface};
use crate::geom::mesh::TriMesh;
use crate::geom::network::{CurveNetwork, NetworkCurve, PlanarDesign};
use crate::import::linkage::ReferenceLinkage;
use crate::job::manifest::{
    DeploySpec, Job, LayoutSource, PredictionMode, RigidMode, StressState, SurfaceNet, SurfaceSpec,
};
use crate::linkage::model::Linkage;
use crate::rod::material::{Material, StoredMaterial};
use crate::rod::section::SectionOptions;
use crate::solve::continuation::Prediction;
use crate::stages::deploy::{linkage_from_design, DeployResult};
use crate::stages::layout::{flat_design_from_planar, FlatDesign, LayoutOptions};

/// Receives the name of each stage as it starts (the CLI shows it on the job's progress bar).
pub trait StageObserver: Sync {
    fn stage(&self, stage: &str);
}

/// An observer that ignores everything (tests, library use).
pub struct Quiet;

impl StageObserver for Quiet {
    fn stage(&self, _stage: &str) {}
}

/// Default discretisation when neither the job nor the design file gives one (MATH.md §0, §1.5).
const DEFAULT_SUBDIVISION: usize = 10;
const DEFAULT_MULT: usize = 5;

/// Builds the planar design of a job whose layout is spline based.
fn planar_design(job: &Job) -> Result<(PlanarDesign, Option<usize>, Option<usize>)> {
    use crate::geom::layout;
    let icp = |n: usize, k: usize| vec![k; n];
    Ok(match &job.layout.source {
        LayoutSource::Reference { path } => anyhow::bail!(
            "{}: a reference linkage carries no spline design",
            path.display()
        ),
        LayoutSource::CurvesFile { path } => {
            let file = crate::import::cshell::read_cshell_design(path)?;
            (file.design, Some(file.subdivision), Some(file.mult))
        }
        LayoutSource::InlineCurves {
            joints,
            curves,
            families,
            interior_control_points,
            offsets,
        } => {
            let network = CurveNetwork {
                num_joints: joints.len(),
                curves: curves
                    .iter()
                    .zip(families)
                    .map(|(c, f)| NetworkCurve {
                        joints: c.clone(),
                        family: *f,
                        interior_control_points: icp(c.len() - 1, *interior_control_points),
                    })
                    .collect(),
            };
            let mut q: Vec<f64> = joints.iter().flat_map(|p| [p[0], p[1]]).collect();
            let m = network.num_offsets();
            match offsets {
                Some(o) if o.len() != m => anyhow::bail!(
                    "{}: key `layout.offsets`: expected {m} offsets (one per interior control point), found {}",
                    job.file.display(),
                    o.len()
                ),
                Some(o) => q.extend_from_slice(o),
                None => q.extend(std::iter::repeat_n(0.0, m)),
            }
            let design = PlanarDesign::new(network, q)
                .with_context(|| format!("{}: key `layout.curves`", job.file.display()))?;
            (design, None, None)
        }
        LayoutSource::Grid {
            rows,
            columns,
            spacing,
            angle_deg,
            interior_control_points,
            mobius,
        } => {
            let grid = layout::regular_grid(&layout::RegularGrid {
                n_u: *rows,
                n_v: *columns,
                spacing_u: *spacing,
                spacing_v: *spacing,
                angle: angle_deg.to_radians(),
                interior_control_points: *interior_control_points,
            })?;
            let design = match mobius {
                Some(m) => {
                    let c = |v: [f64; 2]| nalgebra::Complex::new(v[0], v[1]);
                    let map = layout::MobiusMap::new(c(m.a), c(m.b), c(m.c), c(m.d))?;
                    layout::mobius_transform(&grid, &map)?
                }
                None => grid,
            };
            (design, None, None)
        }
        LayoutSource::Rhombus {
            rows,
            columns,
            spacing,
            interior_control_points,
        } => (
            layout::rhombus_grid(&layout::RhombusGrid {
                n_x: *columns,
                n_y: *rows,
                spacing_x: *spacing,
                spacing_y: *spacing,
                interior_control_points: *interior_control_points,
            })?,
            None,
            None,
        ),
        LayoutSource::Radial {
            spokes,
            rings,
            inner_radius,
            outer_radius,
            interior_control_points,
        } => (
            layout::radial_grid(&layout::RadialGrid {
                num_spokes: *spokes,
                num_rings: *rings,
                inner_radius: *inner_radius,
                outer_radius: *outer_radius,
                twist: 0.0,
                interior_control_points: *interior_control_points,
            })?,
            None,
            None,
        ),
    })
}

/// The layout stage with its file inputs. Returns the flat design and, for reference
/// linkages, the material stored in the file.
pub fn build_flat_design(job: &Job) -> Result<FlatDesign> {
    Ok(build_flat_design_and_reference(job)?.0)
}

/// The layout stage; for reference layouts also the imported linkage itself.
fn build_flat_design_and_reference(job: &Job) -> Result<(FlatDesign, Option<ReferenceLinkage>)> {
    if let LayoutSource::Reference { path } = &job.layout.source {
        let linkage = crate::import::linkage::read_reference_linkage(path)?;
        return Ok((linkage.to_flat_design(), Some(linkage)));
    }
    let (design, file_subdivision, file_mult) = planar_design(job)?;
    let options = LayoutOptions {
        spline: SplineMapOptions {
            subdivision: job
                .layout
                .subdivision
                .or(file_subdivision)
                .unwrap_or(DEFAULT_SUBDIVISION),
            mult: job.layout.mult.or(file_mult).unwrap_or(DEFAULT_MULT),
        },
        check_intersections: job.layout.check_intersections,
    };
    let flat = flat_design_from_planar(design, &options)
        .with_context(|| format!("{}: key `layout`", job.file.display()))?;
    Ok((flat, None))
}

/// Builds and tessellates a job's target surface.
fn build_target_surface(job: &Job, spec: &SurfaceSpec) -> Result<TriMesh> {
    use nalgebra::Vector3;
    let (points, n_u, n_v) = match &spec.net {
        SurfaceNet::File(path) => {
            let net = crate::import::surface::read_control_net(path)?;
            (net.points, net.n_u, net.n_v)
        }
        SurfaceNet::Inline {
            points,
            size_u,
            size_v,
        } => (
            points
                .iter()
                .map(|p| Vector3::new(p[0], p[1], p[2]))
                .collect(),
            *size_u,
            *size_v,
        ),
    };
    let points = if spec.preprocess_saddle {
        preprocess_saddle(&points)
    } else {
        points
    };
    let context = || format!("{}: key `surface`", job.file.display());
    let knots = |given: &Option<Vec<f64>>, n: usize, p: usize| -> Result<Vec<f64>> {
        match given {
            Some(k) => Ok(k.clone()),
            None => crate::geom::bspline::clamped_uniform_knots(n, p).with_context(context),
        }
    };
    let surface = BSplineSurface::new(
        spec.degree_u,
        spec.degree_v,
        n_u,
        n_v,
        knots(&spec.knots_u, n_u, spec.degree_u)?,
        knots(&spec.knots_v, n_v, spec.degree_v)?,
        points,
        spec.weights.clone(),
    )
    .with_context(context)?;
    surface
        .tessellate(spec.tessellation, spec.tessellation)
        .with_context(context)
}

/// The deploy stage with its inputs and outputs (`deployed.json`, `deployment.csv`).
fn run_deploy(
    job: &Job,
    spec: &DeploySpec,
    linkage: Linkage,
    target_mesh: Option<TriMesh>,
    dir: &Path,
    observer: &dyn StageObserver,
) -> Result<DeployResult> {
    use crate::stages::deploy::{deploy, DeployOptions, RigidHandling};
    let file = job.file.display();
    let rigid = match spec.rigid {
        RigidMode::PinCentralJoint => RigidHandling::PinCentralJoint,
        RigidMode::Attract => {
            let mesh = target_mesh.ok_or_else(|| {
                anyhow::anyhow!(
                    "{file}: key `deploy.rigid`: \"attract\" needs a target surface: add a [surface] section or use a layout file that stores one"
                )
            })?;
            let targets = match &spec.target_joints {
                Some(path) => {
                    let t = crate::import::linkage::read_reference_linkage(path)?;
                    Some(
                        t.joints
                            .iter()
                            .map(|j| nalgebra::Vector3::new(j.pos[0], j.pos[1], j.pos[2]))
                            .collect(),
                    )
                }
                None => None,
            };
            RigidHandling::Attract {
                mesh,
                weight: spec.attraction_weight,
                targets,
                joint_weight: spec.joint_weight,
            }
        }
    };
    let opts = DeployOptions {
        target_angle: spec.target_angle,
        steps: spec.steps,
        rigid,
        grad_tol: spec.grad_tol,
        grad_tol_final: spec.grad_tol_final,
        newton_iters_per_step: spec.newton_iters_per_step,
        newton_iters_final: spec.newton_iters_final,
        prediction: match spec.prediction {
            PredictionMode::FirstOrder => Prediction::FirstOrder,
            PredictionMode::None => Prediction::None,
        },
    };
    let steps = spec.steps;
    let result = deploy(linkage, &opts, &mut |r| {
        let label = if r.step > steps {
            "deploy: final solve".to_string()
        } else {
            format!("deploy: step {}/{steps}", r.step)
        };
        observer.stage(&label);
        tracing::debug!(
            step = r.step,
            angle = r.control,
            energy = r.energy,
            torque = r.torque,
            iterations = r.iterations,
            gradient = r.free_gradient_norm,
            factorizations = r.factorizations,
            assembly_ms = r.phase_times_s[0] * 1e3,
            factor_ms = r.phase_times_s[1] * 1e3,
            solve_ms = r.phase_times_s[2] * 1e3,
            line_search_ms = r.phase_times_s[3] * 1e3,
            norm_estimate_ms = r.phase_times_s[4] * 1e3,
            wall_ms = r.wall_time_s * 1e3,
            "continuation step"
        );
    })
    .with_context(|| format!("{file}: key `deploy`"))?;
    tracing::info!(
        iterations = result.newton_iterations,
        wall_time_s = result.wall_time_s,
        energy = result.elastic_energy.total(),
        "deployed"
    );
    let e = &result.elastic_energy;
    let value = serde_json::json!({
        "format": "cshell-batch-deployed/1",
        "rigid": match spec.rigid {
            RigidMode::PinCentralJoint => "pin-central-joint",
            RigidMode::Attract => "attract",
        },
        "initial_average_angle": result.initial_average_angle,
        "average_angle": result.average_angle,
        "joint_positions": result.joint_positions,
        "elastic_energy": {
            "total": e.total(),
            "stretch": e.stretch,
            "bend": e.bend,
            "twist": e.twist,
            "barrier": e.barrier,
        },
        "attraction_energy": result.attraction_energy,
        "newton_iterations": result.newton_iterations,
        "flat_presolve_iterations": result.flat_presolve_iterations,
        "flat_energy": result.flat_energy,
        "final_gradient_norm": result.final_gradient_norm,
        "wall_time_s": result.wall_time_s,
        "centerlines": result.centerlines,
    });
    write_json_atomic(&dir.join("deployed.json"), &value, job.output.pretty)?;
    let mut csv = String::from(
        "step,average_angle,energy,torque,newton_iterations,free_gradient_norm,predicted,halved\n",
    );
    for r in &result.steps {
        csv.push_str(&format!(
            "{},{:.17e},{:.17e},{:.17e},{},{:.6e},{},{}\n",
            r.step,
            r.control,
            r.energy,
            r.torque,
            r.iterations,
            r.free_gradient_norm,
            r.predicted,
            r.halved
        ));
    }
    write_atomic(&dir.join("deployment.csv"), csv.as_bytes())?;
    Ok(result)
}

/// Stresses (MATH.md §10) of the given linkage states, in order.
fn state_stresses(
    job: &Job,
    material: &Material,
    rods: &[usize],
    states: &[(StressState, Linkage)],
) -> Result<Vec<crate::stages::stress::LinkageStress>> {
    use crate::rod::stress::SectionStress;
    use crate::stages::stress::linkage_stresses;
    let file = job.file.display();
    let section = SectionStress::of_material(material);
    states
        .iter()
        .map(|(state, linkage)| {
            let st = linkage_stresses(linkage, &section, rods).ok_or_else(|| {
                anyhow::anyhow!("{file}: the {} linkage has no vertices", state.name())
            })?;
            tracing::info!(
                state = state.name(),
                max = st.summary.max,
                median = st.summary.median,
                "von Mises stress"
            );
            Ok(st)
        })
        .collect()
}

/// Writes `stress.json` for the states `[stress]` asks for; returns their summaries for
/// `metrics.json`.
fn write_stress(
    job: &Job,
    states: &[(StressState, Linkage)],
    stresses: &[crate::stages::stress::LinkageStress],
    dir: &Path,
    wants: &dyn Fn(StressState) -> bool,
) -> Result<BTreeMap<String, StressMetrics>> {
    let mut summaries = BTreeMap::new();
    let mut out = serde_json::Map::new();
    for ((state, _), st) in states.iter().zip(stresses) {
        let state = *state;
        if !wants(state) {
            continue;
        }
        let summary = |s: &crate::rod::stress::StressSummary| serde_json::json!({"max": s.max, "median": s.median, "p90": s.p90, "p99": s.p99});
        let segments: Vec<serde_json::Value> = st
            .segments
            .iter()
            .map(|seg| {
                let pick = |f: &dyn Fn(&crate::rod::stress::VertexStress) -> f64| {
                    seg.reported
                        .iter()
                        .map(|&v| f(&seg.vertices[v]))
                        .collect::<Vec<f64>>()
                };
                serde_json::json!({
                    "vertices": seg.reported,
                    "von_mises": pick(&|v| v.von_mises),
                    "normal_max": pick(&|v| v.normal_max),
                    "normal_min": pick(&|v| v.normal_min),
                    "shear_max": pick(&|v| v.shear_max),
                    "axial_strain": pick(&|v| v.axial_strain),
                    "curvature_change": pick(&|v| v.curvature_change),
                    "twist_rate": pick(&|v| v.twist_rate),
                })
            })
            .collect();
        out.insert(
            state.name().to_string(),
            serde_json::json!({
                "von_mises": summary(&st.summary),
                "max_location": {"segment": st.max_location.0, "vertex": st.max_location.1},
                "per_rod": st.per_rod.iter().map(|(rod, s)| {
                    let mut v = summary(s);
                    v["rod"] = serde_json::json!(rod);
                    v
                }).collect::<Vec<_>>(),
                "segments": segments,
            }),
        );
        summaries.insert(
            state.name().to_string(),
            StressMetrics {
                max: st.summary.max,
                median: st.summary.median,
                p90: st.summary.p90,
                p99: st.summary.p99,
            },
        );
    }
    let value = serde_json::json!({
        "format": "cshell-batch-stress/1",
        "stress_unit": "the unit of the material's Young's modulus",
        "states": out,
    });
    write_json_atomic(&dir.join("stress.json"), &value, job.output.pretty)?;
    Ok(summaries)
}

/// Writes `beams_<state>.{ply,obj}` and `centerlines_<state>.obj` for every state, and
/// `target_surface.ply` when there is a target surface.
fn write_meshes(
    job: &Job,
    material: &Material,
    rods: &[usize],
    states: &[(StressState, Linkage)],
    stresses: &[crate::stages::stress::LinkageStress],
    target: Option<&TriMesh>,
    dir: &Path,
) -> Result<()> {
    use crate::export::mesh::{
        beam_mesh, write_obj, write_obj_polylines, write_ply, PlyEncoding, PropertyMesh,
    };
    let encoding = if job.output.ply_ascii {
        PlyEncoding::Ascii
    } else {
        PlyEncoding::BinaryLittleEndian
    };
    for ((state, linkage), st) in states.iter().zip(stresses) {
        let name = state.name();
        let mesh =
            beam_mesh(linkage, &material.boundary_points, rods, Some(st)).ok_or_else(|| {
                anyhow::anyhow!("{}: cannot sweep the {name} beams", job.file.display())
            })?;
        write_ply(&dir.join(format!("beams_{name}.ply")), &mesh, encoding)?;
        write_obj(&dir.join(format!("beams_{name}.obj")), &mesh)?;
        let lines: Vec<Vec<[f64; 3]>> = linkage
            .segments()
            .iter()
            .map(|s| s.rod.positions().iter().map(|p| [p.x, p.y, p.z]).collect())
            .collect();
        write_obj_polylines(&dir.join(format!("centerlines_{name}.obj")), &lines)?;
    }
    if let Some(t) = target {
        let mesh = PropertyMesh {
            vertices: t.vertices().iter().map(|v| [v.x, v.y, v.z]).collect(),
            faces: t.faces().to_vec(),
            ..PropertyMesh::default()
        };
        write_ply(&dir.join("target_surface.ply"), &mesh, encoding)?;
    }
    Ok(())
}

/// Nests the flat state's beams onto sheets and writes `cut_sheet_NN.svg` and
/// `cut_layout.svg`.
fn write_cut_sheets(
    job: &Job,
    material: &Material,
    rods: &[usize],
    linkage: &Linkage,
    dir: &Path,
) -> Result<CutMetrics> {
    use crate::stages::cut::{cut_layout, CutOptions, Nesting};
    let mm_per_unit = job.units.to_mm();
    // d2 is the joint normal, so the section's extent along d1 lies in the flat plane.
    let (lo, hi) = material
        .boundary_points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.x), hi.max(p.x))
        });
    let beam_width = (hi - lo) * mm_per_unit;
    let spec = &job.cut;
    let options = CutOptions {
        mm_per_unit,
        beam_width,
        joint_widening: spec.joint_widening,
        hole_diameter: spec.hole_diameter,
        sheet: spec.sheet,
        margin: spec.margin,
        spacing: spec.spacing,
        label_height: spec
            .label_height
            .unwrap_or_else(|| (0.4 * beam_width).min(5.0)),
        nesting: if spec.skyline {
            Nesting::Skyline
        } else {
            Nesting::Shelf
        },
    };
    let layout = cut_layout(linkage, rods, &options)
        .with_context(|| format!("{}: key `cut`", job.file.display()))?;
    let files = crate::export::cut_svg::write_cut_files(dir, &layout, &job.name)?;
    tracing::info!(
        sheets = layout.sheets.len(),
        beams = layout.assembled.len(),
        beam_width_mm = beam_width,
        "laser-cut sheets written"
    );
    Ok(CutMetrics {
        sheets: layout.sheets.len(),
        beams: layout.assembled.len(),
        sheet_mm: spec.sheet,
        beam_width_mm: beam_width,
        files: files.iter().map(|f| f.display().to_string()).collect(),
    })
}

/// Writes the plots the job's results allow; returns `(file, caption)` of each.
fn write_plots(
    job: &Job,
    dir: &Path,
    deployment: Option<&[(f64, f64, f64)]>,
    deviation: Option<&crate::stages::deviation::TargetDeviation>,
    stress: Option<&(StressState, Vec<f64>)>,
) -> Result<Vec<(String, String)>> {
    use crate::export::plot::{deployment_plot, histogram_plot};
    let units = job.units.name();
    let mut plots = Vec::new();
    let mut write = |file: &str, caption: String, svg: String| -> Result<()> {
        write_atomic(&dir.join(file), svg.as_bytes())?;
        plots.push((file.to_string(), caption));
        Ok(())
    };
    if let Some(series) = deployment.filter(|s| !s.is_empty()) {
        let (angle, (energy, torque)): (Vec<f64>, (Vec<f64>, Vec<f64>)) =
            series.iter().map(|&(a, e, t)| (a, (e, t))).unzip();
        let caption = format!(
            "{}: energy and actuation torque along the deployment (end of each step; with rigid = \"attract\" the energy includes the attraction term)",
            job.name
        );
        let energy_unit = format!("MPa·{units}³");
        let title = format!(
            "{}: energy and actuation torque along the deployment",
            job.name
        );
        write(
            "plot_deployment.svg",
            caption,
            deployment_plot(&title, &angle, &energy, &torque, &energy_unit)?,
        )?;
    }
    if let Some(d) = deviation {
        let percent: Vec<f64> = d
            .joint_distances
            .iter()
            .chain(&d.centerline_distances)
            .map(|v| 100.0 * v / d.target_bbox_diagonal)
            .collect();
        let caption = format!(
            "{}: distance of the deployed joints and centreline vertices to the target surface",
            job.name
        );
        write(
            "plot_target_deviation.svg",
            caption.clone(),
            histogram_plot(&caption, &percent, 30, "distance to the target (% of l0_T)")?,
        )?;
    }
    if let Some((state, values)) = stress.filter(|(_, v)| !v.is_empty()) {
        let caption = format!(
            "{}: von Mises stress of the {} state (per centreline vertex)",
            job.name,
            state.name()
        );
        write(
            "plot_von_mises.svg",
            caption.clone(),
            histogram_plot(&caption, values, 30, "von Mises stress (MPa)")?,
        )?;
    }
    Ok(plots)
}

/// Writes `report.html`, linking every file of the results folder.
fn write_report(
    job: &Job,
    metrics: &Metrics,
    plots: &[(String, String)],
    dir: &Path,
) -> Result<()> {
    use crate::export::report::{report_html, PlotRef};
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|f| !f.starts_with('.'))
        .collect();
    // Written after the report: the metrics file and the job log.
    files.extend(["metrics.json".to_string(), "log.txt".to_string()]);
    files.sort();
    files.dedup();
    let plot_refs: Vec<PlotRef> = plots
        .iter()
        .map(|(file, caption)| PlotRef { file, caption })
        .collect();
    let html = report_html(metrics, job.description.as_deref(), &plot_refs, &files);
    write_atomic(&dir.join("report.html"), html.as_bytes())?;
    Ok(())
}

/// Records the wall time of a finished stage for `metrics.json`.
fn stage_done(stages: &mut BTreeMap<String, StageMetrics>, name: &str, started: Instant) {
    stages.insert(
        name.to_string(),
        StageMetrics {
            wall_time_s: started.elapsed().as_secs_f64(),
        },
    );
}

/// Runs every stage of `job`, writing into `dir` (a staging folder; the caller commits it).
/// `metrics.json` is written last and marks the folder complete.
pub fn execute(
    job: &Job,
    dir: &Path,
    job_hash: &str,
    observer: &dyn StageObserver,
) -> Result<Metrics> {
    let started = Instant::now();
    let mut stages = BTreeMap::new();

    let job_text = std::fs::read(&job.file)
        .with_context(|| format!("cannot read job file {}", job.file.display()))?;
    write_atomic(&dir.join("job.toml"), &job_text)?;

    observer.stage("layout");
    let t = Instant::now();
    let (flat, reference) = build_flat_design_and_reference(job)?;
    let stored_material: Option<StoredMaterial> =
        reference.as_ref().map(|r| r.homogeneous_material.clone());
    stage_done(&mut stages, "layout", t);
    tracing::info!(
        joints = flat.num_joints,
        rods = flat.num_rods,
        segments = flat.segments.len(),
        "layout ready"
    );

    observer.stage("material");
    let t = Instant::now();
    let material = match (&job.material, &stored_material) {
        (Some(spec), _) => Material::with_options(
            spec.young_modulus,
            spec.poisson_ratio,
            &spec.cross_section,
            &SectionOptions {
                stiff_axis: spec.stiff_axis,
                ..SectionOptions::default()
            },
        )
        .with_context(|| format!("{}: key `material`", job.file.display()))?,
        (None, Some(stored)) => Material::from_stored(stored)
            .with_context(|| format!("{}: the stored material", job.file.display()))?,
        (None, None) => anyhow::bail!(
            "{}: key `material`: missing; this layout source stores no material",
            job.file.display()
        ),
    };
    stage_done(&mut stages, "material", t);
    tracing::info!(
        EA = material.stretching_stiffness,
        GJ = material.twisting_stiffness,
        B1 = material.bending_stiffness[0],
        B2 = material.bending_stiffness[1],
        "material ready"
    );

    let mut target_surface = None;
    let mut surface_mesh = None;
    if let Some(spec) = &job.surface {
        observer.stage("surface");
        let t = Instant::now();
        let mesh = build_target_surface(job, spec)?;
        tracing::info!(
            vertices = mesh.vertices().len(),
            faces = mesh.faces().len(),
            "target surface tessellated"
        );
        let value = serde_json::json!({
            "format": "cshell-batch-mesh/1",
            "V": mesh.vertices().iter().map(|v| [v.x, v.y, v.z]).collect::<Vec<_>>(),
            "F": mesh.faces(),
        });
        write_json_atomic(&dir.join("target_surface.json"), &value, job.output.pretty)?;
        target_surface = Some(SurfaceMetrics {
            vertices: mesh.vertices().len(),
            faces: mesh.faces().len(),
            bbox_diagonal: mesh.bbox_diagonal(),
        });
        surface_mesh = Some(mesh);
        stage_done(&mut stages, "surface", t);
    }

    if job.output.flat_json {
        observer.stage("write flat.json");
        let mut value = design_json(
            &job.name,
            job.units.name(),
            &flat,
            MaterialOut {
                spec: job.material.as_ref(),
                derived: Some(serde_json::json!({
                    "young_modulus": material.young_modulus,
                    "shear_modulus": material.shear_modulus,
                    "area": material.area,
                    "stretching_stiffness": material.stretching_stiffness,
                    "twisting_stiffness": material.twisting_stiffness,
                    "bending_stiffness": material.bending_stiffness,
                    "moment_of_inertia": material.moment_of_inertia,
                    "torsion_stress_coefficient": material.torsion_stress_coefficient,
                    "cross_section_height": material.cross_section_height,
                })),
            },
        )?;
        // In clean mode the simulated rest state is the assembled flat linkage, not the
        // design's rest quantities this file holds; the field says which one applies.
        value["rest_state"] = serde_json::json!(if job.layout.clean_rest_state {
            "clean"
        } else {
            "reference"
        });
        write_json_atomic(&dir.join("flat.json"), &value, job.output.pretty)?;
    }

    let mut sim_time_s = None;
    let mut von_mises = None;
    let wants = |s: StressState| job.stress.as_ref().is_some_and(|st| st.states.contains(&s));
    let mut cut = None;
    let mut target_deviation = None;
    // For the plots: (angle°, energy, torque) per continuation step, and the von Mises
    // values of the last evaluated state.
    let mut deployment_series: Option<Vec<(f64, f64, f64)>> = None;
    let mut stress_values: Option<(StressState, Vec<f64>)> = None;
    if job.deploy.is_some() || job.stress.is_some() || job.output.meshes || job.output.cut_sheets {
        let file = job.file.display();
        let linkage = match &reference {
            Some(r) => Linkage::from_reference(r)
                .with_context(|| format!("{file}: key `layout.path`: cannot build the linkage"))?,
            None => linkage_from_design(&flat, &material)
                .with_context(|| format!("{file}: key `layout`: cannot build the linkage"))?,
        };
        let linkage = if job.layout.clean_rest_state {
            let (clean, iterations) = crate::stages::deploy::stress_free_flat(linkage)
                .with_context(|| {
                    format!("{file}: key `layout.rest_state`: the clean flat state is not an equilibrium")
                })?;
            tracing::info!(
                iterations,
                "clean rest state: the assembled flat linkage is its own rest state"
            );
            clean
        } else {
            linkage
        };
        // Attraction target and exported target surface: the job's [surface], else the
        // layout file's stored target mesh.
        let target_mesh = match (surface_mesh.take(), &reference, &job.layout.source) {
            (Some(m), _, _) => Some(m),
            (None, Some(r), _) => Some(
                TriMesh::from_arrays(&r.target_surface.vertices, &r.target_surface.faces)
                    .with_context(|| format!("{file}: key `layout.path`: the target surface"))?,
            ),
            (None, None, LayoutSource::CurvesFile { path }) => {
                match crate::import::cshell::read_cshell_design(path)?.target_mesh {
                    Some(m) => Some(
                        TriMesh::from_arrays(&m.vertices, &m.faces).with_context(|| {
                            format!("{file}: key `layout.path`: the target mesh")
                        })?,
                    ),
                    None => None,
                }
            }
            _ => None,
        };
        // Rod (curve) id of every segment, for per-rod summaries, meshes and cut pieces.
        let rods: Vec<usize> = flat.segments.iter().map(|s| s.rod).collect();
        let mut states: Vec<(StressState, Linkage)> = Vec::new();
        if wants(StressState::Flat) || job.output.meshes || job.output.cut_sheets {
            // The flat state as it rests once assembled: the flat equilibrium (the linkage
            // as built from a spline design is not exactly at equilibrium, MATH.md §1.7).
            let (relaxed, iterations) = crate::stages::deploy::flat_equilibrium(linkage.clone())
                .with_context(|| format!("{file}: the flat equilibrium did not converge"))?;
            tracing::debug!(iterations, "flat equilibrium for stresses and meshes");
            states.push((StressState::Flat, relaxed));
        }
        if let Some(spec) = &job.deploy {
            observer.stage("deploy");
            let t = Instant::now();
            let result = run_deploy(job, spec, linkage, target_mesh.clone(), dir, observer)?;
            sim_time_s = Some(result.wall_time_s);
            stage_done(&mut stages, "deploy", t);
            deployment_series = Some(
                result
                    .steps
                    .iter()
                    .map(|r| (r.control.to_degrees(), r.energy, r.torque))
                    .collect(),
            );
            if let Some(mesh) = &target_mesh {
                let t = Instant::now();
                let tree = crate::geom::mesh::ClosestPointTree::new(mesh.clone());
                if let Some(d) = crate::stages::deviation::target_deviation(&result.linkage, &tree)
                {
                    tracing::info!(
                        mean_percent = d.all_percent.mean,
                        max_percent = d.all_percent.max,
                        "target deviation of the deployed state"
                    );
                    target_deviation = Some(d);
                }
                stage_done(&mut stages, "target deviation", t);
            }
            states.push((StressState::Deployed, result.linkage));
        }
        if job.output.cut_sheets {
            if let Some((_, linkage)) = states.iter().find(|(s, _)| *s == StressState::Flat) {
                observer.stage("cut sheets");
                let t = Instant::now();
                cut = Some(write_cut_sheets(job, &material, &rods, linkage, dir)?);
                stage_done(&mut stages, "cut", t);
            }
        }
        if !states.is_empty() && (job.stress.is_some() || job.output.meshes) {
            observer.stage("stress");
            let t = Instant::now();
            let stresses = state_stresses(job, &material, &rods, &states)?;
            if let (Some((state, _)), Some(st)) = (states.last(), stresses.last()) {
                let values = st
                    .segments
                    .iter()
                    .flat_map(|seg| seg.reported.iter().map(|&v| seg.vertices[v].von_mises))
                    .collect();
                stress_values = Some((*state, values));
            }
            if job.stress.is_some() {
                von_mises = Some(write_stress(job, &states, &stresses, dir, &wants)?);
            }
            stage_done(&mut stages, "stress", t);
            if job.output.meshes {
                observer.stage("meshes");
                let t = Instant::now();
                write_meshes(
                    job,
                    &material,
                    &rods,
                    &states,
                    &stresses,
                    target_mesh.as_ref(),
                    dir,
                )?;
                stage_done(&mut stages, "meshes", t);
            }
        }
    }

    let mut plots = Vec::new();
    if job.output.plots {
        let t = Instant::now();
        plots = write_plots(
            job,
            dir,
            deployment_series.as_deref(),
            target_deviation.as_ref(),
            stress_values.as_ref(),
        )?;
        stage_done(&mut stages, "plots", t);
    }
    let metrics = Metrics {
        format: METRICS_FORMAT.to_string(),
        job: job.name.clone(),
        job_hash: job_hash.to_string(),
        complete: true,
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        units: job.units.name().to_string(),
        num_joints: flat.num_joints,
        num_rods: flat.num_rods,
        num_segments: flat.segments.len(),
        n_q: flat.n_q(),
        target_surface,
        sim_time_s,
        opt_time_s: None,
        target_fit_percent: None,
        final_energy_percent: None,
        final_objective_percent: None,
        target_deviation: target_deviation.as_ref().map(|d| DeviationMetrics {
            state: "deployed".to_string(),
            target_bbox_diagonal: d.target_bbox_diagonal,
            joint_samples: d.joint_distances.len(),
            centerline_samples: d.centerline_distances.len(),
            absolute: d.all,
            percent: d.all_percent,
            joints_only: d.joints,
        }),
        von_mises,
        cut,
        stages,
        wall_time_s: started.elapsed().as_secs_f64(),
        machine: Machine::current(),
    };
    {
        use crate::export::table::{csv_table, job_report_markdown};
        write_atomic(
            &dir.join("metrics.md"),
            job_report_markdown(&metrics).as_bytes(),
        )?;
        write_atomic(
            &dir.join("metrics.csv"),
            csv_table(std::slice::from_ref(&metrics)).as_bytes(),
        )?;
    }
    if job.output.report {
        write_report(job, &metrics, &plots, dir)?;
    }
    write_json_atomic(&dir.join("metrics.json"), &metrics, true)?;
    Ok(metrics)
}
