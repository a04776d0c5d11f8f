//! The joint-angle barrier of docs/design/MATH.md §4.5: `f(α − π) + f(−α)` per joint with
//! `f(c) = 0` for `c < −0.02` and `f(c) = (−ln((10 − c)/10.02))³` otherwise. It is C² at the
//! activation point (value, slope and curvature vanish there) and part of the elastic energy.

/// Activation offset: the barrier starts 0.02 rad inside (0, π).
const ACTIVATION: f64 = -0.02;

/// `f(c)`, `f'(c)`, `f''(c)`.
fn f(c: f64) -> (f64, f64, f64) {
    if c < ACTIVATION {
        return (0.0, 0.0, 0.0);
    }
    // g = −ln((10 − c)/10.02) = ln 10.02 − ln(10 − c); g' = 1/(10 − c); g'' = g'².
    let inv = 1.0 / (10.0 - c);
    let g = (10.02f64).ln() - (10.0 - c).ln();
    let g1 = inv;
    let g2 = inv * inv;
    (
        g * g * g,
        3.0 * g * g * g1,
        6.0 * g * g1 * g1 + 3.0 * g * g * g2,
    )
}

/// Barrier energy of one joint with opening angle `alpha`, with its first and second
/// derivative with respect to `alpha`.
pub fn joint_angle_barrier(alpha: f64) -> (f64, f64, f64) {
    let (a, da, dda) = f(alpha - std::f64::consts::PI);
    let (b, db, ddb) = f(-alpha);
    (a + b, da - db, dda + ddb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inactive_inside_the_safe_range() {
        for alpha in [0.021, 0.5, 1.5, std::f64::consts::PI - 0.021] {
            assert_eq!(joint_angle_barrier(alpha), (0.0, 0.0, 0.0));
        }
    }

    #[test]
    fn matches_the_stored_shell02_value() {
        // docs/design/VALIDATION.md §4: shell02 deployed has one joint at α = −0.087749 with
        // barrier 1.26e−6 (4 significant digits quoted).
        let (e, _, _) = joint_angle_barrier(-0.087749);
        assert!((e - 1.2638e-6).abs() < 0.002e-6, "{e:e}");
    }

    #[test]
    fn derivatives_match_finite_differences() {
        // Central differences with h = 1e-6 have truncation error ~h²·f''' and round-off
        // ~ε·f/h; 1e-6 relative is well above both here.
        for alpha in [-0.3, -0.05, 0.0, 0.01, std::f64::consts::PI - 0.01, 3.3] {
            let h = 1e-6;
            let (_, d, dd) = joint_angle_barrier(alpha);
            let (ep, dp, _) = joint_angle_barrier(alpha + h);
            let (em, dm, _) = joint_angle_barrier(alpha - h);
            let fd1 = (ep - em) / (2.0 * h);
            let fd2 = (dp - dm) / (2.0 * h);
            assert!(
                (d - fd1).abs() <= 1e-6 * d.abs().max(1e-9),
                "α={alpha}: {d} vs {fd1}"
            );
            assert!(
                (dd - fd2).abs() <= 1e-6 * dd.abs().max(1e-9),
                "α={alpha}: {dd} vs {fd2}"
            );
        }
    }

    #[test]
    fn c2_at_activation() {
        let (e, d, dd) = f(ACTIVATION);
        assert!(e.abs() < 1e-30 && d.abs() < 1e-20 && dd.abs() < 1e-10);
    }
}
