//! Reader for the authors' linkage states (`cshells-linkage-json/1`, reference/README.md):
//! joints with their 9 variables and frames, segment rods with rest and deformed state, the
//! homogeneous material, the target surface and the rest-length map.

use std::path::Path;

use nalgebra::{Vector2, Vector3};
use serde::Deserialize;

use super::{read_json, ImportError};
use crate::geom::network::Family;
use crate::linkage::joint::JointState;
use crate::linkage::model::{Linkage, LinkageError, SectionData, Segment};
use crate::linkage::terminal::SegmentEnd;
use crate::rod::der::{BendingModel, DerError, ElasticRod, RodMaterial, Stiffness};

type V3 = Vector3<f64>;

pub const LINKAGE_FORMAT: &str = "cshells-linkage-json/1";

#[derive(Clone, Debug, Deserialize)]
pub struct RefDirectors {
    pub d1: [f64; 3],
    pub d2: [f64; 3],
}

#[derive(Clone, Debug, Deserialize)]
pub struct RefDeformedState {
    pub points: Vec<[f64; 3]>,
    pub thetas: Vec<f64>,
    pub source_tangent: Vec<[f64; 3]>,
    pub source_reference_directors: Vec<RefDirectors>,
    pub source_theta: Vec<f64>,
    pub source_reference_twist: Vec<f64>,
}

/// Material objects deserialise straight into the material layer's record of stored numbers
/// (same field names as the reference JSON).
pub use crate::rod::material::StoredMaterial as RefMaterial;

#[derive(Clone, Debug, Deserialize)]
pub struct RefRod {
    pub rest_points: Vec<[f64; 3]>,
    pub rest_directors: Vec<RefDirectors>,
    pub rest_kappas: Vec<[f64; 2]>,
    pub rest_twists: Vec<f64>,
    pub rest_lengths: Vec<f64>,
    pub edge_materials: Vec<RefMaterial>,
    pub bending_stiffnesses: Vec<[f64; 2]>,
    pub twisting_stiffnesses: Vec<f64>,
    pub stretching_stiffnesses: Vec<f64>,
    pub bending_energy_type: String,
    pub deformed_state: RefDeformedState,
    pub densities: Vec<f64>,
    pub initial_min_rest_length: f64,
}

#[derive(Clone, Debug, Deserialize)]
pub struct RefSegment {
    pub start_joint: Option<usize>,
    pub end_joint: Option<usize>,
    pub rod: RefRod,
}

#[derive(Clone, Debug, Deserialize)]
pub struct RefJoint {
    pub pos: [f64; 3],
    pub omega: [f64; 3],
    pub alpha: f64,
    #[serde(rename = "len_A")]
    pub len_a: f64,
    #[serde(rename = "len_B")]
    pub len_b: f64,
    #[serde(rename = "sign_B")]
    pub sign_b: f64,
    pub source_t: [f64; 3],
    pub source_normal: [f64; 3],
    #[serde(rename = "segments_A")]
    pub segments_a: [Option<usize>; 2],
    #[serde(rename = "segments_B")]
    pub segments_b: [Option<usize>; 2],
    #[serde(rename = "is_start_A")]
    pub is_start_a: [bool; 2],
    #[serde(rename = "is_start_B")]
    pub is_start_b: [bool; 2],
    #[serde(rename = "type")]
    pub joint_type: String,
    pub normal_signs: [f64; 4],
}

#[derive(Clone, Debug, Deserialize)]
pub struct RefMesh {
    #[serde(rename = "V")]
    pub vertices: Vec<[f64; 3]>,
    #[serde(rename = "F")]
    pub faces: Vec<[usize; 3]>,
}

/// Compressed-column sparse matrix as stored in the reference files.
#[derive(Clone, Debug, Deserialize)]
pub struct RefCsc {
    pub m: usize,
    pub n: usize,
    pub nz: usize,
    #[serde(rename = "Ap")]
    pub col_ptr: Vec<usize>,
    #[serde(rename = "Ai")]
    pub row_idx: Vec<usize>,
    #[serde(rename = "Ax")]
    pub values: Vec<f64>,
}

