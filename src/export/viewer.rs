//! The interactive 3D view of `report.html`: a vendored, pinned copy of three.js (0.147.0 from
//! the npm registry, MIT, its licence beside it in `viewer/`), the project's own viewer script
//! and `viewer_models.js`, which carries the job's `.glb` models as base64 with the colour maps
//! and value ranges of their fields.
//!
//! Why classic scripts and embedded models: a page opened from disk (`file://`) may not load ES
//! modules or fetch files beside it in Chromium-family browsers, so three.js 0.147 (the last
//! release with non-module builds of its glTF loader and orbit controls) and a script-embedded
//! model are what make the results folder work offline, as it is.

use std::fmt::Write as _;

use super::colour::{ColourMap, FAMILY_COLOURS};
use super::escape_markup;

/// The folder of the viewer's scripts inside a results folder.
pub const VIEWER_DIR: &str = "viewer";

/// The script with the embedded models, beside `report.html`.
pub const MODELS_SCRIPT: &str = "viewer_models.js";

/// The viewer's files, relative to the results folder, with their content.
pub const VIEWER_ASSETS: [(&str, &[u8]); 5] = [
    (
        "viewer/three.min.js",
        include_bytes!("../../assets/viewer/three/three.min.js"),
    ),
    (
        "viewer/GLTFLoader.js",
        include_bytes!("../../assets/viewer/three/GLTFLoader.js"),
    ),
    (
        "viewer/OrbitControls.js",
        include_bytes!("../../assets/viewer/three/OrbitControls.js"),
    ),
    (
        "viewer/LICENSE-three.txt",
        include_bytes!("../../assets/viewer/three/LICENSE"),
    ),
    (
        "viewer/cshell-viewer.js",
        include_bytes!("../../assets/viewer/cshell-viewer.js"),
    ),
];

/// A colour field of a model: which vertex attribute, drawn how.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewerField {
    /// `stress`, `deviation` or `family` (the colour switch's values).
    pub key: &'static str,
    /// The attribute's name as three.js's glTF loader exposes it ([`loader_attribute`]).
    pub attribute: String,
    pub label: String,
    pub unit: String,
    /// `None` for the categorical family field.
    pub map: Option<ColourMap>,
    pub min: f64,
    pub max: f64,
}

/// One selectable model of the view.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewerModel {
    pub key: String,
    pub label: String,
    /// The `.glb` file of the results folder that holds the same bytes.
    pub file: String,
    pub glb: Vec<u8>,
    pub fields: Vec<ViewerField>,
    /// Shown turned over (half a turn about x), as the static views draw a shell computed as
    /// a bowl: standing on its rim.
    pub turned_over: bool,
}

/// The name under which three.js's glTF loader exposes the custom attribute `_<name>`: it
/// lower-cases the names it does not know (`VON_MISES` → `_von_mises`).
pub fn loader_attribute(name: &str) -> String {
    format!("_{}", name.to_lowercase())
}

fn map_name(map: ColourMap) -> &'static str {
    match map {
        ColourMap::Viridis => "viridis",
        ColourMap::Plasma => "plasma",
    }
}

/// `viewer_models.js`: `window.CSHELL_VIEWER = {maps, families, models}`.
pub fn models_script(models: &[ViewerModel]) -> String {
    let anchors = |m: ColourMap| serde_json::json!(m.anchors());
    let models: Vec<serde_json::Value> = models
        .iter()
        .map(|m| {
            serde_json::json!({
                "key": m.key,
                "label": m.label,
                "file": m.file,
                "fields": m.fields.iter().map(|f| serde_json::json!({
                    "key": f.key,
                    "attribute": f.attribute,
                    "label": f.label,
                    "unit": f.unit,
                    "map": f.map.map(map_name),
                    "min": f.min,
                    "max": f.max,
                })).collect::<Vec<_>>(),
                "glb": base64(&m.glb),
                "turnedOver": m.turned_over,
            })
        })
        .collect();
    let data = serde_json::json!({
        "maps": {
            "viridis": anchors(ColourMap::Viridis),
            "plasma": anchors(ColourMap::Plasma),
        },
        "families": FAMILY_COLOURS,
        "models": models,
    });
    format!(
        "// Written by cshell-batch: the models of report.html's 3D view (the .glb files of this folder, base64).\nwindow.CSHELL_VIEWER = {data};\n"
    )
}

