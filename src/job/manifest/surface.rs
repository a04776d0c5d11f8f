//! The `[surface]` section: the B-spline/NURBS target surface, its control net from a file or
//! inline.

use std::path::PathBuf;

use serde::Deserialize;

use super::check::{count, finite, forbid, positive, required, Ctx, MAX_COUNT};
use crate::job::error::JobError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSurface {
    pub path: Option<String>,
    pub generator: Option<String>,
    pub control_points: Option<Vec<[f64; 3]>>,
    pub size_u: Option<i64>,
    pub size_v: Option<i64>,
    pub degree_u: Option<i64>,
    pub degree_v: Option<i64>,
    pub knots_u: Option<Vec<f64>>,
    pub knots_v: Option<Vec<f64>>,
    pub weights: Option<Vec<f64>>,
    pub preprocess: Option<String>,
    pub tessellation: Option<i64>,
    /// A target mesh (OBJ, PLY or STL) instead of a parametric surface.
    pub mesh: Option<String>,
    /// The length unit of the mesh file's coordinates (default: the job's).
    pub units: Option<String>,
}

/// Where a target surface's control net comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SurfaceNet {
    /// A `cshells-surface-control-points-json/1` file (its net size is in the file).
    File(PathBuf),
    /// Inline control points, u-major (`index = iu·size_v + iv`).
    Inline {
        points: Vec<[f64; 3]>,
        size_u: usize,
        size_v: usize,
    },
    /// A named surface of the authors' examples, generated (docs/design/MATH.md §9.2).
    Generator(SurfaceGenerator),
    /// No parametric surface: a triangle mesh (OBJ, PLY or STL), its coordinates multiplied by
    /// `scale` into the job's units. A target for the deployment and the optimisation only.
    Mesh { path: PathBuf, scale: f64 },
}

/// The named surfaces `[surface] generator` knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceGenerator {
    /// The double bumps: a 10 × 7 bicubic net on an annular sector.
    DoubleBumps,
    /// Our three-bump surface for the paper's 3Bumps rows: a 10 × 10 bicubic net on a square.
    ThreeBumps,
}

/// A B-spline/NURBS target surface (docs/design/MATH.md §9.2).
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceSpec {
    pub net: SurfaceNet,
    pub degree_u: usize,
    pub degree_v: usize,
    /// Explicit knot vectors; `None` = clamped uniform.
    pub knots_u: Option<Vec<f64>>,
    pub knots_v: Option<Vec<f64>>,
    /// NURBS weights (one per control point); `None` = polynomial B-spline.
    pub weights: Option<Vec<f64>>,
    /// Apply the saddle example's normalisation (recentre in xy, min z = 0, scale 2.5).
    pub preprocess_saddle: bool,
    /// Samples per parameter direction of the tessellated target mesh.
    pub tessellation: usize,
}

pub(super) fn validate_surface(
    ctx: &Ctx,
    s: &RawSurface,
    job_units: super::LengthUnit,
    flattened: bool,
    inputs: &mut Vec<PathBuf>,
) -> Result<SurfaceSpec, JobError> {
    if let Some(mesh) = &s.mesh {
        return validate_mesh(ctx, s, mesh, job_units, flattened, inputs);
    }
    forbid(
        ctx,
        "surface.units",
        s.units.is_some(),
        "without a `mesh` (a control net is in the job's units)",
    )?;
    if let Some(name) = &s.generator {
        for (key, present) in net_keys_given(s) {
            forbid(
                ctx,
                key,
                present,
                "with a `generator` (it defines the whole net)",
            )?;
        }
        let generator = match name.as_str() {
            "double-bumps" => SurfaceGenerator::DoubleBumps,
            "three-bumps" => SurfaceGenerator::ThreeBumps,
            other => {
                return Err(ctx.err(
                    "surface.generator",
                    format!("expected \"double-bumps\" or \"three-bumps\", found \"{other}\""),
                ))
            }
        };
        return Ok(SurfaceSpec {
            net: SurfaceNet::Generator(generator),
            degree_u: 3,
            degree_v: 3,
            knots_u: None,
            knots_v: None,
            weights: None,
            preprocess_saddle: false,
            tessellation: tessellation(ctx, s)?,
        });
    }
    let net = match (&s.path, &s.control_points) {
        (Some(_), Some(_)) => {
            return Err(ctx.err(
                "surface.control_points",
                "give either `path` or inline `control_points`, not both",
            ))
        }
        (None, None) => {
            return Err(ctx.err(
                "surface",
                "missing control net; expected `path` (a control-point JSON file), `control_points` with `size_u` and `size_v`, or a `generator`",
            ))
        }
        (Some(p), None) => {
            forbid(ctx, "surface.size_u", s.size_u.is_some(), "with a `path` (the file gives the net size)")?;
            forbid(ctx, "surface.size_v", s.size_v.is_some(), "with a `path` (the file gives the net size)")?;
            let path = ctx.resolve_path("surface.path", p)?;
            inputs.push(path.clone());
            SurfaceNet::File(path)
        }
        (None, Some(points)) => {
            let size_u = count(
                ctx,
                "surface.size_u",
                required(ctx, "surface.size_u", s.size_u, "the number of control points in u")?,
                2,
                MAX_COUNT,
            )?;
            let size_v = count(
                ctx,
                "surface.size_v",
                required(ctx, "surface.size_v", s.size_v, "the number of control points in v")?,
                2,
                MAX_COUNT,
            )?;
            if points.len() != size_u * size_v {
                return Err(ctx.err(
                    "surface.control_points",
                    format!(
                        "expected size_u × size_v = {} points, found {}",
                        size_u * size_v,
                        points.len()
                    ),
                ));
            }
            for (i, p) in points.iter().enumerate() {
                for c in p {
                    finite(ctx, &format!("surface.control_points[{i}]"), *c)?;
                }
            }
            SurfaceNet::Inline {
                points: points.clone(),
                size_u,
                size_v,
            }
        }
    };
    let degree_u = count(ctx, "surface.degree_u", s.degree_u.unwrap_or(3), 1, 7)?;
    let degree_v = count(ctx, "surface.degree_v", s.degree_v.unwrap_or(3), 1, 7)?;
    for (key, knots) in [
        ("surface.knots_u", &s.knots_u),
        ("surface.knots_v", &s.knots_v),
    ] {
        if let Some(k) = knots {
            for (i, v) in k.iter().enumerate() {
                finite(ctx, &format!("{key}[{i}]"), *v)?;
            }
            if k.windows(2).any(|w| w[1] < w[0]) {
                return Err(ctx.err(key, "knots must be non-decreasing"));
            }
        }
    }
    if let Some(w) = &s.weights {
        for (i, v) in w.iter().enumerate() {
            positive(ctx, &format!("surface.weights[{i}]"), *v)?;
        }
    }
    let preprocess_saddle = match s.preprocess.as_deref() {
        None | Some("none") => false,
        Some("saddle") => true,
        Some(other) => {
            return Err(ctx.err(
                "surface.preprocess",
                format!("expected \"none\" or \"saddle\", found \"{other}\""),
            ))
        }
    };
    let tessellation = tessellation(ctx, s)?;
    Ok(SurfaceSpec {
        net,
        degree_u,
        degree_v,
        knots_u: s.knots_u.clone(),
        knots_v: s.knots_v.clone(),
        weights: s.weights.clone(),
        preprocess_saddle,
        tessellation,
    })
}

