//! Rod cross-sections (docs/design/MATH.md §3.1–§3.4): shapes, preprocessing into a centred,
//! principal-aligned polygon, exact area and inertia, a quality triangle mesh, and the
//! Saint-Venant torsion constant with the unit-twist shear field from a P2 FEM.
//!
//! Pipeline of [`SectionAnalysis::new`]:
//! 1. shape → boundary polygon (validated, counter-clockwise);
//! 2. exact polygon moments → centroid, inertia tensor `[[∫y², −∫xy], [−∫xy, ∫x²]]`, rotation
//!    taking the eigenvector of the smaller eigenvalue to `+x = d1` (proper rotation; option D2
//!    swaps the axes);
//! 3. the rotated polygon is meshed (min angle 20°, max area 10⁻³ × bounding-box area by default);
//! 4. P2 torsion FEM on that mesh.
//!
//! Moments are computed with Green's theorem on the rotated polygon, which is exact for
//! polynomials; the conforming mesh has the same area up to rounding (tested), so this equals the
//! "exact triangle quadrature" of the spec.

pub mod mesh;
pub mod polygon;
pub mod torsion;

use nalgebra::{Matrix2, Vector2};
use thiserror::Error;

pub use mesh::{MeshParams, SectionMeshError, TriMesh};
pub use torsion::{Torsion, TorsionError};

type V2 = Vector2<f64>;

/// Errors of section construction.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SectionError {
    /// A shape parameter is out of range (non-positive, non-finite, inconsistent).
    #[error("invalid section parameter: {0}")]
    Parameter(String),
    /// The custom polygon is not a valid simple polygon.
    #[error("invalid section polygon: {0}")]
    Polygon(String),
    /// Invalid analysis options.
    #[error("invalid section options: {0}")]
    Options(String),
    #[error(transparent)]
    Mesh(#[from] SectionMeshError),
    #[error(transparent)]
    Torsion(#[from] TorsionError),
}

/// Cross-section shapes (docs/design/MATH.md §3.1).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum SectionShape {
    /// Corners `(±width/2, ±thickness/2)`.
    Rectangle { width: f64, thickness: f64 },
    /// `(a cos φ, b sin φ)`; `a`, `b` are **semi-axes** (ref).
    Ellipse { semi_axis_a: f64, semi_axis_b: f64 },
    /// Polygon `(0,0), (a,0), (a,h1), (h2,h1), (h2,b), (0,b)`: legs of length `a` (along x) and
    /// `b` (along y) with thicknesses `h1` and `h2`.
    LShape { a: f64, b: f64, h1: f64, h2: f64 },
    /// A simple polygon (clockwise or counter-clockwise).
    Polygon { points: Vec<[f64; 2]> },
}

fn positive(name: &str, v: f64) -> Result<(), SectionError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SectionError::Parameter(format!(
            "{name} must be positive and finite, got {v}"
        )))
    }
}

impl SectionShape {
    /// Checks the parameters without building anything.
    pub fn validate(&self) -> Result<(), SectionError> {
        match self {
            SectionShape::Rectangle { width, thickness } => {
                positive("rectangle width", *width)?;
                positive("rectangle thickness", *thickness)
            }
            SectionShape::Ellipse {
                semi_axis_a,
                semi_axis_b,
            } => {
                positive("ellipse semi_axis_a", *semi_axis_a)?;
                positive("ellipse semi_axis_b", *semi_axis_b)
            }
            SectionShape::LShape { a, b, h1, h2 } => {
                positive("L-shape a", *a)?;
                positive("L-shape b", *b)?;
                positive("L-shape h1", *h1)?;
                positive("L-shape h2", *h2)?;
                // h1 is the thickness of the x leg (measured along y, so bounded by the y leg b)
                // and vice versa; equality would collapse the L into a rectangle with a
                // zero-length edge.
                if *h1 >= *b {
                    return Err(SectionError::Parameter(format!(
                        "L-shape thickness h1 = {h1} must be smaller than leg b = {b}"
                    )));
                }
                if *h2 >= *a {
                    return Err(SectionError::Parameter(format!(
                        "L-shape thickness h2 = {h2} must be smaller than leg a = {a}"
                    )));
                }
                Ok(())
            }
            SectionShape::Polygon { points } => {
                let pts: Vec<V2> = points.iter().map(|p| V2::new(p[0], p[1])).collect();
                polygon::validate_simple_polygon(&pts).map(|_| ())
            }
        }
    }

