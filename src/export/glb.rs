//! Binary glTF 2.0 (`.glb`) of triangle meshes with per-vertex colours and custom scalar
//! attributes, for Blender-class tools and the report's interactive view. The document is built
//! with the `gltf` crate's JSON types and written with its GLB container.
//!
//! Conventions: one node per mesh under a root node that turns the project's z-up
//! coordinates into glTF's y-up ones and scales the job's length unit to metres; positions and
//! scalars as 32-bit floats, indices as 32-bit integers; custom attributes are named with the
//! leading underscore glTF requires of application-specific semantics (`_VON_MISES`,
//! `_TARGET_DISTANCE`, `_FAMILY`). No normals: the beams are prisms whose vertices are shared
//! by faces at right angles, so averaged normals would round them; without `NORMAL`, glTF
//! viewers must shade flat, which is what a rectangular beam looks like.

use std::borrow::Cow;
use std::collections::BTreeMap;

use gltf::json;
use json::validation::{Checked::Valid, USize64};

use super::ExportError;

/// The custom vertex attributes of the beam meshes (without the leading underscore).
pub const VON_MISES: &str = "VON_MISES";
pub const TARGET_DISTANCE: &str = "TARGET_DISTANCE";
pub const FAMILY: &str = "FAMILY";

/// How a mesh is shaded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GlbMaterial {
    /// Opaque, rough, white times the vertex colours.
    Beams,
    /// Light blue, translucent, both sides (the target surface).
    Surface,
}

/// One mesh of the file.
#[derive(Clone, Debug)]
pub struct GlbMesh<'a> {
    pub name: &'a str,
    pub positions: &'a [[f64; 3]],
    pub faces: &'a [[usize; 3]],
    /// Linear RGB per vertex (`COLOR_0`).
    pub colours: Option<Vec<[f32; 3]>>,
    /// Custom per-vertex scalars: the attribute name without its underscore, and the values.
    pub scalars: Vec<(&'a str, Vec<f32>)>,
    pub material: GlbMaterial,
}

/// The `.glb` bytes of `meshes`; `metres_per_unit` scales the job's length unit to glTF's
/// metres; `extras` is stored as the asset's application data (e.g. units, value ranges).
pub fn glb_bytes(
    meshes: &[GlbMesh],
    metres_per_unit: f64,
    extras: &serde_json::Value,
) -> Result<Vec<u8>, ExportError> {
    let mut doc = Document::new();
    let mut children = Vec::new();
    for m in meshes {
        check_mesh(m)?;
        if m.positions.is_empty() || m.faces.is_empty() {
            continue;
        }
        children.push(doc.push_mesh(m)?);
    }
    if children.is_empty() {
        return Err(ExportError::Invalid(
            "glTF: no mesh with vertices and faces to write".to_string(),
        ));
    }
    doc.finish(children, metres_per_unit, extras)
}

/// Refuses a mesh whose colours or scalars do not match its vertices, whose scalars are not
/// finite (the validator rejects them in vertex data) or whose faces index past its vertices.
fn check_mesh(m: &GlbMesh) -> Result<(), ExportError> {
    let nv = m.positions.len();
    let check = |what: &str, len: usize| {
        if len == nv {
            Ok(())
        } else {
            Err(ExportError::Invalid(format!(
                "glTF mesh {}: {len} {what} for {nv} vertices",
                m.name
            )))
        }
    };
    if let Some(c) = &m.colours {
        check("colours", c.len())?;
    }
    for (name, v) in &m.scalars {
        check(name, v.len())?;
        // The validator rejects non-finite floats in vertex data.
        if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
            return Err(ExportError::Invalid(format!(
                "glTF mesh {}: attribute {name} holds {bad}",
                m.name
            )));
        }
    }
    if let Some(f) = m.faces.iter().flatten().find(|&&i| i >= nv) {
        return Err(ExportError::Invalid(format!(
            "glTF mesh {}: face index {f} out of {nv} vertices",
            m.name
        )));
    }
    Ok(())
}

/// The glTF document being built: its JSON root, the binary chunk, the one buffer holding it,
/// and the materials added so far (on first use: the validator reports unused objects).
struct Document {
    root: json::Root,
    bin: Vec<u8>,
    buffer: json::Index<json::Buffer>,
    materials: Vec<(GlbMaterial, json::Index<json::Material>)>,
}

