//! Reader for C-shell design files (`format: "cshells-cshell-params-json/1"`, e.g. the reference
//! models' `cshell_initial.json.gz`; reference/README.md "C-shell design JSON"): the planar design
//! (curve network + design vector `q`), the target mean opening angle, the spline-map settings,
//! the optimiser's `E0` and the target mesh with its target joint positions.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{read_json, ImportError};
use crate::design::spline_map::SplineMapOptions;
use crate::geom::network::{CurveNetwork, Family, NetworkCurve, PlanarDesign};

/// The `format` tag this reader accepts.
pub const CSHELL_FORMAT: &str = "cshells-cshell-params-json/1";

/// Target surface of a design: a triangle mesh and one target position per joint.
#[derive(Clone, Debug, PartialEq)]
pub struct TargetMesh {
    /// Mesh vertices.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles (vertex indices, validated to be in range).
    pub faces: Vec<[usize; 3]>,
    /// Target position of every joint (`targetJP` reshaped to `[nJ][3]`).
    pub target_joints: Vec<[f64; 3]>,
}

/// Content of a C-shell design file.
#[derive(Clone, Debug, PartialEq)]
pub struct CShellDesignFile {
    /// Network from `curves`, `curvesFamily`, `nCPperRodEdge`, and `q` = `fullCurvesDoF`.
    pub design: PlanarDesign,
    /// `alphaTar`: target mean opening angle ᾱ_t (rad).
    pub alpha_target: f64,
    /// `mult`: oversampling factor μ of the constant-speed reparametrisation (docs/design/MATH.md
    /// §1.5).
    pub mult: usize,
    /// `subdivision`: DER edges per segment S.
    pub subdivision: usize,
    /// `initE0`: the optimiser's reference energy `E0`, if stored.
    pub init_e0: Option<f64>,
    /// `targetMesh` (or, if absent, `attractionMesh`), if stored.
    pub target_mesh: Option<TargetMesh>,
}

impl CShellDesignFile {
    /// The spline-map settings stored in the file (`subdivision`, `mult`).
    pub fn spline_map_options(&self) -> SplineMapOptions {
        SplineMapOptions {
            subdivision: self.subdivision,
            mult: self.mult,
        }
    }
}

/// The file's mesh record as stored (the writer in `export::cshell` uses the same struct, so the
/// format's field names live in one place).
#[derive(Deserialize, Serialize)]
pub(crate) struct RawMesh {
    #[serde(rename = "V")]
    pub(crate) v: Vec<[f64; 3]>,
    #[serde(rename = "F")]
    pub(crate) f: Vec<[usize; 3]>,
    #[serde(rename = "targetJP")]
    pub(crate) target_jp: Vec<f64>,
}

/// The file as stored, read here and written by `export::cshell`.
#[derive(Deserialize, Serialize)]
pub(crate) struct RawCShell {
    pub(crate) format: String,
    #[serde(rename = "fullCurvesDoF")]
    pub(crate) full_curves_dof: Vec<f64>,
    #[serde(rename = "nJ")]
    pub(crate) num_joints: usize,
    pub(crate) curves: Vec<Vec<usize>>,
    #[serde(rename = "curvesFamily")]
    pub(crate) curves_family: Vec<usize>,
    #[serde(rename = "nCPperRodEdge")]
    pub(crate) ncp_per_rod_edge: Vec<Vec<usize>>,
    #[serde(rename = "alphaTar")]
    pub(crate) alpha_tar: f64,
    pub(crate) mult: usize,
    pub(crate) subdivision: usize,
    #[serde(rename = "initE0", default, skip_serializing_if = "Option::is_none")]
    pub(crate) init_e0: Option<f64>,
    #[serde(
        rename = "targetMesh",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub(crate) target_mesh: Option<RawMesh>,
    #[serde(
        rename = "attractionMesh",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub(crate) attraction_mesh: Option<RawMesh>,
}

/// Reads a C-shell design file (plain or gzipped JSON).
pub fn read_cshell_design(path: &Path) -> Result<CShellDesignFile, ImportError> {
    let raw: RawCShell = read_json(path)?;
    convert(path, raw)
}

