//! The messages this component sends: HEARTBEAT (who we are), GPS_INPUT (a fix
//! as a GPS receiver would report it), and VISION_POSITION_ESTIMATE or ODOMETRY
//! (the same fix in a local NED frame, for the EKFs' external-vision input).

use super::gps_time::gps_week_time;
use ::mavlink::dialects::common::{
    GpsFixType, GpsInputIgnoreFlags, MavAutopilot, MavEstimatorType, MavFrame, MavMessage,
    MavModeFlag, MavState, MavType, GPS_INPUT_DATA, HEARTBEAT_DATA, ODOMETRY_DATA,
    VISION_POSITION_ESTIMATE_DATA,
};

/// GPS_INPUT has no field for "not a satellite receiver"; autopilots gate on a
/// satellite count (ArduPilot's EKF wants 6 or more), so a fixed count that
/// passes such gates stands in for it. It is not a measurement.
pub const SATELLITES_PLACEHOLDER: u8 = 10;
/// VISION_POSITION_ESTIMATE's angles are the pose the frame was rectified with,
/// which came from the vehicle: they carry no new information, so their variance
/// (rad²) is large enough that an EKF gives them almost no weight.
pub const ECHOED_ANGLE_VARIANCE_RAD2: f32 = 1.0;

/// A fix ready to send.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutgoingFix {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Above mean sea level, when known (the vehicle's own, echoed).
    pub alt_msl_m: Option<f64>,
    /// 1σ horizontal and vertical accuracy, metres.
    pub horiz_sigma_m: f64,
    pub vert_sigma_m: f64,
    /// The frame's time, UNIX epoch microseconds.
    pub time_usec: u64,
    /// The pose the frame was aligned with, degrees; height above ground, metres.
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub height_m: f64,
}

/// This component's heartbeat: an onboard controller, not an autopilot.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The fix as GPS_INPUT for GPS instance `gps_id`. No velocity is measured, so
/// the velocity fields are flagged as ignored; without a vehicle altitude the
/// altitude fields are too. `hdop`/`vdop` carry the 1σ accuracies in metres as
/// well: PX4 has read them as eph/epv, and a dimensionless DOP has no meaning
/// for a map match.
pub fn gps_input(fix: &OutgoingFix, gps_id: u8) -> MavMessage {
    let mut ignore = GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VEL_HORIZ
        | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VEL_VERT
        | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_SPEED_ACCURACY;
    if fix.alt_msl_m.is_none() {
        ignore |= GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_ALT
            | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VDOP
            | GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY;
    }
    let week = gps_week_time(fix.time_usec);
    MavMessage::GPS_INPUT(GPS_INPUT_DATA {
        time_usec: fix.time_usec,
        time_week_ms: week.map_or(0, |w| w.week_ms),
        time_week: week.map_or(0, |w| w.week),
        lat: degrees_e7(fix.lat_deg),
        lon: degrees_e7(fix.lon_deg),
        alt: fix.alt_msl_m.unwrap_or(0.0) as f32,
        hdop: fix.horiz_sigma_m as f32,
        vdop: fix.vert_sigma_m as f32,
        vn: 0.0,
        ve: 0.0,
        vd: 0.0,
        speed_accuracy: 0.0,
        horiz_accuracy: fix.horiz_sigma_m as f32,
        vert_accuracy: fix.vert_sigma_m as f32,
        ignore_flags: ignore,
        gps_id,
        fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
        satellites_visible: SATELLITES_PLACEHOLDER,
        yaw: 0,
    })
}

/// WGS84 degrees in the 1e-7 degree integers MAVLink uses (rounded to the
/// nearest, so the sent position is within 0.5e-7° of the fix).
pub fn degrees_e7(deg: f64) -> i32 {
    (deg * 1e7)
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

/// The fix as a pose in a local NED frame: position, the vehicle's angles and
/// the pose covariance both local-frame messages carry.
struct LocalPose {
    north: f32,
    east: f32,
    down: f32,
    /// The camera's pose back in the vehicle's angles (CameraMount::Body), radians.
    roll: f64,
    pitch: f64,
    yaw: f64,
    /// Upper triangle of the 6×6 covariance of (x, y, z, roll, pitch, yaw), row
    /// by row: σ² on x and y, σ_alt² on z, the echoed angles' variance.
    covariance: [f32; 21],
}

/// Where the diagonal of a 6×6 upper triangle stored row by row sits.
const DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];

