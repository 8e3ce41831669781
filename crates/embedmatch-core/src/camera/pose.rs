//! Where the camera is and which way it looks.
//!
//! World axes: x east, y north, z up (metres; the ground is the plane z = 0).
//! Camera axes: x to the image's right, y to the image's bottom, z along the optical
//! axis. At pitch = roll = 0 the camera looks straight down and the top of the image
//! points at `heading_deg` (clockwise from north); positive pitch tilts the optical
//! axis forward (towards the image top), positive roll tilts it to the image's
//! right. As rotations: `R = R_heading · R_nadir · R_x(pitch) · R_y(roll)` (camera
//! axes: pitch turns about the image's horizontal axis, then roll about the pitched
//! image's vertical axis).

use super::CameraError;
use crate::geom::Point;
use crate::linalg::mat3::{mat_mul, rot_x, rot_y, rot_z, Mat3};

/// Largest |pitch| or |roll| accepted; beyond it the camera is not "down-facing".
pub const MAX_TILT_DEG: f64 = 80.0;

/// Position (map metres), altitude above ground and attitude of the camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Camera position in the map CRS (x east, y north).
    pub position: Point,
    /// Height above the ground plane in metres.
    pub altitude_m: f64,
    /// Direction of the image top, degrees clockwise from north.
    pub heading_deg: f64,
    /// Tilt of the optical axis from nadir towards the image top, degrees.
    pub pitch_deg: f64,
    /// Tilt of the optical axis from nadir towards the image right, degrees.
    pub roll_deg: f64,
}

impl Pose {
    /// A nadir-looking camera at `position`, `altitude_m` above ground.
    pub fn nadir(position: Point, altitude_m: f64, heading_deg: f64) -> Self {
        Self {
            position,
            altitude_m,
            heading_deg,
            pitch_deg: 0.0,
            roll_deg: 0.0,
        }
    }

    pub fn validate(&self) -> Result<(), CameraError> {
        for (name, v) in [
            ("position x", self.position.x),
            ("position y", self.position.y),
            ("altitude", self.altitude_m),
            ("heading", self.heading_deg),
            ("pitch", self.pitch_deg),
            ("roll", self.roll_deg),
        ] {
            if !v.is_finite() {
                return Err(CameraError::NotFinite(name));
            }
        }
        if self.altitude_m <= 0.0 {
            return Err(CameraError::NonPositiveAltitude(self.altitude_m));
        }
        for (name, v) in [("pitch", self.pitch_deg), ("roll", self.roll_deg)] {
            if v.abs() > MAX_TILT_DEG {
                return Err(CameraError::TiltOutOfRange {
                    axis: name,
                    deg: v,
                    max_deg: MAX_TILT_DEG,
                });
            }
        }
        Ok(())
    }

    /// Rotation taking camera-frame vectors to world-frame vectors (its columns are
    /// the camera axes expressed in world coordinates).
    pub fn camera_to_world(&self) -> Mat3 {
        // Nadir, heading north: image right = east, image down = south, axis = down.
        let nadir_north: Mat3 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        let heading = rot_z(-self.heading_deg.to_radians());
        // rot_x(+a) moves the optical axis towards camera -y (the image top).
        let pitch = rot_x(self.pitch_deg.to_radians());
        // rot_y(+a) moves the optical axis towards camera +x (the image right).
        let roll = rot_y(self.roll_deg.to_radians());
        mat_mul(&heading, &mat_mul(&nadir_north, &mat_mul(&pitch, &roll)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::mat3::mat_vec;

    fn axis(p: &Pose) -> [f64; 3] {
        mat_vec(&p.camera_to_world(), &[0.0, 0.0, 1.0])
    }

    #[test]
    fn image_top_points_at_heading() {
        let p = Pose::nadir(Point::new(0.0, 0.0), 100.0, 90.0);
        let up = mat_vec(&p.camera_to_world(), &[0.0, -1.0, 0.0]);
        assert!((up[0] - 1.0).abs() < 1e-12 && up[1].abs() < 1e-12, "{up:?}");
    }

    #[test]
    fn positive_pitch_looks_forward_and_roll_right() {
        let mut p = Pose::nadir(Point::new(0.0, 0.0), 100.0, 0.0);
        p.pitch_deg = 10.0;
        let a = axis(&p);
        assert!(a[1] > 0.17 && a[2] < -0.98, "pitch forward = north: {a:?}");
        p.pitch_deg = 0.0;
        p.roll_deg = 10.0;
        let a = axis(&p);
        assert!(a[0] > 0.17 && a[2] < -0.98, "roll right = east: {a:?}");
    }

    #[test]
    fn bad_poses_are_refused() {
        let ok = Pose::nadir(Point::new(1.0, 2.0), 50.0, 0.0);
        assert!(ok.validate().is_ok());
        let zero = Pose {
            altitude_m: 0.0,
            ..ok
        };
        assert!(matches!(
            zero.validate(),
            Err(CameraError::NonPositiveAltitude(_))
        ));
        let neg = Pose {
            altitude_m: -3.0,
            ..ok
        };
        assert!(matches!(
            neg.validate(),
            Err(CameraError::NonPositiveAltitude(_))
        ));
        let nan = Pose {
            heading_deg: f64::NAN,
            ..ok
        };
        assert!(matches!(
            nan.validate(),
            Err(CameraError::NotFinite("heading"))
        ));
        let tilt = Pose {
            roll_deg: 85.0,
            ..ok
        };
        assert!(matches!(
            tilt.validate(),
            Err(CameraError::TiltOutOfRange { .. })
        ));
    }
}
