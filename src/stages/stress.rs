//! The stress stage (docs/design/MATH.md §10): von Mises stresses of every centreline vertex of a
//! linkage state, with summaries per rod and for the whole structure.
//!
//! Reporting follows docs/design/MATH.md §10: the two vertices of a joint edge exist in both
//! segments of a rod that passes through the joint; each is reported once, from the segment in
//! which it is interior. A segment's end vertex at a joint is therefore dropped when the same rod
//! continues through that joint in another segment, and kept at free rod ends and where a rod
//! stops.

use std::collections::HashMap;

use rayon::prelude::*;

use crate::linkage::Linkage;
use crate::rod::stress::{summarise, vertex_stresses, SectionStress, StressSummary, VertexStress};

/// Stresses of one segment.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentStress {
    /// Indices of the reported centreline vertices (see the module docs).
    pub reported: Vec<usize>,
    /// Stress measures of every vertex of the segment's rod.
    pub vertices: Vec<VertexStress>,
}

/// Stresses of a linkage state.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkageStress {
    pub segments: Vec<SegmentStress>,
    /// Summary of the reported vertices' von Mises stresses.
    pub summary: StressSummary,
    /// `(segment, vertex)` of the maximum.
    pub max_location: (usize, usize),
    /// Per rod (curve) id, in increasing id order: the summary of its reported vertices.
    pub per_rod: Vec<(usize, StressSummary)>,
}

impl LinkageStress {
    /// The von Mises stresses of the reported vertices (joint-edge vertices left out: the set
    /// the summary is over), segment by segment.
    pub fn reported_von_mises(&self) -> impl Iterator<Item = f64> + '_ {
        self.segments
            .iter()
            .flat_map(|s| s.reported.iter().map(move |&v| s.vertices[v].von_mises))
    }
}