/// The subset of the conversion-time `derived` block that tests compare against.
#[derive(Clone, Debug, Deserialize)]
pub struct RefDerived {
    pub num_joints: usize,
    pub num_segments: usize,
    pub num_dofs: usize,
    pub average_angle_dof_index: usize,
    pub average_actuated_joint_angle: f64,
    pub central_joint: usize,
    pub deformed_bbox_diagonal: f64,
    pub total_rest_length: f64,
    pub elastic_energy: RefEnergy,
    #[serde(default)]
    pub design_parameters: Vec<f64>,
    #[serde(default)]
    pub joint_valence: Vec<usize>,
    /// The authors' tools' report of the state's distance to the target surface.
    #[serde(default)]
    pub target_deviation: Option<RefTargetDeviation>,
}

/// `derived.target_deviation`: distances of the joints and of the free centreline vertices
/// to the target surface (docs/design/MATH.md §11.2).
#[derive(Clone, Debug, Deserialize)]
pub struct RefTargetDeviation {
    pub target_bbox_diagonal: f64,
    pub num_joint_samples: usize,
    pub num_centerline_samples: usize,
    pub report: RefDeviationReport,
    pub joint_only_mean: f64,
    pub joint_only_max: f64,
}

#[derive(Clone, Debug, Deserialize)]
pub struct RefDeviationReport {
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    #[serde(rename = "5")]
    pub p5: f64,
    #[serde(rename = "95")]
    pub p95: f64,
}

#[derive(Clone, Debug, Deserialize)]
pub struct RefEnergy {
    pub stretch: f64,
    pub bend: f64,
    pub twist: f64,
    pub angle_penalty: f64,
    pub total: f64,
}

/// A complete reference linkage state.
#[derive(Clone, Debug, Deserialize)]
pub struct ReferenceLinkage {
    pub format: String,
    pub target_surface: RefMesh,
    pub joints: Vec<RefJoint>,
    pub segments: Vec<RefSegment>,
    pub homogeneous_material: RefMaterial,
    pub initial_min_rest_length: f64,
    pub segment_rest_len_to_edge_rest_len_map_transpose: RefCsc,
    pub per_segment_rest_length: Vec<f64>,
    #[serde(default)]
    pub free_angles: Vec<usize>,
    pub derived: Option<RefDerived>,
}

impl ReferenceLinkage {
    /// Number of rods: maximal chains of segments continuing through joints (union of the two
    /// segments of a rod at every joint where it continues).
    pub fn num_rods(&self) -> usize {
        let rod = self.rod_of_segment();
        rod.iter().copied().max().map_or(0, |m| m + 1)
    }

    /// Rod index of every segment: rods are numbered in the order of their first segment.
    pub fn rod_of_segment(&self) -> Vec<usize> {
        let links = self
            .joints
            .iter()
            .flat_map(|j| [j.segments_a, j.segments_b])
            .filter_map(|segs| match segs {
                [Some(a), Some(b)] => Some((a, b)),
                _ => None,
            });
        crate::geom::network::label_components(self.segments.len(), links)
    }

    /// The family label of every segment as the state records it: a segment listed in a joint's
    /// `segments_A` is family A, one in `segments_B` family B (`None` for a segment no joint
    /// names, which `read_reference_linkage` rules out).
    pub fn segment_families(&self) -> Vec<Option<Family>> {
        let mut family = vec![None; self.segments.len()];
        for j in &self.joints {
            for (segs, f) in [(j.segments_a, Family::A), (j.segments_b, Family::B)] {
                for s in segs.into_iter().flatten() {
                    if let Some(slot) = family.get_mut(s) {
                        *slot = Some(f);
                    }
                }
            }
        }
        family
    }