    /// Boundary polygon (counter-clockwise) in the shape's own coordinates; ellipses use
    /// `ellipse_points` samples (1000 for the FE computation, 20 for display).
    pub fn boundary_polygon(&self, ellipse_points: usize) -> Result<Vec<V2>, SectionError> {
        self.validate()?;
        let pts = match self {
            SectionShape::Rectangle { width, thickness } => {
                let (a, b) = (0.5 * width, 0.5 * thickness);
                vec![
                    V2::new(-a, -b),
                    V2::new(a, -b),
                    V2::new(a, b),
                    V2::new(-a, b),
                ]
            }
            SectionShape::Ellipse {
                semi_axis_a,
                semi_axis_b,
            } => {
                if ellipse_points < 8 {
                    return Err(SectionError::Options(format!(
                        "an ellipse needs at least 8 boundary points, got {ellipse_points}"
                    )));
                }
                (0..ellipse_points)
                    .map(|i| {
                        let t = std::f64::consts::TAU * i as f64 / ellipse_points as f64;
                        V2::new(semi_axis_a * t.cos(), semi_axis_b * t.sin())
                    })
                    .collect()
            }
            SectionShape::LShape { a, b, h1, h2 } => vec![
                V2::new(0.0, 0.0),
                V2::new(*a, 0.0),
                V2::new(*a, *h1),
                V2::new(*h2, *h1),
                V2::new(*h2, *b),
                V2::new(0.0, *b),
            ],
            SectionShape::Polygon { points } => {
                points.iter().map(|p| V2::new(p[0], p[1])).collect()
            }
        };
        polygon::validate_simple_polygon(&pts)
    }
}

/// Which principal axis becomes `d1` (docs/design/MATH.md §3.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum StiffAxis {
    /// Default: the long axis (eigenvector of the smaller inertia eigenvalue) is `d1`.
    #[default]
    D1,
    /// Axes swapped: the long axis is `d2`.
    D2,
}

/// Options of the section analysis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SectionOptions {
    /// Principal-axis convention.
    pub stiff_axis: StiffAxis,
    /// Maximum triangle area as a fraction of the bounding-box area of the (rotated) section
    /// (reference: 10⁻³).
    pub max_area_fraction: f64,
    /// Minimum triangle angle in degrees (reference: 20°).
    pub min_angle_deg: f64,
    /// Boundary samples of an ellipse (reference: 1000 for the FEM).
    pub ellipse_points: usize,
    /// Cap on mesh vertices.
    pub max_vertices: usize,
}

impl Default for SectionOptions {
    fn default() -> Self {
        SectionOptions {
            stiff_axis: StiffAxis::D1,
            max_area_fraction: 1e-3,
            min_angle_deg: 20.0,
            ellipse_points: 1000,
            max_vertices: 400_000,
        }
    }
}

/// Geometric properties of the centred, principal-aligned section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SectionProperties {
    /// Area `A`.
    pub area: f64,
    /// Centroid in the shape's input coordinates (subtracted before rotating).
    pub centroid: V2,
    /// `d1` and `d2` expressed in the input coordinates (columns of the rotation `R`, det +1):
    /// section coordinates are `(x', y') = Rᵀ (p − centroid)`.
    pub axes: Matrix2<f64>,
    /// `∫x² dA` in section coordinates (x along d1).
    pub ixx: f64,
    /// `∫y² dA` in section coordinates (y along d2).
    pub iyy: f64,
    /// `∫xy dA` in section coordinates (≈ 0 by construction).
    pub ixy: f64,
    /// Extent of the section along d2 (`crossSectionHeight`).
    pub height: f64,
    /// Extent along d1.
    pub width: f64,
}

/// A fully analysed section: principal-aligned polygon, mesh, properties and torsion.
#[derive(Clone, Debug, PartialEq)]
pub struct SectionAnalysis {
    /// The input shape.
    pub shape: SectionShape,
    /// Boundary polygon in section (d1, d2) coordinates, counter-clockwise.
    pub polygon: Vec<V2>,
    /// Exact geometric properties.
    pub properties: SectionProperties,
    /// Triangle mesh of `polygon`.
    pub mesh: TriMesh,
    /// Torsion solution on `mesh`.
    pub torsion: Torsion,
}

