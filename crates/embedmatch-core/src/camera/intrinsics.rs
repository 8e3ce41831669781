//! Pinhole intrinsics with optional two-term radial (Brown) distortion.
//!
//! Pixel coordinates are continuous with pixel edges at integers: pixel (col, row)
//! covers `[col, col+1) × [row, row+1)` and its centre is `(col + 0.5, row + 0.5)`;
//! x grows right, y grows down. The default principal point is the image centre.

use super::CameraError;

/// Iterations of Newton's method when inverting the radial distortion polynomial.
const UNDISTORT_ITERATIONS: usize = 12;
/// Relative radius change at which Newton's method has converged.
const UNDISTORT_TOLERANCE: f64 = 1e-13;
/// Radius step (normalised image units) when checking that the distortion
/// polynomial is monotonic over the image.
const MONOTONIC_CHECK_STEP: f64 = 1e-3;

/// Focal length, principal point, image size and radial distortion of a camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    /// Focal length in pixels (square pixels: the same along x and y).
    pub focal_px: f64,
    /// Principal point, continuous pixel coordinates.
    pub cx: f64,
    pub cy: f64,
    /// Radial distortion: a normalised undistorted point `p` is imaged at
    /// `p · (1 + k1 r² + k2 r⁴)`, `r = |p|`.
    pub k1: f64,
    pub k2: f64,
}

impl Intrinsics {
    /// A distortion-free camera of the given size and focal length in pixels, with
    /// the principal point at the image centre.
    pub fn from_focal_px(width: u32, height: u32, focal_px: f64) -> Result<Self, CameraError> {
        let intr = Self {
            width,
            height,
            focal_px,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
            k1: 0.0,
            k2: 0.0,
        };
        intr.validate()?;
        Ok(intr)
    }

