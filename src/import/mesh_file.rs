//! Readers for target meshes drawn elsewhere: Wavefront OBJ, PLY (ASCII and binary, through
//! `ply-rs`) and STL (ASCII and binary), each into vertices and triangles. Polygons are
//! triangulated as fans from their first corner; an STL's corners, which the format repeats per
//! facet, are merged where they are bitwise equal, so that the mesh is connected as it was drawn.
//! Lengths are returned as the file has them: the caller scales them to the job's units.

use std::collections::HashMap;
use std::path::Path;

use super::{read_maybe_gz, ImportError};

/// A triangle mesh as read: vertices and corner indices into them.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshFile {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[usize; 3]>,
}

/// The formats [`read_mesh_file`] knows, by file extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Obj,
    Ply,
    Stl,
}

impl MeshFormat {
    /// The format a path's extension names (case-insensitive), if any.
    pub fn of_path(path: &Path) -> Option<MeshFormat> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "obj" => Some(MeshFormat::Obj),
            "ply" => Some(MeshFormat::Ply),
            "stl" => Some(MeshFormat::Stl),
            _ => None,
        }
    }
}

/// Reads a mesh file of the format its extension names.
pub fn read_mesh_file(path: &Path) -> Result<MeshFile, ImportError> {
    let format = MeshFormat::of_path(path).ok_or_else(|| {
        ImportError::content(path, "expected a mesh file ending in .obj, .ply or .stl")
    })?;
    let bytes = read_maybe_gz(path)?;
    let mesh = match format {
        MeshFormat::Obj => parse_obj(&bytes),
        MeshFormat::Ply => parse_ply(&bytes),
        MeshFormat::Stl => parse_stl(&bytes),
    }
    .map_err(|message| ImportError::content(path, message))?;
    check_mesh(&mesh).map_err(|message| ImportError::content(path, message))?;
    Ok(mesh)
}

/// No empty mesh, no non-finite coordinate, no corner out of range, no triangle that repeats a
/// corner.
fn check_mesh(mesh: &MeshFile) -> Result<(), String> {
    if mesh.triangles.is_empty() {
        return Err(format!(
            "no triangles ({} vertices): a target mesh needs faces",
            mesh.vertices.len()
        ));
    }
    if let Some(i) = mesh
        .vertices
        .iter()
        .position(|v| v.iter().any(|c| !c.is_finite()))
    {
        return Err(format!(
            "vertex {i} has a non-finite coordinate {:?}",
            mesh.vertices[i]
        ));
    }
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if let Some(&i) = tri.iter().find(|&&i| i >= mesh.vertices.len()) {
            return Err(format!(
                "triangle {t} names vertex {i} of {}",
                mesh.vertices.len()
            ));
        }
        if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
            return Err(format!("triangle {t} repeats a corner: {tri:?}"));
        }
    }
    Ok(())
}

/// Fan triangles of a polygon given by its corner indices.
fn fan(corners: &[usize], out: &mut Vec<[usize; 3]>) {
    for k in 1..corners.len() - 1 {
        out.push([corners[0], corners[k], corners[k + 1]]);
    }
}

/// Wavefront OBJ: `v x y z [w]` and `f i j k …` with `i`, `i/t`, `i//n` or `i/t/n` corners
/// (1-based, negative ones counted back from the last vertex read); every other statement
/// (texture coordinates, normals, groups, materials, lines) is left out.
fn parse_obj(bytes: &[u8]) -> Result<MeshFile, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let line = line.split('#').next().unwrap_or("");
        let mut words = line.split_whitespace();
        match words.next() {
            Some("v") => {
                let coords: Vec<f64> = words
                    .take(3)
                    .map(|w| {
                        w.parse::<f64>()
                            .map_err(|_| format!("line {line_no}: `{w}` is not a number"))
                    })
                    .collect::<Result<_, _>>()?;
                if coords.len() < 3 {
                    return Err(format!(
                        "line {line_no}: a vertex needs x, y and z, found {}",
                        coords.len()
                    ));
                }
                vertices.push([coords[0], coords[1], coords[2]]);
            }
            Some("f") => {
                let corners: Vec<usize> = words
                    .map(|w| obj_corner(w, vertices.len(), line_no))
                    .collect::<Result<_, _>>()?;
                if corners.len() < 3 {
                    return Err(format!(
                        "line {line_no}: a face needs at least 3 corners, found {}",
                        corners.len()
                    ));
                }
                fan(&corners, &mut triangles);
            }
            _ => {}
        }
    }
    Ok(MeshFile {
        vertices,
        triangles,
    })
}

/// One corner of an OBJ face: its vertex index, 0-based.
fn obj_corner(word: &str, num_vertices: usize, line_no: usize) -> Result<usize, String> {
    let index = word.split('/').next().unwrap_or("");
    let i: i64 = index
        .parse()
        .map_err(|_| format!("line {line_no}: `{word}` is not a face corner"))?;
    let resolved = match i {
        0 => None,
        i if i > 0 => Some(i as usize - 1),
        i => num_vertices.checked_sub(i.unsigned_abs() as usize),
    };
    match resolved {
        Some(v) if v < num_vertices => Ok(v),
        _ => Err(format!(
            "line {line_no}: face corner {i} names no vertex read so far ({num_vertices})"
        )),
    }
}

