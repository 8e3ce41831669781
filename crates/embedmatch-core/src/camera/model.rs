//! A camera at a pose over the ground plane: projection, back-projection, the
//! ground-plane homography, footprint and ground sample distance.

use super::intrinsics::Intrinsics;
use super::pose::Pose;
use super::CameraError;
use crate::geom::Point;
use crate::linalg::mat3::{inverse, mat_mul, mat_vec, transpose, Mat3};

/// Every ray through the image must point at least this far below the horizon, so
/// that the footprint is a bounded polygon and no sky is imaged.
pub const MIN_RAY_DEPRESSION_DEG: f64 = 5.0;
/// Points sampled along each image edge when checking rays and tracing the
/// footprint of a distorted camera (its edges are curves on the ground).
const EDGE_SAMPLES: usize = 16;

/// A projective map of the plane, `p' ~ M · (x, y, 1)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homography {
    pub m: Mat3,
}

impl Homography {
    /// The image of `p`, or `None` when it maps to infinity or behind the camera
    /// (non-positive homogeneous scale).
    pub fn apply(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let v = mat_vec(&self.m, &[p[0], p[1], 1.0]);
        (v[2] > 0.0).then(|| [v[0] / v[2], v[1] / v[2]])
    }

    pub fn inverse(&self) -> Option<Homography> {
        inverse(&self.m).map(|m| Homography { m })
    }
}

/// Intrinsics and pose together, validated: every pixel of the image sees the
/// ground.
#[derive(Clone, Debug)]
pub struct Camera {
    intrinsics: Intrinsics,
    pose: Pose,
    /// Camera-to-world rotation.
    r_cw: Mat3,
    /// World-to-camera rotation.
    r_wc: Mat3,
}

impl Camera {
    pub fn new(intrinsics: Intrinsics, pose: Pose) -> Result<Self, CameraError> {
        intrinsics.validate()?;
        pose.validate()?;
        let r_cw = pose.camera_to_world();
        let cam = Self {
            intrinsics,
            pose,
            r_cw,
            r_wc: transpose(&r_cw),
        };
        cam.check_rays_hit_ground()?;
        Ok(cam)
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    pub fn pose(&self) -> &Pose {
        &self.pose
    }

    fn check_rays_hit_ground(&self) -> Result<(), CameraError> {
        let min_sin = MIN_RAY_DEPRESSION_DEG.to_radians().sin();
        for px in self.border_pixels() {
            let d = self.ray_world(px);
            let depression = (-d[2] / (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()).asin();
            if depression.sin() < min_sin {
                return Err(CameraError::HorizonInView {
                    pitch_deg: self.pose.pitch_deg,
                    roll_deg: self.pose.roll_deg,
                    depression_deg: depression.to_degrees(),
                    min_deg: MIN_RAY_DEPRESSION_DEG,
                });
            }
        }
        Ok(())
    }

    /// Points along the image border, clockwise from the top-left corner.
    fn border_pixels(&self) -> Vec<[f64; 2]> {
        let (w, h) = (
            f64::from(self.intrinsics.width),
            f64::from(self.intrinsics.height),
        );
        let corners = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]];
        let n = if self.intrinsics.has_distortion() {
            EDGE_SAMPLES
        } else {
            1
        };
        let mut out = Vec::with_capacity(4 * n);
        for i in 0..4 {
            let (a, b) = (corners[i], corners[(i + 1) % 4]);
            for k in 0..n {
                let t = k as f64 / n as f64;
                out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            }
        }
        out
    }

    /// World-frame direction of the ray through pixel `px` (not normalised).
    fn ray_world(&self, px: [f64; 2]) -> [f64; 3] {
        let n = self.intrinsics.pixel_to_normalised(px);
        mat_vec(&self.r_cw, &[n[0], n[1], 1.0])
    }