fn convert(path: &Path, raw: RawCShell) -> Result<CShellDesignFile, ImportError> {
    let bad = |m: String| ImportError::content(path, m);
    if raw.format != CSHELL_FORMAT {
        return Err(bad(format!(
            "format is {:?}, expected {CSHELL_FORMAT:?}",
            raw.format
        )));
    }
    if raw.curves.len() != raw.curves_family.len() || raw.curves.len() != raw.ncp_per_rod_edge.len()
    {
        return Err(bad(format!(
            "curves ({}), curvesFamily ({}) and nCPperRodEdge ({}) differ in length",
            raw.curves.len(),
            raw.curves_family.len(),
            raw.ncp_per_rod_edge.len()
        )));
    }
    if !(1..=SplineMapOptions::MAX_MULT).contains(&raw.mult) {
        return Err(bad(format!(
            "mult is {}, expected an integer from 1 to {}",
            raw.mult,
            SplineMapOptions::MAX_MULT
        )));
    }
    // S − 2 full steps per interior segment (docs/design/MATH.md §1.6) must be positive.
    if raw.subdivision < SplineMapOptions::MIN_SUBDIVISION {
        return Err(bad(format!(
            "subdivision is {}, at least 3 edges per segment are needed",
            raw.subdivision
        )));
    }
    if raw.subdivision > SplineMapOptions::MAX_SUBDIVISION {
        return Err(bad(format!(
            "subdivision is {}, expected at most {} edges per segment",
            raw.subdivision,
            SplineMapOptions::MAX_SUBDIVISION
        )));
    }
    if !raw.alpha_tar.is_finite() {
        return Err(bad("alphaTar is not finite".into()));
    }

    let mut curves = Vec::with_capacity(raw.curves.len());
    for (c, ((joints, &fam), ncp)) in raw
        .curves
        .into_iter()
        .zip(&raw.curves_family)
        .zip(raw.ncp_per_rod_edge)
        .enumerate()
    {
        let family = Family::from_index(fam)
            .ok_or_else(|| bad(format!("curvesFamily[{c}] = {fam}, expected 0 or 1")))?;
        curves.push(NetworkCurve {
            joints,
            family,
            interior_control_points: ncp,
        });
    }
    let network = CurveNetwork {
        num_joints: raw.num_joints,
        curves,
    };
    check_network(&network).map_err(bad)?;
    let design = build_design(network, raw.full_curves_dof).map_err(bad)?;

    let target_mesh = match raw.target_mesh.or(raw.attraction_mesh) {
        None => None,
        Some(m) => Some(convert_mesh(m, raw.num_joints).map_err(bad)?),
    };
    if let Some(e0) = raw.init_e0 {
        if !e0.is_finite() {
            return Err(bad("initE0 is not finite".into()));
        }
    }
    Ok(CShellDesignFile {
        design,
        alpha_target: raw.alpha_tar,
        mult: raw.mult,
        subdivision: raw.subdivision,
        init_e0: raw.init_e0,
        target_mesh,
    })
}

/// Topology checks.
///
/// `CurveNetwork::validate` demands that every joint lies on exactly one curve per family. That
/// rejects designs whose rods are split into several curves, such as shell02 (156 one-segment
/// curves forming 24 rods: a valence-4 joint is the shared end of two A curves and two B
/// curves). So the rule is checked here per *rod incidence* instead: a curve passing through a
/// joint counts twice, a curve ending there once, and each family must have one or two
/// incidences at every joint (a rod ends there, or passes / continues through it).
/// Interior control points per segment, as a job's `layout.interior_control_points` allows.
const MAX_INTERIOR_CONTROL_POINTS: usize = 64;

