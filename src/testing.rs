//! Shared test support: seeded pseudo-random generators (no external crates; deterministic, so
//! every test sees the same numbers on every machine), the path of a fixture in `tests/data/`,
//! and small fixtures several layers' tests use.

/// splitmix64.
pub(crate) struct SplitMix64(pub(crate) u64);

impl SplitMix64 {
    /// Uniform in [0, 1).
    pub(crate) fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−1, 1).
    pub(crate) fn sym(&mut self) -> f64 {
        2.0 * self.next_f64() - 1.0
    }

    /// `n` values uniform in [−scale, scale).
    pub(crate) fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.sym()).collect()
    }
}

/// A linear congruential generator, values in [−1, 1].
pub(crate) struct Lcg(u64);

impl Lcg {
    pub(crate) fn new(seed: u64) -> Self {
        Lcg(seed.wrapping_mul(6364136223846793005).wrapping_add(1))
    }

    pub(crate) fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// `n` values in [−1, 1].
    pub(crate) fn vec(&mut self, n: usize) -> Vec<f64> {
        (0..n).map(|_| self.next()).collect()
    }
}

/// The authors' saddle target (tests/data, MATH.md §9.2): the 21 × 21 net preprocessed and
/// made bicubic.
pub(crate) fn saddle_surface() -> crate::geom::bspline::BSplineSurface {
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data"))
        .join("saddle/surface_control_points.json.gz");
    let net = crate::import::surface::read_control_net(&path).unwrap();
    let points = crate::geom::bspline::preprocess_saddle(&net.points);
    crate::geom::bspline::BSplineSurface::bicubic(net.n_u, net.n_v, points).unwrap()
}

/// Laser-cut acrylic (E 2100 MPa, ν 0.35) of a `width` × 0.2 rectangle.
fn acrylic_rectangle(width: f64) -> crate::rod::material::Material {
    crate::rod::material::Material::new(
        2100.0,
        0.35,
        &crate::rod::section::SectionShape::Rectangle {
            width,
            thickness: 0.2,
        },
    )
    .unwrap()
}

/// The authors' examples' material: E 2100, ν 0.35, a 1.2 × 0.2 rectangle.
pub(crate) fn acrylic_material() -> crate::rod::material::Material {
    acrylic_rectangle(1.2)
}

/// The default job's material (jobs/dome02.toml): E 2100, ν 0.35, a 1.0 × 0.2 rectangle.
pub(crate) fn dome02_material() -> crate::rod::material::Material {
    acrylic_rectangle(1.0)
}

/// A fixture's path: `rel` below the repository's `tests/data/`.
pub(crate) fn test_data(rel: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}
