//! The EmbedMatch SLAM loop (paper §2.1): LocalAlign from the previous image
//! point, then Embed Match from that estimate inside a radius e_max that covers
//! the error accumulated since the last accepted fix.
//!
//! The loop keeps two chains over the same frames: odometry alone (dead
//! reckoning from the start) and the globally aligned estimate. A fix replaces the
//! estimate only when its confidence accepts it; a rejected fix leaves the
//! odometry estimate in place and the next search radius grows by the odometry's
//! error, so the loop can recover after a stretch the map cannot resolve (uniform
//! fields, snow) instead of being pulled onto a wrong peak.

use super::calibration::OdometryCalibration;
use super::local::{LocalAlign, LocalAlignError, Motion};
use super::sequence::{FixSequence, SequenceRule};
use super::stack::{StackRule, StackedPeak, SurfaceStack};
use embedmatch_core::align::{AlignError, Fix, Prior};
use embedmatch_core::geom::Point;
use serde::{Deserialize, Serialize};

/// Error radius (metres) assigned to an accepted fix: the paper's e_em. The
/// synthetic benchmarks put 95 % of accepted `search` fixes within 2 m.
pub const DEFAULT_FIX_ERROR_M: f64 = 2.0;
/// σ (metres) of an accepted fix's error when fixes are fused with odometry: the
/// dense embedder's cross-season fixes have a median error of about 1.3 m
/// (`embedmatch fly` on the procedural scene), i.e. σ ≈ 1 m per axis.
pub const DEFAULT_FIX_SIGMA_M: f64 = 1.0;
/// Each odometry step widens the error radius by this many of its σ: VO errors
/// are correlated from frame to frame (scale and heading bias), so they are added
/// linearly rather than in quadrature.
pub const DEFAULT_SIGMA_MULTIPLIER: f64 = 3.0;
/// Smallest search radius, about twice the window side (16 m by default). The
/// confidence's z-score compares the peak with the surface of the whole disk; on
/// a disk not much wider than the MEA hill the hill dominates that surface and
/// even a clear, correct fix scores low. Measured on the synthetic flight of
/// tests/slam_loop.rs (16 m windows, fixes within 0.3 m, margins ≈ 0.3): z ≈ 2.7
/// at e_max 20 m, 3.3 at 26 m, under the acceptance bar of 3 at the former.
pub const DEFAULT_MIN_EMAX_M: f64 = 32.0;
/// Largest search radius: past it the disk holds so many look-alike places that
/// a fix is more likely wrong than right, and the scan's cost keeps growing.
pub const DEFAULT_MAX_EMAX_M: f64 = 80.0;
/// A fused fix farther from the prediction than this many combined σ is refused.
/// The prediction's σ adds the steps' σ linearly, an upper bound for errors
/// that are correlated from step to step, so right fixes lie well inside it:
/// over 162 flights (the tuning sets and the held-out sets up to scenes
/// 131–133 of docs/RESULTS.md, with the 4σ gate) 10 096
/// fused fixes within 5 m of the truth had a median of 0.27 and 14 beyond 3
/// combined σ, half of them the first right fix after a look-alike was fused.
/// The look-alike places 20–41 m off that the loop fused lay at 2.9–4.0σ. At
/// 3σ instead of 4σ, with a doubted step's σ raised to keep a reversal inside
/// the gate ([`DOUBTED_SIGMA_FRACTION`]), 8 of 180 flights improved (41.5 →
/// 13.6 m at most), none got worse, and the wrong fixes fused on the 144
/// held-out ones fell from 21 to 12. The e_max disk's radius is also about 3σ,
/// so a fused fix that the second search of a fix on the rim finds past it
/// ([`RIM_RESEARCH_GROWTH`]) is refused by the gate and followed only through
/// the sequence rule.
pub const INNOVATION_GATE_SIGMAS: f64 = 3.0;
/// A measured step may differ from the previous one by at most this many times
/// the previous step's length plus [`MOTION_GATE_FLOOR_M`] (a reversal at
/// constant speed differs by twice the step).
pub const MOTION_GATE_STEPS: f64 = 2.0;
pub const MOTION_GATE_FLOOR_M: f64 = 3.0;
/// A measured step's length may differ from the median of the last
/// [`MOTION_GATE_LENGTH_STEPS`] good steps by at most this share of it plus
/// [`MOTION_GATE_FLOOR_M`]: frames come at a steady spacing, and a turn changes
/// the direction of a step, not its length. On a procedural lawnmower flight (scene 52) a
/// wrong correlation peak at a turn gave a 7 m step after 20 m ones, which the
/// direction gate let through (its change, 26 m, is what a right-angle turn
/// gives) and dead reckoning then repeated for 25 frames. The median, not the
/// previous step: one wrong step that slips through must not make the right
/// ones after it look wrong.
pub const MOTION_GATE_LENGTH_CHANGE: f64 = 0.3;
pub const MOTION_GATE_LENGTH_STEPS: usize = 5;
/// A weak correlation peak (below the PSR bar, [`LocalAlignError::Ambiguous`]) is
/// taken as the step only where it differs from the previous good step by at
/// most this share of that step's length plus [`WEAK_STEP_GATE_FLOOR_M`] (0.8: a
/// turn of about 47° at the same speed) and passes the motion gates. Weak peaks
/// are right where the ground changes under a turn and wrong over featureless
/// or repeated ground: on a tuning flight (scene 61, seed 21) two of four were
/// within 0.8 m of the truth on turns of 22° and 33°, where repeating the
/// previous step is 7–11 m off, and the two wrong ones were a 52 m step and a
/// reversal, which the gate refuses. A wrong peak inside the gate is at most the
/// gate off, so the step's σ is at least a third of it.
pub const WEAK_STEP_GATE_SHARE: f64 = 0.8;
pub const WEAK_STEP_GATE_FLOOR_M: f64 = 2.0;
/// A measured step that turns back by more than 90° from the previous good one
/// passes the gates (a drone may turn back) but gets the σ of a doubted step
/// ([`DOUBTED_SIGMA_FRACTION`]; before the 3σ gate, a lost step's): a
/// wrong correlation peak over repeated ground often measures the step
/// reversed, 40 m from the truth on a 20 m step, and with its own σ (a few
/// decimetres) the next search disk and the innovation gate exclude the truth.
/// On the tuning flights (scenes 51–53, 61–63) it made no flight worse and
/// brought the lawnmower flights' median maximum from 29.9 to 19.6 m (measured
/// with that σ, half the step, and the 4σ gate of the time).
pub const DOUBTED_TURN_COS: f64 = 0.0;
/// σ of a doubted step ([`DOUBTED_TURN_COS`]) as a share of its length: a step
/// measured reversed where the drone went on lies two steps from the truth,
/// which this σ keeps inside the innovation gate.
pub const DOUBTED_SIGMA_FRACTION: f64 = 2.0 / INNOVATION_GATE_SIGMAS;
/// A fix on the rim of its e_max disk says the truth may lie outside it: the
/// loop searches once more from the same prior over a disk this many times as
/// wide (at most the largest e_max). A lost step assumes the previous one again
/// (turning on along a curve, [`LOST_TURN_MAX_DEG`]) with σ half its length, so
/// the disk covers about 1.5 steps of error, and where the drone turned back
/// the truth is two steps away. On the held-out flights
/// before this rule the frame of largest error was, on most failing flights, a
/// right fix (within 1–4 m of the truth, margin up to 0.17) refused on the rim
/// of a disk 32–45 m wide with the truth 32–45 m from the prediction.
pub const RIM_RESEARCH_GROWTH: f64 = 1.5;
/// A confident fix that the innovation gate refuses, but that lies within this
/// share of the previous good step's length (the motion gates' reference) plus [`REPEATED_STEP_FLOOR_M`] of
/// where repeating that step would have put the drone, says the measured step
/// was wrong: the loop takes the repeated step instead and fuses the fix. A
/// wrong correlation peak that passes the motion gates (a turn of the right
/// size in the wrong direction) otherwise keeps its own σ of a few decimetres,
/// and every right fix after it is refused until the sequence rule gathers
/// three. On the tuning flights, the confident fixes the gate refused after
/// such steps lay 0.1–4.2 m from the repeated step (5 of 6; the sixth was a
/// look-alike 32 m from it).
pub const REPEATED_STEP_SHARE: f64 = 0.3;
pub const REPEATED_STEP_FLOOR_M: f64 = 2.0;
/// When LocalAlign fails, the loop assumes the previous motion again (turning
/// on along a curve, [`LOST_TURN_MAX_DEG`]) with this σ as a share of its
/// length (we know the drone moved, not exactly how).
pub const LOST_SIGMA_FRACTION: f64 = 0.5;
/// σ (metres) of a step when LocalAlign fails and no earlier motion is known.
pub const LOST_SIGMA_FLOOR_M: f64 = 1.0;
/// A lost step goes on turning as the last two good steps turned, where they
/// turned by at most this many degrees: a drone on a curve keeps its turn rate
/// for a step, and a corner (a lawnmower's turns 45–90° in one step) is followed
/// by a straight line. LocalAlign loses steps mostly where the path turns and
/// the ground changes under it. On the tuning flights (scenes 51–53 and 61–63,
/// the true steps around each step the loop lost) repeating the previous step
/// was more than 5 m off on 5 of 13 lost steps on curves, extrapolating the turn
/// on 2 (at a bound of 30–60°: the same; 15–25°: 3); on the 41 lost steps of the
/// lawnmower flights both were exact, and a bound of 45° or more put 2 of them
/// 15 m off after a corner.
pub const LOST_TURN_MAX_DEG: f64 = 30.0;
/// A run of lost steps goes on turning for at most this many steps (at most
/// 90° in all): a curve does not go on for ever, and past a right angle the
/// turn says nothing of where the drone went.
pub const LOST_TURN_MAX_STEPS: usize = 3;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlamConfig {
    pub start: Point,
    /// How far the start may be from the truth, metres.
    pub start_error_m: f64,
    pub fix_error_m: f64,
    pub sigma_multiplier: f64,
    pub min_emax_m: f64,
    pub max_emax_m: f64,
    /// Run Embed Match on every n-th image point (1: every one).
    pub match_every: usize,
    /// `None`: an accepted fix replaces the estimate (the paper). `Some(σ)`: it is
    /// fused with the odometry prediction, each weighted by the inverse of its
    /// variance, so a fix's own scatter is averaged down along the track instead
    /// of being copied into it.
    pub fix_sigma_m: Option<f64>,
    /// Estimate the odometry's rotation and scale bias from pairs of accepted
    /// fixes and remove it from later steps ([`super::calibration`]).
    pub calibrate_odometry: bool,
    /// Treat an odometry step no turn at that speed can explain as lost.
    pub gate_odometry: bool,
    /// Also accept fixes the single-frame confidence refuses once enough recent
    /// fixes agree with them after odometry ([`super::sequence`]); `None`: one
    /// frame's confidence alone decides (the paper).
    #[serde(default)]
    pub sequence: Option<SequenceRule>,
    /// Search once more over a wider disk when a fix lies on the rim of its
    /// e_max disk ([`RIM_RESEARCH_GROWTH`]); off in the paper's loop. A config
    /// written before this setting existed reads it as on, the loop's default.
    #[serde(default = "yes")]
    pub widen_on_rim: bool,
    /// Also accept a fix the frame's rule refuses where the mean of the recent
    /// frames' surfaces, laid over each other by the odometry, has a clear
    /// peak at it ([`super::stack`]). A config written before this setting
    /// existed reads it as on, the loop's default.
    #[serde(default = "default_stack")]
    pub stack: Option<StackRule>,
}