fn check_network(network: &CurveNetwork) -> Result<(), String> {
    if network.curves.is_empty() {
        return Err("the design has no curves".into());
    }
    // Every joint lies on a curve: nJ cannot exceed the curves' joint entries (checked before
    // anything is sized by it).
    let entries: usize = network.curves.iter().map(|c| c.joints.len()).sum();
    if network.num_joints > entries {
        return Err(format!(
            "nJ = {} joints, but the curves list only {entries} joint entries",
            network.num_joints
        ));
    }
    let mut incidences = vec![[0usize; 2]; network.num_joints];
    for (c, curve) in network.curves.iter().enumerate() {
        let m = curve.joints.len();
        if m < 2 {
            return Err(format!(
                "curve {c} has {m} joint(s); at least two are needed"
            ));
        }
        if curve.interior_control_points.len() != m - 1 {
            return Err(format!(
                "nCPperRodEdge[{c}] has {} entries for {} segments",
                curve.interior_control_points.len(),
                m - 1
            ));
        }
        if let Some(&n) = curve
            .interior_control_points
            .iter()
            .find(|&&n| n > MAX_INTERIOR_CONTROL_POINTS)
        {
            return Err(format!(
                "nCPperRodEdge[{c}] has {n} interior control points on a segment, expected at most {MAX_INTERIOR_CONTROL_POINTS}"
            ));
        }
        for (k, &j) in curve.joints.iter().enumerate() {
            if j >= network.num_joints {
                return Err(format!(
                    "curve {c} names joint {j}, but nJ = {}",
                    network.num_joints
                ));
            }
            if k > 0 && curve.joints[k - 1] == j {
                return Err(format!("curve {c} visits joint {j} twice in a row"));
            }
            // An interior passage counts 2, an end 1 (both ends of a closed curve: 1 + 1).
            incidences[j][curve.family.index()] += if k == 0 || k == m - 1 { 1 } else { 2 };
        }
    }
    for (j, inc) in incidences.iter().enumerate() {
        for (f, &n) in inc.iter().enumerate() {
            if !(1..=2).contains(&n) {
                return Err(format!(
                    "joint {j} has {n} incidence(s) of family {f} rods; every joint must be \
                     crossed (or ended at) by exactly one rod of each family"
                ));
            }
        }
    }
    Ok(())
}

/// The design-vector checks of `PlanarDesign::new` (length, finiteness, non-degenerate chords),
/// without its stricter per-curve family rule (see [`check_network`]).
fn build_design(network: CurveNetwork, q: Vec<f64>) -> Result<PlanarDesign, String> {
    let expected = network.num_design_vars();
    if q.len() != expected {
        return Err(format!(
            "fullCurvesDoF has {} entries, the network needs 2·nJ + ΣnCP = {expected}",
            q.len()
        ));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(format!("fullCurvesDoF[{i}] is not finite"));
    }
    let design = PlanarDesign { network, q };
    for (s, seg) in design.network.segments().iter().enumerate() {
        let a = design.joint_xy(seg.start_joint);
        let b = design.joint_xy(seg.end_joint);
        if (a[0] - b[0]).hypot(a[1] - b[1]) <= 1e-12 * (1.0 + a[0].abs().max(a[1].abs())) {
            return Err(format!(
                "segment {s} joins joints {} and {}, which coincide",
                seg.start_joint, seg.end_joint
            ));
        }
    }
    Ok(design)
}

fn convert_mesh(m: RawMesh, num_joints: usize) -> Result<TargetMesh, String> {
    if let Some(i) = m.v.iter().position(|v| v.iter().any(|c| !c.is_finite())) {
        return Err(format!("target mesh vertex {i} is not finite"));
    }
    if let Some((i, f)) =
        m.f.iter()
            .enumerate()
            .find(|(_, f)| f.iter().any(|&k| k >= m.v.len()))
    {
        return Err(format!(
            "target mesh face {i} = {f:?} refers past the {} vertices",
            m.v.len()
        ));
    }
    if m.target_jp.len() != 3 * num_joints {
        return Err(format!(
            "targetJP has {} entries, expected 3·nJ = {}",
            m.target_jp.len(),
            3 * num_joints
        ));
    }
    if m.target_jp.iter().any(|c| !c.is_finite()) {
        return Err("targetJP has a non-finite entry".into());
    }
    let target_joints = m
        .target_jp
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    Ok(TargetMesh {
        vertices: m.v,
        faces: m.f,
        target_joints,
    })
}

/// Reader for the spline pipeline test vectors (`cshells-spline-pipeline-test-vectors/1`),
/// used by the spline-map tests.
#[cfg(test)]
pub(crate) mod test_vectors {
    use std::path::Path;

    use serde::Deserialize;

    use crate::import::ImportError;