/// PLY through `ply-rs`: the `vertex` element's `x`, `y`, `z` (any scalar type) and the
/// `face` element's `vertex_indices` (or `vertex_index`) lists.
fn parse_ply(bytes: &[u8]) -> Result<MeshFile, String> {
    use ply_rs::parser::Parser;
    use ply_rs::ply::{DefaultElement, Property};
    let mut reader = std::io::BufReader::new(bytes);
    let ply = Parser::<DefaultElement>::new()
        .read_ply(&mut reader)
        .map_err(|e| {
            let message = e.to_string();
            format!(
                "not a readable PLY file: {}",
                message.split_whitespace().collect::<Vec<_>>().join(" ")
            )
        })?;
    let scalar = |p: &Property| -> Option<f64> {
        Some(match *p {
            Property::Char(v) => v.into(),
            Property::UChar(v) => v.into(),
            Property::Short(v) => v.into(),
            Property::UShort(v) => v.into(),
            Property::Int(v) => v.into(),
            Property::UInt(v) => v.into(),
            Property::Float(v) => v.into(),
            Property::Double(v) => v,
            _ => return None,
        })
    };
    let list = |p: &Property| -> Option<Vec<i64>> {
        Some(match p {
            Property::ListChar(v) => v.iter().map(|&x| x.into()).collect(),
            Property::ListUChar(v) => v.iter().map(|&x| x.into()).collect(),
            Property::ListShort(v) => v.iter().map(|&x| x.into()).collect(),
            Property::ListUShort(v) => v.iter().map(|&x| x.into()).collect(),
            Property::ListInt(v) => v.iter().map(|&x| x.into()).collect(),
            Property::ListUInt(v) => v.iter().map(|&x| x.into()).collect(),
            _ => return None,
        })
    };
    let elements = |name: &str| ply.payload.get(name).map(Vec::as_slice).unwrap_or(&[]);
    let mut vertices = Vec::new();
    for (i, v) in elements("vertex").iter().enumerate() {
        let mut xyz = [0.0; 3];
        for (c, key) in ["x", "y", "z"].iter().enumerate() {
            xyz[c] = v
                .get(*key)
                .and_then(scalar)
                .ok_or_else(|| format!("vertex {i} has no scalar `{key}`"))?;
        }
        vertices.push(xyz);
    }
    let mut triangles = Vec::new();
    for (i, f) in elements("face").iter().enumerate() {
        let corners = f
            .get("vertex_indices")
            .or_else(|| f.get("vertex_index"))
            .and_then(list)
            .ok_or_else(|| format!("face {i} has no integer list `vertex_indices`"))?;
        if corners.len() < 3 {
            return Err(format!(
                "face {i} needs at least 3 corners, found {}",
                corners.len()
            ));
        }
        let corners: Vec<usize> = corners
            .iter()
            .map(|&c| usize::try_from(c).map_err(|_| format!("face {i} has a negative corner {c}")))
            .collect::<Result<_, _>>()?;
        fan(&corners, &mut triangles);
    }
    Ok(MeshFile {
        vertices,
        triangles,
    })
}

/// STL: binary when its size is exactly that its triangle count says (84 + 50 n bytes), ASCII
/// otherwise (`facet … outer loop vertex x y z ×3 endloop endfacet`).
fn parse_stl(bytes: &[u8]) -> Result<MeshFile, String> {
    let mut merged = CornerMerge::default();
    if bytes.len() >= 84 {
        let count = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize;
        if Some(bytes.len()) == count.checked_mul(50).and_then(|b| b.checked_add(84)) {
            let mut triangles = Vec::with_capacity(count);
            for t in 0..count {
                let facet = &bytes[84 + 50 * t..84 + 50 * (t + 1)];
                let coordinate = |k: usize| {
                    let b = &facet[12 + 4 * k..16 + 4 * k];
                    f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                };
                let corner = |c: usize| {
                    [
                        coordinate(3 * c),
                        coordinate(3 * c + 1),
                        coordinate(3 * c + 2),
                    ]
                };
                triangles.push([0, 1, 2].map(|c| merged.index(corner(c))));
            }
            return Ok(MeshFile {
                vertices: merged.vertices,
                triangles,
            });
        }
    }
    let text = std::str::from_utf8(bytes).map_err(|_| {
        "neither a binary STL (its size is not 84 + 50 × its triangle count) nor ASCII text"
            .to_string()
    })?;
    if !text.trim_start().starts_with("solid") {
        return Err("an ASCII STL starts with `solid`".into());
    }
    let mut triangles = Vec::new();
    let mut corners: Vec<usize> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        let mut words = line.split_whitespace();
        match words.next() {
            Some("vertex") => {
                let coords: Vec<f64> = words
                    .map(|w| {
                        w.parse::<f64>()
                            .map_err(|_| format!("line {line_no}: `{w}` is not a number"))
                    })
                    .collect::<Result<_, _>>()?;
                if coords.len() != 3 {
                    return Err(format!(
                        "line {line_no}: a vertex needs x, y and z, found {} numbers",
                        coords.len()
                    ));
                }
                corners.push(merged.index([coords[0], coords[1], coords[2]]));
            }
            Some("endloop") => {
                if corners.len() != 3 {
                    return Err(format!(
                        "line {line_no}: a facet needs 3 vertices, found {}",
                        corners.len()
                    ));
                }
                triangles.push([corners[0], corners[1], corners[2]]);
                corners.clear();
            }
            _ => {}
        }
    }
    if !corners.is_empty() {
        return Err("the file ends inside a facet".into());
    }
    Ok(MeshFile {
        vertices: merged.vertices,
        triangles,
    })
}

