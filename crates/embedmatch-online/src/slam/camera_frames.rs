//! Camera frames in the EmbedMatch loop: each frame with the pose its sensors
//! reported, rectified once north-up for the odometry, and Embed Match through
//! the flight-time [`Aligner`] (the same rectify → embed → align path as
//! `embedmatch align`).
//!
//! This is what a flight over real imagery needs; `embedmatch fly` feeds it
//! simulated frames.

use super::local::RectifiedFrame;
use super::tracker::EmbedMatcher;
use crate::{AlignRequest, Aligner, FrameInput, Lens, OnlineError, StageTimings};
use embedmatch_core::align::{AlignError, Fix, Method, Prior};
use embedmatch_core::camera::{
    rectify, Camera, CameraError, Intrinsics, Pose, Rectified, RectifyOptions,
};
use embedmatch_embed::NorthUpImage;

/// A frame with its reported pose (the position in it is ignored: the loop
/// supplies the prior) and its north-up rectification.
pub struct PoseFrame {
    pub input: FrameInput,
    pub reported: Pose,
    pub rectified: Rectified,
}

impl PoseFrame {
    /// Rectifies `input` with the reported pose at `gsd_m` (the aligner's
    /// [`Aligner::rectify_gsd_m`], so odometry and Embed Match see one scale), or
    /// at the frame's own nadir GSD.
    pub fn new(
        input: FrameInput,
        reported: Pose,
        intrinsics: Intrinsics,
        gsd_m: Option<f64>,
    ) -> Result<Self, CameraError> {
        let camera = Camera::new(intrinsics, reported)?;
        let options =
            RectifyOptions::at_gsd(gsd_m.unwrap_or_else(|| camera.gsd_at_principal_point_m()));
        let rectified = rectify(&input.rgb, input.valid.as_ref(), &camera, &options)?;
        Ok(Self {
            input,
            reported,
            rectified,
        })
    }
}

impl RectifiedFrame for PoseFrame {
    fn rectified(&self) -> &NorthUpImage {
        &self.rectified.image
    }

    fn camera_px(&self) -> [f64; 2] {
        self.rectified.nadir_px
    }
}

/// Embed Match of [`PoseFrame`]s with an [`Aligner`]. A frame off the field or
/// without a whole window is a point without a fix; any other error stops the
/// loop and is kept in [`AlignerMatcher::fatal`] with its full detail.
pub struct AlignerMatcher<'a> {
    aligner: &'a Aligner,
    lens: Lens,
    method: Method,
    /// Stage timings of every search, in order (a frame searched again over a
    /// wider disk, its fix on the rim of the first, has two).
    pub timings: Vec<StageTimings>,
    pub fatal: Option<OnlineError>,
}

impl<'a> AlignerMatcher<'a> {
    pub fn new(aligner: &'a Aligner, lens: Lens, method: Method) -> Self {
        Self {
            aligner,
            lens,
            method,
            timings: Vec::new(),
            fatal: None,
        }
    }
}

impl EmbedMatcher<PoseFrame> for AlignerMatcher<'_> {
    fn embed_match(&mut self, frame: &PoseFrame, prior: Prior) -> Result<Fix, AlignError> {
        let req = AlignRequest::at_pose(
            self.lens,
            prior.position,
            &frame.reported,
            prior.emax_m,
            self.method,
        );
        match self.aligner.align_frame(&frame.input, &req) {
            Ok(fix) => {
                self.timings.push(fix.timings);
                Ok(fix.fix)
            }
            Err(OnlineError::NoCoverage { x, y, .. }) => Err(AlignError::NoCoverage { x, y }),
            Err(OnlineError::Align(e)) => Err(e),
            Err(OnlineError::InvalidRequest(_)) => Err(AlignError::EmptyFrame),
            Err(other) => {
                let msg = other.to_string();
                self.fatal = Some(other);
                Err(AlignError::InvalidConfig(msg))
            }
        }
    }
}