    /// The layout-stage description of this state: rest lengths, rest curvatures (κ̄1 at the
    /// interior vertices), rest polylines and family labels of every segment, and the joint
    /// positions (those of the stored state, i.e. of the flat *equilibrium*, which may differ
    /// from the rest layout the rest quantities were made from).
    pub fn to_flat_design(&self) -> crate::linkage::flat_design::FlatDesign {
        use crate::linkage::flat_design::{DesignSegment, FlatDesign};
        let rods = self.rod_of_segment();
        let families = self.segment_families();
        let segments = self
            .segments
            .iter()
            .enumerate()
            .map(|(s, seg)| {
                let nv = seg.rod.rest_points.len();
                DesignSegment {
                    start_joint: seg.start_joint.unwrap_or(usize::MAX),
                    end_joint: seg.end_joint.unwrap_or(usize::MAX),
                    rod: rods[s],
                    family: families[s],
                    rest_length: self.per_segment_rest_length[s],
                    rest_kappa: seg.rod.rest_kappas[1..nv - 1]
                        .iter()
                        .map(|k| k[0])
                        .collect(),
                    rest_polyline: seg.rod.rest_points.clone(),
                }
            })
            .collect();
        FlatDesign {
            num_joints: self.joints.len(),
            num_rods: rods.iter().copied().max().map_or(0, |m| m + 1),
            joint_positions: self.joints.iter().map(|j| j.pos).collect(),
            segments,
            design: None,
            subdivision: self.segments[0].rod.rest_points.len() - 1,
            mult: None,
        }
    }
}

impl ReferenceLinkage {
    /// Builds the linkage exactly as stored in a reference file: joint variables and frames,
    /// incidence with the stored signs, every segment's rod with its stored rest lengths, rest
    /// curvatures and twists, stiffnesses, densities, bending model, deformed state and source
    /// frame. The terminal edges are then regenerated from the joints (they agree with the
    /// stored points to round-off, see the tests).
    pub fn to_linkage(&self) -> Result<Linkage, LinkageError> {
        let r = self;
        let mat = &r.homogeneous_material;
        let section = SectionData {
            area: mat.area,
            inertia: mat.moment_of_inertia,
            young_modulus: mat.young_modulus,
            height: mat.cross_section_height,
        };
        let to_v = |a: &[f64; 3]| V3::new(a[0], a[1], a[2]);
        let joints: Vec<JointState> = r
            .joints
            .iter()
            .map(|j| JointState {
                position: to_v(&j.pos),
                omega: to_v(&j.omega),
                alpha: j.alpha,
                len_a: j.len_a,
                len_b: j.len_b,
                source_t: to_v(&j.source_t),
                source_normal: to_v(&j.source_normal),
                sign_b: j.sign_b,
            })
            .collect();
        let ns = r.segments.len();
        let mut ends: Vec<[Option<SegmentEnd>; 2]> = vec![[None, None]; ns];
        for (ji, j) in r.joints.iter().enumerate() {
            for (x, (segs, starts)) in [(j.segments_a, j.is_start_a), (j.segments_b, j.is_start_b)]
                .into_iter()
                .enumerate()
            {
                for k in 0..2 {
                    let Some(s) = segs[k] else { continue };
                    if s >= ns {
                        return Err(LinkageError::Invalid(format!(
                            "joint {ji} names segment {s} of {ns}"
                        )));
                    }
                    let is_start = starts[k];
                    // e_X points out of X0 and into X1 (§4.1): the terminal edge is +e_X when
                    // the segment's orientation agrees with that direction.
                    let sign = if is_start == (k == 1) { 1.0 } else { -1.0 };
                    let end = SegmentEnd {
                        joint: ji,
                        rod_b: x == 1,
                        sign,
                        offset: if x == 0 { 0.5 } else { -0.5 } * section.height,
                        sigma: j.normal_signs[2 * x + k],
                    };
                    let slot = &mut ends[s][usize::from(!is_start)];
                    if slot.is_some() {
                        return Err(LinkageError::Invalid(format!(
                            "segment {s} end claimed by two joints"
                        )));
                    }
                    *slot = Some(end);
                }
            }
        }
        let mut segments = Vec::with_capacity(ns);
        for (si, seg) in r.segments.iter().enumerate() {
            let expect = [seg.start_joint, seg.end_joint];
            for k in 0..2 {
                if ends[si][k].map(|e| e.joint) != expect[k] {
                    return Err(LinkageError::Invalid(format!(
                        "segment {si}: joint incidence disagrees with its {} joint",
                        if k == 0 { "start" } else { "end" }
                    )));
                }
            }
            let rod = build_rod(&seg.rod).map_err(|source| LinkageError::Rod {
                segment: si,
                source,
            })?;
            segments.push(Segment {
                rod,
                ends: ends[si],
                rest_length: r.per_segment_rest_length.get(si).copied().unwrap_or(0.0),
            });
        }
        Linkage::assemble(joints, segments, section, r.initial_min_rest_length)
    }
}

