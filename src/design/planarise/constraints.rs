//! The planarisation's inequality constraints on the flat joints (docs/design/MATH.md §9.5),
//! each as `g(c) ≥ 0` with its gradient:
//!
//! * quad non-inversion: the larger over the quad's two triangulations of the smaller signed
//!   triangle area (times the quad's starting orientation) is at least
//!   `factorArea·ℓ_A·ℓ_B/(2·n_quads)`;
//! * corner angles: the signed angle at each of the quad's four corners, between the edges to
//!   the next and to the previous corner in the quad's orientation, is at least 0. Its upper
//!   bound π holds by construction (`atan2` returns angles in (−π, π]), so only the lower one is
//!   a constraint.
//!
//! The min/max of the area constraint make it piecewise smooth; its gradient is the active
//! piece's.

/// Constraints of one planarisation, fixed at its start.
#[derive(Clone, Debug, PartialEq)]
pub struct FlatConstraints {
    quads: Vec<[usize; 4]>,
    /// Starting orientation of each quad (±1).
    orientation: Vec<f64>,
    min_area: f64,
}

fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// Signed area of the flat triangle `(p, q, r)` and its gradients in the three points.
fn triangle_area(p: [f64; 2], q: [f64; 2], r: [f64; 2]) -> (f64, [[f64; 2]; 3]) {
    let area = 0.5 * cross(sub(q, p), sub(r, p));
    // ∂/∂q = ½·(r − p)^⊥, ∂/∂r = ½·(p − q)^⊥ with v^⊥ = (v_y, −v_x); ∂/∂p = −(∂q + ∂r).
    let perp = |v: [f64; 2]| [0.5 * v[1], -0.5 * v[0]];
    let gq = perp(sub(r, p));
    let gr = perp(sub(p, q));
    let gp = [-(gq[0] + gr[0]), -(gq[1] + gr[1])];
    (area, [gp, gq, gr])
}

impl FlatConstraints {
    /// Constraints of `quads` (corner order as in the topology) at the starting flat joints
    /// `c0`, with the area bound `factor_area·ℓ_A·ℓ_B/(2·n_quads)`.
    pub fn new(
        quads: Vec<[usize; 4]>,
        c0: &[[f64; 2]],
        factor_area: f64,
        l_a: f64,
        l_b: f64,
    ) -> Self {
        let orientation = quads
            .iter()
            .map(|q| {
                let area = triangle_area(c0[q[0]], c0[q[1]], c0[q[2]]).0
                    + triangle_area(c0[q[0]], c0[q[2]], c0[q[3]]).0;
                if area < 0.0 {
                    -1.0
                } else {
                    1.0
                }
            })
            .collect();
        let min_area = factor_area * l_a * l_b / (2.0 * quads.len().max(1) as f64);
        FlatConstraints {
            quads,
            orientation,
            min_area,
        }
    }

    /// Number of constraints: one area and four corner angles per quad.
    pub fn len(&self) -> usize {
        5 * self.quads.len()
    }

    pub fn is_empty(&self) -> bool {
        self.quads.is_empty()
    }

    /// The area bound.
    pub fn min_area(&self) -> f64 {
        self.min_area
    }

    /// Values `g_i(c)` (feasible when ≥ 0) into `values`, and, when given, the dense Jacobian
    /// (row `i` = `∂g_i/∂c`, 2 entries per joint) into `jacobian`, which the caller zeroed.
    pub fn evaluate(&self, c: &[[f64; 2]], values: &mut [f64], mut jacobian: Option<&mut [f64]>) {
        let n = 2 * c.len();
        for (k, (q, &sign)) in self.quads.iter().zip(&self.orientation).enumerate() {
            let p = |i: usize| c[q[i]];
            // Triangulations (1,2,3)+(1,3,4) and (1,2,4)+(2,3,4) of the quad 1-2-3-4.
            let tris = [[0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3]];
            let areas: Vec<(f64, [[f64; 2]; 3])> = tris
                .iter()
                .map(|t| {
                    let (a, g) = triangle_area(p(t[0]), p(t[1]), p(t[2]));
                    (sign * a, g.map(|v| [sign * v[0], sign * v[1]]))
                })
                .collect();
            let smaller = |x: usize, y: usize| if areas[x].0 <= areas[y].0 { x } else { y };
            let (first, second) = (smaller(0, 1), smaller(2, 3));
            let active = if areas[first].0 >= areas[second].0 {
                first
            } else {
                second
            };
            let row = 5 * k;
            values[row] = areas[active].0 - self.min_area;
            if let Some(jac) = jacobian.as_deref_mut() {
                for (corner, g) in tris[active].iter().zip(&areas[active].1) {
                    let j = q[*corner];
                    jac[row * n + 2 * j] += g[0];
                    jac[row * n + 2 * j + 1] += g[1];
                }
            }
            // Corner angles: at corner i between a = next − here and b = previous − here.
            for i in 0..4 {
                let (here, next, prev) = (q[i], q[(i + 1) % 4], q[(i + 3) % 4]);
                let (a, b) = (sub(c[next], c[here]), sub(c[prev], c[here]));
                let (s, d) = (sign * cross(a, b), a[0] * b[0] + a[1] * b[1]);
                let r = row + 1 + i;
                values[r] = s.atan2(d);
                if let Some(jac) = jacobian.as_deref_mut() {
                    let denom = s * s + d * d;
                    if denom > 0.0 {
                        // dθ = (d·ds − s·dd)/(s² + d²); ds/da = sign·(b_y, −b_x),
                        // ds/db = sign·(−a_y, a_x), dd/da = b, dd/db = a.
                        let ga = [
                            (d * sign * b[1] - s * b[0]) / denom,
                            (d * sign * -b[0] - s * b[1]) / denom,
                        ];
                        let gb = [
                            (d * sign * -a[1] - s * a[0]) / denom,
                            (d * sign * a[0] - s * a[1]) / denom,
                        ];
                        for k in 0..2 {
                            jac[r * n + 2 * next + k] += ga[k];
                            jac[r * n + 2 * prev + k] += gb[k];
                            jac[r * n + 2 * here + k] -= ga[k] + gb[k];
                        }
                    }
                }
            }
        }
    }
}
