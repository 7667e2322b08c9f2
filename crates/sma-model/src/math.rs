//! Float helpers on `libm`, so the host and a microcontroller compute the
//! same bits.

/// The logistic function `1 / (1 + e^-z)`, accurate in both tails.
#[inline]
pub(crate) fn logistic(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + libm::exp(-z))
    } else {
        let e = libm::exp(z);
        e / (1.0 + e)
    }
}

/// `x` limited to `[lo, hi]` (NaN-free inputs; `lo <= hi`).
#[inline]
pub(crate) fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}