/// Rotation taking the eigenvector of the smaller eigenvalue of the symmetric 2×2 matrix
/// `[[a, b], [b, c]]` to `+x`. Returns the unit eigenvector `e0` (its sign fixed so the result is
/// deterministic: positive x component, or positive y when x vanishes).
fn smaller_eigenvector(a: f64, b: f64, c: f64) -> V2 {
    let scale = a.abs() + c.abs() + b.abs();
    let gap = ((a - c) * (a - c) + 4.0 * b * b).sqrt();
    if gap <= 1e-12 * scale {
        // Isotropic inertia (circle, square): every axis is principal; keep the input axes.
        return V2::new(1.0, 0.0);
    }
    // θ = ½ atan2(2b, a − c) is the direction of the larger eigenvalue's eigenvector.
    let th = 0.5 * (2.0 * b).atan2(a - c);
    let mut e0 = V2::new(-th.sin(), th.cos());
    let tol = 1e-14;
    if e0.x < -tol || (e0.x.abs() <= tol && e0.y < 0.0) {
        e0 = -e0;
    }
    e0
}

impl SectionAnalysis {
    /// Runs the whole preprocessing and torsion analysis (docs/design/MATH.md §3.2–§3.4).
    pub fn new(shape: &SectionShape, opts: &SectionOptions) -> Result<Self, SectionError> {
        Self::with_max_area(shape, opts, None)
    }

    /// As [`SectionAnalysis::new`] but with an absolute maximum triangle area overriding
    /// `opts.max_area_fraction` (used for mesh-convergence studies).
    pub fn with_max_area(
        shape: &SectionShape,
        opts: &SectionOptions,
        max_area: Option<f64>,
    ) -> Result<Self, SectionError> {
        if !(opts.max_area_fraction.is_finite() && opts.max_area_fraction > 0.0) {
            return Err(SectionError::Options(format!(
                "max_area_fraction must be positive, got {}",
                opts.max_area_fraction
            )));
        }
        let input = shape.boundary_polygon(opts.ellipse_points)?;
        let m0 = polygon::moments(&input);
        let centroid = V2::new(m0.mx / m0.area, m0.my / m0.area);
        let centred: Vec<V2> = input.iter().map(|p| p - centroid).collect();
        let mc = polygon::moments(&centred);
        // Inertia tensor I = ∫ [[y², −xy], [−xy, x²]] dA.
        let e0 = smaller_eigenvector(mc.myy, -mc.mxy, mc.mxx);
        let mut d1 = e0;
        let mut d2 = V2::new(-e0.y, e0.x);
        if opts.stiff_axis == StiffAxis::D2 {
            // Quarter turn (still a proper rotation): the long axis becomes d2.
            (d1, d2) = (-d2, d1);
        }
        let axes = Matrix2::from_columns(&[d1, d2]);
        let poly: Vec<V2> = centred
            .iter()
            .map(|p| V2::new(p.dot(&d1), p.dot(&d2)))
            .collect();
        let m = polygon::moments(&poly);
        let (mut lo, mut hi) = (poly[0], poly[0]);
        for p in &poly {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let ext = hi - lo;
        let properties = SectionProperties {
            area: m.area,
            centroid,
            axes,
            ixx: m.mxx,
            iyy: m.myy,
            ixy: m.mxy,
            height: ext.y,
            width: ext.x,
        };
        let params = MeshParams {
            max_area: max_area.unwrap_or(opts.max_area_fraction * ext.x * ext.y),
            min_angle_deg: opts.min_angle_deg,
            max_vertices: opts.max_vertices,
        };
        let mesh = mesh::triangulate(&poly, &params)?;
        let torsion = torsion::solve_torsion(&mesh)?;
        Ok(SectionAnalysis {
            shape: shape.clone(),
            polygon: poly,
            properties,
            mesh,
            torsion,
        })
    }

    /// Boundary vertices of the mesh in (d1, d2) coordinates, in counter-clockwise order — the
    /// stress sample points of docs/design/MATH.md §10.
    pub fn boundary_points(&self) -> Vec<V2> {
        self.mesh
            .boundary
            .iter()
            .map(|&i| self.mesh.vertices[i])
            .collect()
    }

    /// Unit-twist shear `s` at the boundary vertices (same order as [`Self::boundary_points`]).
    pub fn boundary_shear(&self) -> Vec<V2> {
        self.mesh
            .boundary
            .iter()
            .map(|&i| self.torsion.vertex_shear[i])
            .collect()
    }
}

#[cfg(test)]
mod tests;