    /// One expanded curve of the test vectors.
    #[derive(Deserialize, Debug)]
    pub struct ExpandedCurve {
        pub curve_index: usize,
        pub control_point_indices: Vec<usize>,
        pub joint_positions_in_cp_list: Vec<usize>,
        #[serde(rename = "constant_speed_knot_params_sKnots")]
        pub s_knots: Vec<f64>,
        #[serde(rename = "constant_speed_refined_params_refinedS")]
        pub refined_s: Vec<f64>,
        #[serde(rename = "disc_params_discS")]
        pub disc_s: Vec<f64>,
        pub disc_points_before_straightening: Vec<[f64; 3]>,
        pub disc_points_after_straightening: Vec<[f64; 3]>,
        pub rest_kappas: Vec<f64>,
    }

    /// The whole test-vector file.
    #[derive(Deserialize, Debug)]
    pub struct SplineTestVectors {
        pub format: String,
        pub model: String,
        pub subdivision: usize,
        pub mult: usize,
        pub control_points: Vec<[f64; 3]>,
        pub curves_with_cp: Vec<Vec<usize>>,
        pub design_parameters: Vec<f64>,
        pub curves: Vec<ExpandedCurve>,
    }

    pub fn read(path: &Path) -> Result<SplineTestVectors, ImportError> {
        read_json_exact(path)
    }

    /// Reads a C-shell design file with exactly rounded floats (see [`parse_json_exact`]).
    pub fn read_cshell_design_exact(path: &Path) -> Result<super::CShellDesignFile, ImportError> {
        super::convert(path, read_json_exact(path)?)
    }

    /// Like `read_json`, but every number goes through `str::parse::<f64>` (correctly rounded).
    /// serde_json without its `float_roundtrip` feature (not enabled in Cargo.toml) parses
    /// about one float in ten 1 ulp off; bit-level comparisons with the reference need exact
    /// inputs.
    pub fn read_json_exact<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ImportError> {
        let bytes = crate::import::read_maybe_gz(path)?;
        let text = std::str::from_utf8(&bytes)
            .map_err(|e| ImportError::content(path, format!("not UTF-8: {e}")))?;
        let value = parse_json_exact(text).map_err(|m| ImportError::content(path, m))?;
        serde_json::from_value(value).map_err(|source| ImportError::Json {
            path: path.to_path_buf(),
            source,
        })
    }

    /// A small JSON parser producing `serde_json::Value` with correctly rounded numbers.
    pub fn parse_json_exact(text: &str) -> Result<serde_json::Value, String> {
        let mut p = Parser {
            s: text.as_bytes(),
            i: 0,
        };
        let v = p.value()?;
        p.ws();
        if p.i != p.s.len() {
            return Err(format!("trailing characters at byte {}", p.i));
        }
        Ok(v)
    }

