//! Readers for target-surface inputs: B-spline control nets (`cshells-surface-control-points-json/1`,
//! the saddle) and triangle meshes with target joints (`cshells-mesh-json/1`, hexagon_x).

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

use super::{read_json, ImportError};
use crate::geom::bspline::{BSplineError, BSplineSurface};
use crate::geom::mesh::TriMesh;

const CONTROL_POINTS_FORMAT: &str = "cshells-surface-control-points-json/1";
const MESH_FORMAT: &str = "cshells-mesh-json/1";

/// A control net as stored: `n_u × n_v` points, u-major (index `iu·n_v + iv`).
#[derive(Clone, Debug, PartialEq)]
pub struct ControlNet {
    /// Control points in u.
    pub n_u: usize,
    /// Control points in v.
    pub n_v: usize,
    /// u-major control points.
    pub points: Vec<Vector3<f64>>,
}

impl ControlNet {
    /// Bicubic B-spline with clamped uniform knots over this net (the reference convention).
    pub fn to_bicubic(&self) -> Result<BSplineSurface, BSplineError> {
        BSplineSurface::bicubic(self.n_u, self.n_v, self.points.clone())
    }
}

#[derive(Deserialize)]
struct ControlPointsFile {
    format: String,
    content: ControlPointsContent,
}

#[derive(Deserialize)]
#[serde(rename_all = "PascalCase")]
struct ControlPointsContent {
    control_points: Vec<Xyz>,
    /// Control points per direction minus one (inferred, reference/README.md).
    u: usize,
    v: usize,
}

#[derive(Deserialize)]
#[serde(rename_all = "UPPERCASE")]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

/// Reads a `cshells-surface-control-points-json/1` file into a control net of
/// `(U + 1) × (V + 1)` points (21 × 21 for the saddle).
pub fn read_control_net(path: &Path) -> Result<ControlNet, ImportError> {
    let file: ControlPointsFile = read_json(path)?;
    if file.format != CONTROL_POINTS_FORMAT {
        return Err(ImportError::content(
            path,
            format!(
                "format is {:?}, expected {CONTROL_POINTS_FORMAT:?}",
                file.format
            ),
        ));
    }
    let c = file.content;
    let (n_u, n_v) = (c.u.saturating_add(1), c.v.saturating_add(1));
    if n_u.checked_mul(n_v) != Some(c.control_points.len()) {
        return Err(ImportError::content(
            path,
            format!(
                "{} control points for a {n_u} x {n_v} net (U = {}, V = {})",
                c.control_points.len(),
                c.u,
                c.v
            ),
        ));
    }
    let points: Vec<Vector3<f64>> = c
        .control_points
        .iter()
        .map(|p| Vector3::new(p.x, p.y, p.z))
        .collect();
    if let Some(i) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(ImportError::content(
            path,
            format!("control point {i} is not finite"),
        ));
    }
    Ok(ControlNet { n_u, n_v, points })
}

/// A target mesh with target joint positions.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshWithTargets {
    /// The validated triangle mesh (`V`, `F`).
    pub mesh: TriMesh,
    /// Target joint positions (`targetJP`, flattened triples in the file).
    pub target_joints: Vec<Vector3<f64>>,
}

#[derive(Deserialize)]
struct MeshFile {
    format: String,
    #[serde(rename = "V")]
    v: Vec<[f64; 3]>,
    #[serde(rename = "F")]
    f: Vec<[usize; 3]>,
    #[serde(rename = "targetJP", default)]
    target_jp: Vec<f64>,
}