impl Document {
    /// An empty document with its asset description and its (still empty) buffer.
    fn new() -> Self {
        let mut root = json::Root {
            asset: json::Asset {
                generator: Some(format!("cshell-batch {}", env!("CARGO_PKG_VERSION"))),
                ..json::Asset::default()
            },
            ..json::Root::default()
        };
        let buffer = root.push(json::Buffer {
            byte_length: USize64(0),
            name: None,
            uri: None,
            extensions: None,
            extras: None,
        });
        Document {
            root,
            bin: Vec::new(),
            buffer,
            materials: Vec::new(),
        }
    }

    /// Adds a checked, non-empty mesh: its vertex attributes and indices, its material and
    /// the node holding it (returned).
    fn push_mesh(&mut self, m: &GlbMesh) -> Result<json::Index<json::Node>, ExportError> {
        let (root, bin, buffer) = (&mut self.root, &mut self.bin, self.buffer);
        let positions: Vec<[f32; 3]> = m.positions.iter().map(|p| p.map(|c| c as f32)).collect();
        let (lo, hi) = positions.iter().fold(
            ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])],
                    [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])],
                )
            },
        );
        if !lo.iter().chain(&hi).all(|v| v.is_finite()) {
            return Err(ExportError::Invalid(format!(
                "glTF mesh {}: non-finite vertex position",
                m.name
            )));
        }
        let mut attributes = BTreeMap::new();
        let pos = push_floats(root, bin, buffer, &positions, json::accessor::Type::Vec3);
        root.accessors[pos.value()].min = Some(serde_json::json!(lo));
        root.accessors[pos.value()].max = Some(serde_json::json!(hi));
        attributes.insert(Valid(json::mesh::Semantic::Positions), pos);
        if let Some(c) = &m.colours {
            let col = push_floats(root, bin, buffer, c, json::accessor::Type::Vec3);
            attributes.insert(Valid(json::mesh::Semantic::Colors(0)), col);
        }
        for (name, values) in &m.scalars {
            let wrapped: Vec<[f32; 1]> = values.iter().map(|&v| [v]).collect();
            let acc = push_floats(root, bin, buffer, &wrapped, json::accessor::Type::Scalar);
            attributes.insert(Valid(json::mesh::Semantic::Extras(name.to_string())), acc);
        }
        let indices: Vec<u32> = m
            .faces
            .iter()
            .flatten()
            .map(|&i| {
                u32::try_from(i).map_err(|_| {
                    ExportError::Invalid(format!("glTF mesh {}: index {i} too large", m.name))
                })
            })
            .collect::<Result<_, _>>()?;
        let idx = push_indices(root, bin, buffer, &indices);
        let material_index = match self.materials.iter().find(|(k, _)| *k == m.material) {
            Some(&(_, i)) => i,
            None => {
                let i = root.push(material(m.material));
                self.materials.push((m.material, i));
                i
            }
        };
        let mesh = root.push(json::Mesh {
            extensions: None,
            extras: None,
            name: Some(m.name.to_string()),
            primitives: vec![json::mesh::Primitive {
                attributes,
                extensions: None,
                extras: None,
                indices: Some(idx),
                material: Some(material_index),
                mode: Valid(json::mesh::Mode::Triangles),
                targets: None,
            }],
            weights: None,
        });
        Ok(root.push(json::Node {
            mesh: Some(mesh),
            name: Some(m.name.to_string()),
            ..node()
        }))
    }

    /// Puts the mesh nodes under the root node (z-up to y-up, job units to metres) of the one
    /// scene, stores `extras`, and writes the GLB container.
    fn finish(
        self,
        children: Vec<json::Index<json::Node>>,
        metres_per_unit: f64,
        extras: &serde_json::Value,
    ) -> Result<Vec<u8>, ExportError> {
        let Document {
            mut root,
            mut bin,
            buffer,
            ..
        } = self;
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let unit = metres_per_unit as f32;
        let top = root.push(json::Node {
            children: Some(children),
            name: Some("c-shell (z-up, job units)".to_string()),
            // −90° about x: the project's z axis becomes glTF's y axis.
            rotation: Some(json::scene::UnitQuaternion([-s, 0.0, 0.0, s])),
            scale: Some([unit; 3]),
            ..node()
        });
        let scene = root.push(json::Scene {
            extensions: None,
            extras: None,
            name: Some("c-shell".to_string()),
            nodes: vec![top],
        });
        root.scene = Some(scene);
        root.asset.extras = Some(
            serde_json::value::to_raw_value(extras)
                .map_err(|e| ExportError::Invalid(format!("glTF extras: {e}")))?,
        );
        root.buffers[buffer.value()].byte_length = USize64(bin.len() as u64);
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let json_text = json::serialize::to_vec(&root)
            .map_err(|e| ExportError::Invalid(format!("glTF document: {e}")))?;
        let glb = gltf::binary::Glb {
            header: gltf::binary::Header {
                magic: *b"glTF",
                version: 2,
                // Recomputed by the writer.
                length: 0,
            },
            json: Cow::Owned(json_text),
            bin: Some(Cow::Owned(bin)),
        };
        glb.to_vec()
            .map_err(|e| ExportError::Invalid(format!("glTF container: {e}")))
    }
}

