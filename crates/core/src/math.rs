//! Float functions that work with and without `std` (through `libm` when `std` is off).

pub use num_traits::Float;

/// `x` clamped to `[lo, hi]`; NaN maps to `lo` so a bad value can never escape the bounds.
#[inline]
pub fn clamp_finite(x: f64, lo: f64, hi: f64) -> f64 {
    if x.is_nan() || x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}
