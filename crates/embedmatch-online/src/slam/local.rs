//! Frame-to-frame alignment: how far the camera moved between two consecutive
//! image points, and how sure that is. The SLAM loop widens its search radius by
//! this error, so an honest error estimate matters as much as the motion itself.

use embedmatch_core::geom::Point;
use embedmatch_embed::NorthUpImage;
use serde::{Deserialize, Serialize};

/// Motion of the camera centre from the previous image point to the current one.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Displacement in metres, x east, y north.
    pub delta: Point,
    /// One-sigma error of `delta` per axis, metres.
    pub sigma_m: f64,
    /// Method-specific strength of the match (phase correlation: peak-to-sidelobe
    /// ratio); larger is better.
    pub quality: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum LocalAlignError {
    #[error("frames have different ground sample distances ({a} m/px and {b} m/px); rectify both to one GSD")]
    GsdMismatch { a: f64, b: f64 },
    #[error("{which} frame: {problem}")]
    BadFrame {
        which: &'static str,
        problem: String,
    },
    #[error("frames overlap too little: {share:.0} % of the correlation window is imaged in both (need {need:.0} %)")]
    TooLittleOverlap { share: f64, need: f64 },
    #[error("no clear correlation peak (peak-to-sidelobe ratio {psr:.1}, need {need:.1})")]
    Ambiguous {
        psr: f64,
        need: f64,
        /// The motion the weak peak measures, where it is strong enough to be a
        /// candidate and was measured on enough common ground: too uncertain on
        /// its own, but a loop may take it where it agrees closely with the
        /// motion before it (a steady flight changes its step little).
        weak: Option<Motion>,
    },
    #[error("correlation peak at {shift_px:.0} px is beyond the {max_px:.0} px a reliable shift may have")]
    ShiftTooLarge { shift_px: f64, max_px: f64 },
    #[error("invalid local-align setting: {0}")]
    InvalidConfig(String),
    /// An implementation's own failure, kept whole.
    #[error(transparent)]
    Other(Box<dyn std::error::Error + Send + Sync>),
}

impl LocalAlignError {
    /// Whether the next pair of frames may succeed where this one failed (a
    /// featureless or fast-moving stretch), as opposed to a setting or input that
    /// will fail every time.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            LocalAlignError::TooLittleOverlap { .. }
                | LocalAlignError::Ambiguous { .. }
                | LocalAlignError::ShiftTooLarge { .. }
                | LocalAlignError::Other(_)
        )
    }
}

/// The SLAM's own frame-to-frame alignment (paper: LocalAlign(i, j)).
///
/// Generic over the frame type so that the same loop runs on rectified images
/// ([`super::PhaseCorrelation`]), on an external SLAM's poses, or on simulated
/// odometry in tests.
pub trait LocalAlign<F: ?Sized> {
    fn relative_motion(&mut self, previous: &F, current: &F) -> Result<Motion, LocalAlignError>;

    /// The longest step (metres) this method measures between frames like
    /// `frame`, where it knows one. A loop that has no earlier step to assume
    /// when the first one is lost knows no more than that the drone moved less
    /// than about this far. `None` by default.
    fn reach_m(&self, _frame: &F) -> Option<f64> {
        None
    }
}

/// A LocalAlign whose frames were rectified with a pose that is itself uncertain:
/// a compass error of δ rad turns the measured motion by δ and a barometric
/// error of ε scales it by 1 + ε, neither of which the image pair can reveal. The
/// motion's σ grows by `relative_sigma` × its length to say so.
pub struct WithPoseError<L> {
    pub inner: L,
    /// σ of the relative motion error from the pose (e.g. heading σ in radians
    /// plus the relative altitude σ).
    pub relative_sigma: f64,
}

impl<F: ?Sized, L: LocalAlign<F>> LocalAlign<F> for WithPoseError<L> {
    fn relative_motion(&mut self, previous: &F, current: &F) -> Result<Motion, LocalAlignError> {
        let mut m = self.inner.relative_motion(previous, current)?;
        m.sigma_m += self.relative_sigma * m.delta.norm();
        Ok(m)
    }

    fn reach_m(&self, frame: &F) -> Option<f64> {
        self.inner.reach_m(frame)
    }
}

/// A frame that carries its north-up rectified image (rotation removed with the
/// pose heading, scaled to a known GSD).
pub trait RectifiedFrame {
    fn rectified(&self) -> &NorthUpImage;

    /// Continuous pixel coordinates (edges at integers, x right, y down) of the
    /// point below the camera: the position the motion is measured between.
    /// By default the image centre.
    fn camera_px(&self) -> [f64; 2] {
        let img = self.rectified();
        [img.rgb.width() as f64 / 2.0, img.rgb.height() as f64 / 2.0]
    }
}

impl RectifiedFrame for NorthUpImage {
    fn rectified(&self) -> &NorthUpImage {
        self
    }
}

/// A frame from the camera module: its nadir point need not be the image centre
/// (a bounding-box rectification of a tilted frame).
impl RectifiedFrame for embedmatch_core::camera::Rectified {
    fn rectified(&self) -> &NorthUpImage {
        &self.image
    }

    fn camera_px(&self) -> [f64; 2] {
        self.nadir_px
    }
}