    /// Ground-plane homography from map offsets relative to the camera's nadir point
    /// (metres east, metres north) to normalised undistorted image coordinates.
    ///
    /// Offsets rather than absolute map coordinates keep the arithmetic exact for
    /// large projected coordinates (UTM eastings of 10⁵–10⁶ m).
    pub fn ground_offset_to_normalised(&self) -> Homography {
        let alt = self.pose.altitude_m;
        // Camera-frame coordinates of ground point (dx, dy, 0) relative to the
        // camera at (0, 0, alt): R_wc · (dx, dy, -alt).
        let lift: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -alt]];
        Homography {
            m: mat_mul(&self.r_wc, &lift),
        }
    }

    /// The inverse of [`Self::ground_offset_to_normalised`].
    pub fn normalised_to_ground_offset(&self) -> Homography {
        let alt = self.pose.altitude_m;
        // Ray d = R_cw · (u, v, 1) meets z = 0 at t = alt / -d_z: (dx, dy) = t (d_x, d_y).
        let r = &self.r_cw;
        Homography {
            m: [
                [alt * r[0][0], alt * r[0][1], alt * r[0][2]],
                [alt * r[1][0], alt * r[1][1], alt * r[1][2]],
                [-r[2][0], -r[2][1], -r[2][2]],
            ],
        }
    }

    /// Pixel of the ground point at map offset `offset` (metres east, north of the
    /// nadir point), or `None` when it lies behind the camera. The pixel may be
    /// outside the image.
    pub fn ground_offset_to_pixel(&self, offset: [f64; 2]) -> Option<[f64; 2]> {
        self.ground_offset_to_normalised()
            .apply(offset)
            .map(|n| self.intrinsics.normalised_to_pixel(n))
    }

    /// Map offset from the nadir point of the ground seen at pixel `px`, or `None`
    /// when the ray misses the ground.
    pub fn pixel_to_ground_offset(&self, px: [f64; 2]) -> Option<[f64; 2]> {
        let n = self.intrinsics.pixel_to_normalised(px);
        self.normalised_to_ground_offset().apply(n)
    }

    /// Pixel of a map point (absolute map coordinates).
    pub fn ground_to_pixel(&self, p: Point) -> Option<[f64; 2]> {
        let o = p - self.pose.position;
        self.ground_offset_to_pixel([o.x, o.y])
    }

    /// Map point seen at pixel `px`.
    pub fn pixel_to_ground(&self, px: [f64; 2]) -> Option<Point> {
        self.pixel_to_ground_offset(px)
            .map(|o| self.pose.position + Point::new(o[0], o[1]))
    }

    /// Where the optical axis meets the ground.
    pub fn principal_ground_point(&self) -> Point {
        let px = [self.intrinsics.cx, self.intrinsics.cy];
        // Validated in `new`: every image ray, the principal one included, hits the ground.
        self.pixel_to_ground(px).unwrap_or(self.pose.position)
    }

    /// The ground polygon the image sees, as map points in image order starting at
    /// the top-left corner, going clockwise in the image. A distorted camera's
    /// footprint edges are curves, sampled along each edge.
    pub fn footprint(&self) -> Vec<Point> {
        self.border_pixels()
            .into_iter()
            .filter_map(|px| self.pixel_to_ground(px))
            .collect()
    }

    /// Ground sample distance straight below a nadir camera: altitude / focal length.
    pub fn nadir_gsd_m(&self) -> f64 {
        self.pose.altitude_m / self.intrinsics.focal_px
    }

    /// Ground sample distance at pixel `px`: the square root of the ground area one
    /// pixel covers there (tilt stretches pixels; this is their mean side).
    pub fn gsd_at_pixel_m(&self, px: [f64; 2]) -> f64 {
        const H: f64 = 0.5;
        let g = |x: f64, y: f64| self.pixel_to_ground_offset([x, y]);
        match (
            g(px[0] - H, px[1]),
            g(px[0] + H, px[1]),
            g(px[0], px[1] - H),
            g(px[0], px[1] + H),
        ) {
            (Some(a), Some(b), Some(c), Some(d)) => {
                let ex = [(b[0] - a[0]) / (2.0 * H), (b[1] - a[1]) / (2.0 * H)];
                let ey = [(d[0] - c[0]) / (2.0 * H), (d[1] - c[1]) / (2.0 * H)];
                (ex[0] * ey[1] - ex[1] * ey[0]).abs().sqrt()
            }
            _ => f64::INFINITY,
        }
    }

    /// Ground sample distance at the principal point.
    pub fn gsd_at_principal_point_m(&self) -> f64 {
        self.gsd_at_pixel_m([self.intrinsics.cx, self.intrinsics.cy])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(pitch: f64, roll: f64, heading: f64) -> Camera {
        let intr = Intrinsics::from_hfov(1000, 800, 90.0).unwrap();
        let pose = Pose {
            position: Point::new(430_000.0, 5_550_000.0),
            altitude_m: 100.0,
            heading_deg: heading,
            pitch_deg: pitch,
            roll_deg: roll,
        };
        Camera::new(intr, pose).unwrap()
    }

    #[test]
    fn nadir_footprint_matches_hand_computation() {
        // hfov 90°, f = 500 px, 100 m up: half-width = 100 m, half-height = 80 m.
        let c = cam(0.0, 0.0, 0.0);
        let fp = c.footprint();
        let o = c.pose().position;
        let want = [
            (-100.0, 80.0),
            (100.0, 80.0),
            (100.0, -80.0),
            (-100.0, -80.0),
        ];
        assert_eq!(fp.len(), 4);
        for (p, w) in fp.iter().zip(want) {
            assert!(
                (p.x - o.x - w.0).abs() < 1e-6 && (p.y - o.y - w.1).abs() < 1e-6,
                "{p:?} vs {w:?}"
            );
        }
        assert!((c.nadir_gsd_m() - 0.2).abs() < 1e-12);
        assert!((c.gsd_at_principal_point_m() - 0.2).abs() < 1e-6);
    }

    #[test]
    fn heading_90_puts_image_top_east() {
        let c = cam(0.0, 0.0, 90.0);
        let top_centre = c.pixel_to_ground([500.0, 0.0]).unwrap() - c.pose().position;
        assert!(
            (top_centre.x - 80.0).abs() < 1e-6 && top_centre.y.abs() < 1e-6,
            "{top_centre:?}"
        );
    }

    #[test]
    fn pitched_footprint_matches_hand_computation() {
        // Pitch 20° forward (north), vertical half-FOV = atan(400/500).
        let c = cam(20.0, 0.0, 0.0);
        let half_v = (400.0_f64 / 500.0).atan();
        let far = 100.0 * (20f64.to_radians() + half_v).tan();
        let near = 100.0 * (20f64.to_radians() - half_v).tan();
        let o = c.pose().position;
        let top = c.pixel_to_ground([500.0, 0.0]).unwrap() - o;
        let bottom = c.pixel_to_ground([500.0, 800.0]).unwrap() - o;
        assert!((top.y - far).abs() < 1e-6, "{} vs {far}", top.y);
        assert!((bottom.y - near).abs() < 1e-6, "{} vs {near}", bottom.y);
        let axis = c.principal_ground_point() - o;
        assert!((axis.y - 100.0 * 20f64.to_radians().tan()).abs() < 1e-6);
        // Slant range 100/cos20 and obliquity: GSD² = (d/f)² / cos(20°).
        let g = 100.0 / 20f64.to_radians().cos() / 500.0;
        let want = (g * g / 20f64.to_radians().cos()).sqrt();
        assert!((c.gsd_at_principal_point_m() - want).abs() < 1e-6);
    }

    #[test]
    fn horizon_in_view_is_refused() {
        let intr = Intrinsics::from_hfov(1000, 800, 90.0).unwrap();
        let pose = Pose {
            pitch_deg: 50.0,
            ..Pose::nadir(Point::new(0.0, 0.0), 100.0, 0.0)
        };
        let r = Camera::new(intr, pose);
        assert!(matches!(r, Err(CameraError::HorizonInView { .. })), "{r:?}");
    }

    #[test]
    fn homographies_are_inverse() {
        let c = cam(12.0, -7.0, 133.0);
        let h = c.ground_offset_to_normalised();
        let hi = c.normalised_to_ground_offset();
        for p in [[0.0, 0.0], [30.0, -20.0], [-55.5, 61.0]] {
            let back = hi.apply(h.apply(p).unwrap()).unwrap();
            assert!((back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9);
        }
    }
}
