//! Rod material record (docs/design/MATH.md §3.5): elastic moduli, cross-section and every derived
//! stiffness, plus the section mesh with its unit-twist shear field for stress evaluation (§10).
//!
//! Two constructors:
//! * [`Material::new`] — from `(E, ν, shape)`, computing everything (§3.2–§3.4);
//! * [`Material::from_stored`] — from the numbers stored in the reference models, which keep the
//!   stiffnesses but not the section mesh; the rectangle `w = A/h` × `h` is rebuilt (ref) so that
//!   stresses can be evaluated, while the stored stiffnesses are used as given.
//!
//! The record is cloned per rod; the heavy part (mesh and shear field) is shared via `Arc`.

use std::sync::Arc;

use nalgebra::Vector2;
use thiserror::Error;

use super::section::{SectionAnalysis, SectionError, SectionOptions, SectionShape, StiffAxis};

type V2 = Vector2<f64>;

/// Material construction errors.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MaterialError {
    /// An elastic or stored parameter is out of range.
    #[error("invalid material parameter: {0}")]
    Parameter(String),
    /// The cross-section could not be analysed.
    #[error(transparent)]
    Section(#[from] SectionError),
}

/// The section data needed by the stress evaluation: boundary sample points of the centred,
/// principal-aligned section mesh in (d1, d2) coordinates and the unit-twist shear
/// `s = ∇ψ + (−y, x)` there (docs/design/MATH.md §10).
#[derive(Clone, Debug, PartialEq)]
pub struct StressSection {
    /// The full analysis (mesh, warping, vertex shear field).
    pub analysis: SectionAnalysis,
    /// Boundary vertices of the section mesh (counter-clockwise), (d1, d2) coordinates.
    pub boundary_points: Vec<V2>,
    /// Unit-twist shear at `boundary_points`.
    pub boundary_shear: Vec<V2>,
}

impl StressSection {
    fn new(analysis: SectionAnalysis) -> Self {
        let boundary_points = analysis.boundary_points();
        let boundary_shear = analysis.boundary_shear();
        StressSection {
            analysis,
            boundary_points,
            boundary_shear,
        }
    }
}

/// The numbers stored in a reference material object (field names as in the reference JSON,
/// `../reference/README.md`, so the import layer can deserialise straight into it).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
pub struct StoredMaterial {
    pub young_modulus: f64,
    pub shear_modulus: f64,
    pub area: f64,
    /// `EA`.
    pub stretching_stiffness: f64,
    /// `GJ`.
    pub twisting_stiffness: f64,
    /// `(B1, B2)`.
    pub bending_stiffness: [f64; 2],
    /// `(I11, I22)`.
    pub moment_of_inertia: [f64; 2],
    /// `τ_c = G·max|s|`.
    pub torsion_stress_coefficient: f64,
    /// Extent along d2.
    pub cross_section_height: f64,
    /// Section outline in (d1, d2) coordinates (4 corners for rectangles).
    #[serde(rename = "cross_section_boundary_pts")]
    pub boundary_points: Vec<[f64; 2]>,
}

/// A material as a job states it (`[material]` in the job manifest): elastic moduli,
/// cross-section shape and stiff axis; [`Material`] derives the stiffnesses from it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MaterialSpec {
    /// Young's modulus in MPa.
    pub young_modulus: f64,
    pub poisson_ratio: f64,
    pub cross_section: SectionShape,
    pub stiff_axis: StiffAxis,
}

/// A homogeneous rod material with its cross-section (docs/design/MATH.md §3.5).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Young's modulus `E`.
    pub young_modulus: f64,
    /// Poisson ratio `ν`.
    pub poisson_ratio: f64,
    /// Shear modulus `G = E / (2(1 + ν))`.
    pub shear_modulus: f64,
    /// Section shape the record was built from (for stored materials: the rebuilt rectangle).
    pub shape: SectionShape,
    /// Principal-axis convention used.
    pub stiff_axis: StiffAxis,
    /// Area `A`.
    pub area: f64,
    /// `EA`.
    pub stretching_stiffness: f64,
    /// `GJ`.
    pub twisting_stiffness: f64,
    /// `(B1, B2) = E (∫x², ∫y²)`; `B1` multiplies `κ1`.
    pub bending_stiffness: [f64; 2],
    /// `(I11, I22) = (∫y², ∫x²)`, paired with the directors in the mass matrix.
    pub moment_of_inertia: [f64; 2],
    /// `τ_c = G · max_vertices |s|`.
    pub torsion_stress_coefficient: f64,
    /// `h`: extent of the section along d2 (sets the joint offsets).
    pub cross_section_height: f64,
    /// Section outline in (d1, d2) coordinates for display (rectangle corners, 20-point ellipse,
    /// polygon vertices).
    pub boundary_points: Vec<V2>,
    /// Section mesh and shear field for stresses (shared).
    pub stress: Arc<StressSection>,
}

fn check_positive(name: &str, v: f64) -> Result<(), MaterialError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(MaterialError::Parameter(format!(
            "{name} must be positive and finite, got {v}"
        )))
    }
}

