//! Fixes to the autopilot over MAVLink 2: `embedmatch align --stream --mavlink
//! ENDPOINT`. The stream is the same ([`crate::stream`]); beside it this module
//! keeps a link to the vehicle that
//!
//! - sends a HEARTBEAT at 1 Hz as an onboard controller with its own component
//!   id ([`link`]);
//! - reads the vehicle's ATTITUDE, GLOBAL_POSITION_INT and ALTITUDE, and lets a
//!   request take its heading, pitch, roll, height and prior from them when it
//!   does not give them itself ([`vehicle`]);
//! - sends each accepted fix as GPS_INPUT, and optionally as
//!   VISION_POSITION_ESTIMATE or ODOMETRY in a local NED frame, stamped with the
//!   frame's time ([`outgoing`]).
//!
//! The transports (UDP out/in, serial) are ours ([`transport`]); the mavlink
//! crate frames and checks the messages.

pub mod endpoint;
pub mod gps_time;
pub mod link;
pub mod outgoing;
mod serial;
pub mod session;
mod transport;
pub mod vehicle;

pub use endpoint::Endpoint;
pub use link::{Identity, Link, LinkCounts};
pub use session::{run_mavlink_stream, LocalMessage, SessionSettings, SessionSummary};
pub use vehicle::{CameraMount, VehiclePose, VehicleState, MAX_STATE_AGE};

/// Why a link could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum MavlinkError {
    #[error("MAVLink endpoint {endpoint:?}: {what}")]
    Endpoint { endpoint: String, what: String },
    #[error("MAVLink endpoint {endpoint:?}: {what}")]
    Open { endpoint: String, what: String },
}