/// The fix in the local NED frame whose origin is `origin` (lat, lon degrees;
/// the first fix sent): north and east on the WGS84 ellipsoid's local radii,
/// down as minus the height above ground.
fn local_pose(fix: &OutgoingFix, origin: (f64, f64)) -> LocalPose {
    let (north, east) = local_north_east(origin, (fix.lat_deg, fix.lon_deg));
    let h = (fix.horiz_sigma_m * fix.horiz_sigma_m) as f32;
    let v = (fix.vert_sigma_m * fix.vert_sigma_m) as f32;
    let a = ECHOED_ANGLE_VARIANCE_RAD2;
    let mut covariance = [0.0f32; 21];
    for (i, var) in DIAGONAL.into_iter().zip([h, h, v, a, a, a]) {
        covariance[i] = var;
    }
    LocalPose {
        north: north as f32,
        east: east as f32,
        down: -fix.height_m as f32,
        roll: (-fix.roll_deg).to_radians(),
        pitch: fix.pitch_deg.to_radians(),
        yaw: wrap_pi(fix.heading_deg.to_radians()),
        covariance,
    }
}

/// The fix as VISION_POSITION_ESTIMATE in the local NED frame whose origin is
/// `origin` (see [`local_pose`]); `usec` is the frame's time.
pub fn vision_position(fix: &OutgoingFix, origin: (f64, f64)) -> MavMessage {
    let p = local_pose(fix, origin);
    MavMessage::VISION_POSITION_ESTIMATE(VISION_POSITION_ESTIMATE_DATA {
        usec: fix.time_usec,
        x: p.north,
        y: p.east,
        z: p.down,
        roll: p.roll as f32,
        pitch: p.pitch as f32,
        yaw: p.yaw as f32,
        covariance: p.covariance,
        reset_counter: 0,
    })
}

/// The fix as ODOMETRY: the same pose and covariance as
/// [`vision_position`], in `MAV_FRAME_LOCAL_NED`, its attitude as a quaternion;
/// no velocity is measured, so the velocities and angular rates are NaN and the
/// velocity covariance is marked unknown (NaN first element), as the message
/// defines; the quality is 0 (unknown). `time_usec` is the frame's time.
pub fn odometry(fix: &OutgoingFix, origin: (f64, f64)) -> MavMessage {
    let p = local_pose(fix, origin);
    let mut velocity_covariance = [0.0f32; 21];
    velocity_covariance[0] = f32::NAN;
    MavMessage::ODOMETRY(ODOMETRY_DATA {
        time_usec: fix.time_usec,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        x: p.north,
        y: p.east,
        z: p.down,
        q: quaternion(p.roll, p.pitch, p.yaw),
        vx: f32::NAN,
        vy: f32::NAN,
        vz: f32::NAN,
        rollspeed: f32::NAN,
        pitchspeed: f32::NAN,
        yawspeed: f32::NAN,
        pose_covariance: p.covariance,
        velocity_covariance,
        reset_counter: 0,
        estimator_type: MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION,
        quality: 0,
    })
}

/// The rotation of intrinsic yaw, pitch, roll (z-y'-x'', the aerospace
/// convention MAVLink uses) as a unit quaternion (w, x, y, z).
pub fn quaternion(roll: f64, pitch: f64, yaw: f64) -> [f32; 4] {
    let (sr, cr) = (roll / 2.0).sin_cos();
    let (sp, cp) = (pitch / 2.0).sin_cos();
    let (sy, cy) = (yaw / 2.0).sin_cos();
    [
        (cr * cp * cy + sr * sp * sy) as f32,
        (sr * cp * cy - cr * sp * sy) as f32,
        (cr * sp * cy + sr * cp * sy) as f32,
        (cr * cp * sy - sr * sp * cy) as f32,
    ]
}

fn wrap_pi(a: f64) -> f64 {
    let t = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
    t - std::f64::consts::PI
}