/// Shear modulus from `E` and `ν`.
pub fn shear_modulus(young_modulus: f64, poisson_ratio: f64) -> f64 {
    young_modulus / (2.0 * (1.0 + poisson_ratio))
}

impl Material {
    /// Builds the material from `E`, `ν` and a section shape with the reference meshing
    /// parameters (docs/design/MATH.md §3.2).
    pub fn new(
        young_modulus: f64,
        poisson_ratio: f64,
        shape: &SectionShape,
    ) -> Result<Self, MaterialError> {
        Self::with_options(
            young_modulus,
            poisson_ratio,
            shape,
            &SectionOptions::default(),
        )
    }

    /// As [`Material::new`] with explicit section options (stiff axis, mesh quality).
    pub fn with_options(
        young_modulus: f64,
        poisson_ratio: f64,
        shape: &SectionShape,
        opts: &SectionOptions,
    ) -> Result<Self, MaterialError> {
        check_positive("Young's modulus", young_modulus)?;
        // Thermodynamic bounds of an isotropic material.
        if !(poisson_ratio.is_finite() && poisson_ratio > -1.0 && poisson_ratio < 0.5) {
            return Err(MaterialError::Parameter(format!(
                "Poisson ratio must lie in (-1, 0.5), got {poisson_ratio}"
            )));
        }
        let g = shear_modulus(young_modulus, poisson_ratio);
        let analysis = SectionAnalysis::new(shape, opts)?;
        let p = analysis.properties;
        // Display outline: ellipses with 20 points (docs/design/MATH.md §3.1), mapped with the FE
        // section's centroid and axes so that it overlays the mesh.
        let outline = shape.boundary_polygon(20)?;
        let boundary_points = outline
            .iter()
            .map(|q| {
                let c = q - p.centroid;
                V2::new(c.dot(&p.axes.column(0)), c.dot(&p.axes.column(1)))
            })
            .collect();
        Ok(Material {
            young_modulus,
            poisson_ratio,
            shear_modulus: g,
            shape: shape.clone(),
            stiff_axis: opts.stiff_axis,
            area: p.area,
            stretching_stiffness: young_modulus * p.area,
            twisting_stiffness: g * analysis.torsion.j,
            bending_stiffness: [young_modulus * p.ixx, young_modulus * p.iyy],
            moment_of_inertia: [p.iyy, p.ixx],
            torsion_stress_coefficient: g * analysis.torsion.max_vertex_shear,
            cross_section_height: p.height,
            boundary_points,
            stress: Arc::new(StressSection::new(analysis)),
        })
    }

