//! The JSON-lines stream with a MAVLink link beside it: each request is answered
//! exactly as by `--stream` ([`crate::stream`], the same parser and aligner),
//! with what the vehicle last said filling what the request leaves out; an
//! accepted fix then goes to the vehicle, and the response line gains a
//! `mavlink` object saying what was sent, with which pose, and how long it took.
//! A refused fix or an error line sends nothing.

use super::link::Link;
use super::outgoing::{gps_input, odometry, vision_position, OutgoingFix};
use super::vehicle::{CameraMount, VehiclePose};
use crate::aligner::Aligner;
use crate::request::{AlignRequest, RequestParts};
use crate::stream::{answer_request, for_each_request, StreamIoError, StreamSummary};
use crate::FixReport;
use serde_json::json;
use std::io::{BufRead, Write};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Default 1σ horizontal accuracy of a fix: the loop's fix σ
/// ([`crate::slam::tracker::DEFAULT_FIX_SIGMA_M`]), which its fusion is tuned
/// with.
pub const DEFAULT_HORIZ_SIGMA_M: f64 = crate::slam::tracker::DEFAULT_FIX_SIGMA_M;
/// Default 1σ of the altitude sent: the altitude is the vehicle's own, echoed so
/// that a receiver that does not honour the ignore flags sees a sane value; a
/// wide σ keeps an EKF that fuses it anyway from trusting it.
pub const DEFAULT_VERT_SIGMA_M: f64 = 10.0;

/// How fixes are reported to the vehicle.
#[derive(Clone, Debug)]
pub struct SessionSettings {
    /// 1σ horizontal accuracy of an accepted fix, metres.
    pub horiz_sigma_m: f64,
    /// 1σ of the altitude sent (the vehicle's own, echoed), metres.
    pub vert_sigma_m: f64,
    /// GPS instance the fixes are for (GPS_INPUT `gps_id`).
    pub gps_id: u8,
    /// Also send the fix in the local NED frame of the first fix sent, as this
    /// message (None: GPS_INPUT only).
    pub local: Option<LocalMessage>,
    pub mount: CameraMount,
}

/// The message that carries a fix in the local NED frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LocalMessage {
    VisionPositionEstimate,
    Odometry,
}

/// Fixes sent over a whole stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SessionSummary {
    pub stream: StreamSummary,
    /// Accepted fixes sent.
    pub sent: usize,
    /// Accepted fixes that could not be sent (nobody to send to, an I/O error,
    /// a field without WGS84).
    pub unsent: usize,
}

/// Answers every request line of `input` on `output`, sending accepted fixes on
/// `link`. Only an I/O error on `output` (or reading `input`) stops it.
pub fn run_mavlink_stream<R: BufRead, W: Write>(
    aligner: &Aligner,
    input: R,
    output: W,
    defaults: &RequestParts,
    link: &Link,
    settings: &SessionSettings,
) -> Result<SessionSummary, StreamIoError> {
    let mut sent = 0;
    let mut unsent = 0;
    let mut origin: Option<(f64, f64)> = None;
    let stream = for_each_request(input, output, |line| {
        let taken_up = Instant::now();
        let arrival_usec = unix_usec_now();
        let pose = link.vehicle().pose_at(taken_up, settings.mount);
        let merged = pose.parts().or(defaults);
        let answered = answer_request(aligner, line, &merged);
        let mut response = answered.to_json();
        let Ok((report, request)) = &answered.outcome else {
            return response;
        };
        let (time_usec, time_source) = match answered.time_usec {
            Some(t) => (t, "request"),
            None => (arrival_usec, "received"),
        };
        let aligned = Instant::now();
        let outcome = if report.confidence.accepted {
            send_fix(
                link,
                settings,
                report,
                request,
                &pose,
                time_usec,
                &mut origin,
            )
        } else {
            Ok(Vec::new())
        };
        let done = Instant::now();
        let ms = |a: Instant, b: Instant| b.duration_since(a).as_secs_f64() * 1e3;
        let mut info = json!({
            "time_usec": time_usec,
            "time_source": time_source,
            "pose": {
                "heading_deg": request.heading_deg,
                "pitch_deg": request.pitch_deg,
                "roll_deg": request.roll_deg,
                "altitude_m": request.altitude_m,
            },
            "vehicle": pose,
            "horiz_accuracy_m": settings.horiz_sigma_m,
            "vert_accuracy_m": settings.vert_sigma_m,
        });
        match outcome {
            Ok(names) => {
                if !names.is_empty() {
                    sent += 1;
                    info["latency_ms"] = json!(ms(taken_up, done));
                    info["send_ms"] = json!(ms(aligned, done));
                }
                info["sent"] = json!(names);
            }
            Err(why) => {
                unsent += 1;
                info["sent"] = json!([]);
                info["send_error"] = json!(why);
            }
        }
        if let Some(obj) = response.as_object_mut() {
            obj.insert("mavlink".into(), info);
        }
        response
    })?;
    Ok(SessionSummary {
        stream,
        sent,
        unsent,
    })
}

/// Sends an accepted fix; the names of the messages sent, or why none was.
fn send_fix(
    link: &Link,
    settings: &SessionSettings,
    report: &FixReport,
    request: &AlignRequest,
    pose: &VehiclePose,
    time_usec: u64,
    origin: &mut Option<(f64, f64)>,
) -> Result<Vec<&'static str>, String> {
    let (Some(lat), Some(lon)) = (report.lat, report.lon) else {
        return Err("the field is in local metres: there is no WGS84 position to send".into());
    };
    let fix = OutgoingFix {
        lat_deg: lat,
        lon_deg: lon,
        alt_msl_m: pose.alt_msl_m,
        horiz_sigma_m: settings.horiz_sigma_m,
        vert_sigma_m: settings.vert_sigma_m,
        time_usec,
        heading_deg: request.heading_deg,
        pitch_deg: request.pitch_deg,
        roll_deg: request.roll_deg,
        height_m: request.altitude_m,
    };
    let mut messages = vec![("GPS_INPUT", gps_input(&fix, settings.gps_id))];
    if let Some(local) = settings.local {
        let o = *origin.get_or_insert((lat, lon));
        messages.push(match local {
            LocalMessage::VisionPositionEstimate => {
                ("VISION_POSITION_ESTIMATE", vision_position(&fix, o))
            }
            LocalMessage::Odometry => ("ODOMETRY", odometry(&fix, o)),
        });
    }
    let mut names = Vec::new();
    for (name, msg) in &messages {
        match link.send(msg) {
            Ok(true) => names.push(*name),
            Ok(false) => return Err("no vehicle heard yet: nowhere to send to".into()),
            Err(e) => return Err(format!("cannot send {name}: {e}")),
        }
    }
    Ok(names)
}

fn unix_usec_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
}