/// STL corners merged where their coordinates are bitwise equal.
#[derive(Default)]
struct CornerMerge {
    vertices: Vec<[f64; 3]>,
    index_of: HashMap<[u64; 3], usize>,
}

impl CornerMerge {
    fn index(&mut self, p: [f64; 3]) -> usize {
        // −0 and +0 are one point.
        let key = p.map(|c| (c + 0.0).to_bits());
        *self.index_of.entry(key).or_insert_with(|| {
            self.vertices.push(p);
            self.vertices.len() - 1
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit square as two triangles, in each format.
    fn square() -> MeshFile {
        MeshFile {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.5],
                [0.0, 1.0, 0.0],
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn obj_quads_are_fans_and_corners_may_carry_texture_and_normal_indices() {
        let text =
            "# a square\nv 0 0 0\nv 1 0 0\nv 1 1 0.5\nv 0 1 0\nvn 0 0 1\nf 1/1/1 2//1 -2 4\n";
        assert_eq!(parse_obj(text.as_bytes()).unwrap(), square());
    }

    #[test]
    fn obj_errors_name_the_line() {
        assert!(parse_obj(b"v 0 0\n").unwrap_err().contains("line 1"));
        assert!(parse_obj(b"v 0 0 0\nf 1 2 3\n")
            .unwrap_err()
            .contains("line 2: face corner 2"));
        assert!(parse_obj(b"v 0 0 x\n").unwrap_err().contains("`x`"));
    }

    #[test]
    fn ascii_and_binary_stl_merge_the_repeated_corners() {
        let m = square();
        let mut ascii = String::from("solid square\n");
        let mut binary = vec![0u8; 80];
        binary.extend_from_slice(&(m.triangles.len() as u32).to_le_bytes());
        for t in &m.triangles {
            ascii.push_str("facet normal 0 0 1\nouter loop\n");
            binary.extend_from_slice(&[0u8; 12]);
            for &i in t {
                let v = m.vertices[i];
                ascii.push_str(&format!("vertex {} {} {}\n", v[0], v[1], v[2]));
                for c in v {
                    binary.extend_from_slice(&(c as f32).to_le_bytes());
                }
            }
            ascii.push_str("endloop\nendfacet\n");
            binary.extend_from_slice(&[0u8; 2]);
        }
        ascii.push_str("endsolid square\n");
        assert_eq!(parse_stl(ascii.as_bytes()).unwrap(), m);
        assert_eq!(parse_stl(&binary).unwrap(), m);
        // A binary file whose count does not match its size is not read as binary.
        binary[80] = 200;
        assert!(parse_stl(&binary).is_err());
    }

    #[test]
    fn ascii_and_binary_ply_read_through_ply_rs() {
        let header = |format: &str| {
            format!(
                "ply\nformat {format} 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
            )
        };
        let m = square();
        let mut ascii = header("ascii");
        for v in &m.vertices {
            ascii.push_str(&format!("{} {} {}\n", v[0], v[1], v[2]));
        }
        ascii.push_str("4 0 1 2 3\n");
        assert_eq!(parse_ply(ascii.as_bytes()).unwrap(), m);
        let mut binary = header("binary_little_endian").into_bytes();
        for v in &m.vertices {
            for c in v {
                binary.extend_from_slice(&c.to_le_bytes());
            }
        }
        binary.push(4);
        for i in 0..4i32 {
            binary.extend_from_slice(&i.to_le_bytes());
        }
        assert_eq!(parse_ply(&binary).unwrap(), m);
        // A count far beyond the file ends at the file's end, as an error.
        let huge = ascii.replace("element vertex 4", "element vertex 4000000000");
        assert!(parse_ply(huge.as_bytes()).is_err());
    }

    #[test]
    fn meshes_without_faces_or_with_bad_corners_are_refused() {
        let empty = MeshFile {
            vertices: vec![[0.0; 3]],
            triangles: vec![],
        };
        assert!(check_mesh(&empty).unwrap_err().contains("no triangles"));
        let mut m = square();
        m.vertices[1][2] = f64::NAN;
        assert!(check_mesh(&m).unwrap_err().contains("non-finite"));
        let mut m = square();
        m.triangles[1] = [0, 2, 2];
        assert!(check_mesh(&m).unwrap_err().contains("repeats"));
    }
}
