//! What the vehicle last said about itself: attitude (ATTITUDE), position and
//! height (GLOBAL_POSITION_INT, ALTITUDE). A frame's request takes from here what
//! it does not give itself: heading, pitch, roll, height above ground, and the
//! position prior.
//!
//! The newest message of each kind wins (by the vehicle's `time_boot_ms`, so a
//! datagram that arrives late does not replace a newer one; a vehicle that
//! rebooted is followed once its old message is stale). A message older than
//! [`MAX_STATE_AGE`] when a request is taken up is not used: a turning vehicle's
//! heading from half a second ago is already degrees off. Values that are not
//! finite or out of range are refused on arrival, so a hostile or broken sender
//! cannot put NaN into a request.

use crate::request::{PriorInput, RequestParts};
use ::mavlink::dialects::common::MavMessage;
use embedmatch_core::geo::LatLon;
use serde::Serialize;
use std::time::{Duration, Instant};

/// Vehicle state older than this (by the time it arrived) is not used.
pub const MAX_STATE_AGE: Duration = Duration::from_millis(500);
/// Heights above ground below this are not used as a frame's altitude: on the
/// ground (or below home) the camera sees no usable footprint.
pub const MIN_HEIGHT_M: f64 = 1.0;

/// How the camera is mounted: which of the vehicle's angles are the camera's.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum CameraMount {
    /// Fixed to the body, looking down, image top towards the nose: heading is
    /// the vehicle's yaw, pitch its pitch (nose up tilts the view forward, to
    /// the image top), roll minus its roll (right wing down tilts the view to
    /// the left). Exact for each angle alone, first-order for combined tilts.
    #[default]
    Body,
    /// On a gimbal that holds nadir: only the yaw is the camera's heading.
    Gimbal,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Stamped<T> {
    value: T,
    boot_ms: u32,
    at: Instant,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Attitude {
    roll_rad: f64,
    pitch_rad: f64,
    yaw_rad: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Position {
    lat_deg: f64,
    lon_deg: f64,
    /// Above mean sea level.
    alt_msl_m: f64,
    /// Above home.
    relative_alt_m: f64,
}

/// The latest vehicle messages, as they arrived.
#[derive(Clone, Debug, Default)]
pub struct VehicleState {
    attitude: Option<Stamped<Attitude>>,
    position: Option<Stamped<Position>>,
    /// ALTITUDE's `altitude_terrain` (height above the terrain), when known.
    terrain_height: Option<Stamped<f64>>,
}

/// What an incoming message did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Update {
    /// Stored as the newest of its kind.
    Stored,
    /// A kind this link does not read, or older than the one stored.
    Ignored,
    /// Refused: a value not finite or out of range.
    Refused,
}

/// What a request may take from the vehicle, and how old each part was.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct VehiclePose {
    pub heading_deg: Option<f64>,
    pub pitch_deg: Option<f64>,
    pub roll_deg: Option<f64>,
    /// Height above ground: ALTITUDE's terrain height, else the height above
    /// home.
    pub altitude_m: Option<f64>,
    pub lat: Option<f64>,
    pub lon: Option<f64>,
    /// Above mean sea level, for GPS_INPUT's `alt`.
    pub alt_msl_m: Option<f64>,
    pub attitude_age_ms: Option<f64>,
    pub position_age_ms: Option<f64>,
}

impl VehiclePose {
    /// The request parts this pose gives (the request's own values win over
    /// them, and they win over the command line's).
    pub fn parts(&self) -> RequestParts {
        RequestParts {
            prior: match (self.lat, self.lon) {
                (Some(lat), Some(lon)) => Some(PriorInput::LatLon(LatLon::new(lat, lon))),
                _ => None,
            },
            altitude_m: self.altitude_m,
            heading_deg: self.heading_deg,
            pitch_deg: self.pitch_deg,
            roll_deg: self.roll_deg,
            ..Default::default()
        }
    }
}

impl VehicleState {
    /// Takes in one message that arrived at `now`.
    pub fn update(&mut self, msg: &MavMessage, now: Instant) -> Update {
        match msg {
            MavMessage::ATTITUDE(a) => {
                let v = Attitude {
                    roll_rad: f64::from(a.roll),
                    pitch_rad: f64::from(a.pitch),
                    yaw_rad: f64::from(a.yaw),
                };
                let ok = [v.roll_rad, v.pitch_rad, v.yaw_rad]
                    .iter()
                    .all(|x| x.is_finite() && x.abs() <= 2.0 * std::f64::consts::PI);
                if !ok {
                    return Update::Refused;
                }
                store(&mut self.attitude, v, a.time_boot_ms, now)
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                let v = Position {
                    lat_deg: f64::from(p.lat) / 1e7,
                    lon_deg: f64::from(p.lon) / 1e7,
                    alt_msl_m: f64::from(p.alt) / 1e3,
                    relative_alt_m: f64::from(p.relative_alt) / 1e3,
                };
                // (0, 0) is what autopilots send before they have a position.
                let unset = p.lat == 0 && p.lon == 0;
                if unset || v.lat_deg.abs() > 90.0 || v.lon_deg.abs() > 180.0 {
                    return Update::Refused;
                }
                store(&mut self.position, v, p.time_boot_ms, now)
            }
            MavMessage::ALTITUDE(a) => {
                let h = f64::from(a.altitude_terrain);
                // Unknown terrain height is sent as NaN (or -1000 by some).
                if !h.is_finite() || h < 0.0 {
                    return Update::Refused;
                }
                // ALTITUDE has no boot time; microseconds since boot or UNIX
                // time, reduced to milliseconds for the ordering only.
                let ms = (a.time_usec / 1000) as u32;
                store(&mut self.terrain_height, h, ms, now)
            }
            _ => Update::Ignored,
        }
    }

