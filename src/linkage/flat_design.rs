//! The flat design a linkage is built from: per rod segment its joints, rod, rest length,
//! rest curvatures and rest polyline (docs/design/MATH.md §1.8–§1.10), plus the joint positions of
//! the flat layout. The layout stage produces it from a spline design; the reference reader
//! produces it from a stored linkage.

use crate::geom::network::PlanarDesign;

/// One rod segment of a flat design, in the reference segment order.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignSegment {
    pub start_joint: usize,
    pub end_joint: usize,
    /// Rod (maximal chain of continuing segments) the segment belongs to.
    pub rod: usize,
    /// Rest length between the two joint centres (docs/design/MATH.md §1.9).
    pub rest_length: f64,
    /// Rest curvature κ̄1 at the segment's interior vertices 1..S−1 (docs/design/MATH.md §1.8).
    pub rest_kappa: Vec<f64>,
    /// The rest polyline (S + 1 points, z = 0).
    pub rest_polyline: Vec<[f64; 3]>,
}

/// Everything later stages need from the layout.
#[derive(Clone, Debug, PartialEq)]
pub struct FlatDesign {
    pub num_joints: usize,
    pub num_rods: usize,
    /// Joint positions of the flat layout.
    pub joint_positions: Vec<[f64; 3]>,
    pub segments: Vec<DesignSegment>,
    /// The spline design it came from, when there is one (`None` for imported linkages).
    pub design: Option<PlanarDesign>,
    pub subdivision: usize,
    pub mult: Option<usize>,
}

impl FlatDesign {
    /// Number of design variables n_q (None when the layout has no spline design).
    pub fn n_q(&self) -> Option<usize> {
        self.design.as_ref().map(|d| d.q.len())
    }
}