/// Builds one segment rod from its stored record.
fn build_rod(r: &RefRod) -> Result<ElasticRod, DerError> {
    let to_v = |a: &[f64; 3]| V3::new(a[0], a[1], a[2]);
    let rest: Vec<V3> = r.rest_points.iter().map(to_v).collect();
    let m = r
        .edge_materials
        .first()
        .map(|m| RodMaterial {
            stretch: m.stretching_stiffness,
            bend: m.bending_stiffness,
            twist: m.twisting_stiffness,
        })
        .unwrap_or(RodMaterial {
            stretch: 1.0,
            bend: [1.0, 1.0],
            twist: 1.0,
        });
    let mut rod = ElasticRod::new(&rest, Stiffness::Homogeneous(m))?;
    rod.set_rest_lengths(&r.rest_lengths)?;
    rod.set_rest_kappas(
        &r.rest_kappas
            .iter()
            .map(|k| Vector2::new(k[0], k[1]))
            .collect::<Vec<_>>(),
    )?;
    rod.set_rest_twists(&r.rest_twists)?;
    rod.set_stiffnesses(
        &r.stretching_stiffnesses,
        &r.bending_stiffnesses
            .iter()
            .map(|b| Vector2::new(b[0], b[1]))
            .collect::<Vec<_>>(),
        &r.twisting_stiffnesses,
    )?;
    rod.set_densities(&r.densities)?;
    rod.set_bending_model(match r.bending_energy_type.as_str() {
        "Bergou2010" => BendingModel::Bergou2010,
        _ => BendingModel::Bergou2008,
    });
    let ds = &r.deformed_state;
    let ts: Vec<V3> = ds.source_tangent.iter().map(to_v).collect();
    let us: Vec<V3> = ds
        .source_reference_directors
        .iter()
        .map(|d| to_v(&d.d1))
        .collect();
    let vs: Vec<V3> = ds
        .source_reference_directors
        .iter()
        .map(|d| to_v(&d.d2))
        .collect();
    rod.set_source_frame(&ts, &us, &vs, &ds.source_theta, &ds.source_reference_twist)?;
    let pts: Vec<V3> = ds.points.iter().map(to_v).collect();
    rod.set_state(&pts, &ds.thetas)?;
    Ok(rod)
}

/// Reads a linkage state file and checks its structural consistency (indices in range,
/// per-rod array lengths), so later stages can index without panicking.
pub fn read_reference_linkage(path: &Path) -> Result<ReferenceLinkage, ImportError> {
    let linkage: ReferenceLinkage = read_json(path)?;
    check(&linkage).map_err(|m| ImportError::content(path, m))?;
    Ok(linkage)
}