    /// What the vehicle offers a request taken up at `now`: only parts younger
    /// than [`MAX_STATE_AGE`].
    pub fn pose_at(&self, now: Instant, mount: CameraMount) -> VehiclePose {
        let fresh = |at: Instant| now.saturating_duration_since(at) <= MAX_STATE_AGE;
        let age_ms = |at: Instant| now.saturating_duration_since(at).as_secs_f64() * 1e3;
        let mut pose = VehiclePose::default();
        if let Some(a) = self.attitude.filter(|a| fresh(a.at)) {
            pose.heading_deg = Some(a.value.yaw_rad.to_degrees().rem_euclid(360.0));
            if mount == CameraMount::Body {
                pose.pitch_deg = Some(a.value.pitch_rad.to_degrees());
                pose.roll_deg = Some(-a.value.roll_rad.to_degrees());
            }
            pose.attitude_age_ms = Some(age_ms(a.at));
        }
        if let Some(p) = self.position.filter(|p| fresh(p.at)) {
            pose.lat = Some(p.value.lat_deg);
            pose.lon = Some(p.value.lon_deg);
            pose.alt_msl_m = Some(p.value.alt_msl_m);
            pose.altitude_m = Some(p.value.relative_alt_m);
            pose.position_age_ms = Some(age_ms(p.at));
        }
        if let Some(h) = self.terrain_height.filter(|h| fresh(h.at)) {
            pose.altitude_m = Some(h.value);
        }
        if pose.altitude_m.is_some_and(|h| h < MIN_HEIGHT_M) {
            pose.altitude_m = None;
        }
        pose
    }
}

fn store<T>(slot: &mut Option<Stamped<T>>, value: T, boot_ms: u32, now: Instant) -> Update {
    let replace = match slot {
        None => true,
        Some(old) => {
            boot_ms >= old.boot_ms || now.saturating_duration_since(old.at) > MAX_STATE_AGE
        }
    };
    if !replace {
        return Update::Ignored;
    }
    *slot = Some(Stamped {
        value,
        boot_ms,
        at: now,
    });
    Update::Stored
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::mavlink::dialects::common::{ATTITUDE_DATA, GLOBAL_POSITION_INT_DATA};

    fn attitude(boot_ms: u32, roll: f32, pitch: f32, yaw: f32) -> MavMessage {
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: boot_ms,
            roll,
            pitch,
            yaw,
            ..Default::default()
        })
    }

    #[test]
    fn the_newest_fresh_attitude_is_the_pose() {
        let t0 = Instant::now();
        let mut s = VehicleState::default();
        assert_eq!(
            s.update(&attitude(1000, 0.1, 0.05, -0.5), t0),
            Update::Stored
        );
        // A late datagram with an older boot time does not replace it.
        assert_eq!(s.update(&attitude(900, 0.0, 0.0, 1.0), t0), Update::Ignored);
        let p = s.pose_at(t0 + Duration::from_millis(100), CameraMount::Body);
        assert!((p.heading_deg.unwrap() - (360.0 - 0.5f64.to_degrees())).abs() < 1e-4);
        assert!((p.pitch_deg.unwrap() - 0.05f64.to_degrees()).abs() < 1e-4);
        assert!((p.roll_deg.unwrap() + 0.1f64.to_degrees()).abs() < 1e-4);
        let g = s.pose_at(t0, CameraMount::Gimbal);
        assert!(g.heading_deg.is_some() && g.pitch_deg.is_none() && g.roll_deg.is_none());
        // Stale: nothing.
        let late = s.pose_at(
            t0 + MAX_STATE_AGE + Duration::from_millis(1),
            CameraMount::Body,
        );
        assert_eq!(late, VehiclePose::default());
        // After a reboot (boot time restarts) the stale message is replaced.
        let t1 = t0 + Duration::from_secs(2);
        assert_eq!(s.update(&attitude(5, 0.0, 0.0, 0.0), t1), Update::Stored);
    }

    #[test]
    fn broken_values_are_refused_and_leave_the_pose_alone() {
        let t0 = Instant::now();
        let mut s = VehicleState::default();
        s.update(&attitude(1, 0.0, 0.0, 0.25), t0);
        for bad in [f32::NAN, f32::INFINITY, 100.0] {
            assert_eq!(s.update(&attitude(2, 0.0, 0.0, bad), t0), Update::Refused);
        }
        let h = s.pose_at(t0, CameraMount::Body).heading_deg.unwrap();
        assert!((h - 0.25f64.to_degrees()).abs() < 1e-4, "{h}");
        let unset = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA::default());
        assert_eq!(s.update(&unset, t0), Update::Refused);
        let pos = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 3,
            lat: 501_000_000,
            lon: 200_300_000,
            alt: 350_000,
            relative_alt: 100_000,
            ..Default::default()
        });
        assert_eq!(s.update(&pos, t0), Update::Stored);
        let p = s.pose_at(t0, CameraMount::Body);
        assert_eq!((p.lat, p.lon), (Some(50.1), Some(20.03)));
        assert_eq!((p.altitude_m, p.alt_msl_m), (Some(100.0), Some(350.0)));
        assert!(matches!(p.parts().prior, Some(PriorInput::LatLon(_))));
    }
}
