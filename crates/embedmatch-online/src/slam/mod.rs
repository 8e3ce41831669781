//! The aerial SLAM loop of the paper's §2.1: a frame-to-frame [`LocalAlign`]
//! (visual odometry) carries the position from one image point to the next, and
//! Embed Match pulls each new point back onto the map whenever its fix is
//! confident. Odometry error alone grows with the distance flown; with accepted
//! fixes the global error stays bounded by Embed Match's own error e_em, for any
//! map size, as long as e_em + e_loc < e_max (paper eq. 1–8).
//!
//! - [`local`]: the [`LocalAlign`] trait and its result, [`Motion`].
//! - [`phase`]: [`PhaseCorrelation`], a LocalAlign for nadir frames rectified to
//!   north-up (the pose heading removes rotation before it runs).
//! - [`tracker`]: [`EmbedMatchSlam`], the loop and its map of image points.
//! - [`tum`], [`geojson`]: trajectory I/O for an external SLAM and for GIS.
//! - [`sequence`]: temporal evidence, fixes that agree with each other after
//!   odometry.
//! - [`stack`]: temporal evidence, the mean of recent frames' MEA surfaces laid
//!   over each other by the odometry.
//! - [`metrics`]: global error along a trajectory against the truth.
//! - [`report`]: a flight's per-point CSV and its summary.

pub mod calibration;
pub mod camera_frames;
mod fft2d;
pub mod geojson;
pub mod local;
pub mod metrics;
pub mod phase;
pub mod report;
pub mod sequence;
pub mod stack;
pub mod tracker;
pub mod tum;

pub use camera_frames::{AlignerMatcher, PoseFrame};
pub use geojson::{write_geojson, GeoJsonOptions};
pub use local::{LocalAlign, LocalAlignError, Motion, RectifiedFrame, WithPoseError};
pub use metrics::{ErrorBin, TrajectoryErrors};
pub use phase::{PhaseCorrelation, PhaseCorrelationConfig};
pub use report::{write_flight_csv, FlightReport, FlightSummary};
pub use sequence::SequenceRule;
pub use stack::StackRule;
pub use tracker::{
    EmbedMatchSlam, EmbedMatcher, FixOutcome, FixSummary, ImagePoint, SlamConfig, SlamError,
};
pub use tum::{read_tum, write_tum, TrajectoryError, TumPose};