fn node() -> json::Node {
    json::Node {
        camera: None,
        children: None,
        extensions: None,
        extras: None,
        matrix: None,
        mesh: None,
        name: None,
        rotation: None,
        scale: None,
        translation: None,
        skin: None,
        weights: None,
    }
}

fn material(kind: GlbMaterial) -> json::Material {
    let (name, colour, mode, double_sided) = match kind {
        GlbMaterial::Beams => (
            "beams",
            [1.0, 1.0, 1.0, 1.0],
            json::material::AlphaMode::Opaque,
            false,
        ),
        GlbMaterial::Surface => (
            "target surface",
            [0.45, 0.6, 0.8, 0.3],
            json::material::AlphaMode::Blend,
            true,
        ),
    };
    json::Material {
        name: Some(name.to_string()),
        alpha_mode: Valid(mode),
        double_sided,
        pbr_metallic_roughness: json::material::PbrMetallicRoughness {
            base_color_factor: json::material::PbrBaseColorFactor(colour),
            metallic_factor: json::material::StrengthFactor(0.0),
            roughness_factor: json::material::StrengthFactor(0.8),
            ..Default::default()
        },
        ..Default::default()
    }
}

/// Appends `data` (4-byte aligned) as a buffer view with a float accessor of `kind`.
fn push_floats<const N: usize>(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    buffer: json::Index<json::Buffer>,
    data: &[[f32; N]],
    kind: json::accessor::Type,
) -> json::Index<json::Accessor> {
    let offset = bin.len();
    for v in data.iter().flatten() {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    let view = push_view(
        root,
        buffer,
        offset..bin.len(),
        json::buffer::Target::ArrayBuffer,
    );
    root.push(accessor(
        view,
        data.len(),
        json::accessor::ComponentType::F32,
        kind,
    ))
}

/// A tightly packed buffer view over `bytes` of the binary chunk.
fn push_view(
    root: &mut json::Root,
    buffer: json::Index<json::Buffer>,
    bytes: std::ops::Range<usize>,
    target: json::buffer::Target,
) -> json::Index<json::buffer::View> {
    root.push(json::buffer::View {
        buffer,
        byte_length: USize64(bytes.len() as u64),
        byte_offset: Some(USize64(bytes.start as u64)),
        byte_stride: None,
        name: None,
        target: Some(Valid(target)),
        extensions: None,
        extras: None,
    })
}

/// Appends `indices` as a buffer view with an unsigned-int accessor.
fn push_indices(
    root: &mut json::Root,
    bin: &mut Vec<u8>,
    buffer: json::Index<json::Buffer>,
    indices: &[u32],
) -> json::Index<json::Accessor> {
    let offset = bin.len();
    for i in indices {
        bin.extend_from_slice(&i.to_le_bytes());
    }
    let view = push_view(
        root,
        buffer,
        offset..bin.len(),
        json::buffer::Target::ElementArrayBuffer,
    );
    root.push(accessor(
        view,
        indices.len(),
        json::accessor::ComponentType::U32,
        json::accessor::Type::Scalar,
    ))
}

fn accessor(
    view: json::Index<json::buffer::View>,
    count: usize,
    component: json::accessor::ComponentType,
    kind: json::accessor::Type,
) -> json::Accessor {
    json::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64(count as u64),
        component_type: Valid(json::accessor::GenericComponentType(component)),
        extensions: None,
        extras: None,
        type_: Valid(kind),
        min: None,
        max: None,
        name: None,
        normalized: false,
        sparse: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
        (
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        )
    }

    /// Reads the file back with the `gltf` crate's own reader: container, document, accessor
    /// counts and the attribute names the viewer relies on. (The independent check, the
    /// Khronos validator, runs in `scripts/browser-test.sh`.)
    #[test]
    fn a_written_file_reads_back_with_its_meshes_and_attributes() {
        let (v, f) = tetra();
        let square = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
        ];
        let square_faces = [[0, 1, 2], [0, 2, 3]];
        let meshes = [
            GlbMesh {
                name: "beams",
                positions: &v,
                faces: &f,
                colours: Some(vec![[1.0, 0.0, 0.0]; 4]),
                scalars: vec![
                    ("VON_MISES", vec![0.0, 1.0, 2.0, 3.0]),
                    ("FAMILY", vec![0.0; 4]),
                ],
                material: GlbMaterial::Beams,
            },
            GlbMesh {
                name: "target surface",
                positions: &square,
                faces: &square_faces,
                colours: None,
                scalars: vec![],
                material: GlbMaterial::Surface,
            },
        ];
        let bytes = glb_bytes(&meshes, 0.01, &serde_json::json!({"units": "cm"})).unwrap();
        assert_eq!(&bytes[0..4], b"glTF");
        assert_eq!(bytes.len() % 4, 0);
        assert_eq!(
            u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize,
            bytes.len()
        );
        let glb = gltf::binary::Glb::from_slice(&bytes).unwrap();
        let root = json::Root::from_slice(&glb.json).unwrap();
        assert_eq!(root.meshes.len(), 2);
        let prim = &root.meshes[0].primitives[0];
        let names: Vec<String> = prim
            .attributes
            .keys()
            .map(|k| match k {
                Valid(s) => s.to_string(),
                _ => String::from("?"),
            })
            .collect();
        for want in ["POSITION", "COLOR_0", "_VON_MISES", "_FAMILY"] {
            assert!(
                names.iter().any(|n| n == want),
                "{want} missing in {names:?}"
            );
        }
        let count = |i: json::Index<json::Accessor>| root.accessors[i.value()].count.0;
        assert_eq!(count(prim.indices.unwrap()), 12);
        for acc in prim.attributes.values() {
            assert_eq!(count(*acc), 4);
        }
        let surface = &root.meshes[1].primitives[0];
        assert_eq!(count(surface.indices.unwrap()), 6);
        assert!(!surface
            .attributes
            .contains_key(&Valid(json::mesh::Semantic::Colors(0))));
        // Every view lies inside the binary chunk.
        let bin = glb.bin.unwrap();
        assert!(root.buffers[0].byte_length.0 as usize <= bin.len());
        for view in &root.buffer_views {
            let end = view.byte_offset.map_or(0, |o| o.0) + view.byte_length.0;
            assert!(end <= root.buffers[0].byte_length.0);
        }
        // The von Mises values are stored as written.
        let vm = prim.attributes[&Valid(json::mesh::Semantic::Extras("VON_MISES".into()))];
        let view = &root.buffer_views[root.accessors[vm.value()].buffer_view.unwrap().value()];
        let off = view.byte_offset.unwrap().0 as usize;
        let values: Vec<f32> = bin[off..off + 16]
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(values, [0.0, 1.0, 2.0, 3.0]);
        assert!(String::from_utf8_lossy(&glb.json).contains("\"units\":\"cm\""));
    }

    #[test]
    fn inconsistent_meshes_are_refused() {
        let (v, f) = tetra();
        let bad = [GlbMesh {
            name: "beams",
            positions: &v,
            faces: &f,
            colours: Some(vec![[1.0, 0.0, 0.0]; 3]),
            scalars: vec![],
            material: GlbMaterial::Beams,
        }];
        let e = glb_bytes(&bad, 1.0, &serde_json::Value::Null).unwrap_err();
        assert!(e.to_string().contains("3 colours for 4 vertices"), "{e}");
        let out_of_range = [[0, 1, 7]];
        let bad = [GlbMesh {
            name: "beams",
            positions: &v,
            faces: &out_of_range,
            colours: None,
            scalars: vec![],
            material: GlbMaterial::Beams,
        }];
        assert!(glb_bytes(&bad, 1.0, &serde_json::Value::Null).is_err());
        let nan = [GlbMesh {
            name: "beams",
            positions: &v,
            faces: &f,
            colours: None,
            scalars: vec![(VON_MISES, vec![0.0, f32::NAN, 1.0, 2.0])],
            material: GlbMaterial::Beams,
        }];
        let e = glb_bytes(&nan, 1.0, &serde_json::Value::Null).unwrap_err();
        assert!(e.to_string().contains("VON_MISES holds NaN"), "{e}");
        let e = glb_bytes(&[], 1.0, &serde_json::Value::Null).unwrap_err();
        assert!(e.to_string().contains("no mesh"), "{e}");
    }
}
