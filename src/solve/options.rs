//! Range checks of options, shared by the engines' users: the stages and the design
//! optimisation check the options they are given (so a library user or a sweep that builds
//! options without a job file gets the same checks), and the job manifest maps an
//! [`OptionError`] onto the TOML key `<section>.<option>`. Each option's default and range have
//! one home, the type that uses the option; these helpers only word the messages alike.

use thiserror::Error;

/// An option outside its valid range. `option` is the option's field name, which is also its
/// key in the job file's section.
#[derive(Clone, Debug, PartialEq, Error)]
#[error("invalid option {option}: {reason}")]
pub struct OptionError {
    pub option: &'static str,
    pub reason: String,
}

impl OptionError {
    pub fn new(option: &'static str, reason: impl Into<String>) -> Self {
        OptionError {
            option,
            reason: reason.into(),
        }
    }
}

/// `v` must be finite and positive.
pub fn positive(option: &'static str, v: f64) -> Result<f64, OptionError> {
    if !v.is_finite() {
        Err(OptionError::new(
            option,
            format!("expected a finite number, found {v}"),
        ))
    } else if v > 0.0 {
        Ok(v)
    } else {
        Err(OptionError::new(
            option,
            format!("expected a positive number, found {v}"),
        ))
    }
}

/// `v` must be finite and ≥ 0.
pub fn non_negative(option: &'static str, v: f64) -> Result<f64, OptionError> {
    if !v.is_finite() {
        Err(OptionError::new(
            option,
            format!("expected a finite number, found {v}"),
        ))
    } else if v >= 0.0 {
        Ok(v)
    } else {
        Err(OptionError::new(
            option,
            format!("expected a number ≥ 0, found {v}"),
        ))
    }
}

/// `v` must be a weight in `[0, 1]`.
pub fn unit_weight(option: &'static str, v: f64) -> Result<f64, OptionError> {
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else if !v.is_finite() {
        Err(OptionError::new(
            option,
            format!("expected a finite number, found {v}"),
        ))
    } else {
        Err(OptionError::new(
            option,
            format!("expected a weight in [0, 1], found {v}"),
        ))
    }
}

/// `v` must lie in `min..=max`.
pub fn count_in(
    option: &'static str,
    v: usize,
    min: usize,
    max: usize,
) -> Result<usize, OptionError> {
    if v < min || v > max {
        Err(OptionError::new(
            option,
            format!("expected an integer from {min} to {max}, found {v}"),
        ))
    } else {
        Ok(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_match_the_manifest_wording() {
        assert_eq!(
            positive("grad_tol", -1.0).unwrap_err().reason,
            "expected a positive number, found -1"
        );
        assert_eq!(
            positive("grad_tol", f64::NAN).unwrap_err().reason,
            "expected a finite number, found NaN"
        );
        let e = count_in("steps", 0, 1, 100_000).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid option steps: expected an integer from 1 to 100000, found 0"
        );
        assert_eq!(count_in("steps", 5, 1, 10), Ok(5));
        assert_eq!(
            non_negative("w_ip", -1.0).unwrap_err().reason,
            "expected a number ≥ 0, found -1"
        );
        assert_eq!(non_negative("w_ip", 0.0), Ok(0.0));
        assert_eq!(
            unit_weight("gamma", 1.5).unwrap_err().reason,
            "expected a weight in [0, 1], found 1.5"
        );
        assert_eq!(
            unit_weight("gamma", f64::NAN).unwrap_err().reason,
            "expected a finite number, found NaN"
        );
    }
}