fn yes() -> bool {
    true
}

fn default_stack() -> Option<StackRule> {
    Some(StackRule::default())
}

impl SlamConfig {
    pub fn new(start: Point, start_error_m: f64) -> Self {
        Self {
            start,
            start_error_m,
            fix_error_m: DEFAULT_FIX_ERROR_M,
            sigma_multiplier: DEFAULT_SIGMA_MULTIPLIER,
            min_emax_m: DEFAULT_MIN_EMAX_M,
            max_emax_m: DEFAULT_MAX_EMAX_M,
            match_every: 1,
            fix_sigma_m: Some(DEFAULT_FIX_SIGMA_M),
            calibrate_odometry: true,
            gate_odometry: true,
            sequence: Some(SequenceRule::default()),
            widen_on_rim: true,
            stack: default_stack(),
        }
    }

    pub fn validate(&self) -> Result<(), SlamError> {
        let bad = |s: &str| Err(SlamError::InvalidConfig(s.to_string()));
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !self.start.is_finite() {
            return bad("start position is not finite");
        }
        if !nonneg(self.start_error_m) {
            return bad("start error must be a non-negative number of metres");
        }
        if !nonneg(self.fix_error_m) {
            return bad("fix error must be a non-negative number of metres");
        }
        if !(self.sigma_multiplier.is_finite() && self.sigma_multiplier > 0.0) {
            return bad("sigma multiplier must be positive");
        }
        if !(self.min_emax_m.is_finite() && self.min_emax_m > 0.0) {
            return bad("minimum e_max must be a positive number of metres");
        }
        if !(self.max_emax_m.is_finite() && self.max_emax_m >= self.min_emax_m) {
            return bad("maximum e_max must be at least the minimum e_max");
        }
        if self
            .fix_sigma_m
            .is_some_and(|s| !(s.is_finite() && s > 0.0))
        {
            return bad("fix σ must be a positive number of metres");
        }
        if self.match_every == 0 {
            return bad("match_every must be at least 1");
        }
        if let Some(rule) = &self.sequence {
            rule.validate().map_err(SlamError::InvalidConfig)?;
        }
        if let Some(rule) = &self.stack {
            rule.validate().map_err(SlamError::InvalidConfig)?;
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SlamError {
    #[error("invalid SLAM setting: {0}")]
    InvalidConfig(String),
    #[error("local alignment of image point {index}: {source}")]
    LocalAlign {
        index: usize,
        #[source]
        source: LocalAlignError,
    },
    #[error("Embed Match at image point {index}: {source}")]
    Align {
        index: usize,
        #[source]
        source: AlignError,
    },
}

/// What a fix said, kept with its image point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FixSummary {
    pub position: Point,
    pub score: f64,
    pub margin: f64,
    pub z: f64,
    pub on_rim: bool,
    /// MEA evaluations, optimiser plus confidence.
    pub evaluations: usize,
    /// How many recent fixes, this one included, agreed with it after odometry
    /// ([`super::sequence`]); `None` where the sequence rule did not look at it.
    #[serde(default)]
    pub agreeing: Option<usize>,
    /// Accepted on the agreement of recent fixes, not on this frame's confidence.
    #[serde(default)]
    pub by_sequence: bool,
    /// This frame's own acceptance rule accepted the fix (the loop may still
    /// refuse it as too far from the prediction).
    #[serde(default)]
    pub confident: bool,
    /// Share of the windows that voted for the fix, where counted.
    #[serde(default)]
    pub votes: Option<f64>,
    /// Why the frame's own rule refused the fix, one reason each.
    #[serde(default)]
    pub refused: Vec<String>,
    /// The peak of the mean of the recent surfaces ([`super::stack`]), where
    /// earlier surfaces could be laid over this one.
    #[serde(default)]
    pub stacked: Option<StackedPeak>,
    /// Accepted on that mean surface's peak, not on this frame's confidence.
    #[serde(default)]
    pub by_stack: bool,
}

impl FixSummary {
    fn of(fix: &Fix, agreeing: Option<usize>) -> Self {
        Self {
            position: fix.position,
            score: fix.score,
            margin: fix.confidence.margin,
            z: fix.confidence.z,
            on_rim: fix.confidence.on_rim,
            evaluations: fix.evaluations + fix.confidence_evaluations,
            agreeing,
            by_sequence: false,
            confident: fix.confidence.accepted,
            votes: fix.confidence.votes,
            refused: fix
                .confidence
                .refused
                .iter()
                .map(|r| r.to_string())
                .collect(),
            stacked: None,
            by_stack: false,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum FixOutcome {
    /// The fix replaced the odometry estimate.
    Accepted(FixSummary),
    /// The confidence refused the fix; the odometry estimate was kept.
    Rejected(FixSummary),
    /// Embed Match could not run here (no map coverage, no windows).
    Failed { reason: String },
    /// Not an image point Embed Match runs on (`match_every`).
    Skipped,
}

impl FixOutcome {
    pub fn summary(&self) -> Option<&FixSummary> {
        match self {
            FixOutcome::Accepted(s) | FixOutcome::Rejected(s) => Some(s),
            _ => None,
        }
    }

    pub fn is_accepted(&self) -> bool {
        matches!(self, FixOutcome::Accepted(_))
    }
}

/// One image point of the map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImagePoint {
    pub index: usize,
    /// Dead reckoning from the start, never corrected: odometry alone.
    pub odometry_only: Point,
    /// The previous estimate moved by this step's motion: the prior of Embed
    /// Match, except where a confident fix replaced the measured step by the
    /// repeated previous one ([`REPEATED_STEP_SHARE`]): then the prediction of
    /// that step (Embed Match searched around the measured one).
    pub predicted: Point,
    /// The globally aligned position.
    pub estimate: Point,
    /// Radius the truth is believed to lie within after this point, metres.
    pub error_radius_m: f64,
    /// Standard deviation of the estimate's error (per axis), metres: what a fix
    /// is weighed against when fixes are fused.
    pub sigma_m: f64,
    /// Search radius Embed Match was given; `None` where it did not run.
    pub emax_m: Option<f64>,
    /// This step's motion; `None` at the first point.
    pub motion: Option<Motion>,
    /// Why the measured step was not used, if it was not: LocalAlign failed or
    /// a gate refused the step (the previous motion was reused), or a
    /// confident fix contradicted it ([`REPEATED_STEP_SHARE`]).
    pub odometry_lost: Option<String>,
    pub fix: FixOutcome,
}

/// Embed Match from a prior: the real embedder + field, or a synthetic one.
/// `Err(AlignError::NoCoverage | EmptyFrame)` is a point without a fix; any other
/// error stops the loop (it would fail on every frame).
pub trait EmbedMatcher<F: ?Sized> {
    fn embed_match(&mut self, frame: &F, prior: Prior) -> Result<Fix, AlignError>;
}

impl<F: ?Sized, T> EmbedMatcher<F> for T
where
    T: FnMut(&F, Prior) -> Result<Fix, AlignError>,
{
    fn embed_match(&mut self, frame: &F, prior: Prior) -> Result<Fix, AlignError> {
        self(frame, prior)
    }
}

/// The loop. Feed it frames in flight order with [`EmbedMatchSlam::push`].
pub struct EmbedMatchSlam<F, L, M> {
    config: SlamConfig,
    local: L,
    matcher: M,
    previous: Option<F>,
    last_motion: Option<Motion>,
    /// The good step before `last_motion` and the steps from it to
    /// `last_motion` (1 when none was lost between): how the path was turning.
    motion_before_last: Option<(Motion, usize)>,
    /// Steps lost in a row since `last_motion` ([`LOST_TURN_MAX_DEG`]).
    lost_in_a_row: usize,
    /// The last step the estimate moved by: `last_motion`, except after a
    /// confident fix replaced a measured step by the repeated previous one
    /// ([`REPEATED_STEP_SHARE`]). The next step's alternative repeats this
    /// one; the gates keep `last_motion`, which also steers odometry alone.
    estimate_motion: Option<Motion>,
    /// The last step LocalAlign measured, whether the gates passed it or not.
    last_measured: Option<Motion>,
    /// Lengths of the last good steps, newest last (the length gate's reference).
    recent_step_m: std::collections::VecDeque<f64>,
    points: Vec<ImagePoint>,
    calibration: OdometryCalibration,
    sequence: FixSequence,
    /// Σ of the odometry steps' σ so far (how far dead reckoning may have drifted).
    odometry_sigma_m: f64,
    stack: SurfaceStack,
    /// Σ of the steps the estimate was moved by (bias-corrected, a repeated
    /// step where one replaced the measured one), up to the last point: the
    /// difference between two points is the odometry between them.
    chain: Point,
}

impl<F, L, M> EmbedMatchSlam<F, L, M>
where
    L: LocalAlign<F>,
    M: EmbedMatcher<F>,
{
    pub fn new(config: SlamConfig, local: L, matcher: M) -> Result<Self, SlamError> {
        config.validate()?;
        Ok(Self {
            config,
            local,
            matcher,
            previous: None,
            last_motion: None,
            motion_before_last: None,
            lost_in_a_row: 0,
            estimate_motion: None,
            last_measured: None,
            recent_step_m: std::collections::VecDeque::new(),
            points: Vec::new(),
            calibration: OdometryCalibration::default(),
            sequence: FixSequence::default(),
            odometry_sigma_m: 0.0,
            stack: SurfaceStack::default(),
            chain: Point::default(),
        })
    }

    pub fn config(&self) -> &SlamConfig {
        &self.config
    }

    /// The map of image points so far.
    pub fn points(&self) -> &[ImagePoint] {
        &self.points
    }

    /// The Embed Match implementation (e.g. to read what it recorded).
    pub fn matcher(&self) -> &M {
        &self.matcher
    }

    /// The odometry bias estimated so far.
    pub fn calibration(&self) -> &OdometryCalibration {
        &self.calibration
    }

    pub fn into_points(self) -> Vec<ImagePoint> {
        self.points
    }

    /// Adds the next image point: LocalAlign from the previous one, then Embed
    /// Match from that estimate.
    pub fn push(&mut self, frame: F) -> Result<&ImagePoint, SlamError> {
        let index = self.points.len();
        let previous_good = self.estimate_motion;
        let cfg = &self.config;
        let (motion, lost, odometry_only, predicted, radius, sigma) =
            match (&self.previous, self.points.last()) {
                (Some(prev), Some(last)) => {
                    let (motion, lost) = match self.local.relative_motion(prev, &frame) {
                        Ok(m) => {
                            let verdict = self.implausible(&m);
                            self.last_measured = Some(m);
                            match verdict {
                                Some(why) => (self.dead_reckoning(&frame), Some(why)),
                                None => (self.doubted_if_turned_back(m), None),
                            }
                        }
                        Err(e) if e.is_transient() => match self.steady_weak_step(&e) {
                            Some(m) => {
                                self.last_measured = Some(m);
                                (m, None)
                            }
                            None => (self.dead_reckoning(&frame), Some(e.to_string())),
                        },
                        Err(source) => return Err(SlamError::LocalAlign { index, source }),
                    };
                    (
                        Some(motion),
                        lost,
                        last.odometry_only + motion.delta,
                        last.estimate + self.corrected(motion.delta),
                        last.error_radius_m + cfg.sigma_multiplier * motion.sigma_m,
                        // Odometry errors are correlated step to step: added linearly.
                        last.sigma_m + motion.sigma_m,
                    )
                }
                _ => (
                    None,
                    None,
                    cfg.start,
                    cfg.start,
                    cfg.start_error_m,
                    cfg.start_error_m / cfg.sigma_multiplier,
                ),
            };
        let repeated = match (motion, previous_good, self.points.last()) {
            // Only where fixes are fused: without the innovation gate no
            // confident fix is refused for disagreeing with the step.
            (Some(m), Some(g), Some(last))
                if lost.is_none() && cfg.gate_odometry && cfg.fix_sigma_m.is_some() =>
            {
                changed_beyond(&m, &g, REPEATED_STEP_SHARE, REPEATED_STEP_FLOOR_M).map(
                    |(_, allowed)| {
                        let motion = Motion {
                            sigma_m: g.sigma_m + allowed / INNOVATION_GATE_SIGMAS,
                            ..g
                        };
                        RepeatedStep {
                            motion,
                            predicted: last.estimate + self.corrected(g.delta),
                            sigma_m: last.sigma_m + motion.sigma_m,
                            allowed_m: allowed,
                        }
                    },
                )
            }
            _ => None,
        };
        if lost.is_none() {
            self.estimate_motion = motion;
            self.motion_before_last = self.last_motion.map(|m| (m, self.lost_in_a_row + 1));
            self.last_motion = motion;
            self.lost_in_a_row = 0;
            if let Some(m) = motion {
                if self.recent_step_m.len() == MOTION_GATE_LENGTH_STEPS {
                    self.recent_step_m.pop_front();
                }
                self.recent_step_m.push_back(m.delta.norm());
            }
        } else {
            self.lost_in_a_row += 1;
        }
        if let Some(m) = motion {
            self.odometry_sigma_m += m.sigma_m;
        }
        let mut point = ImagePoint {
            index,
            odometry_only,
            predicted,
            estimate: predicted,
            error_radius_m: radius,
            sigma_m: sigma,
            emax_m: None,
            motion,
            odometry_lost: lost,
            fix: FixOutcome::Skipped,
        };
        if index.is_multiple_of(self.config.match_every) {
            let emax = radius.clamp(self.config.min_emax_m, self.config.max_emax_m);
            point.emax_m = Some(emax);
            let prior = Prior {
                position: predicted,
                emax_m: emax,
            };
            let mut found = self.matcher.embed_match(&frame, prior);
            // The disk the kept fix was searched over (its surface's rim).
            let mut scanned = prior;
            if let Some(wider) = found
                .as_ref()
                .ok()
                .filter(|f| f.confidence.on_rim)
                .and_then(|_| self.wider_disk(emax))
            {
                let prior = Prior {
                    emax_m: wider,
                    ..prior
                };
                match self.matcher.embed_match(&frame, prior) {
                    Ok(mut fix) => {
                        // The point's cost is both searches'.
                        if let Ok(first) = &found {
                            fix.evaluations += first.evaluations + first.confidence_evaluations;
                        }
                        point.emax_m = Some(wider);
                        scanned = prior;
                        found = Ok(fix);
                    }
                    // The wider disk leaves the map: the first fix stands.
                    Err(AlignError::NoCoverage { .. } | AlignError::EmptyFrame) => {}
                    Err(source) => return Err(SlamError::Align { index, source }),
                }
            }
            point.fix = match found {
                Ok(fix) => self.judge(&mut point, fix, repeated, scanned),
                Err(e @ (AlignError::NoCoverage { .. } | AlignError::EmptyFrame)) => {
                    FixOutcome::Failed {
                        reason: e.to_string(),
                    }
                }
                Err(source) => return Err(SlamError::Align { index, source }),
            };
        }
        self.chain = self.chain_at(&point);
        self.previous = Some(frame);
        self.points.push(point);
        Ok(&self.points[index])
    }

    /// Accepts or refuses the fix made at `point`, and moves the estimate when
    /// it is accepted: by this frame's confidence when the fix also agrees with
    /// the prediction, or by the agreement of recent fixes ([`super::sequence`]).
    /// A sequence that contradicts the prediction means the odometry is wrong
    /// (a jump): its fix replaces the estimate instead of being fused with it.
    /// A confident fix that contradicts the measured step but agrees with the
    /// previous one repeated (`repeated`) first replaces the step.
    fn judge(
        &mut self,
        point: &mut ImagePoint,
        mut fix: Fix,
        repeated: Option<RepeatedStep>,
        scanned: Prior,
    ) -> FixOutcome {
        let finite = fix.position.is_finite();
        if let Some(r) = repeated.filter(|r| {
            finite
                && fix.confidence.accepted
                && !self.within_gate(fix.position, point.predicted, point.sigma_m)
                && fix.position.distance(r.predicted) <= r.allowed_m
        }) {
            self.take_repeated_step(point, r);
            // Its σ is at least a third of `allowed_m`, so the gate (3σ) holds it.
            debug_assert!(
                !point.sigma_m.is_finite()
                    || self.within_gate(fix.position, point.predicted, point.sigma_m)
            );
        }
        let (predicted, sigma) = (point.predicted, point.sigma_m);
        // The sequence rule always weighs a fix against the prediction, also in
        // the paper's loop, where one frame's confidence is trusted alone.
        let fits_prediction = finite && self.within_gate(fix.position, predicted, sigma);
        let confident = fix.confidence.accepted;
        let agreement = match self.config.sequence {
            Some(rule) if rule.is_candidate(&fix) => Some((
                rule,
                self.sequence.add(
                    &rule,
                    rule.window * self.config.match_every,
                    point.index,
                    confident,
                    fix.position - point.odometry_only,
                    self.odometry_sigma_m,
                    self.fix_sigma(),
                ),
            )),
            _ => None,
        };
        // The surface moves into the stack: the fix is not read for it again.
        let stacked = match (self.config.stack, fix.surface.take()) {
            (Some(rule), Some(surface)) if finite => self
                .stack
                .add(
                    &rule,
                    rule.frames.saturating_mul(self.config.match_every),
                    point.index,
                    self.chain_at(point),
                    self.odometry_sigma_m,
                    surface,
                    scanned,
                )
                .map(|peak| (rule, peak)),
            _ => None,
        };
        let mut summary = FixSummary::of(&fix, agreement.map(|(_, a)| a.all));
        summary.stacked = stacked.as_ref().map(|(_, p)| p.clone());
        let by_frame = confident && finite && self.consistent(fix.position, predicted, sigma);
        // The mean surface vouches for the hill; the fix must lie on it, and
        // near the prediction: laid by the odometry, the surfaces say nothing
        // of where the odometry itself went wrong.
        let by_stack = !by_frame
            && fits_prediction
            && stacked
                .as_ref()
                .is_some_and(|(rule, p)| rule.vouches_for(p, fix.position, sigma));
        let by_sequence = agreement.is_some_and(|(rule, a)| {
            if fits_prediction {
                // Fixes the frames refuse add evidence only near the prediction:
                // a look-alike that several frames in a row score alike lies
                // farther off than right fixes do.
                a.all >= rule.agree
                    && self.within_sigmas(
                        fix.position,
                        predicted,
                        sigma,
                        rule.prediction_gate_sigmas,
                    )
            } else {
                confident && a.confident >= rule.agree
            }
        });
        if !(by_frame || by_sequence || by_stack) {
            return FixOutcome::Rejected(summary);
        }
        summary.by_stack = by_stack;
        summary.by_sequence = !(by_frame || by_stack);
        // Accepted against the prediction: the odometry jumped.
        let jumped = !(by_frame || fits_prediction);
        // A fix taken on the mean surface is less exact than a confident one.
        let fix_sigma = match &stacked {
            Some((rule, _)) if by_stack => rule.fix_sigma_m,
            _ => self.fix_sigma(),
        };
        match self.config.fix_sigma_m.map(|_| fix_sigma) {
            Some(sf) if !jumped => {
                let (vp, vf) = (sigma * sigma, sf * sf);
                let gain = vp / (vp + vf);
                point.estimate = predicted + (fix.position - predicted) * gain;
                point.sigma_m = (vp * vf / (vp + vf)).sqrt();
            }
            _ => {
                if jumped {
                    // Baselines across the jump measure it, not the odometry's bias,
                    // and surfaces laid across it land where the jump put them.
                    self.calibration.restart_baseline();
                    self.stack = SurfaceStack::default();
                }
                point.estimate = fix.position;
                point.sigma_m = fix_sigma;
            }
        }
        point.error_radius_m = self.config.fix_error_m + point.estimate.distance(fix.position);
        self.calibration.add_fix(fix.position, point.odometry_only);
        FixOutcome::Accepted(summary)
    }

    /// Replaces `point`'s measured step by the repeated previous one, after a
    /// confident fix contradicted the first and agreed with the second
    /// ([`REPEATED_STEP_SHARE`]).
    fn take_repeated_step(&mut self, point: &mut ImagePoint, r: RepeatedStep) {
        if let Some(m) = point.motion {
            point.odometry_lost = Some(format!(
                "step of {:.1} m contradicted by a confident fix that agrees with the previous step repeated",
                m.delta.norm()
            ));
            // The odometry-only chain keeps the measured step, now known to
            // be this far off: fixes on either side of it are not compared
            // by the sequence rule.
            self.odometry_sigma_m += (m.delta - r.motion.delta).norm();
        }
        point.motion = Some(r.motion);
        self.estimate_motion = Some(r.motion);
        point.predicted = r.predicted;
        point.sigma_m = r.sigma_m;
        // The motion gates keep the measured step as their reference: they
        // also steer dead reckoning for the odometry-only chain, which no fix
        // may touch (it is the baseline the loop is measured against). The
        // right step after the wrong one usually passes them as a turn does
        // (the direction gate allows twice the step); where it does not, it is
        // lost, the refuted step is assumed again with a lost step's σ (not
        // turned on: the turn into it was wrong), and the next fix corrects
        // it. The odometry-only chain holds the wrong step: baselines across
        // it would measure it, not the odometry's bias.
        self.motion_before_last = None;
        self.calibration.restart_baseline();
    }

    /// Where the chain of steps ([`Self::chain`]) stands at `point`, whose
    /// prediction is the last estimate moved by its step.
    fn chain_at(&self, point: &ImagePoint) -> Point {
        self.points.last().map_or(self.chain, |last| {
            self.chain + (point.predicted - last.estimate)
        })
    }

    /// A step's displacement with the odometry's estimated bias removed, where
    /// the loop calibrates it.
    fn corrected(&self, delta: Point) -> Point {
        if self.config.calibrate_odometry {
            self.calibration.correct(delta)
        } else {
            delta
        }
    }

    /// The e_max of the second search after a fix on the rim of a disk of
    /// `emax` metres; `None` where the disk cannot grow.
    fn wider_disk(&self, emax: f64) -> Option<f64> {
        if !self.config.widen_on_rim {
            return None;
        }
        let wider = (RIM_RESEARCH_GROWTH * emax).min(self.config.max_emax_m);
        (wider > emax).then_some(wider)
    }

    /// σ of one accepted fix's error, per axis, metres.
    fn fix_sigma(&self) -> f64 {
        self.config
            .fix_sigma_m
            .unwrap_or(self.config.fix_error_m / self.config.sigma_multiplier)
    }

    /// Whether a confident fix agrees with the prediction of standard deviation
    /// `sigma`: within [`INNOVATION_GATE_SIGMAS`] of their combined σ (always,
    /// when fixes are not fused: the paper's loop trusts the confidence alone).
    /// A look-alike place inside a wide e_max disk can score a confident peak;
    /// the odometry says it is too far from where the drone can be.
    fn consistent(&self, fix: Point, predicted: Point, sigma: f64) -> bool {
        self.config.fix_sigma_m.is_none() || self.within_gate(fix, predicted, sigma)
    }

    /// Whether `fix` lies within [`INNOVATION_GATE_SIGMAS`] of the combined σ of
    /// the prediction (`sigma`) and of a fix.
    fn within_gate(&self, fix: Point, predicted: Point, sigma: f64) -> bool {
        self.within_sigmas(fix, predicted, sigma, INNOVATION_GATE_SIGMAS)
    }

    /// Whether `fix` lies within `gate` combined σ of the prediction.
    fn within_sigmas(&self, fix: Point, predicted: Point, sigma: f64, gate: f64) -> bool {
        let sf = self.fix_sigma();
        fix.distance(predicted) <= gate * (sigma * sigma + sf * sf).sqrt()
    }

    /// Why a measured step cannot be the drone's: it differs from the previous
    /// step by more than any turn at that speed allows (twice the step, plus a
    /// floor for speed changes), or its length differs from the previous one's
    /// by more than the spacing of frames varies. A wrong correlation peak gives
    /// such steps.
    fn implausible(&self, m: &Motion) -> Option<String> {
        if !self.config.gate_odometry {
            return None;
        }
        let last = self.last_motion?;
        let differs = |reference: &Motion| {
            changed_beyond(m, reference, MOTION_GATE_STEPS, MOTION_GATE_FLOOR_M)
        };
        // A step that agrees with the last measured one passes even where it
        // differs from the last one used: when a wrong step slipped through,
        // the right steps after it differ from it, and a gate against it alone
        // refused every one of them (measured: a flight whose dead reckoning
        // then repeated one wrong 35 m step for 60 frames).
        let agrees_with_measured = self
            .last_measured
            .as_ref()
            .is_some_and(|r| differs(r).is_none());
        if let Some((change, allowed)) = differs(&last).filter(|_| !agrees_with_measured) {
            return Some(format!(
                "step of {:.1} m differs from the previous one by {change:.1} m (at most {allowed:.1} m is plausible)",
                m.delta.norm()
            ));
        }
        let recent: Vec<f64> = self.recent_step_m.iter().copied().collect();
        let (length, typical) = (m.delta.norm(), embedmatch_core::stats::median(&recent));
        let allowed = MOTION_GATE_LENGTH_CHANGE * typical + MOTION_GATE_FLOOR_M;
        ((length - typical).abs() > allowed).then(|| {
            format!(
                "step of {length:.1} m where the recent ones were {typical:.1} m (its length may differ by at most {allowed:.1} m)"
            )
        })
    }

    /// The weak peak's step of a failed LocalAlign, where it is within
    /// [`WEAK_STEP_GATE_SHARE`] of the previous good step and passes the motion
    /// gates; its σ is at least a third of that gate, since a wrong peak may
    /// lie anywhere inside it.
    fn steady_weak_step(&self, e: &LocalAlignError) -> Option<Motion> {
        let LocalAlignError::Ambiguous { weak: Some(w), .. } = e else {
            return None;
        };
        if !self.config.gate_odometry {
            return None;
        }
        let last = self.last_motion?;
        let allowed = WEAK_STEP_GATE_SHARE * last.delta.norm() + WEAK_STEP_GATE_FLOOR_M;
        if !w.delta.is_finite()
            || changed_beyond(w, &last, WEAK_STEP_GATE_SHARE, WEAK_STEP_GATE_FLOOR_M).is_some()
        {
            return None;
        }
        if self.implausible(w).is_some() {
            return None;
        }
        Some(Motion {
            sigma_m: w.sigma_m.max(allowed / 3.0),
            ..*w
        })
    }

    /// `m`, with the σ of a doubted step where it turns back from the previous
    /// good step by more than [`DOUBTED_TURN_COS`] allows.
    fn doubted_if_turned_back(&self, m: Motion) -> Motion {
        let Some(last) = self.last_motion.filter(|_| self.config.gate_odometry) else {
            return m;
        };
        let (a, b) = (m.delta.norm(), last.delta.norm());
        let cos = (m.delta.x * last.delta.x + m.delta.y * last.delta.y) / (a * b);
        if !(a > 0.0 && b > 0.0 && cos < DOUBTED_TURN_COS) {
            return m;
        }
        Motion {
            sigma_m: m.sigma_m.max(DOUBTED_SIGMA_FRACTION * a),
            ..m
        }
    }

    /// The motion assumed when LocalAlign fails: the last good one again, turning
    /// on as the path turned ([`LOST_TURN_MAX_DEG`]), with a σ that admits we do
    /// not know it; before any good step, no motion with the σ of a step
    /// anywhere within LocalAlign's reach ([`LocalAlign::reach_m`]).
    fn dead_reckoning(&self, frame: &F) -> Motion {
        match self.last_motion {
            Some(m) => Motion {
                delta: self.turned_on(m.delta),
                sigma_m: (LOST_SIGMA_FRACTION * m.delta.norm()).max(LOST_SIGMA_FLOOR_M) + m.sigma_m,
                quality: 0.0,
            },
            None => Motion {
                delta: Point::default(),
                sigma_m: self
                    .local
                    .reach_m(frame)
                    .map_or(LOST_SIGMA_FLOOR_M, |r| (r / 2.0).max(LOST_SIGMA_FLOOR_M)),
                quality: 0.0,
            },
        }
    }

    /// The last good step `last`, turned on as the two good steps before this
    /// point turned, once for each step lost since and at most
    /// [`LOST_TURN_MAX_STEPS`] times ([`LOST_TURN_MAX_DEG`]); `last` unchanged
    /// where they turned more, or without the odometry gates (the paper's loop
    /// repeats the step).
    fn turned_on(&self, last: Point) -> Point {
        let Some((before, steps)) = self
            .motion_before_last
            .filter(|_| self.config.gate_odometry)
        else {
            return last;
        };
        let before = before.delta;
        if !(last.norm() > 0.0 && before.norm() > 0.0) {
            return last;
        }
        // The turn of one step, where steps were lost between the two.
        let turn = (before.x * last.y - before.y * last.x)
            .atan2(before.x * last.x + before.y * last.y)
            / steps as f64;
        if turn.is_nan() || turn.abs() > LOST_TURN_MAX_DEG.to_radians() {
            return last;
        }
        let carried = (self.lost_in_a_row + 1).min(LOST_TURN_MAX_STEPS);
        last.rotated(turn * carried as f64)
    }
}

/// The previous good step repeated, the alternative to a measured step that
/// differs from it: where it puts the drone, with what σ, and how far from
/// there a fix may lie and still confirm it.
#[derive(Clone, Copy, Debug)]
struct RepeatedStep {
    motion: Motion,
    predicted: Point,
    sigma_m: f64,
    allowed_m: f64,
}

/// Where step `m` differs from `reference` by more than `share` of the
/// reference's length plus `floor_m`: the change and what was allowed (the
/// direction gate and the weak-peak gate, with their own bounds).
fn changed_beyond(m: &Motion, reference: &Motion, share: f64, floor_m: f64) -> Option<(f64, f64)> {
    let change = (m.delta - reference.delta).norm();
    let allowed = share * reference.delta.norm() + floor_m;
    (change > allowed).then_some((change, allowed))
}
