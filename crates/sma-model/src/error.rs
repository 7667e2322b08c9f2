//! The one error type of the model: a parameter that is not physical.

use core::fmt;

/// A parameter value that the model refuses, with the configuration key it
/// came from (for example `tanh.a_h_per_c`), so that the message can point
/// at the exact place to fix.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub struct ParamError {
    /// Full configuration key, `section.name`.
    pub key: &'static str,
    /// The refused value.
    pub value: f64,
    /// Why it is refused (a short phrase such as "must be positive").
    pub reason: &'static str,
}

impl ParamError {
    /// Builds an error for `key` = `value`.
    pub const fn new(key: &'static str, value: f64, reason: &'static str) -> Self {
        Self { key, value, reason }
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}` = {}: {}", self.key, self.value, self.reason)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ParamError {}

/// Checks that `value` is finite.
pub(crate) fn finite(key: &'static str, value: f64) -> Result<f64, ParamError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ParamError::new(key, value, "must be a finite number"))
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn positive(key: &'static str, value: f64) -> Result<f64, ParamError> {
    finite(key, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(ParamError::new(key, value, "must be positive"))
    }
}

/// Checks that `value` is a phase fraction, in 0–1 (NaN is not).
pub(crate) fn fraction(key: &'static str, value: f64) -> Result<f64, ParamError> {
    if (0.0..=1.0).contains(&value) {
        Ok(value)
    } else {
        Err(ParamError::new(
            key,
            value,
            "must be a phase fraction in 0–1",
        ))
    }
}

/// Checks that `value` is finite and not negative.
pub(crate) fn non_negative(key: &'static str, value: f64) -> Result<f64, ParamError> {
    finite(key, value)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(ParamError::new(key, value, "must not be negative"))
    }
}
