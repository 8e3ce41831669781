//! The drone camera: intrinsics, pose, ground footprint and sample distance, and
//! the two warps between a camera frame and a north-up map view.
//!
//! - [`render_frame`]: what a camera at a pose sees of a north-up map raster (the
//!   flight simulator makes drone frames with it).
//! - [`rectify`]: a frame warped back to north-up nadir at a chosen GSD, with a
//!   validity mask, so that its windows are W×W metres like the field's
//!   (DESIGN.md §2, "Coordinates").
//!
//! Both warps go through the ground-plane homography of [`Camera`]; radial
//! distortion is applied on top of it in normalised image coordinates.

pub mod exif;
mod intrinsics;
mod model;
mod pose;
mod raster;
mod rectify;
mod render;

use crate::numfmt::Shown;
pub use intrinsics::Intrinsics;
pub use model::{Camera, Homography, MIN_RAY_DEPRESSION_DEG};
pub use pose::{Pose, MAX_TILT_DEG};
pub use raster::MapRaster;
pub use rectify::{rectify, FrameWindows, Rectified, RectifyOptions, DEFAULT_MAX_RECTIFIED_PIXELS};
pub use render::{
    render_frame, RenderedFrame, Supersample, MAX_AUTO_SUPERSAMPLE, MAX_FRAME_PIXELS,
};

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("altitude above ground must be positive, got {0} m")]
    NonPositiveAltitude(f64),
    #[error("horizontal field of view must be in (0°, 180°), got {0}°")]
    FovOutOfRange(f64),
    #[error("{0} is not a finite number")]
    NotFinite(&'static str),
    #[error("{axis} of {deg}° is beyond the ±{max_deg}° a down-facing camera allows")]
    TiltOutOfRange {
        axis: &'static str,
        deg: f64,
        max_deg: f64,
    },
    #[error(
        "tilt (pitch {pitch_deg}°, roll {roll_deg}°) brings the horizon into view: an image ray \
         points {depression_deg:.1}° below the horizon, at least {min_deg}° is needed"
    )]
    HorizonInView {
        pitch_deg: f64,
        roll_deg: f64,
        depression_deg: f64,
        min_deg: f64,
    },
    #[error("image size {width}×{height} has no pixels")]
    EmptyImage { width: u32, height: u32 },
    #[error("invalid camera intrinsics: {0}")]
    InvalidIntrinsics(String),
    #[error("ground sample distance must be positive, got {0} m/px")]
    InvalidGsd(f64),
    #[error("supersampling factor must be at least 1")]
    InvalidSupersample,
    #[error("frame is {frame_width}×{frame_height} px but the camera is {width}×{height} px")]
    FrameSizeMismatch {
        frame_width: u32,
        frame_height: u32,
        width: u32,
        height: u32,
    },
    #[error("output image would be {}×{} px, more than the {max_pixels} px allowed", Shown(*.width), Shown(*.height))]
    OutputTooLarge {
        width: f64,
        height: f64,
        max_pixels: u64,
    },
    /// The rectified ground footprint rounds to no pixel at the working GSD (or
    /// is not finite): the frame covers less ground than one output pixel.
    #[error("output image would be {}×{} px: the frame covers less than one pixel of ground at this GSD", Shown(*.width), Shown(*.height))]
    OutputEmpty { width: f64, height: f64 },
    #[error("invalid windows: {0}")]
    InvalidWindows(String),
}
