//! Triangle meshes and polylines as PLY (binary little-endian or ASCII) and OBJ, the formats
//! meshio, ParaView, Blender and MeshLab open directly. Every file is written atomically.

use std::fmt::Write as _;
use std::path::Path;

use super::atomic::write_atomic;
use super::colour::ColourMap;
use super::ExportError;

/// A triangle mesh with the per-vertex properties of the beam meshes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PropertyMesh {
    pub vertices: Vec<[f64; 3]>,
    pub faces: Vec<[usize; 3]>,
    /// Per vertex: von Mises stress (PLY property `von_mises`, float).
    pub von_mises: Option<Vec<f64>>,
    /// Per vertex: rod (curve) id (PLY property `rod_id`, int).
    pub rod_id: Option<Vec<u32>>,
    /// Per vertex: family, 0 = A, 1 = B (PLY property `family`, uchar).
    pub family: Option<Vec<u8>>,
    /// Per vertex: a displacement, e.g. the stiffness mode's (PLY properties `mode_x`, `mode_y`,
    /// `mode_z`, float; ParaView's "Warp By Vector" shows the mode).
    pub mode: Option<Vec<[f64; 3]>>,
    /// Per vertex: the distance of its centreline vertex to the target surface (PLY property
    /// `target_distance`, float, job units).
    pub target_distance: Option<Vec<f64>>,
}

/// PLY encoding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyEncoding {
    BinaryLittleEndian,
    Ascii,
}

/// Writes `mesh` as PLY: `element vertex` with `float x, y, z` and the present properties,
/// `element face` with `list uchar int vertex_indices`.
pub fn write_ply(
    path: &Path,
    mesh: &PropertyMesh,
    encoding: PlyEncoding,
) -> Result<(), ExportError> {
    let nv = mesh.vertices.len();
    for (name, len) in [
        ("von_mises", mesh.von_mises.as_ref().map(Vec::len)),
        ("rod_id", mesh.rod_id.as_ref().map(Vec::len)),
        ("family", mesh.family.as_ref().map(Vec::len)),
        ("mode", mesh.mode.as_ref().map(Vec::len)),
        (
            "target_distance",
            mesh.target_distance.as_ref().map(Vec::len),
        ),
    ] {
        if let Some(len) = len {
            if len != nv {
                return Err(ExportError::Invalid(format!(
                    "PLY property {name}: {len} values for {nv} vertices"
                )));
            }
        }
    }
    let mut header = String::from("ply\n");
    header.push_str(match encoding {
        PlyEncoding::BinaryLittleEndian => "format binary_little_endian 1.0\n",
        PlyEncoding::Ascii => "format ascii 1.0\n",
    });
    header.push_str("comment written by cshell-batch\n");
    let _ = writeln!(header, "element vertex {nv}");
    header.push_str("property float x\nproperty float y\nproperty float z\n");
    if mesh.von_mises.is_some() {
        header.push_str("property float von_mises\n");
    }
    if mesh.rod_id.is_some() {
        header.push_str("property int rod_id\n");
    }
    if mesh.family.is_some() {
        header.push_str("property uchar family\n");
    }
    if mesh.mode.is_some() {
        header.push_str("property float mode_x\nproperty float mode_y\nproperty float mode_z\n");
    }
    if mesh.target_distance.is_some() {
        header.push_str("property float target_distance\n");
    }
    let _ = writeln!(header, "element face {}", mesh.faces.len());
    header.push_str("property list uchar int vertex_indices\nend_header\n");
    let mut bytes = header.into_bytes();
    match encoding {
        PlyEncoding::BinaryLittleEndian => {
            for (i, v) in mesh.vertices.iter().enumerate() {
                for c in v {
                    bytes.extend_from_slice(&(*c as f32).to_le_bytes());
                }
                if let Some(s) = &mesh.von_mises {
                    bytes.extend_from_slice(&(s[i] as f32).to_le_bytes());
                }
                if let Some(r) = &mesh.rod_id {
                    bytes.extend_from_slice(&(r[i] as i32).to_le_bytes());
                }
                if let Some(f) = &mesh.family {
                    bytes.push(f[i]);
                }
                if let Some(m) = &mesh.mode {
                    for c in m[i] {
                        bytes.extend_from_slice(&(c as f32).to_le_bytes());
                    }
                }
                if let Some(d) = &mesh.target_distance {
                    bytes.extend_from_slice(&(d[i] as f32).to_le_bytes());
                }
            }
            for f in &mesh.faces {
                bytes.push(3);
                for &i in f {
                    bytes.extend_from_slice(&(i as i32).to_le_bytes());
                }
            }
        }
        PlyEncoding::Ascii => {
            let mut text = String::new();
            for (i, v) in mesh.vertices.iter().enumerate() {
                let _ = write!(text, "{} {} {}", v[0] as f32, v[1] as f32, v[2] as f32);
                if let Some(s) = &mesh.von_mises {
                    let _ = write!(text, " {}", s[i] as f32);
                }
                if let Some(r) = &mesh.rod_id {
                    let _ = write!(text, " {}", r[i]);
                }
                if let Some(f) = &mesh.family {
                    let _ = write!(text, " {}", f[i]);
                }
                if let Some(m) = &mesh.mode {
                    let _ = write!(
                        text,
                        " {} {} {}",
                        m[i][0] as f32, m[i][1] as f32, m[i][2] as f32
                    );
                }
                if let Some(d) = &mesh.target_distance {
                    let _ = write!(text, " {}", d[i] as f32);
                }
                text.push('\n');
            }
            for f in &mesh.faces {
                let _ = writeln!(text, "3 {} {} {}", f[0], f[1], f[2]);
            }
            bytes.extend_from_slice(text.as_bytes());
        }
    }
    write_atomic(path, &bytes).map_err(ExportError::write(path))?;
    Ok(())
}