/// The keys that describe a control net, with whether each is given: a `generator` or a
/// `mesh` stands for the whole net and takes none of them.
fn net_keys_given(s: &RawSurface) -> [(&'static str, bool); 10] {
    [
        ("surface.path", s.path.is_some()),
        ("surface.control_points", s.control_points.is_some()),
        ("surface.size_u", s.size_u.is_some()),
        ("surface.size_v", s.size_v.is_some()),
        ("surface.degree_u", s.degree_u.is_some()),
        ("surface.degree_v", s.degree_v.is_some()),
        ("surface.knots_u", s.knots_u.is_some()),
        ("surface.knots_v", s.knots_v.is_some()),
        ("surface.weights", s.weights.is_some()),
        ("surface.preprocess", s.preprocess.is_some()),
    ]
}

/// `[surface] mesh`: a target mesh file, alone in its section but for its `units`.
fn validate_mesh(
    ctx: &Ctx,
    s: &RawSurface,
    mesh: &str,
    job_units: super::LengthUnit,
    flattened: bool,
    inputs: &mut Vec<PathBuf>,
) -> Result<SurfaceSpec, JobError> {
    if flattened {
        return Err(ctx.err(
            "surface.mesh",
            "layout.source = \"flatten\" needs a parametric surface (a control net: `path`, `control_points` or a `generator`); a mesh can be a target of the deployment and the optimisation only",
        ));
    }
    let also = [
        ("surface.generator", s.generator.is_some()),
        ("surface.tessellation", s.tessellation.is_some()),
    ];
    for (key, present) in net_keys_given(s).into_iter().chain(also) {
        forbid(
            ctx,
            key,
            present,
            "with a `mesh` (the mesh is the whole target)",
        )?;
    }
    let path = ctx.resolve_path("surface.mesh", mesh)?;
    if crate::import::mesh_file::MeshFormat::of_path(&path).is_none() {
        return Err(ctx.err(
            "surface.mesh",
            format!("expected a file ending in .obj, .ply or .stl, found \"{mesh}\""),
        ));
    }
    inputs.push(path.clone());
    let file_units = match &s.units {
        Some(name) => super::parse_length_unit(ctx, "surface.units", name)?,
        None => job_units,
    };
    Ok(SurfaceSpec {
        net: SurfaceNet::Mesh {
            path,
            scale: file_units.to_mm() / job_units.to_mm(),
        },
        degree_u: 1,
        degree_v: 1,
        knots_u: None,
        knots_v: None,
        weights: None,
        preprocess_saddle: false,
        tessellation: 0,
    })
}

/// Samples per direction of the tessellated target mesh (20: the reference's 20 × 20, §9.8).
fn tessellation(ctx: &Ctx, s: &RawSurface) -> Result<usize, JobError> {
    count(
        ctx,
        "surface.tessellation",
        s.tessellation.unwrap_or(20),
        2,
        10_000,
    )
}
