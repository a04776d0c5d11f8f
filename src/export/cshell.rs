//! A C-shell design file in the authors' format (`cshells-cshell-params-json/1`, the format
//! `[layout] source = "curves"` reads): the optimised design of a job, loadable by a later job.

use std::path::Path;

use super::ExportError;
use crate::geom::mesh::TriMesh;
use crate::geom::network::PlanarDesign;
use crate::import::cshell::{RawCShell, RawMesh, CSHELL_FORMAT};

/// What the design file holds besides the design.
pub struct CShellExtras<'a> {
    pub alpha_target: f64,
    pub subdivision: usize,
    pub mult: usize,
    pub init_e0: Option<f64>,
    /// The target mesh and one target position per joint.
    pub target: Option<(&'a TriMesh, &'a [[f64; 3]])>,
}

/// Writes `design` as a C-shell design file (atomically).
pub fn write_cshell_design(
    path: &Path,
    design: &PlanarDesign,
    extras: &CShellExtras<'_>,
) -> Result<(), ExportError> {
    if let Some((_, joints)) = extras.target {
        if joints.len() != design.network.num_joints {
            return Err(ExportError::Invalid(format!(
                "{} target joints for {} joints",
                joints.len(),
                design.network.num_joints
            )));
        }
    }
    let curves = &design.network.curves;
    let out = RawCShell {
        format: CSHELL_FORMAT.to_string(),
        full_curves_dof: design.q.clone(),
        num_joints: design.network.num_joints,
        curves: curves.iter().map(|c| c.joints.clone()).collect(),
        curves_family: curves.iter().map(|c| c.family.index()).collect(),
        ncp_per_rod_edge: curves
            .iter()
            .map(|c| c.interior_control_points.clone())
            .collect(),
        alpha_tar: extras.alpha_target,
        mult: extras.mult,
        subdivision: extras.subdivision,
        init_e0: extras.init_e0,
        target_mesh: extras.target.map(|(mesh, joints)| RawMesh {
            v: mesh.vertex_arrays(),
            f: mesh.faces().to_vec(),
            target_jp: joints.iter().flatten().copied().collect(),
        }),
        attraction_mesh: None,
    };
    let bytes = serde_json::to_vec(&out).map_err(ExportError::serialise(path))?;
    super::atomic::write_atomic(path, &bytes).map_err(ExportError::write(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written file reads back (through the authors'-format reader) as the same design.
    #[test]
    fn a_written_design_reads_back_identically() {
        let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/dome02/cshell_initial.json.gz");
        let file = crate::import::cshell::read_cshell_design(&src).unwrap();
        let m = file.target_mesh.as_ref().unwrap();
        let mesh = TriMesh::from_arrays(&m.vertices, &m.faces).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("design.json");
        write_cshell_design(
            &path,
            &file.design,
            &CShellExtras {
                alpha_target: file.alpha_target,
                subdivision: file.subdivision,
                mult: file.mult,
                init_e0: file.init_e0,
                target: Some((&mesh, &m.target_joints)),
            },
        )
        .unwrap();
        let back = crate::import::cshell::read_cshell_design(&path).unwrap();
        assert_eq!(back, file);
    }
}
