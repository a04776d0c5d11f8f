//! The layout stage: from a planar design (topology + q) to the rest state of every rod
//! segment (docs/design/MATH.md §1), or from an imported reference linkage to the same description.

use thiserror::Error;

use crate::design::spline_map::{SplineMap, SplineMapOptions};
use crate::geom::intersect::{design_segments, first_crossing};
use crate::geom::network::{NetworkError, PlanarDesign};
use crate::linkage::flat_design::{DesignSegment, FlatDesign};
use crate::solve::options::{count_in, OptionError};

#[derive(Debug, Error)]
pub enum LayoutStageError {
    #[error(transparent)]
    InvalidOption(#[from] OptionError),
    #[error("invalid layout: {0}")]
    Network(#[from] NetworkError),
    #[error("spline map failed: {0}")]
    Spline(String),
    #[error(
        "the planar layout intersects itself: segment {a} (joints {a_joints:?}) crosses segment {b} (joints {b_joints:?}) near ({x:.6}, {y:.6})"
    )]
    SelfIntersection {
        a: usize,
        b: usize,
        a_joints: (usize, usize),
        b_joints: (usize, usize),
        x: f64,
        y: f64,
    },
}

/// Options of the layout stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutOptions {
    pub spline: SplineMapOptions,
    pub check_intersections: bool,
}

impl LayoutOptions {
    /// DER edges per segment `S` (docs/design/MATH.md §0; 10 by default, [`SplineMapOptions`]).
    pub const MIN_SUBDIVISION: usize = SplineMapOptions::MIN_SUBDIVISION;
    pub const MAX_SUBDIVISION: usize = SplineMapOptions::MAX_SUBDIVISION;
    /// Oversampling factor `μ` of the constant-speed reparametrisation (MATH.md §1.5).
    pub const MAX_MULT: usize = SplineMapOptions::MAX_MULT;

    /// Checks every option against its range; [`flat_design_from_planar`] calls it first.
    pub fn validate(&self) -> Result<(), OptionError> {
        count_in(
            "subdivision",
            self.spline.subdivision,
            Self::MIN_SUBDIVISION,
            Self::MAX_SUBDIVISION,
        )?;
        count_in("mult", self.spline.mult, 1, Self::MAX_MULT)?;
        Ok(())
    }
}

/// Evaluates the spline map of a planar design and checks that the layout is embeddable.
pub fn flat_design_from_planar(
    design: PlanarDesign,
    options: &LayoutOptions,
) -> Result<FlatDesign, LayoutStageError> {
    options.validate()?;
    let map = SplineMap::for_design(&design, options.spline)
        .and_then(|m| m.evaluate(&design.q))
        .map_err(|e| LayoutStageError::Spline(e.to_string()))?;
    let segs = design.network.segments();
    let rods = design.network.rod_of_segment();
    let s = options.spline.subdivision;
    let mut segments = Vec::with_capacity(segs.len());
    for (i, seg) in segs.iter().enumerate() {
        segments.push(DesignSegment {
            start_joint: seg.start_joint,
            end_joint: seg.end_joint,
            rod: rods[i],
            family: Some(design.network.curves[seg.curve].family),
            rest_length: map.rest.segment_rest_length[i],
            rest_kappa: map.rest.rest_kappa[i * (s - 1)..(i + 1) * (s - 1)].to_vec(),
            rest_polyline: map.segment_rest_polylines[i].clone(),
        });
    }
    if options.check_intersections {
        let polylines: Vec<Vec<[f64; 2]>> = segments
            .iter()
            .map(|seg| seg.rest_polyline.iter().map(|p| [p[0], p[1]]).collect())
            .collect();
        // Rods cross at every joint inside their joint edges, and consecutive segments share
        // the joint edge, whose ends lie half an edge from the joint. The test measures from a
        // segment's polyline end, which is the far end of the joint edge: the near end of a
        // shared joint edge lies exactly one joint-edge length from it, so that contact sits on
        // the boundary of a one-edge radius and round-off decides it (it did for the fitted
        // torus). Contacts are therefore allowed within 1.5 joint-edge lengths of a polyline
        // end (joint edge = shorter incident segment / (S − 1), docs/design/MATH.md §1.11; the
        // largest over the joints, since the test takes one radius); a beam that comes back
        // and crosses another further out is caught.
        let mut joint_edge = vec![f64::INFINITY; design.network.num_joints];
        for seg in &segments {
            let e = seg.rest_length / (s - 1) as f64;
            for j in [seg.start_joint, seg.end_joint] {
                joint_edge[j] = joint_edge[j].min(e);
            }
        }
        let joint_radius = 1.5
            * joint_edge
                .iter()
                .copied()
                .filter(|e| e.is_finite())
                .fold(0.0, f64::max);
        let polys = design_segments(&design, &polylines)
            .map_err(|e| LayoutStageError::Spline(e.to_string()))?;
        let hit = first_crossing(&polys, joint_radius)
            .map_err(|e| LayoutStageError::Spline(e.to_string()))?;
        if let Some(hit) = hit {
            return Err(LayoutStageError::SelfIntersection {
                a: hit.segment_a,
                b: hit.segment_b,
                a_joints: (
                    segments[hit.segment_a].start_joint,
                    segments[hit.segment_a].end_joint,
                ),
                b_joints: (
                    segments[hit.segment_b].start_joint,
                    segments[hit.segment_b].end_joint,
                ),
                x: hit.point[0],
                y: hit.point[1],
            });
        }
    }
    let joint_positions = (0..design.network.num_joints)
        .map(|j| {
            let p = design.joint_xy(j);
            [p[0], p[1], 0.0]
        })
        .collect();
    Ok(FlatDesign {
        num_joints: design.network.num_joints,
        num_rods: design.network.num_rods(),
        joint_positions,
        segments,
        design: Some(design),
        subdivision: s,
        mult: Some(options.spline.mult),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::design::fit::tests::{control_point_distance, data, fit_and_report};
    use crate::design::fit::{FitOptions, JointPlacement};
    use crate::import::cshell::read_cshell_design;

    /// A flat design made by the layout stage from a spline design carries the design's joints
    /// and family labels; fitting it with those joints recovers the design. (A test of the fit,
    /// kept here because `design` may not use `stages`, not even in test code.)
    #[test]
    fn own_layout_round_trips_with_stored_joints() {
        let file = read_cshell_design(&data("dome02/cshell_initial.json.gz")).unwrap();
        let layout = LayoutOptions {
            spline: file.spline_map_options(),
            check_intersections: false,
        };
        let flat = flat_design_from_planar(file.design.clone(), &layout).unwrap();
        let options = FitOptions {
            joints: JointPlacement::Stored,
            ..FitOptions::default()
        };
        let fit = fit_and_report("dome02 layout", &flat, &options);
        assert!(fit.converged);
        assert!(fit.kappa_max_abs < 3e-13 && fit.length_max_abs < 1e-13);
        assert_eq!(fit.design.network, file.design.network);
        let dc = control_point_distance(&fit.design, &file.design, options.spline);
        assert!(dc < 1e-12, "{dc}");
    }
}
