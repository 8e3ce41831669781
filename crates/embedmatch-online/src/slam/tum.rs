//! The TUM trajectory format (`timestamp tx ty tz qx qy qz qw`, one pose a line,
//! `#` comments), the interface to an external SLAM: read its trajectory, take
//! its frame-to-frame motion as the LocalAlign, write the globally aligned
//! trajectory back in the same format.

use super::local::{LocalAlign, LocalAlignError, Motion};
use super::tracker::ImagePoint;
use embedmatch_core::geom::Point;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A quaternion whose norm is farther than this from 1 is refused rather than
/// silently normalised: it is a sign of a column mix-up, not of rounding.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-2;

#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("{path}: line {line}: {problem}")]
    Parse {
        path: String,
        line: usize,
        problem: String,
    },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: no poses (only blank or comment lines)")]
    Empty { path: String },
    #[error("{0}")]
    Invalid(String),
    #[error("GeoJSON encoding: {0}")]
    GeoJson(#[source] serde_json::Error),
}

/// One pose: time in seconds, position in metres, orientation as a unit
/// quaternion (x, y, z, w).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TumPose {
    pub timestamp: f64,
    pub t: [f64; 3],
    pub q: [f64; 4],
}

impl TumPose {
    pub fn position(&self) -> Point {
        Point::new(self.t[0], self.t[1])
    }

    /// Rotation about the vertical axis, radians, counter-clockwise from x.
    pub fn yaw(&self) -> f64 {
        let [x, y, z, w] = self.q;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// Parses TUM text; `name` (the file) goes into every error.
pub fn parse_tum(text: &str, name: &str) -> Result<Vec<TumPose>, TrajectoryError> {
    let mut poses: Vec<TumPose> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let err = |problem: String| TrajectoryError::Parse {
            path: name.to_string(),
            line,
            problem,
        };
        let content = raw.trim();
        if content.is_empty() || content.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = content.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(err(format!(
                "expected 8 values (timestamp tx ty tz qx qy qz qw), found {}",
                fields.len()
            )));
        }
        const NAMES: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
        let mut v = [0.0f64; 8];
        for (k, f) in fields.iter().enumerate() {
            v[k] = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(format!("{} {f:?} is not a finite number", NAMES[k])))?;
        }
        let q = [v[4], v[5], v[6], v[7]];
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(err(format!(
                "quaternion (qx qy qz qw) has norm {norm:.4}, not 1"
            )));
        }
        if let Some(prev) = poses.last() {
            if v[0] <= prev.timestamp {
                return Err(err(format!(
                    "timestamp {} is not after the previous one ({})",
                    v[0], prev.timestamp
                )));
            }
        }
        poses.push(TumPose {
            timestamp: v[0],
            t: [v[1], v[2], v[3]],
            q: q.map(|c| c / norm),
        });
    }
    if poses.is_empty() {
        return Err(TrajectoryError::Empty {
            path: name.to_string(),
        });
    }
    Ok(poses)
}

pub fn read_tum(path: &Path) -> Result<Vec<TumPose>, TrajectoryError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::Io {
        path: name.clone(),
        source,
    })?;
    parse_tum(&text, &name)
}

/// TUM text of the poses; numbers in their shortest exact form, so reading the
/// text back gives the same values.
pub fn format_tum(poses: &[TumPose]) -> String {
    let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for p in poses {
        s.push_str(&format!(
            "{} {} {} {} {} {} {} {}\n",
            p.timestamp, p.t[0], p.t[1], p.t[2], p.q[0], p.q[1], p.q[2], p.q[3]
        ));
    }
    s
}

/// Writes the poses; the file appears complete or not at all.
pub fn write_tum(path: &Path, poses: &[TumPose]) -> Result<(), TrajectoryError> {
    for (i, p) in poses.iter().enumerate() {
        let finite = p.timestamp.is_finite()
            && p.t.iter().all(|v| v.is_finite())
            && p.q.iter().all(|v| v.is_finite());
        if !finite {
            return Err(TrajectoryError::Invalid(format!(
                "{}: pose {i} has a non-finite value; nothing written",
                path.display()
            )));
        }
    }
    write_atomically(path, format_tum(poses).as_bytes())
}