/// The report's section with the canvas, the switches and the scripts; `files` are the
/// models' `.glb` files.
pub fn viewer_section(files: &[String]) -> String {
    let mut s = String::new();
    s.push_str("<h3>Interactive view</h3>\n<div class=\"viewer-controls\">");
    s.push_str("<label>Model <select id=\"cshell-model\"></select></label> ");
    s.push_str("<label>Colour <select id=\"cshell-colour\">");
    for (key, label) in [
        ("stress", "von Mises stress"),
        ("deviation", "distance to the target surface"),
        ("family", "family"),
    ] {
        let _ = write!(s, "<option value=\"{key}\">{label}</option>");
    }
    s.push_str("</select></label> <label><input type=\"checkbox\" id=\"cshell-surface\" checked> target surface</label>");
    let _ = writeln!(
        s,
        " <small>three.js 0.147.0, <a href=\"{}\">MIT licence</a></small></div>",
        VIEWER_ASSETS[3].0
    );
    s.push_str("<canvas id=\"cshell-canvas\"></canvas>\n<div id=\"cshell-legend\"></div>\n<p id=\"cshell-status\">Loading the 3D view (it needs JavaScript and WebGL).</p>\n");
    let files: Vec<String> = files.iter().map(|f| escape_markup(f)).collect();
    let _ = writeln!(
        s,
        "<noscript><p>The 3D view needs JavaScript; the models are in {}.</p></noscript>",
        files.join(", ")
    );
    for (file, _) in &VIEWER_ASSETS[..3] {
        let _ = writeln!(s, "<script src=\"{file}\"></script>");
    }
    let _ = writeln!(s, "<script src=\"{MODELS_SCRIPT}\"></script>");
    let _ = writeln!(s, "<script src=\"{}\"></script>", VIEWER_ASSETS[4].0);
    s
}

/// The CSS of the section.
pub const VIEWER_STYLE: &str =
    "#cshell-canvas{width:100%;height:560px;border:1px solid #ddd;display:block;touch-action:none}\
.viewer-controls{margin:.5em 0}.viewer-controls label{margin-right:1.5em}\
#cshell-legend{margin:.4em 0;display:flex;gap:.6em;align-items:center;font-size:90%}\
#cshell-legend .bar{display:inline-block;width:240px;height:14px;border:1px solid #888}\
#cshell-legend .swatch{border-left:18px solid;padding-left:6px}";

/// Standard base64 with padding (RFC 4648).
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (i, shift) in [18, 12, 6, 0].iter().enumerate() {
            if i <= chunk.len() {
                out.push(ALPHABET[((n >> shift) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_examples() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
        assert_eq!(base64(&[0xff, 0xfe, 0x00]), "//4A");
    }

    #[test]
    fn the_models_script_carries_the_maps_fields_and_bytes() {
        let models = [ViewerModel {
            key: "deployed".into(),
            label: "deployed".into(),
            file: "beams_deployed.glb".into(),
            glb: b"glTF".to_vec(),
            turned_over: true,
            fields: vec![ViewerField {
                key: "stress",
                attribute: loader_attribute("VON_MISES"),
                label: "von Mises stress".into(),
                unit: "MPa".into(),
                map: Some(ColourMap::Viridis),
                min: 0.0,
                max: 12.5,
            }],
        }];
        let js = models_script(&models);
        let json = js
            .split_once("window.CSHELL_VIEWER = ")
            .unwrap()
            .1
            .trim_end()
            .trim_end_matches(';');
        let v: serde_json::Value = serde_json::from_str(json).unwrap();
        assert_eq!(v["models"][0]["glb"], "Z2xURg==");
        assert_eq!(v["models"][0]["turnedOver"], true);
        assert_eq!(v["models"][0]["fields"][0]["map"], "viridis");
        assert_eq!(v["models"][0]["fields"][0]["max"], 12.5);
        assert_eq!(v["maps"]["viridis"][0], serde_json::json!([68, 1, 84]));
        assert_eq!(v["families"][1], serde_json::json!(FAMILY_COLOURS[1]));
    }

    #[test]
    fn the_section_loads_every_script_it_needs_in_order() {
        let html = viewer_section(&[]);
        let order: Vec<usize> = [
            "viewer/three.min.js",
            "viewer/GLTFLoader.js",
            "viewer/OrbitControls.js",
            MODELS_SCRIPT,
            "viewer/cshell-viewer.js",
        ]
        .iter()
        .map(|f| html.find(&format!("<script src=\"{f}\"")).expect(f))
        .collect();
        assert!(order.windows(2).all(|w| w[0] < w[1]), "{order:?}");
        for id in [
            "cshell-canvas",
            "cshell-model",
            "cshell-colour",
            "cshell-surface",
            "cshell-legend",
            "cshell-status",
        ] {
            assert!(html.contains(&format!("id=\"{id}\"")), "{id}");
        }
    }
}
