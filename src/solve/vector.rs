//! Dense vector helpers on `f64` slices, shared by the solvers and the design layers. The sums
//! run front to back, so every caller gets the same bits as a plain loop would.

/// `aᵀb`; the shorter slice sets the length.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `‖v‖₂`.
pub fn norm2(v: &[f64]) -> f64 {
    dot(v, v).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_and_norm_of_small_vectors() {
        assert_eq!(dot(&[1.0, 2.0, 3.0], &[4.0, -5.0, 6.0]), 12.0);
        assert_eq!(norm2(&[3.0, 4.0]), 5.0);
        assert_eq!(norm2(&[]), 0.0);
        // The same bits as the plain front-to-back loop.
        let v: Vec<f64> = (0..97).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut s = 0.0;
        for x in &v {
            s += x * x;
        }
        assert_eq!(norm2(&v).to_bits(), s.sqrt().to_bits());
    }
}