/// Stresses of `linkage` in its current state, with `rod_of_segment[s]` the rod (curve) id of
/// segment `s` (per-rod summaries); `None` for a linkage without vertices or a wrong-length
/// rod map.
pub fn linkage_stresses(
    linkage: &Linkage,
    section: &SectionStress,
    rod_of_segment: &[usize],
) -> Option<LinkageStress> {
    let segments = linkage.segments();
    if rod_of_segment.len() != segments.len() {
        return None;
    }
    // How many segment ends of each rod family meet at each joint.
    let mut ends_at: HashMap<(usize, bool), usize> = HashMap::new();
    for seg in segments {
        for end in seg.ends.iter().flatten() {
            *ends_at.entry((end.joint, end.rod_b)).or_default() += 1;
        }
    }
    let per_segment: Vec<SegmentStress> = segments
        .par_iter()
        .map(|seg| {
            let vertices = vertex_stresses(&seg.rod, section);
            let nv = vertices.len();
            let continues = |k: usize| {
                seg.ends[k].is_some_and(|e| ends_at.get(&(e.joint, e.rod_b)).copied() >= Some(2))
            };
            let reported = (0..nv)
                .filter(|&v| !((v == 0 && continues(0)) || (v + 1 == nv && continues(1))))
                .collect();
            SegmentStress { reported, vertices }
        })
        .collect();
    let mut values = Vec::new();
    let mut locations = Vec::new();
    let mut by_rod: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
    for (si, s) in per_segment.iter().enumerate() {
        for &v in &s.reported {
            let vm = s.vertices[v].von_mises;
            values.push(vm);
            locations.push((si, v));
            by_rod.entry(rod_of_segment[si]).or_default().push(vm);
        }
    }
    let summary = summarise(&values)?;
    let per_rod = by_rod
        .into_iter()
        .filter_map(|(rod, v)| summarise(&v).map(|s| (rod, s)))
        .collect();
    Some(LinkageStress {
        max_location: locations[summary.argmax],
        segments: per_segment,
        summary,
        per_rod,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linkage::model::tests::load;
    use crate::rod::material::Material;

    /// dome02's stored flat and deployed states: every distinct vertex is reported once (the
    /// two vertices of every joint edge a rod passes through appear in two segments), and the
    /// flat state's stresses are small against the deployed ones. The flat state is not
    /// exactly stress-free: its stored elastic energy is 6.4e−7 of the deployed one, so the
    /// stresses, which scale like the square root of the energy, are ~1e−3 of the deployed
    /// ones (measured below; issue 5's 1e−6 needs clean mode, tested next).
    #[test]
    fn dome02_flat_is_nearly_stress_free_against_deployed() {
        let (r, flat) = load("dome02", "flat_initial");
        let (_, deployed) = load("dome02", "deployed_initial");
        let material = Material::from_stored(&r.homogeneous_material).unwrap();
        let section = SectionStress::of_material(&material);
        let rods = r.rod_of_segment();
        let f = linkage_stresses(&flat, &section, &rods).unwrap();
        let d = linkage_stresses(&deployed, &section, &rods).unwrap();
        // Distinct vertices: 96 segments × 11 vertices minus one per continuing segment end.
        let reported: usize = d.segments.iter().map(|s| s.reported.len()).sum();
        let total: usize = d.segments.iter().map(|s| s.vertices.len()).sum();
        let mut positions: Vec<[i64; 3]> = Vec::new();
        for (seg, s) in deployed.segments().iter().zip(&d.segments) {
            for &v in &s.reported {
                let p = seg.rod.positions()[v];
                positions.push([p.x, p.y, p.z].map(|c| (c * 1e6).round() as i64));
            }
        }
        positions.sort_unstable();
        let before = positions.len();
        positions.dedup();
        assert_eq!(positions.len(), before, "a vertex is reported twice");
        // ... and none is lost: the reported set covers every distinct centreline position.
        let mut all: Vec<[i64; 3]> = deployed
            .segments()
            .iter()
            .flat_map(|seg| seg.rod.positions().iter())
            .map(|p| [p.x, p.y, p.z].map(|c| (c * 1e6).round() as i64))
            .collect();
        all.sort_unstable();
        all.dedup();
        assert_eq!(
            all, positions,
            "reported vertices differ from the distinct vertices"
        );
        println!(
            "dome02: {reported} of {total} vertices reported; max von Mises flat {:.3e}, \
             deployed {:.3e} (ratio {:.2e}) at {:?}; median deployed {:.3e}",
            f.summary.max,
            d.summary.max,
            f.summary.max / d.summary.max,
            d.max_location,
            d.summary.median
        );
        assert!(f.summary.max < 1e-2 * d.summary.max);
        assert_eq!(d.per_rod.len(), 16);
    }

    /// Clean mode (docs/design/MATH.md §1.14) on dome02 built from its spline design: the assembled
    /// flat C-shell has no energy and no stress, and the flat solve takes no Newton step. Issue 5
    /// asks for a flat maximum ≤ 1e-6 of the deployed one.
    #[test]
    fn dome02_is_stress_free_in_clean_mode() {
        use crate::rod::section::{SectionOptions, SectionShape};
        use crate::stages::layout::{flat_design_from_planar, LayoutOptions};
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/dome02/cshell_initial.json.gz");
        let file = crate::import::cshell::read_cshell_design(&path).unwrap();
        let options = LayoutOptions {
            spline: crate::design::spline_map::SplineMapOptions {
                subdivision: file.subdivision,
                mult: file.mult,
            },
            check_intersections: false,
        };
        let flat = flat_design_from_planar(file.design, &options).unwrap();
        let material = Material::with_options(
            2100.0,
            0.35,
            &SectionShape::Rectangle {
                width: 1.0,
                thickness: 0.2,
            },
            &SectionOptions::default(),
        )
        .unwrap();
        let linkage = crate::stages::deploy::linkage_from_design(&flat, &material).unwrap();
        let (clean, iterations) = crate::stages::deploy::stress_free_flat(linkage).unwrap();
        assert_eq!(iterations, 0);
        let e = clean.energy_breakdown();
        let scale = material.stretching_stiffness * clean.total_segment_rest_length();
        assert!(e.stretch + e.bend + e.twist <= 1e-20 * scale, "{e:?}");
        let rods: Vec<usize> = flat.segments.iter().map(|s| s.rod).collect();
        let section = SectionStress::of_material(&material);
        let f = linkage_stresses(&clean, &section, &rods).unwrap();
        // The deployed maximum of dome02 is 16.2 MPa (stored state and the default job).
        let (r, deployed) = load("dome02", "deployed_initial");
        let stored = Material::from_stored(&r.homogeneous_material).unwrap();
        let d = linkage_stresses(&deployed, &SectionStress::of_material(&stored), &rods).unwrap();
        let ratio = f.summary.max / d.summary.max;
        assert!(ratio <= 1e-6, "flat/deployed {ratio:e}");
        println!("clean-mode flat/deployed max von Mises: {ratio:e}");
    }
}