    struct Parser<'a> {
        s: &'a [u8],
        i: usize,
    }

    impl Parser<'_> {
        fn ws(&mut self) {
            while self.i < self.s.len() && self.s[self.i].is_ascii_whitespace() {
                self.i += 1;
            }
        }
        fn peek(&mut self) -> Result<u8, String> {
            self.ws();
            self.s
                .get(self.i)
                .copied()
                .ok_or_else(|| "unexpected end".to_string())
        }
        fn expect(&mut self, c: u8) -> Result<(), String> {
            if self.peek()? != c {
                return Err(format!("expected {:?} at byte {}", c as char, self.i));
            }
            self.i += 1;
            Ok(())
        }
        fn literal(
            &mut self,
            word: &str,
            v: serde_json::Value,
        ) -> Result<serde_json::Value, String> {
            if self.s[self.i..].starts_with(word.as_bytes()) {
                self.i += word.len();
                Ok(v)
            } else {
                Err(format!("bad literal at byte {}", self.i))
            }
        }
        fn value(&mut self) -> Result<serde_json::Value, String> {
            use serde_json::Value;
            match self.peek()? {
                b'{' => {
                    self.i += 1;
                    let mut map = serde_json::Map::new();
                    if self.peek()? == b'}' {
                        self.i += 1;
                        return Ok(Value::Object(map));
                    }
                    loop {
                        let key = self.string()?;
                        self.expect(b':')?;
                        let v = self.value()?;
                        map.insert(key, v);
                        match self.peek()? {
                            b',' => self.i += 1,
                            b'}' => {
                                self.i += 1;
                                return Ok(Value::Object(map));
                            }
                            _ => return Err(format!("bad object at byte {}", self.i)),
                        }
                    }
                }
                b'[' => {
                    self.i += 1;
                    let mut arr = Vec::new();
                    if self.peek()? == b']' {
                        self.i += 1;
                        return Ok(Value::Array(arr));
                    }
                    loop {
                        arr.push(self.value()?);
                        match self.peek()? {
                            b',' => self.i += 1,
                            b']' => {
                                self.i += 1;
                                return Ok(Value::Array(arr));
                            }
                            _ => return Err(format!("bad array at byte {}", self.i)),
                        }
                    }
                }
                b'"' => Ok(Value::String(self.string()?)),
                b't' => self.literal("true", Value::Bool(true)),
                b'f' => self.literal("false", Value::Bool(false)),
                b'n' => self.literal("null", Value::Null),
                _ => self.number(),
            }
        }
        fn string(&mut self) -> Result<String, String> {
            self.expect(b'"')?;
            let start = self.i;
            let mut escaped = false;
            while self.i < self.s.len() {
                match self.s[self.i] {
                    b'\\' => {
                        escaped = true;
                        self.i += 2;
                    }
                    b'"' => {
                        let raw = &self.s[start..self.i];
                        self.i += 1;
                        let raw = std::str::from_utf8(raw).map_err(|e| e.to_string())?;
                        if !escaped {
                            return Ok(raw.to_string());
                        }
                        // Rare (notes only): let serde_json decode the escapes.
                        return serde_json::from_str(&format!("\"{raw}\""))
                            .map_err(|e| e.to_string());
                    }
                    _ => self.i += 1,
                }
            }
            Err("unterminated string".into())
        }
        fn number(&mut self) -> Result<serde_json::Value, String> {
            let start = self.i;
            while self.i < self.s.len()
                && matches!(
                    self.s[self.i],
                    b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E'
                )
            {
                self.i += 1;
            }
            let tok = std::str::from_utf8(&self.s[start..self.i]).map_err(|e| e.to_string())?;
            if !tok.contains(['.', 'e', 'E']) {
                if let Ok(u) = tok.parse::<u64>() {
                    return Ok(u.into());
                }
                if let Ok(i) = tok.parse::<i64>() {
                    return Ok(i.into());
                }
            }
            let f: f64 = tok
                .parse()
                .map_err(|_| format!("bad number {tok:?} at byte {start}"))?;
            serde_json::Number::from_f64(f)
                .map(serde_json::Value::Number)
                .ok_or_else(|| format!("non-finite number at byte {start}"))
        }
    }

    #[derive(Deserialize)]
    struct Derived {
        design_parameters: Vec<f64>,
    }
    #[derive(Deserialize)]
    struct LinkageDerived {
        derived: Derived,
    }

    /// `derived.design_parameters` of a linkage file (e.g. `flat_initial.json.gz`).
    pub fn read_linkage_design_parameters(path: &Path) -> Result<Vec<f64>, ImportError> {
        let l: LinkageDerived = read_json_exact(path)?;
        Ok(l.derived.design_parameters)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::test_data as data;

    #[test]
    fn reads_dome02_and_shell02() {
        // Counts from reference/README.md and docs/design/VALIDATION.md §4 (exact integers); the
        // angles and E0 are the values printed in docs/design/VALIDATION.md (alphaTar is stored one
        // ulp below the deployed state's ᾱ_t 1.3603544683194606, hence the 1e-15 tolerance).
        let cases = [
            (
                "dome02",
                56,
                16,
                96,
                304,
                1.3603544683194606,
                0.7250370068633527,
                1166,
                2220,
            ),
            (
                "shell02",
                90,
                156,
                156,
                804,
                1.409470255889375,
                1.475777572553627,
                2565,
                4965,
            ),
        ];
        for (model, nj, nc, ns, nq, alpha, e0, nv, nf) in cases {
            let f = read_cshell_design(&data(&format!("{model}/cshell_initial.json.gz")))
                .expect("reference design reads");
            let net = &f.design.network;
            assert_eq!(net.num_joints, nj);
            assert_eq!(net.curves.len(), nc);
            assert_eq!(net.num_segments(), ns);
            assert_eq!(net.num_design_vars(), nq);
            assert_eq!(f.design.q.len(), nq);
            assert_eq!((f.mult, f.subdivision), (5, 10));
            assert_eq!(f.spline_map_options(), SplineMapOptions::default());
            assert!((f.alpha_target - alpha).abs() < 1e-15);
            assert_eq!(f.init_e0, Some(e0));
            let mesh = f.target_mesh.expect("target mesh present");
            assert_eq!((mesh.vertices.len(), mesh.faces.len()), (nv, nf));
            assert_eq!(mesh.target_joints.len(), nj);
        }
    }

    #[test]
    fn exact_json_parser_round_trips_and_agrees_with_serde() {
        use test_vectors::parse_json_exact;
        // Shortest round-trip representations (Rust's `{:?}` for f64) must parse back to the
        // same bits; serde_json without `float_roundtrip` may be 1 ulp off, never more.
        let xs = [
            12.339629155069845,
            0.1,
            -2.5e-300,
            6.02214076e23,
            9.029561858231022,
            1e-320,
        ];
        let text = format!(
            r#"{{"a": [{}], "s": "x\"y", "n": null, "b": [true, false], "i": -3, "u": 7}}"#,
            xs.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let v = parse_json_exact(&text).expect("valid JSON");
        let serde: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
        for (i, x) in xs.iter().enumerate() {
            assert_eq!(v["a"][i].as_f64(), Some(*x));
            let s = serde["a"][i].as_f64().expect("number");
            assert!((s - x).abs() <= f64::EPSILON * x.abs() || s == *x);
        }
        assert_eq!(v["s"], "x\"y");
        assert_eq!(v["i"], serde["i"]);
        assert_eq!(v["u"], serde["u"]);
        assert_eq!(v["b"], serde["b"]);
        assert!(v["n"].is_null());
        assert!(parse_json_exact("[1, 2").is_err());
        assert!(parse_json_exact("{} x").is_err());
    }

    #[test]
    fn rejects_bad_content_with_messages() {
        let dir = tempfile::tempdir().expect("tempdir");
        let write = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).expect("write");
            p
        };
        let base = |curves: &str, q: &str, fam: &str| {
            format!(
                r#"{{"format":"cshells-cshell-params-json/1","fullCurvesDoF":{q},"nJ":2,
                "curves":{curves},"curvesFamily":{fam},"nCPperRodEdge":[[0],[0]],"alphaTar":1.0,
                "mult":5,"subdivision":10}}"#
            )
        };
        // Two joints, one A and one B curve between them: valid.
        let ok = write("ok.json", &base("[[0,1],[1,0]]", "[0,0,1,0]", "[0,1]"));
        let f = read_cshell_design(&ok).expect("valid minimal design");
        assert_eq!(f.target_mesh, None);

        let cases = [
            (
                base("[[0,1],[1,0]]", "[0,0,1]", "[0,1]"),
                "fullCurvesDoF has 3",
            ),
            (
                base("[[0,1],[1,0]]", "[0,0,1,0]", "[0,2]"),
                "curvesFamily[1] = 2",
            ),
            (base("[[0,2],[1,0]]", "[0,0,1,0]", "[0,1]"), "names joint 2"),
            (base("[[0,1],[1,0]]", "[0,0,0,0]", "[0,1]"), "coincide"),
            (base("[[0,1],[1,0]]", "[0,0,1,0]", "[0,0]"), "incidence"),
        ];
        for (i, (text, needle)) in cases.iter().enumerate() {
            let p = write(&format!("bad{i}.json"), text);
            match read_cshell_design(&p) {
                Err(ImportError::Content { message, .. }) => {
                    assert!(message.contains(needle), "{message}")
                }
                other => panic!("case {i}: expected a content error, got {other:?}"),
            }
        }
        let p = write(
            "fmt.json",
            &base("[[0,1],[1,0]]", "[0,0,1,0]", "[0,1]").replace("/1", "/9"),
        );
        assert!(matches!(
            read_cshell_design(&p),
            Err(ImportError::Content { .. })
        ));
    }
}