/// Writes `mesh` as OBJ; with `von_mises`, each vertex carries an RGB colour (the `v x y z r g
/// b` extension Blender and MeshLab read) on the design views' stress map (viridis) over
/// `[0, max]`.
pub fn write_obj(path: &Path, mesh: &PropertyMesh) -> Result<(), ExportError> {
    let mut text = String::from("# written by cshell-batch\n");
    let max = mesh
        .von_mises
        .as_ref()
        .map(|s| s.iter().copied().fold(0.0f64, f64::max));
    for (i, v) in mesh.vertices.iter().enumerate() {
        match (&mesh.von_mises, max) {
            (Some(s), Some(m)) if m > 0.0 => {
                let [r, g, b] = ColourMap::Viridis.at(s[i] / m).map(|c| c as f64 / 255.0);
                let _ = writeln!(text, "v {} {} {} {r:.4} {g:.4} {b:.4}", v[0], v[1], v[2]);
            }
            _ => {
                let _ = writeln!(text, "v {} {} {}", v[0], v[1], v[2]);
            }
        }
    }
    for f in &mesh.faces {
        let _ = writeln!(text, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    write_atomic(path, text.as_bytes()).map_err(ExportError::write(path))?;
    Ok(())
}

/// Writes polylines (e.g. rod centrelines) as OBJ `l` elements, one per polyline.
pub fn write_obj_polylines(path: &Path, lines: &[Vec<[f64; 3]>]) -> Result<(), ExportError> {
    let mut text = String::from("# written by cshell-batch\n");
    for line in lines {
        for v in line {
            let _ = writeln!(text, "v {} {} {}", v[0], v[1], v[2]);
        }
    }
    let mut base = 1;
    for line in lines {
        text.push('l');
        for k in 0..line.len() {
            let _ = write!(text, " {}", base + k);
        }
        text.push('\n');
        base += line.len();
    }
    write_atomic(path, text.as_bytes()).map_err(ExportError::write(path))?;
    Ok(())
}

/// Per-centreline-vertex fields carried onto the swept beams by [`beam_mesh`].
#[derive(Clone, Copy, Debug, Default)]
pub struct BeamFields<'a> {
    /// The state's stresses: per vertex the von Mises stress of its centreline vertex.
    pub stress: Option<&'a crate::stages::stress::LinkageStress>,
    /// Per segment, per centreline vertex: a displacement (the section moves with it,
    /// unrotated).
    pub mode: Option<&'a [Vec<[f64; 3]>]>,
    /// Per segment, per centreline vertex: the distance to the target surface.
    pub target_distance: Option<&'a [Vec<f64>]>,
}

/// The solid beams of a linkage state: every segment's rod swept with `outline` (section
/// coordinates) along its centreline and material frame; per vertex the segment's rod id
/// (`rods`) and family (B when the segment hangs on its joints as rod B), and the `fields` of
/// its centreline vertex that are given.
pub fn beam_mesh(
    linkage: &crate::linkage::Linkage,
    outline: &[nalgebra::Vector2<f64>],
    rods: &[usize],
    fields: &BeamFields,
) -> Option<PropertyMesh> {
    let BeamFields {
        stress,
        mode,
        target_distance,
    } = *fields;
    let mut mesh = PropertyMesh {
        von_mises: stress.map(|_| Vec::new()),
        mode: mode.map(|_| Vec::new()),
        target_distance: target_distance.map(|_| Vec::new()),
        rod_id: Some(Vec::new()),
        family: Some(Vec::new()),
        ..PropertyMesh::default()
    };
    for (s, seg) in linkage.segments().iter().enumerate() {
        let (d1, d2) = seg.rod.material_directors();
        let swept = crate::geom::sweep::sweep_section(seg.rod.positions(), d1, d2, outline)?;
        let base = mesh.vertices.len();
        let family = u8::from(seg.is_family_b());
        mesh.vertices
            .extend(swept.vertices.iter().map(|v| [v.x, v.y, v.z]));
        mesh.faces.extend(
            swept
                .faces
                .iter()
                .map(|f| [f[0] + base, f[1] + base, f[2] + base]),
        );
        let rod = u32::try_from(*rods.get(s)?).ok()?;
        for &cv in &swept.centerline_vertex {
            if let (Some(vm), Some(st)) = (mesh.von_mises.as_mut(), stress) {
                vm.push(st.segments.get(s)?.vertices.get(cv)?.von_mises);
            }
            if let (Some(out), Some(m)) = (mesh.mode.as_mut(), mode) {
                out.push(*m.get(s)?.get(cv)?);
            }
            if let (Some(out), Some(d)) = (mesh.target_distance.as_mut(), target_distance) {
                out.push(*d.get(s)?.get(cv)?);
            }
            mesh.rod_id.as_mut()?.push(rod);
            mesh.family.as_mut()?.push(family);
        }
    }
    Some(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> PropertyMesh {
        PropertyMesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            von_mises: Some(vec![0.0, 1.0, 2.0, 3.0]),
            rod_id: Some(vec![0, 0, 1, 1]),
            family: Some(vec![0, 1, 0, 1]),
            mode: Some(vec![
                [0.0; 3],
                [0.5, 0.0, 0.0],
                [0.0, -1.0, 0.0],
                [0.0, 0.0, 0.25],
            ]),
            target_distance: Some(vec![0.0, 0.1, 0.2, 0.5]),
        }
    }

    /// Both PLY encodings read back with an independent parser (the ply-rs crate): counts,
    /// property names and values.
    #[test]
    fn ply_reads_back_with_an_independent_parser() {
        use ply_rs::parser::Parser;
        use ply_rs::ply::{DefaultElement, Property};
        let dir = tempfile::tempdir().unwrap();
        for encoding in [PlyEncoding::BinaryLittleEndian, PlyEncoding::Ascii] {
            let path = dir.path().join("t.ply");
            write_ply(&path, &tetra(), encoding).unwrap();
            let mut f = std::fs::File::open(&path).unwrap();
            let ply = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
            let verts = &ply.payload["vertex"];
            let faces = &ply.payload["face"];
            assert_eq!((verts.len(), faces.len()), (4, 4));
            let props: Vec<&String> = ply.header.elements["vertex"].properties.keys().collect();
            assert_eq!(
                props,
                [
                    "x",
                    "y",
                    "z",
                    "von_mises",
                    "rod_id",
                    "family",
                    "mode_x",
                    "mode_y",
                    "mode_z",
                    "target_distance"
                ]
            );
            assert_eq!(verts[3]["target_distance"], Property::Float(0.5));
            assert_eq!(verts[2]["mode_y"], Property::Float(-1.0));
            assert_eq!(verts[3]["mode_z"], Property::Float(0.25));
            assert_eq!(verts[3]["von_mises"], Property::Float(3.0));
            assert_eq!(verts[2]["rod_id"], Property::Int(1));
            assert_eq!(verts[1]["family"], Property::UChar(1));
            assert_eq!(faces[3]["vertex_indices"], Property::ListInt(vec![1, 2, 3]));
        }
    }

    #[test]
    fn obj_has_coloured_vertices_and_one_based_faces() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.obj");
        write_obj(&path, &tetra()).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), 4);
        // The largest stress at viridis' top, (253, 231, 37) / 255.
        assert!(text.contains("v 0 0 1 0.9922 0.9059 0.1451"), "{text}");
        assert!(text.contains("f 2 3 4"));
        let lines = dir.path().join("l.obj");
        write_obj_polylines(&lines, &[vec![[0.0; 3], [1.0, 0.0, 0.0]], vec![[0.0; 3]]]).unwrap();
        let text = std::fs::read_to_string(&lines).unwrap();
        assert!(text.contains("l 1 2\nl 3\n"), "{text}");
    }
}