fn check(l: &ReferenceLinkage) -> Result<(), String> {
    if l.format != LINKAGE_FORMAT {
        return Err(format!(
            "format is \"{}\", expected \"{LINKAGE_FORMAT}\"",
            l.format
        ));
    }
    let nj = l.joints.len();
    let ns = l.segments.len();
    if nj < 2 || ns == 0 {
        return Err(format!(
            "a linkage needs joints and segments, found {nj} joints and {ns} segments"
        ));
    }
    if l.per_segment_rest_length.len() != ns {
        return Err(format!(
            "per_segment_rest_length has {} entries for {ns} segments",
            l.per_segment_rest_length.len()
        ));
    }
    for (s, seg) in l.segments.iter().enumerate() {
        if seg.start_joint.is_none() || seg.end_joint.is_none() {
            return Err(format!(
                "segment {s} has a free end; linkages with free rod ends are not supported"
            ));
        }
        for j in [seg.start_joint, seg.end_joint].into_iter().flatten() {
            if j >= nj {
                return Err(format!("segment {s} names joint {j} of {nj}"));
            }
        }
        let r = &seg.rod;
        let nv = r.rest_points.len();
        if nv < 3 {
            return Err(format!("segment {s}: a rod needs at least 3 vertices"));
        }
        let ne = nv - 1;
        let lens = [
            ("rest_kappas", r.rest_kappas.len(), nv),
            ("rest_twists", r.rest_twists.len(), nv),
            ("rest_lengths", r.rest_lengths.len(), ne),
            ("rest_directors", r.rest_directors.len(), ne),
            ("bending_stiffnesses", r.bending_stiffnesses.len(), nv),
            ("twisting_stiffnesses", r.twisting_stiffnesses.len(), nv),
            ("stretching_stiffnesses", r.stretching_stiffnesses.len(), ne),
            ("densities", r.densities.len(), ne),
            ("deformed_state.points", r.deformed_state.points.len(), nv),
            ("deformed_state.thetas", r.deformed_state.thetas.len(), ne),
            (
                "deformed_state.source_tangent",
                r.deformed_state.source_tangent.len(),
                ne,
            ),
            (
                "deformed_state.source_reference_directors",
                r.deformed_state.source_reference_directors.len(),
                ne,
            ),
            (
                "deformed_state.source_theta",
                r.deformed_state.source_theta.len(),
                ne,
            ),
            (
                "deformed_state.source_reference_twist",
                r.deformed_state.source_reference_twist.len(),
                nv,
            ),
        ];
        for (name, got, want) in lens {
            if got != want {
                return Err(format!(
                    "segment {s}: {name} has {got} entries, expected {want}"
                ));
            }
        }
    }
    for (j, joint) in l.joints.iter().enumerate() {
        for s in joint
            .segments_a
            .iter()
            .chain(joint.segments_b.iter())
            .flatten()
        {
            if *s >= ns {
                return Err(format!("joint {j} names segment {s} of {ns}"));
            }
        }
        if joint.segments_a[0].is_none() || joint.segments_b[0].is_none() {
            return Err(format!("joint {j} lacks an A or a B segment"));
        }
    }
    let nv_mesh = l.target_surface.vertices.len();
    if let Some(f) = l
        .target_surface
        .faces
        .iter()
        .position(|f| f.iter().any(|&v| v >= nv_mesh))
    {
        return Err(format!(
            "target_surface face {f} names a vertex beyond {nv_mesh}"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::test_data as data;

    #[test]
    fn dome02_flat_counts_match_the_reference_table() {
        let l = read_reference_linkage(&data("dome02/flat_initial.json.gz")).unwrap();
        assert_eq!(l.joints.len(), 56);
        assert_eq!(l.segments.len(), 96);
        assert_eq!(l.num_rods(), 16);
        let d = l.derived.as_ref().unwrap();
        assert_eq!(d.num_dofs, 3288);
        assert_eq!(d.central_joint, 53);
        assert_eq!(l.target_surface.vertices.len(), 1166);
        assert_eq!(l.target_surface.faces.len(), 2220);
    }

    #[test]
    fn torus_rod_count_matches_table_1() {
        // Table 1 "Torus": #J = 242, #R = 44 (docs/design/MATH.md §11.2).
        let l = read_reference_linkage(&data("torus_symmetric/flat_initial.json.gz")).unwrap();
        assert_eq!(l.joints.len(), 242);
        assert_eq!(l.num_rods(), 44);
    }

    #[test]
    fn wrong_format_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.json");
        std::fs::write(&p, b"{\"format\": \"other\"}").unwrap();
        let err = read_reference_linkage(&p).unwrap_err().to_string();
        assert!(err.contains("x.json"), "{err}");
    }
}
