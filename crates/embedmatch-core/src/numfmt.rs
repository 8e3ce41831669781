//! Numbers as error messages show them: a value a user typed as `1e300` is echoed
//! as `1e300`, not as the 301 digits `{}` prints for it.

use std::fmt;

/// Below this magnitude (and above [`SMALLEST_PLAIN`]) a number prints as `{}`.
const LARGEST_PLAIN: f64 = 1e9;
const SMALLEST_PLAIN: f64 = 1e-4;

/// Displays an `f64` in at most about 24 characters: plainly in the range people
/// write plainly, in shortest scientific notation outside it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shown(pub f64);

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        let a = v.abs();
        if !v.is_finite() || v == 0.0 || (SMALLEST_PLAIN..LARGEST_PLAIN).contains(&a) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Shown;

    #[test]
    fn huge_and_tiny_numbers_are_short() {
        assert_eq!(Shown(1e300).to_string(), "1e300");
        assert_eq!(Shown(-1e308).to_string(), "-1e308");
        assert_eq!(Shown(1.5e-9).to_string(), "1.5e-9");
        assert_eq!(Shown(5550899.3).to_string(), "5550899.3");
        assert_eq!(Shown(0.0).to_string(), "0");
        assert_eq!(Shown(f64::NAN).to_string(), "NaN");
        assert_eq!(Shown(f64::INFINITY).to_string(), "inf");
    }
}