    /// A distortion-free camera whose image spans `hfov_deg` horizontally.
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64) -> Result<Self, CameraError> {
        if !hfov_deg.is_finite() || hfov_deg <= 0.0 || hfov_deg >= 180.0 {
            return Err(CameraError::FovOutOfRange(hfov_deg));
        }
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage { width, height });
        }
        let focal_px = f64::from(width) / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Self::from_focal_px(width, height, focal_px)
    }

    pub fn with_principal_point(mut self, cx: f64, cy: f64) -> Result<Self, CameraError> {
        self.cx = cx;
        self.cy = cy;
        self.validate()?;
        Ok(self)
    }

    pub fn with_distortion(mut self, k1: f64, k2: f64) -> Result<Self, CameraError> {
        self.k1 = k1;
        self.k2 = k2;
        self.validate()?;
        Ok(self)
    }

    /// The same camera for an image resized to `width × height` (focal length and
    /// principal point scale with the horizontal factor; the aspect must match).
    pub fn scaled_to(&self, width: u32, height: u32) -> Result<Self, CameraError> {
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage { width, height });
        }
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        if (sx - sy).abs() > 0.01 * sx {
            return Err(CameraError::InvalidIntrinsics(format!(
                "cannot scale a {}×{} camera to {width}×{height}: the aspect ratio differs",
                self.width, self.height
            )));
        }
        let scaled = Self {
            width,
            height,
            focal_px: self.focal_px * sx,
            cx: self.cx * sx,
            cy: self.cy * sy,
            ..*self
        };
        scaled.validate()?;
        Ok(scaled)
    }

    /// Horizontal field of view in degrees (ignoring distortion).
    pub fn hfov_deg(&self) -> f64 {
        2.0 * (f64::from(self.width) / 2.0 / self.focal_px)
            .atan()
            .to_degrees()
    }

    pub fn has_distortion(&self) -> bool {
        self.k1 != 0.0 || self.k2 != 0.0
    }

    /// Checks every field; the distortion must map radius monotonically over the
    /// whole image, otherwise pixels would have two ground points.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::EmptyImage {
                width: self.width,
                height: self.height,
            });
        }
        for (name, v) in [
            ("focal length", self.focal_px),
            ("principal point x", self.cx),
            ("principal point y", self.cy),
            ("distortion k1", self.k1),
            ("distortion k2", self.k2),
        ] {
            if !v.is_finite() {
                return Err(CameraError::NotFinite(name));
            }
        }
        if self.focal_px <= 0.0 {
            return Err(CameraError::InvalidIntrinsics(format!(
                "focal length must be positive, got {} px",
                self.focal_px
            )));
        }
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        if !(0.0..=w).contains(&self.cx) || !(0.0..=h).contains(&self.cy) {
            return Err(CameraError::InvalidIntrinsics(format!(
                "principal point ({}, {}) lies outside the {}×{} image",
                self.cx, self.cy, self.width, self.height
            )));
        }
        if self.has_distortion() {
            self.check_distortion_monotonic()?;
        }
        Ok(())
    }

    fn check_distortion_monotonic(&self) -> Result<(), CameraError> {
        let r_max = self.max_distorted_radius();
        let mut r = 0.0;
        loop {
            let slope = 1.0 + 3.0 * self.k1 * r * r + 5.0 * self.k2 * r.powi(4);
            if slope <= 0.0 {
                return Err(CameraError::InvalidIntrinsics(format!(
                    "radial distortion k1 = {}, k2 = {} folds back inside the image (at radius {r:.3})",
                    self.k1, self.k2
                )));
            }
            if self.distort_radius(r) >= r_max {
                return Ok(());
            }
            r += MONOTONIC_CHECK_STEP;
        }
    }

    /// The largest normalised (distorted) radius of any image corner.
    fn max_distorted_radius(&self) -> f64 {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .iter()
            .map(|&(x, y)| ((x - self.cx) / self.focal_px).hypot((y - self.cy) / self.focal_px))
            .fold(0.0, f64::max)
    }

    fn distort_radius(&self, r: f64) -> f64 {
        let r2 = r * r;
        r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2)
    }

    /// Normalised undistorted image coordinates (ray direction x/z, y/z) to pixels.
    pub fn normalised_to_pixel(&self, n: [f64; 2]) -> [f64; 2] {
        let k = if self.has_distortion() {
            let r2 = n[0] * n[0] + n[1] * n[1];
            1.0 + self.k1 * r2 + self.k2 * r2 * r2
        } else {
            1.0
        };
        [
            self.cx + self.focal_px * n[0] * k,
            self.cy + self.focal_px * n[1] * k,
        ]
    }

    /// Pixels to normalised undistorted image coordinates.
    pub fn pixel_to_normalised(&self, px: [f64; 2]) -> [f64; 2] {
        let d = [
            (px[0] - self.cx) / self.focal_px,
            (px[1] - self.cy) / self.focal_px,
        ];
        if !self.has_distortion() {
            return d;
        }
        let rd = d[0].hypot(d[1]);
        if rd == 0.0 {
            return d;
        }
        // Newton on r·(1 + k1 r² + k2 r⁴) = rd; monotonic over the image (validated).
        let mut r = rd;
        for _ in 0..UNDISTORT_ITERATIONS {
            let r2 = r * r;
            let f = r * (1.0 + self.k1 * r2 + self.k2 * r2 * r2) - rd;
            let df = 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2;
            if df <= 0.0 {
                break;
            }
            let step = f / df;
            r -= step;
            if step.abs() <= UNDISTORT_TOLERANCE * rd {
                break;
            }
        }
        let s = r / rd;
        [d[0] * s, d[1] * s]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hfov_90_on_1000_px_is_500_px_focal() {
        let intr = Intrinsics::from_hfov(1000, 750, 90.0).unwrap();
        assert!((intr.focal_px - 500.0).abs() < 1e-9);
        assert!((intr.hfov_deg() - 90.0).abs() < 1e-9);
        assert_eq!((intr.cx, intr.cy), (500.0, 375.0));
    }

    #[test]
    fn fov_out_of_range_is_refused() {
        for fov in [0.0, -5.0, 180.0, 200.0, f64::NAN] {
            assert!(matches!(
                Intrinsics::from_hfov(640, 480, fov),
                Err(CameraError::FovOutOfRange(_))
            ));
        }
    }

    #[test]
    fn distortion_round_trips() {
        let intr = Intrinsics::from_hfov(640, 480, 80.0)
            .unwrap()
            .with_distortion(-0.12, 0.03)
            .unwrap();
        for &(x, y) in &[
            (0.0, 0.0),
            (10.5, 400.0),
            (639.0, 1.0),
            (320.0, 240.0),
            (600.0, 470.0),
        ] {
            let n = intr.pixel_to_normalised([x, y]);
            let back = intr.normalised_to_pixel(n);
            assert!(
                (back[0] - x).abs() < 1e-9 && (back[1] - y).abs() < 1e-9,
                "{x},{y} -> {back:?}"
            );
        }
    }

    #[test]
    fn folding_distortion_is_refused() {
        let r = Intrinsics::from_hfov(640, 480, 120.0)
            .unwrap()
            .with_distortion(-0.5, 0.0);
        assert!(matches!(r, Err(CameraError::InvalidIntrinsics(_))), "{r:?}");
    }

    #[test]
    fn scaling_keeps_the_field_of_view() {
        let intr = Intrinsics::from_hfov(4000, 3000, 70.0).unwrap();
        let small = intr.scaled_to(512, 384).unwrap();
        assert!((small.hfov_deg() - 70.0).abs() < 1e-9);
        assert!(intr.scaled_to(512, 512).is_err());
    }
}
