//! `flat.json`: the project's documented design format (docs/formats.md), format tag
//! `cshell-batch-design/1`.

use serde::Serialize;

use crate::geom::network::Family;
use crate::linkage::flat_design::FlatDesign;
use crate::rod::material::MaterialSpec;

pub const DESIGN_FORMAT: &str = "cshell-batch-design/1";

#[derive(Serialize)]
struct CurveOut<'a> {
    joints: &'a [usize],
    family: &'static str,
    interior_control_points: &'a [usize],
}

#[derive(Serialize)]
struct TopologyOut<'a> {
    num_joints: usize,
    curves: Vec<CurveOut<'a>>,
}

#[derive(Serialize)]
struct SegmentOut<'a> {
    start_joint: usize,
    end_joint: usize,
    rod: usize,
    rest_length: f64,
    rest_kappa: &'a [f64],
    rest_polyline: &'a [[f64; 3]],
}

/// Material as written to the design file: the job's specification plus, when known, the
/// derived stiffnesses (`derived` is produced by the cross-section stage).
#[derive(Serialize)]
pub struct MaterialOut<'a> {
    #[serde(flatten)]
    pub spec: Option<&'a MaterialSpec>,
    pub derived: Option<serde_json::Value>,
}

#[derive(Serialize)]
struct DesignOut<'a> {
    format: &'static str,
    name: &'a str,
    units: &'a str,
    num_joints: usize,
    num_rods: usize,
    num_segments: usize,
    subdivision: usize,
    mult: Option<usize>,
    topology: Option<TopologyOut<'a>>,
    n_q: Option<usize>,
    q: Option<&'a [f64]>,
    joint_positions: &'a [[f64; 3]],
    material: MaterialOut<'a>,
    segments: Vec<SegmentOut<'a>>,
}

/// Builds the JSON value of a flat design.
pub fn design_json(
    name: &str,
    units: &str,
    flat: &FlatDesign,
    material: MaterialOut<'_>,
) -> serde_json::Result<serde_json::Value> {
    let topology = flat.design.as_ref().map(|d| TopologyOut {
        num_joints: d.network.num_joints,
        curves: d
            .network
            .curves
            .iter()
            .map(|c| CurveOut {
                joints: &c.joints,
                family: match c.family {
                    Family::A => "A",
                    Family::B => "B",
                },
                interior_control_points: &c.interior_control_points,
            })
            .collect(),
    });
    let out = DesignOut {
        format: DESIGN_FORMAT,
        name,
        units,
        num_joints: flat.num_joints,
        num_rods: flat.num_rods,
        num_segments: flat.segments.len(),
        subdivision: flat.subdivision,
        mult: flat.mult,
        topology,
        n_q: flat.n_q(),
        q: flat.design.as_ref().map(|d| d.q.as_slice()),
        joint_positions: &flat.joint_positions,
        material,
        segments: flat
            .segments
            .iter()
            .map(|s| SegmentOut {
                start_joint: s.start_joint,
                end_joint: s.end_joint,
                rod: s.rod,
                rest_length: s.rest_length,
                rest_kappa: &s.rest_kappa,
                rest_polyline: &s.rest_polyline,
            })
            .collect(),
    };
    serde_json::to_value(out)
}