/// Reads a `cshells-mesh-json/1` file (`V`, `F`, `targetJP`).
pub fn read_mesh_json(path: &Path) -> Result<MeshWithTargets, ImportError> {
    let file: MeshFile = read_json(path)?;
    if file.format != MESH_FORMAT {
        return Err(ImportError::content(
            path,
            format!("format is {:?}, expected {MESH_FORMAT:?}", file.format),
        ));
    }
    if !file.target_jp.len().is_multiple_of(3) {
        return Err(ImportError::content(
            path,
            format!(
                "targetJP has {} entries, not a multiple of 3",
                file.target_jp.len()
            ),
        ));
    }
    if let Some(i) = file.target_jp.iter().position(|x| !x.is_finite()) {
        return Err(ImportError::content(
            path,
            format!("targetJP entry {i} is not finite"),
        ));
    }
    let mesh = TriMesh::from_arrays(&file.v, &file.f)
        .map_err(|e| ImportError::content(path, format!("invalid mesh: {e}")))?;
    let target_joints = file
        .target_jp
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect();
    Ok(MeshWithTargets {
        mesh,
        target_joints,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::bspline::preprocess_saddle;

    use crate::testing::test_data as data;

    #[test]
    fn saddle_loads_preprocesses_and_tessellates() {
        let net = read_control_net(&data("saddle/surface_control_points.json.gz")).unwrap();
        assert_eq!((net.n_u, net.n_v, net.points.len()), (21, 21, 441));
        // First control point as stored in the file. serde_json is built without its
        // `float_roundtrip` feature, whose default parser may be off by one ulp: allow 2 ulp.
        let first = Vector3::new(
            8.934561624396812,
            -7.7590706093624675,
            -0.024646627154433394,
        );
        for k in 0..3 {
            assert!((net.points[0][k] - first[k]).abs() <= 2.0 * f64::EPSILON * first[k].abs());
        }
        let pre = ControlNet {
            points: preprocess_saddle(&net.points),
            ..net.clone()
        };
        let n = pre.points.len() as f64;
        let mean_x = pre.points.iter().map(|p| p.x).sum::<f64>() / n;
        let min_z = pre.points.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        // Centred up to round-off of 441 summands of size ~25.
        assert!(mean_x.abs() < 1e-12);
        assert_eq!(min_z, 0.0);
        let s = pre.to_bicubic().unwrap();
        let mesh = s.tessellate_default().unwrap();
        assert_eq!((mesh.vertices().len(), mesh.faces().len()), (400, 722));
        // Corners of a clamped surface are the corner control points (exact).
        assert_eq!(mesh.vertices()[0], pre.points[0]);
        assert_eq!(mesh.vertices()[399], pre.points[440]);
        assert_eq!(mesh.vertices()[19], pre.points[20]);
    }

    #[test]
    fn hexagon_mesh_loads() {
        let m = read_mesh_json(&data("hexagon_x/attraction_mesh.json.gz")).unwrap();
        assert_eq!(m.mesh.vertices().len(), 722);
        assert_eq!(m.mesh.faces().len(), 1346);
        assert_eq!(m.target_joints.len(), 453);
        // 2 ulp: see the note on serde_json's float parsing above.
        let x0: f64 = -51.397727650552476;
        assert!((m.mesh.vertices()[0].x - x0).abs() <= 2.0 * f64::EPSILON * x0.abs());
    }

    #[test]
    fn wrong_format_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.json");
        std::fs::write(&p, r#"{"format":"other","V":[],"F":[],"targetJP":[]}"#).unwrap();
        assert!(matches!(
            read_mesh_json(&p),
            Err(ImportError::Content { .. })
        ));
        std::fs::write(
            &p,
            r#"{"format":"cshells-mesh-json/1","V":[[0,0,0]],"F":[[0,1,2]],"targetJP":[]}"#,
        )
        .unwrap();
        assert!(matches!(
            read_mesh_json(&p),
            Err(ImportError::Content { .. })
        ));
        std::fs::write(
            &p,
            r#"{"format":"cshells-surface-control-points-json/1","content":{"ControlPoints":[{"X":0,"Y":0,"Z":0}],"U":1,"V":1}}"#,
        )
        .unwrap();
        assert!(matches!(
            read_control_net(&p),
            Err(ImportError::Content { .. })
        ));
    }
}
