//! The average-angle change of variables (docs/design/MATH.md §5): the opening angles of the
//! actuated joints `α_{a_0..a_{n−1}}` are replaced by partial sums of their deviations from the
//! mean, `α̃_k = Σ_{i≤k}(α_{a_i} − ᾱ)` for `k < n − 1`, and `α̃_{n−1} = ᾱ`. Pinning the single DOF
//! `ᾱ` then actuates the linkage while keeping the reduced Hessian sparse and positive definite
//! near stable equilibria (unlike a KKT constraint, §5.3).
//!
//! In matrix form `α = A α̃`: column `k < n−1` of `A` has `+1` in row `k` and `−1` in row
//! `k + 1`; the last column (ᾱ) is all ones.

/// The map for a fixed, sorted list of actuated joints (at least two).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AverageAngleMap {
    actuated: Vec<usize>,
}

impl AverageAngleMap {
    /// `actuated` must be sorted, distinct and hold at least two joints; returns `None` otherwise.
    pub fn new(actuated: Vec<usize>) -> Option<Self> {
        let sorted = actuated.windows(2).all(|w| w[0] < w[1]);
        (actuated.len() >= 2 && sorted).then_some(AverageAngleMap { actuated })
    }

    /// The actuated joints, in order.
    pub fn actuated(&self) -> &[usize] {
        &self.actuated
    }

    /// The joint whose α slot holds ᾱ (the last actuated joint).
    pub fn average_angle_joint(&self) -> usize {
        self.actuated[self.actuated.len() - 1]
    }

    /// α (actuated joints, in order) → α̃.
    pub fn forward(&self, alpha: &[f64], tilde: &mut [f64]) {
        let n = self.actuated.len();
        let mean = alpha.iter().sum::<f64>() / n as f64;
        let mut acc = 0.0;
        for k in 0..n - 1 {
            acc += alpha[k] - mean;
            tilde[k] = acc;
        }
        tilde[n - 1] = mean;
    }

    /// α̃ → α (actuated joints, in order): `α_k = α̃_k − α̃_{k−1} + ᾱ`, with `α̃_{−1} = 0` and
    /// `α̃_{n−1}` replaced by 0 in the difference for the last joint.
    pub fn inverse(&self, tilde: &[f64], alpha: &mut [f64]) {
        let n = self.actuated.len();
        let mean = tilde[n - 1];
        let mut prev = 0.0;
        for k in 0..n - 1 {
            alpha[k] = tilde[k] - prev + mean;
            prev = tilde[k];
        }
        alpha[n - 1] = mean - prev;
    }

    /// Gradient transform `g̃ = Aᵀ g`: `g̃_k = g_k − g_{k+1}` for `k < n − 1`, `g̃_{n−1} = Σ g`.
    pub fn pull_back_gradient(&self, g: &[f64], g_tilde: &mut [f64]) {
        let n = self.actuated.len();
        for k in 0..n - 1 {
            g_tilde[k] = g[k] - g[k + 1];
        }
        g_tilde[n - 1] = g.iter().sum();
    }

    /// The entries of column `k` of `A` as (row, value) pairs (rows index actuated joints).
    pub fn column(&self, k: usize) -> Vec<(usize, f64)> {
        let n = self.actuated.len();
        if k + 1 < n {
            vec![(k, 1.0), (k + 1, -1.0)]
        } else {
            (0..n).map(|r| (r, 1.0)).collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(n: usize) -> AverageAngleMap {
        AverageAngleMap::new((0..n).map(|i| 2 * i + 1).collect()).unwrap()
    }

    #[test]
    fn forward_inverse_round_trip_and_mean() {
        let m = map(7);
        let alpha: Vec<f64> = (0..7).map(|i| 0.3 + 0.17 * i as f64).collect();
        let mut t = vec![0.0; 7];
        let mut back = vec![0.0; 7];
        m.forward(&alpha, &mut t);
        m.inverse(&t, &mut back);
        for (a, b) in alpha.iter().zip(&back) {
            assert!((a - b).abs() < 1e-14);
        }
        let mean = alpha.iter().sum::<f64>() / 7.0;
        assert!((t[6] - mean).abs() < 1e-15);
        // Stepping ᾱ by Δ shifts every actuated angle by Δ.
        t[6] += 0.25;
        m.inverse(&t, &mut back);
        for (a, b) in alpha.iter().zip(&back) {
            assert!((b - a - 0.25).abs() < 1e-14);
        }
    }

    #[test]
    fn gradient_transform_is_the_transpose_of_the_inverse_map() {
        // g̃ = Aᵀ g with A = ∂α/∂α̃: compare against the columns of A built by perturbation.
        let m = map(5);
        let g = [0.3, -1.2, 0.5, 2.0, -0.7];
        let mut gt = [0.0; 5];
        m.pull_back_gradient(&g, &mut gt);
        let base = [0.1, 0.2, -0.1, 0.05, 1.0];
        let mut a0 = [0.0; 5];
        m.inverse(&base, &mut a0);
        for k in 0..5 {
            let mut t = base;
            t[k] += 1.0;
            let mut a1 = [0.0; 5];
            m.inverse(&t, &mut a1);
            let col: Vec<f64> = (0..5).map(|r| a1[r] - a0[r]).collect();
            let dot: f64 = col.iter().zip(&g).map(|(c, g)| c * g).sum();
            assert!((dot - gt[k]).abs() < 1e-13);
            let mut from_column = [0.0; 5];
            for (r, v) in m.column(k) {
                from_column[r] += v;
            }
            for r in 0..5 {
                assert!((from_column[r] - col[r]).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn rejects_unsorted_or_tiny_sets() {
        assert!(AverageAngleMap::new(vec![3]).is_none());
        assert!(AverageAngleMap::new(vec![3, 1]).is_none());
        assert!(AverageAngleMap::new(vec![1, 1]).is_none());
        assert_eq!(map(3).average_angle_joint(), 5);
    }
}