/// The external trajectory with x, y replaced by the globally aligned estimates
/// (map metres); timestamps, z and orientation pass through.
pub fn aligned_poses(
    input: &[TumPose],
    points: &[ImagePoint],
) -> Result<Vec<TumPose>, TrajectoryError> {
    if input.len() != points.len() {
        return Err(TrajectoryError::Invalid(format!(
            "{} poses but {} aligned image points",
            input.len(),
            points.len()
        )));
    }
    Ok(input
        .iter()
        .zip(points)
        .map(|(p, ip)| TumPose {
            t: [ip.estimate.x, ip.estimate.y, p.t[2]],
            ..*p
        })
        .collect())
}

/// A frame that carries the external SLAM's pose.
pub trait HasTumPose {
    fn tum_pose(&self) -> &TumPose;
}

impl HasTumPose for TumPose {
    fn tum_pose(&self) -> &TumPose {
        self
    }
}

/// σ of an external SLAM's step as a share of its length when the SLAM gives no
/// covariance: 2 %, typical of visual odometry drift.
pub const DEFAULT_EXTERNAL_SIGMA_FRACTION: f64 = 0.02;
/// Least σ of an external SLAM's step, metres.
pub const DEFAULT_EXTERNAL_SIGMA_FLOOR_M: f64 = 0.1;

/// LocalAlign from an external SLAM's trajectory: the motion between consecutive
/// poses, turned into the map frame by a rotation (radians, counter-clockwise)
/// and scale (map metres per SLAM unit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TumOdometry {
    pub rotation_rad: f64,
    pub scale: f64,
    pub sigma_fraction: f64,
    pub sigma_floor_m: f64,
}

impl Default for TumOdometry {
    fn default() -> Self {
        Self {
            rotation_rad: 0.0,
            scale: 1.0,
            sigma_fraction: DEFAULT_EXTERNAL_SIGMA_FRACTION,
            sigma_floor_m: DEFAULT_EXTERNAL_SIGMA_FLOOR_M,
        }
    }
}

impl<F: HasTumPose + ?Sized> LocalAlign<F> for TumOdometry {
    fn relative_motion(&mut self, previous: &F, current: &F) -> Result<Motion, LocalAlignError> {
        if !(self.scale.is_finite() && self.scale > 0.0 && self.rotation_rad.is_finite()) {
            return Err(LocalAlignError::InvalidConfig(
                "external odometry: scale must be positive and rotation finite".into(),
            ));
        }
        let d = current.tum_pose().position() - previous.tum_pose().position();
        let delta = d.rotated(self.rotation_rad) * self.scale;
        Ok(Motion {
            delta,
            sigma_m: (self.sigma_fraction * delta.norm()).max(self.sigma_floor_m),
            quality: 1.0,
        })
    }
}

/// [`embedmatch_core::fsutil::write_atomically`] with the error of this module.
pub(crate) fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), TrajectoryError> {
    embedmatch_core::fsutil::write_atomically(path, bytes).map_err(|source| TrajectoryError::Io {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_of_a_quarter_turn() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let p = TumPose {
            timestamp: 0.0,
            t: [0.0; 3],
            q: [0.0, 0.0, h, h],
        };
        assert!((p.yaw() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn external_odometry_rotates_and_scales_steps() {
        let a = TumPose {
            timestamp: 0.0,
            t: [0.0, 0.0, 0.0],
            q: [0.0, 0.0, 0.0, 1.0],
        };
        let b = TumPose {
            timestamp: 1.0,
            t: [1.0, 0.0, 0.0],
            ..a
        };
        let mut odo = TumOdometry {
            rotation_rad: std::f64::consts::FRAC_PI_2,
            scale: 10.0,
            ..Default::default()
        };
        let m = odo.relative_motion(&a, &b).unwrap();
        assert!((m.delta.x).abs() < 1e-9 && (m.delta.y - 10.0).abs() < 1e-9);
        assert!((m.sigma_m - 0.2).abs() < 1e-12);
    }
}