/// North and east metres from `origin` to `p` (both lat, lon degrees) on the
/// WGS84 ellipsoid's meridian and prime-vertical radii at the origin: within a
/// centimetre over the few kilometres a flight covers.
pub fn local_north_east(origin: (f64, f64), p: (f64, f64)) -> (f64, f64) {
    const A: f64 = 6_378_137.0;
    const F: f64 = 1.0 / 298.257_223_563;
    let e2 = F * (2.0 - F);
    let lat0 = origin.0.to_radians();
    let s = lat0.sin();
    let w = (1.0 - e2 * s * s).sqrt();
    let meridian = A * (1.0 - e2) / (w * w * w);
    let prime = A / w;
    let north = (p.0 - origin.0).to_radians() * meridian;
    let east = (p.1 - origin.1).to_radians() * prime * lat0.cos();
    (north, east)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fix() -> OutgoingFix {
        OutgoingFix {
            lat_deg: 50.123_456_78,
            lon_deg: -20.000_000_04,
            alt_msl_m: None,
            horiz_sigma_m: 1.5,
            vert_sigma_m: 4.0,
            time_usec: 1_700_000_000_123_456,
            heading_deg: 350.0,
            pitch_deg: 2.0,
            roll_deg: -3.0,
            height_m: 100.0,
        }
    }

    #[test]
    fn gps_input_carries_the_fix_its_time_and_sigma() {
        let MavMessage::GPS_INPUT(g) = gps_input(&fix(), 0) else {
            panic!("not GPS_INPUT")
        };
        assert_eq!((g.lat, g.lon), (501_234_568, -200_000_000));
        assert_eq!(g.time_usec, 1_700_000_000_123_456);
        // 2023-11-14T22:13:20.123Z: GPS week 2288, Tuesday.
        assert_eq!(g.time_week, 2288);
        assert_eq!(g.time_week_ms, 2 * 86_400_000 + 80_000_123 + 18_000);
        assert_eq!((g.horiz_accuracy, g.vert_accuracy), (1.5, 4.0));
        assert!(g
            .ignore_flags
            .contains(GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_ALT));
        let with_alt = OutgoingFix {
            alt_msl_m: Some(312.5),
            ..fix()
        };
        let MavMessage::GPS_INPUT(g) = gps_input(&with_alt, 1) else {
            panic!("not GPS_INPUT")
        };
        assert_eq!((g.alt, g.gps_id), (312.5, 1));
        assert!(!g
            .ignore_flags
            .contains(GpsInputIgnoreFlags::GPS_INPUT_IGNORE_FLAG_ALT));
    }

    #[test]
    fn local_ned_is_metres_from_the_origin() {
        // 0.001° of latitude at 50° N is 111.2 m; of longitude 71.7 m.
        let (n, e) = local_north_east((50.0, 20.0), (50.001, 20.001));
        assert!(
            (n - 111.25).abs() < 0.05 && (e - 71.70).abs() < 0.05,
            "{n} {e}"
        );
        let MavMessage::VISION_POSITION_ESTIMATE(v) =
            vision_position(&fix(), (50.12345678, -20.00000004))
        else {
            panic!("not VISION_POSITION_ESTIMATE")
        };
        assert_eq!((v.x, v.y, v.z), (0.0, 0.0, -100.0));
        assert_eq!(
            (v.covariance[0], v.covariance[6], v.covariance[11]),
            (2.25, 2.25, 16.0)
        );
        assert!((v.yaw - (-10f32).to_radians()).abs() < 1e-6, "{}", v.yaw);
    }

    #[test]
    fn odometry_is_the_vision_pose_in_local_ned_with_unknown_velocity() {
        let f = OutgoingFix {
            lat_deg: 50.001,
            lon_deg: 20.001,
            ..fix()
        };
        let MavMessage::ODOMETRY(o) = odometry(&f, (50.0, 20.0)) else {
            panic!("not ODOMETRY")
        };
        let MavMessage::VISION_POSITION_ESTIMATE(v) = vision_position(&f, (50.0, 20.0)) else {
            panic!("not VISION_POSITION_ESTIMATE")
        };
        assert_eq!((o.x, o.y, o.z), (v.x, v.y, v.z));
        assert!((o.x - 111.25).abs() < 0.05 && (o.y - 71.70).abs() < 0.05);
        assert_eq!(o.pose_covariance, v.covariance);
        assert_eq!(o.time_usec, f.time_usec);
        assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
        assert!(o.vx.is_nan() && o.yawspeed.is_nan() && o.velocity_covariance[0].is_nan());
        // The quaternion turns the body x axis to the heading (350°) and is of unit length.
        let [w, x, y, z] = o.q.map(f64::from);
        assert!(((w * w + x * x + y * y + z * z) - 1.0).abs() < 1e-6);
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        let pitch = (2.0 * (w * y - z * x)).asin();
        let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
        assert!((yaw.to_degrees() + 10.0).abs() < 1e-4, "{yaw}");
        assert!((pitch.to_degrees() - 2.0).abs() < 1e-4, "{pitch}");
        assert!((roll.to_degrees() - 3.0).abs() < 1e-4, "{roll}");
    }
}
