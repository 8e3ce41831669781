//! The affine map between pixel and map coordinates of a north-up (or rotated) raster.

use crate::geom::Point;

/// Pixel (col, row) → map (x, y), in GDAL's geotransform order:
/// `x = c[0] + col·c[1] + row·c[2]`, `y = c[3] + col·c[4] + row·c[5]`.
///
/// Pixel coordinates are continuous: (0, 0) is the outer top-left corner of the
/// top-left pixel, and the centre of pixel (c, r) is (c + 0.5, r + 0.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeoTransform {
    pub coeffs: [f64; 6],
}

impl GeoTransform {
    /// A north-up transform from the map position of the top-left corner and the
    /// pixel size (positive; y decreases downwards).
    pub fn north_up(top_left_x: f64, top_left_y: f64, pixel_w: f64, pixel_h: f64) -> Self {
        Self {
            coeffs: [top_left_x, pixel_w, 0.0, top_left_y, 0.0, -pixel_h],
        }
    }

    pub fn pixel_to_map(&self, col: f64, row: f64) -> Point {
        let c = &self.coeffs;
        Point::new(
            c[0] + col * c[1] + row * c[2],
            c[3] + col * c[4] + row * c[5],
        )
    }

    fn determinant(&self) -> f64 {
        let c = &self.coeffs;
        c[1] * c[5] - c[2] * c[4]
    }

    /// True when the transform can be inverted and all its coefficients are finite.
    pub fn is_valid(&self) -> bool {
        self.coeffs.iter().all(|v| v.is_finite()) && self.determinant().abs() > 0.0
    }

    /// Map (x, y) → continuous pixel (col, row). `None` for a degenerate transform.
    pub fn map_to_pixel(&self, p: Point) -> Option<(f64, f64)> {
        let c = &self.coeffs;
        let det = self.determinant();
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let dx = p.x - c[0];
        let dy = p.y - c[3];
        Some(((c[5] * dx - c[2] * dy) / det, (c[1] * dy - c[4] * dx) / det))
    }

    /// The pixel size along x and y in map units (lengths of the column and row steps).
    pub fn pixel_size(&self) -> (f64, f64) {
        let c = &self.coeffs;
        (c[1].hypot(c[4]), c[2].hypot(c[5]))
    }

    /// True when rows run exactly along x and columns along y (no rotation or shear).
    pub fn is_north_up(&self) -> bool {
        self.coeffs[2] == 0.0 && self.coeffs[4] == 0.0 && self.coeffs[5] < 0.0
    }

    /// The same transform shifted by (dcol, drow) pixels: pixel (0,0) of the result is
    /// pixel (dcol, drow) of `self`.
    pub fn shifted(&self, dcol: f64, drow: f64) -> Self {
        let p = self.pixel_to_map(dcol, drow);
        let mut coeffs = self.coeffs;
        coeffs[0] = p.x;
        coeffs[3] = p.y;
        Self { coeffs }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_to_pixel_inverts_pixel_to_map_with_rotation() {
        let t = GeoTransform {
            coeffs: [1000.0, 0.5, 0.1, 2000.0, 0.05, -0.5],
        };
        let p = t.pixel_to_map(12.25, 7.5);
        let (c, r) = t.map_to_pixel(p).unwrap();
        assert!((c - 12.25).abs() < 1e-9 && (r - 7.5).abs() < 1e-9);
    }

    #[test]
    fn degenerate_transform_is_rejected() {
        let t = GeoTransform {
            coeffs: [0.0, 1.0, 1.0, 0.0, 1.0, 1.0],
        };
        assert!(!t.is_valid());
        assert!(t.map_to_pixel(Point::new(1.0, 1.0)).is_none());
    }
}