    /// Builds the material from stored reference numbers. The stiffnesses are kept as stored; the
    /// section mesh for stresses is rebuilt from the rectangle `w = A/h` by `h` (ref,
    /// docs/design/MATH.md §3.5) — every reference model uses rectangles.
    pub fn from_stored(stored: &StoredMaterial) -> Result<Self, MaterialError> {
        check_positive("young_modulus", stored.young_modulus)?;
        check_positive("shear_modulus", stored.shear_modulus)?;
        check_positive("area", stored.area)?;
        check_positive("stretching_stiffness", stored.stretching_stiffness)?;
        check_positive("twisting_stiffness", stored.twisting_stiffness)?;
        check_positive("bending_stiffness[0]", stored.bending_stiffness[0])?;
        check_positive("bending_stiffness[1]", stored.bending_stiffness[1])?;
        check_positive("moment_of_inertia[0]", stored.moment_of_inertia[0])?;
        check_positive("moment_of_inertia[1]", stored.moment_of_inertia[1])?;
        check_positive("cross_section_height", stored.cross_section_height)?;
        if !(stored.torsion_stress_coefficient.is_finite()
            && stored.torsion_stress_coefficient >= 0.0)
        {
            return Err(MaterialError::Parameter(format!(
                "torsion_stress_coefficient must be finite and non-negative, got {}",
                stored.torsion_stress_coefficient
            )));
        }
        if stored
            .boundary_points
            .iter()
            .any(|p| !p[0].is_finite() || !p[1].is_finite())
        {
            return Err(MaterialError::Parameter(
                "non-finite cross-section boundary point".into(),
            ));
        }
        let h = stored.cross_section_height;
        let shape = SectionShape::Rectangle {
            width: stored.area / h,
            thickness: h,
        };
        let analysis = SectionAnalysis::new(&shape, &SectionOptions::default())?;
        Ok(Material {
            young_modulus: stored.young_modulus,
            poisson_ratio: stored.young_modulus / (2.0 * stored.shear_modulus) - 1.0,
            shear_modulus: stored.shear_modulus,
            shape,
            stiff_axis: StiffAxis::D1,
            area: stored.area,
            stretching_stiffness: stored.stretching_stiffness,
            twisting_stiffness: stored.twisting_stiffness,
            bending_stiffness: stored.bending_stiffness,
            moment_of_inertia: stored.moment_of_inertia,
            torsion_stress_coefficient: stored.torsion_stress_coefficient,
            cross_section_height: h,
            boundary_points: stored
                .boundary_points
                .iter()
                .map(|p| V2::new(p[0], p[1]))
                .collect(),
            stress: Arc::new(StressSection::new(analysis)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct LinkageFile {
        homogeneous_material: StoredMaterial,
    }

    fn stored(model: &str) -> StoredMaterial {
        let path = format!(
            "{}/tests/data/{model}/flat_initial.json.gz",
            env!("CARGO_MANIFEST_DIR")
        );
        crate::import::read_json::<LinkageFile>(std::path::Path::new(&path))
            .unwrap()
            .homogeneous_material
    }

    const MODELS: [(&str, f64, f64); 4] = [
        ("dome02", 1.0, 0.2),
        ("shell02", 0.3, 0.2),
        ("torus_symmetric", 1.1, 0.2),
        ("flower01", 0.5, 0.25),
    ];

    #[test]
    fn computed_material_matches_reference_records() {
        for (model, w, t) in MODELS {
            let s = stored(model);
            let m = Material::new(
                2100.0,
                0.35,
                &SectionShape::Rectangle {
                    width: w,
                    thickness: t,
                },
            )
            .unwrap();
            let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
            // G = E/2.7 reproduces the stored 777.777… to rounding.
            assert!(rel(m.shear_modulus, s.shear_modulus) < 1e-15);
            // Exact moments: 1e-12 (the stored numbers carry ~1e-15 rounding of their own).
            assert!(rel(m.area, s.area) < 1e-12, "{model}");
            assert!(rel(m.stretching_stiffness, s.stretching_stiffness) < 1e-12);
            for k in 0..2 {
                assert!(rel(m.bending_stiffness[k], s.bending_stiffness[k]) < 1e-12);
                assert!(rel(m.moment_of_inertia[k], s.moment_of_inertia[k]) < 1e-12);
            }
            assert!(rel(m.cross_section_height, s.cross_section_height) < 1e-12);
            // docs/design/VALIDATION.md §2: GJ to 5e-5 of the stored P2-FEM value, τ_c to 1%.
            assert!(rel(m.twisting_stiffness, s.twisting_stiffness) < 5e-5);
            assert!(rel(m.torsion_stress_coefficient, s.torsion_stress_coefficient) < 0.01);
            // Same corner set (the stored order starts at an arbitrary corner).
            assert_eq!(m.boundary_points.len(), 4);
            for q in &s.boundary_points {
                let d = m
                    .boundary_points
                    .iter()
                    .map(|p| (p - V2::new(q[0], q[1])).norm())
                    .fold(f64::INFINITY, f64::min);
                assert!(d < 1e-12, "{model}: corner {q:?}");
            }
        }
    }

    #[test]
    fn stored_material_rebuilds_the_rectangle_section() {
        for (model, w, t) in MODELS {
            let s = stored(model);
            let m = Material::from_stored(&s).unwrap();
            // Stored stiffnesses are used verbatim.
            assert_eq!(m.twisting_stiffness, s.twisting_stiffness);
            assert_eq!(m.bending_stiffness, s.bending_stiffness);
            // ν = E/(2G) − 1 = 0.35 up to rounding.
            assert!((m.poisson_ratio - 0.35).abs() < 1e-12);
            // The rebuilt rectangle has the reference dimensions (w = A/h).
            let p = &m.stress.analysis.properties;
            assert!(
                (p.width - w).abs() < 1e-12 && (p.height - t).abs() < 1e-12,
                "{model}"
            );
            // ... and its FEM reproduces the stored GJ (5e-5) and τ_c (1%).
            let gj = m.shear_modulus * m.stress.analysis.torsion.j;
            assert!((gj - s.twisting_stiffness).abs() < 5e-5 * s.twisting_stiffness);
            let tc = m.shear_modulus * m.stress.analysis.torsion.max_vertex_shear;
            assert!(
                (tc - s.torsion_stress_coefficient).abs() < 0.01 * s.torsion_stress_coefficient
            );
            assert_eq!(
                m.stress.boundary_points.len(),
                m.stress.boundary_shear.len()
            );
        }
        let mut bad = stored("dome02");
        bad.cross_section_height = 0.0;
        assert!(Material::from_stored(&bad).is_err());
        bad.cross_section_height = f64::NAN;
        assert!(Material::from_stored(&bad).is_err());
    }

    #[test]
    fn parameter_validation_and_fast_path() {
        let r = SectionShape::Rectangle {
            width: 1.0,
            thickness: 0.2,
        };
        assert!(Material::new(0.0, 0.35, &r).is_err());
        assert!(Material::new(2100.0, 0.5, &r).is_err());
        assert!(Material::new(2100.0, -1.0, &r).is_err());
        assert!(Material::new(2100.0, f64::NAN, &r).is_err());
        // The full pipeline for the 1.0 × 0.2 rectangle must be far below a second; the bound is
        // loose (shared 2-core machine) but would catch an accidental O(n³) path.
        let t0 = std::time::Instant::now();
        let m = Material::new(2100.0, 0.35, &r).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        eprintln!("1.0x0.2 material: {dt:.3} s, GJ {}", m.twisting_stiffness);
        assert!(dt < 1.0);
    }
}
