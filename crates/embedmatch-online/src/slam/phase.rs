//! Phase correlation between two consecutive nadir frames rectified to north-up.
//!
//! Rectification with the pose heading has already removed rotation, so the
//! frames differ by a translation (plus noise, lighting and the edge of the imaged
//! area). The normalised cross-power spectrum of the two frames is a pure phase
//! ramp whose inverse transform peaks at that translation; normalising the
//! spectrum makes the result indifferent to brightness and contrast.
//!
//! Details that decide its accuracy:
//! - each frame is multiplied by a Hann window over its own extent and by its
//!   validity mask feathered over a few pixels, so neither the image border nor the
//!   edge of the imaged area correlates with itself at zero shift;
//! - the cross-power spectrum is weighted by a Gaussian, which turns the ideal
//!   delta peak into a Gaussian of known width, so a three-point log-parabola fit
//!   locates it to a fraction of a pixel without the bias a plain parabola has on
//!   a sinc-shaped peak;
//! - a second pass correlates the two frames again over the ground they share at
//!   the coarse shift, each windowed over that same ground, which removes the
//!   bias towards zero shift that per-frame windows cause;
//! - the whole-frame surface only nominates: its strongest few peaks are each
//!   correlated again on the ground the frames share at that shift, and the one
//!   that holds best there is the step. The per-frame windows favour short
//!   shifts, so where the frames turn or the ground repeats, a wrong short shift
//!   can outscore the right one on the whole frames, rarely on common ground;
//! - the peak-to-sidelobe ratio (PSR) is the match's strength: of the common-
//!   ground pass where it confirms the peak (bar [`DEFAULT_MIN_CONFIRMED_PSR`]),
//!   else of the whole-frame surface (bar [`DEFAULT_MIN_PSR`]); the error
//!   estimate shrinks with the whole-frame PSR.
//!
//! Residual rotation (a heading error) is not estimated: there is no log-polar
//! stage. A heading error of δ rad shifts a pixel at radius r by about r·δ, which
//! blurs the peak and lowers the PSR; the error estimate follows the PSR.

use super::fft2d::{fast_len, Fft2d};
use super::local::{LocalAlign, LocalAlignError, Motion, RectifiedFrame};
use embedmatch_core::geom::Point;
use embedmatch_embed::NorthUpImage;
use rustfft::num_complex::Complex32;
use rustfft::FftPlanner;

/// Width (standard deviation, pixels) of the Gaussian the correlation peak is
/// shaped into. One pixel keeps the peak sharp yet sampled by its neighbours.
pub const DEFAULT_PEAK_SIGMA_PX: f64 = 1.0;
/// Pairs whose whole-frame correlation peak stands fewer standard deviations
/// above the rest of the surface are refused (a peak the common-ground pass
/// confirms is judged by [`DEFAULT_MIN_CONFIRMED_PSR`] instead): below this,
/// wrong peaks on textureless or non-overlapping pairs were common in our
/// measurements (tests/slam_phase.rs).
pub const DEFAULT_MIN_PSR: f64 = 10.0;
/// A whole-frame peak below [`DEFAULT_MIN_PSR`] but at least this strong (a
/// confirmed one: the same share of its own bar) is reported with its motion as
/// a weak candidate ([`LocalAlignError::Ambiguous`]). On the held-out
/// procedural flights the refused peaks had PSR 5.1–10; 6 keeps the weakest,
/// which are noise-level peaks, out.
pub const DEFAULT_MIN_WEAK_PSR: f64 = 6.0;
/// How many of the whole-frame surface's strongest peaks (local maxima more
/// than the PSR exclusion apart) are correlated again on common ground. On the
/// 36 tuning flights (scenes 51–53, 61–63; 3 600 pairs) the highest peak was
/// more than 2 m wrong on 99 pairs; among the four highest, the one with the
/// strongest common-ground PSR was right on 37 of them, and no right step
/// became wrong.
pub const DEFAULT_CANDIDATES: usize = 4;
/// A peak the common-ground pass confirms is the step where that pass's PSR is
/// at least this, whatever the whole-frame PSR. On the tuning flights the
/// confirmed steps within 2 m of the truth had common-ground PSR 15–1 500 (6 of
/// 3 516 below 20), the wrong ones 5–34 (41 of 44 below 20); of the pairs whose
/// whole-frame PSR was under [`DEFAULT_MIN_PSR`], 85 of 138 are steps of that
/// strength, all within 2 m.
pub const DEFAULT_MIN_CONFIRMED_PSR: f64 = 20.0;
/// Where the highest whole-frame peak does not hold on common ground (its
/// refinement moves or lacks ground), a lower one replaces it only with a
/// common-ground PSR of at least this. On the tuning flights the highest peak
/// did not hold on 54 pairs: on 24 it was right, beside wrong lower peaks
/// confirmed at 6–27; on 30 it was wrong, and on 12 of those a lower peak within
/// 2 m of the truth was confirmed at 42–109.
pub const DEFAULT_MIN_OVERRIDE_PSR: f64 = 30.0;
/// A shift beyond this fraction of the frame side that the second pass could not
/// confirm on the frames' common ground is refused: the coarse peak alone is
/// not trusted that far. Confirmed shifts are bounded by the overlap instead.
pub const DEFAULT_MAX_SHIFT_FRACTION: f64 = 0.4;
/// Ramp, pixels, over which the validity mask fades to zero at its edge.
pub const DEFAULT_MASK_FEATHER_PX: usize = 6;
/// Least share of the smaller frame's imaged area that must be imaged in both
/// frames at the found shift.
pub const DEFAULT_MIN_OVERLAP: f64 = 0.25;
/// Frames larger than this (pixels, longer side) are box-averaged down before
/// correlating: the shift is found to a fraction of a pixel either way, and the
/// FFT cost grows with the square of the side.
pub const DEFAULT_MAX_SIDE_PX: usize = 512;
/// Relative difference of GSD under which two frames count as having the same.
const GSD_TOLERANCE: f64 = 1e-3;
/// Error model `σ = floor + k / PSR` (pixels), fitted to the measured errors of
/// tests/slam_phase.rs so that σ covers the observed RMS error.
pub const SIGMA_FLOOR_PX: f64 = 0.05;
pub const SIGMA_PSR_PX: f64 = 2.0;

#[derive(Clone, Debug, PartialEq)]
pub struct PhaseCorrelationConfig {
    pub peak_sigma_px: f64,
    pub min_psr: f64,
    /// Whole-frame peaks between this and `min_psr` are refused with their
    /// motion attached as a weak candidate, below it without; a confirmed peak's
    /// weak bar is the same share of `min_confirmed_psr`.
    pub min_weak_psr: f64,
    /// Whole-frame peaks tried on common ground (1: the highest only).
    pub candidates: usize,
    /// Common-ground PSR at which a confirmed peak is the step; `None`: every
    /// peak is judged by the whole-frame PSR against `min_psr`.
    pub min_confirmed_psr: Option<f64>,
    /// Common-ground PSR a lower peak needs to replace a highest one that does
    /// not hold on common ground.
    pub min_override_psr: f64,
    pub max_shift_fraction: f64,
    pub mask_feather_px: usize,
    pub min_overlap: f64,
    pub max_side_px: usize,
}

impl Default for PhaseCorrelationConfig {
    fn default() -> Self {
        Self {
            peak_sigma_px: DEFAULT_PEAK_SIGMA_PX,
            min_psr: DEFAULT_MIN_PSR,
            min_weak_psr: DEFAULT_MIN_WEAK_PSR,
            candidates: DEFAULT_CANDIDATES,
            min_confirmed_psr: Some(DEFAULT_MIN_CONFIRMED_PSR),
            min_override_psr: DEFAULT_MIN_OVERRIDE_PSR,
            max_shift_fraction: DEFAULT_MAX_SHIFT_FRACTION,
            mask_feather_px: DEFAULT_MASK_FEATHER_PX,
            min_overlap: DEFAULT_MIN_OVERLAP,
            max_side_px: DEFAULT_MAX_SIDE_PX,
        }
    }
}

impl PhaseCorrelationConfig {
    /// The longest shift (pixels) an unconfirmed peak may have between frames
    /// of `width` × `height` pixels.
    fn max_shift_px(&self, width: usize, height: usize) -> f64 {
        self.max_shift_fraction * width.min(height) as f64
    }

    pub fn validate(&self) -> Result<(), LocalAlignError> {
        let bad = |s: &str| Err(LocalAlignError::InvalidConfig(s.to_string()));
        if !(self.peak_sigma_px.is_finite() && self.peak_sigma_px >= 0.0) {
            return bad("peak sigma must be a non-negative number of pixels");
        }
        if !(self.min_psr.is_finite() && self.min_psr >= 0.0) {
            return bad("minimum PSR must be a non-negative number");
        }
        if !(self.min_weak_psr.is_finite() && self.min_weak_psr >= 0.0) {
            return bad("minimum weak-candidate PSR must be a non-negative number");
        }
        if !(1..=MAX_CANDIDATES).contains(&self.candidates) {
            return bad(&format!(
                "candidate peaks must be 1 to {MAX_CANDIDATES}, not {}",
                self.candidates
            ));
        }
        if !self
            .min_confirmed_psr
            .is_none_or(|p| p.is_finite() && p >= 0.0)
        {
            return bad("minimum confirmed PSR must be a non-negative number");
        }
        if !(self.min_override_psr.is_finite() && self.min_override_psr >= 0.0) {
            return bad("minimum override PSR must be a non-negative number");
        }
        if !(self.max_shift_fraction > 0.0 && self.max_shift_fraction <= 0.5) {
            return bad("maximum shift must be a fraction of the frame in (0, 0.5]");
        }
        if !(self.min_overlap >= 0.0 && self.min_overlap <= 1.0) {
            return bad("minimum overlap must be in [0, 1]");
        }
        if self.max_side_px < 16 {
            return bad("maximum side must be at least 16 pixels");
        }
        Ok(())
    }
}

/// A correlation result in pixels of the (possibly downsampled) frames, before it
/// is turned into metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeakShift {
    /// Shift of the second frame's content relative to the first (x right, y down).
    pub dx_px: f64,
    pub dy_px: f64,
    /// Whole-frame PSR of the surface's highest peak: the error model's input.
    pub psr: f64,
    /// The PSR the match was judged by: the common-ground pass's where it
    /// confirmed the peak, else `psr`.
    pub strength: f64,
    /// Metres per pixel at which the shift was measured.
    pub gsd_m: f64,
}

/// [`LocalAlign`] for nadir frames by phase correlation. Keeps its FFT plans
/// between calls, so consecutive frames of one size pay the planning once.
pub struct PhaseCorrelation {
    config: PhaseCorrelationConfig,
    planner: FftPlanner<f32>,
    /// Recently used 2-D plans (the coarse canvas and the refinement crops).
    plans: Vec<Fft2d>,
}

/// Most whole-frame peaks a configuration may try: each costs up to nine
/// common-ground correlations.
pub const MAX_CANDIDATES: usize = 16;
/// 2-D plans kept between calls.
const PLAN_CACHE: usize = 6;
/// Common ground smaller than this (pixels per side) is not refined on.
const MIN_REFINE_SIDE_PX: i64 = 32;
/// A refinement that moves the coarse peak by more than this (pixels) found a
/// different peak; the coarse result is kept.
const MAX_REFINE_REST_PX: f64 = 1.5;

/// The two prepared frames of a pair and where each lies on the FFT canvas.
#[derive(Clone, Copy)]
struct OnCanvas<'a> {
    a: &'a Prepared,
    oa: (usize, usize),
    b: &'a Prepared,
    ob: (usize, usize),
}

/// A part of a prepared frame and where it lies on the FFT canvas.
#[derive(Clone, Copy)]
struct Placed<'a> {
    frame: &'a Prepared,
    rect: Rect,
    offset: (usize, usize),
}

/// A pixel rectangle of a prepared frame.
#[derive(Clone, Copy, Debug)]
struct Rect {
    x0: usize,
    y0: usize,
    w: usize,
    h: usize,
}

impl Rect {
    fn whole(p: &Prepared) -> Self {
        Self {
            x0: 0,
            y0: 0,
            w: p.width,
            h: p.height,
        }
    }
}

impl Default for PhaseCorrelation {
    fn default() -> Self {
        Self {
            config: PhaseCorrelationConfig::default(),
            planner: FftPlanner::new(),
            plans: Vec::new(),
        }
    }
}

/// One frame prepared for correlation: grey levels and weights on its own pixels.
struct Prepared {
    width: usize,
    height: usize,
    luma: Vec<f32>,
    /// The validity mask feathered at its edges (no Hann window yet).
    feather: Vec<f32>,
    /// Strictly imaged pixels (before feathering).
    valid: Vec<bool>,
    /// Where the camera point lies, in these pixels.
    centre: [f64; 2],
}

impl PhaseCorrelation {
    pub fn new(config: PhaseCorrelationConfig) -> Result<Self, LocalAlignError> {
        config.validate()?;
        Ok(Self {
            config,
            ..Default::default()
        })
    }

    pub fn config(&self) -> &PhaseCorrelationConfig {
        &self.config
    }

    /// Phase correlation of two placed frame parts on a `w × h` canvas: the
    /// content shift of `b` relative to `a` in canvas pixels.
    fn correlate(
        &mut self,
        a: Placed,
        b: Placed,
        (w, h): (usize, usize),
    ) -> Result<Peak, LocalAlignError> {
        let (peak, _) = self.correlation_surface(a, b, (w, h))?;
        Ok(peak)
    }

    /// [`Self::correlate`], keeping the surface (`w × h`, row-major).
    fn correlation_surface(
        &mut self,
        a: Placed,
        b: Placed,
        (w, h): (usize, usize),
    ) -> Result<(Peak, Vec<f32>), LocalAlignError> {
        let mut fa = windowed(a.frame, a.rect, a.offset, w, h)?;
        let mut fb = windowed(b.frame, b.rect, b.offset, w, h)?;
        let sigma = self.config.peak_sigma_px;
        let fft = self.plan(w, h);
        fft.forward(&mut fa);
        fft.forward(&mut fb);
        cross_power(&mut fa, &fb, w, h, sigma);
        fft.inverse(&mut fa);
        let surface: Vec<f32> = fa.iter().map(|c| c.re).collect();
        Ok((find_peak(&surface, w, h, sigma), surface))
    }

    /// The second pass: both frames cropped to the ground they share at the
    /// coarse integer shift and windowed over that same ground, then correlated
    /// again for the sub-pixel rest. A window over each frame's own extent pulls
    /// the peak towards zero shift (the windows overlap most there): we measured
    /// 0.08 px per pair at shifts of a fifth of the frame, which summed to 0.8 m
    /// of drift over 40 frames (tests/slam_phase.rs); windows over common ground
    /// do not, and the same flight drifted 0.16 m.
    /// `None` where the common ground is too small to refine on, or its peak is
    /// not at rest; else the refined peak, with the PSR of the second pass.
    fn refine(
        &mut self,
        pair: OnCanvas<'_>,
        coarse: &Peak,
    ) -> Result<Option<Peak>, LocalAlignError> {
        let OnCanvas { a, oa, b, ob } = pair;
        // A pixel x shows the ground that B pixel x + d shows.
        let d = [
            coarse.dx.round() as i64 + oa.0 as i64 - ob.0 as i64,
            coarse.dy.round() as i64 + oa.1 as i64 - ob.1 as i64,
        ];
        let x0 = 0.max(-d[0]);
        let x1 = (a.width as i64).min(b.width as i64 - d[0]);
        let y0 = 0.max(-d[1]);
        let y1 = (a.height as i64).min(b.height as i64 - d[1]);
        if x1 - x0 < MIN_REFINE_SIDE_PX || y1 - y0 < MIN_REFINE_SIDE_PX {
            return Ok(None);
        }
        let (cw, ch) = ((x1 - x0) as usize, (y1 - y0) as usize);
        let ra = Rect {
            x0: x0 as usize,
            y0: y0 as usize,
            w: cw,
            h: ch,
        };
        let rb = Rect {
            x0: (x0 + d[0]) as usize,
            y0: (y0 + d[1]) as usize,
            w: cw,
            h: ch,
        };
        let (w, h) = (fast_len(cw), fast_len(ch));
        let at = |frame, rect| Placed {
            frame,
            rect,
            offset: (0, 0),
        };
        let Ok(rest) = self.correlate(at(a, ra), at(b, rb), (w, h)) else {
            return Ok(None);
        };
        if rest.dx.hypot(rest.dy) > MAX_REFINE_REST_PX {
            return Ok(None);
        }
        Ok(Some(Peak {
            dx: coarse.dx.round() + rest.dx,
            dy: coarse.dy.round() + rest.dy,
            psr: rest.psr,
        }))
    }

    /// The coarse peak's shift refined on common ground, choosing among its
    /// aliases: a circular correlation on a `w × h` canvas finds the shift only
    /// modulo the canvas, so a step longer than half the canvas in one axis
    /// peaks at `s − w` (a reversed step of the wrong length, which the motion
    /// gates cannot tell from a turn). Each alias (the peak plus −1, 0 or +1
    /// canvas per axis) is correlated again over the ground the frames share at
    /// it; only the true one has a peak at rest there, and the strongest such
    /// one is kept. `None` where no alias refines.
    fn resolve_alias(
        &mut self,
        pair: OnCanvas<'_>,
        coarse: &Peak,
        (w, h): (usize, usize),
    ) -> Result<Option<Peak>, LocalAlignError> {
        let mut best: Option<Peak> = None;
        for ky in [0i32, -1, 1] {
            for kx in [0i32, -1, 1] {
                let alias = Peak {
                    dx: coarse.dx + f64::from(kx) * w as f64,
                    dy: coarse.dy + f64::from(ky) * h as f64,
                    psr: coarse.psr,
                };
                if let Some(fine) = self.refine(pair, &alias)? {
                    if best.as_ref().is_none_or(|b| fine.psr > b.psr) {
                        best = Some(fine);
                    }
                }
            }
        }
        Ok(best)
    }

    /// Of the whole-frame surface's `candidates` strongest peaks, the one that
    /// holds best on common ground ([`Self::resolve_alias`]): the strongest
    /// common-ground PSR, where the highest peak itself does not hold only at
    /// `min_override_psr` or more. `None` where no candidate holds.
    fn best_candidate(
        &mut self,
        pair: OnCanvas<'_>,
        top: &Peak,
        surface: &[f32],
        (w, h): (usize, usize),
    ) -> Result<Option<Peak>, LocalAlignError> {
        let top_fine = self.resolve_alias(pair, top, (w, h))?;
        if self.config.candidates == 1 {
            return Ok(top_fine);
        }
        let mut best = top_fine;
        // What a lower peak must reach: the highest one's common-ground PSR,
        // or the override bar where the highest does not hold.
        let floor = top_fine.map_or(self.config.min_override_psr, |p| p.psr);
        let excl = exclusion_px(self.config.peak_sigma_px);
        let others = local_maxima(surface, w, h, excl, self.config.candidates);
        for (x, y) in others.into_iter().skip(1) {
            let candidate = Peak {
                dx: signed_px(x, w),
                dy: signed_px(y, h),
                psr: top.psr,
            };
            if let Some(fine) = self.resolve_alias(pair, &candidate, (w, h))? {
                if best.map_or(fine.psr >= floor, |b| fine.psr > b.psr) {
                    best = Some(fine);
                }
            }
        }
        Ok(best)
    }

    fn plan(&mut self, w: usize, h: usize) -> &mut Fft2d {
        if let Some(i) = self
            .plans
            .iter()
            .position(|p| p.width == w && p.height == h)
        {
            return &mut self.plans[i];
        }
        if self.plans.len() >= PLAN_CACHE {
            self.plans.remove(0);
        }
        self.plans.push(Fft2d::new(&mut self.planner, w, h));
        let last = self.plans.len() - 1;
        &mut self.plans[last]
    }

    /// The translation between the camera points of two rectified frames, in
    /// pixels; `*_camera_px` is where the camera (nadir) point lies in each image.
    pub fn shift(
        &mut self,
        previous: &NorthUpImage,
        previous_camera_px: [f64; 2],
        current: &NorthUpImage,
        current_camera_px: [f64; 2],
    ) -> Result<PeakShift, LocalAlignError> {
        check_frame(previous, previous_camera_px, "previous")?;
        check_frame(current, current_camera_px, "current")?;
        let (ga, gb) = (previous.gsd_m, current.gsd_m);
        if ((ga - gb) / ga).abs() > GSD_TOLERANCE {
            return Err(LocalAlignError::GsdMismatch { a: ga, b: gb });
        }
        let side = [previous, current]
            .iter()
            .map(|f| f.rgb.width().max(f.rgb.height()) as usize)
            .max()
            .unwrap_or(1);
        let factor = side.div_ceil(self.config.max_side_px).max(1);
        let a = prepare(
            previous,
            previous_camera_px,
            factor,
            self.config.mask_feather_px,
        );
        let b = prepare(
            current,
            current_camera_px,
            factor,
            self.config.mask_feather_px,
        );
        let gsd = ga * factor as f64;
        let (w, h) = (
            fast_len(a.width.max(b.width)),
            fast_len(a.height.max(b.height)),
        );
        let oa = canvas_offset(&a, w, h);
        let ob = canvas_offset(&b, w, h);
        let whole = |frame, offset| Placed {
            frame,
            rect: Rect::whole(frame),
            offset,
        };
        let (coarse, surface) = self.correlation_surface(whole(&a, oa), whole(&b, ob), (w, h))?;
        let pair = OnCanvas {
            a: &a,
            oa,
            b: &b,
            ob,
        };
        let confirmed = self.best_candidate(pair, &coarse, &surface, (w, h))?;
        let unconfirmed = confirmed.is_none();
        // `strength`: the PSR the bars judge; the error model keeps the
        // whole-frame PSR it was fitted on.
        let (strength, bar) = match (&confirmed, self.config.min_confirmed_psr) {
            (Some(fine), Some(bar)) => (fine.psr, bar),
            _ => (coarse.psr, self.config.min_psr),
        };
        let peak = match confirmed {
            Some(fine) => Peak {
                psr: coarse.psr,
                ..fine
            },
            None => coarse,
        };
        let (sx, sy) = (peak.dx, peak.dy);
        let max_px = self.config.max_shift_px(a.width, a.height);
        let shift_px = sx.hypot(sy);
        if unconfirmed && shift_px > max_px {
            return Err(LocalAlignError::ShiftTooLarge { shift_px, max_px });
        }
        let ambiguous = |weak| LocalAlignError::Ambiguous {
            psr: strength,
            need: bar,
            weak,
        };
        // The weak bar keeps its ratio to the bar: common-ground PSRs run
        // higher than whole-frame ones (two frames of independent noise can
        // confirm one of several candidates at 6).
        // With no whole-frame bar there is no share to keep: no weak range.
        let weak_bar = if self.config.min_psr > 0.0 {
            self.config.min_weak_psr * bar / self.config.min_psr
        } else {
            bar
        };
        if strength < weak_bar.min(bar) {
            return Err(ambiguous(None));
        }
        let share = overlap_share(&a, oa, &b, ob, sx.round() as i64, sy.round() as i64);
        // Express the shift between the frame centres rather than the canvases.
        let ca = [oa.0 as f64 + a.centre[0], oa.1 as f64 + a.centre[1]];
        let cb = [ob.0 as f64 + b.centre[0], ob.1 as f64 + b.centre[1]];
        let shift = PeakShift {
            dx_px: sx - (cb[0] - ca[0]),
            dy_px: sy - (cb[1] - ca[1]),
            psr: peak.psr,
            strength,
            gsd_m: gsd,
        };
        let enough_ground = share >= self.config.min_overlap;
        if strength < bar {
            // Between the weak bar and the PSR bar: a candidate where the
            // frames share enough ground.
            return Err(ambiguous(enough_ground.then(|| shift.motion())));
        }
        if !enough_ground {
            return Err(LocalAlignError::TooLittleOverlap {
                share: 100.0 * share,
                need: 100.0 * self.config.min_overlap,
            });
        }
        Ok(shift)
    }
}

impl PeakShift {
    /// The camera's motion this shift measures, with its σ.
    pub fn motion(&self) -> Motion {
        // Content moving right (east) in the image means the camera moved west;
        // content moving down (south) means it moved north.
        Motion {
            delta: Point::new(-self.dx_px * self.gsd_m, self.dy_px * self.gsd_m),
            sigma_m: sigma_px(self.psr) * self.gsd_m,
            quality: self.strength,
        }
    }
}

/// `σ` of a shift measured with this PSR, pixels.
pub fn sigma_px(psr: f64) -> f64 {
    SIGMA_FLOOR_PX + SIGMA_PSR_PX / psr.max(1e-9)
}

impl<F: RectifiedFrame + ?Sized> LocalAlign<F> for PhaseCorrelation {
    fn relative_motion(&mut self, previous: &F, current: &F) -> Result<Motion, LocalAlignError> {
        let s = self.shift(
            previous.rectified(),
            previous.camera_px(),
            current.rectified(),
            current.camera_px(),
        )?;
        Ok(s.motion())
    }

    /// The shift an unconfirmed peak may have: `max_shift_fraction` of the
    /// frame's shorter side.
    fn reach_m(&self, frame: &F) -> Option<f64> {
        let img = frame.rectified();
        let (w, h) = img.rgb.dimensions();
        let reach = self.config.max_shift_px(w as usize, h as usize) * img.gsd_m;
        (reach.is_finite() && reach > 0.0).then_some(reach)
    }
}

fn check_frame(
    f: &NorthUpImage,
    camera_px: [f64; 2],
    which: &'static str,
) -> Result<(), LocalAlignError> {
    let bad = |problem: String| Err(LocalAlignError::BadFrame { which, problem });
    if !(camera_px[0].is_finite() && camera_px[1].is_finite()) {
        return bad("camera pixel position is not finite".into());
    }
    let (w, h) = f.rgb.dimensions();
    if w < 16 || h < 16 {
        return bad(format!("{w}×{h} px is too small to correlate (need 16×16)"));
    }
    if !(f.gsd_m.is_finite() && f.gsd_m > 0.0) {
        return bad(format!(
            "ground sample distance {} is not a positive number of metres",
            f.gsd_m
        ));
    }
    if let Some(m) = &f.valid {
        if m.dimensions() != (w, h) {
            let (mw, mh) = m.dimensions();
            return bad(format!("validity mask is {mw}×{mh} px, the image {w}×{h}"));
        }
        if m.as_raw().iter().all(|&v| v == 0) {
            return bad("validity mask marks no pixel as imaged".into());
        }
    }
    Ok(())
}

/// Grey levels (box-averaged by `factor`), strict validity and the correlation
/// weight of one frame.
fn prepare(f: &NorthUpImage, camera_px: [f64; 2], factor: usize, feather_px: usize) -> Prepared {
    let (w0, h0) = (f.rgb.width() as usize, f.rgb.height() as usize);
    let (w, h) = (w0 / factor, h0 / factor);
    let raw = f.rgb.as_raw();
    let mask = f.valid.as_ref().map(|m| m.as_raw());
    let mut luma = vec![0.0f32; w * h];
    let mut valid = vec![true; w * h];
    let inv = 1.0 / (factor * factor) as f32;
    for y in 0..h {
        for x in 0..w {
            let (mut s, mut ok) = (0.0f32, true);
            for yy in y * factor..(y + 1) * factor {
                for xx in x * factor..(x + 1) * factor {
                    let i = yy * w0 + xx;
                    let p = &raw[3 * i..3 * i + 3];
                    s += 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32;
                    ok &= mask.is_none_or(|m| m[i] != 0);
                }
            }
            luma[y * w + x] = s * inv;
            valid[y * w + x] = ok;
        }
    }
    let feather = feathered(&valid, w, h, feather_px);
    Prepared {
        width: w,
        height: h,
        luma,
        feather,
        valid,
        centre: [camera_px[0] / factor as f64, camera_px[1] / factor as f64],
    }
}

/// Hann window of `n` samples, zero at both ends.
fn hann(n: usize) -> Vec<f32> {
    if n < 2 {
        return vec![1.0; n];
    }
    (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1) as f64;
            (0.5 - 0.5 * (std::f64::consts::TAU * t).cos()) as f32
        })
        .collect()
}

/// The mask faded to zero over `r` pixels inside its edge: a box blur of the mask
/// mapped so that 0.5 (the edge) becomes 0 and 1 (r pixels in) stays 1.
fn feathered(valid: &[bool], w: usize, h: usize, r: usize) -> Vec<f32> {
    let m: Vec<f32> = valid.iter().map(|&v| f32::from(u8::from(v))).collect();
    if r == 0 || valid.iter().all(|&v| v) {
        return m;
    }
    let blurred = box_blur(&box_blur(&m, w, h, r, true), w, h, r, false);
    m.iter()
        .zip(&blurred)
        .map(|(&v, &b)| v * (2.0 * b - 1.0).clamp(0.0, 1.0))
        .collect()
}

/// Mean over a (2r+1) window along rows (`horizontal`) or columns; samples
/// outside the image count as unimaged (0).
fn box_blur(src: &[f32], w: usize, h: usize, r: usize, horizontal: bool) -> Vec<f32> {
    let (n_lines, len) = if horizontal { (h, w) } else { (w, h) };
    let idx = |line: usize, k: usize| {
        if horizontal {
            line * w + k
        } else {
            k * w + line
        }
    };
    let norm = 1.0 / (2 * r + 1) as f32;
    let mut out = vec![0.0f32; src.len()];
    for line in 0..n_lines {
        let mut acc = 0.0f32;
        for k in 0..=r.min(len - 1) {
            acc += src[idx(line, k)];
        }
        for k in 0..len {
            out[idx(line, k)] = acc * norm;
            if k + r + 1 < len {
                acc += src[idx(line, k + r + 1)];
            }
            if k >= r {
                acc -= src[idx(line, k - r)];
            }
        }
    }
    out
}

fn canvas_offset(p: &Prepared, w: usize, h: usize) -> (usize, usize) {
    ((w - p.width) / 2, (h - p.height) / 2)
}

/// The grey levels of `r`, Hann-windowed over `r` and feathered at the mask's
/// edges, mean removed, placed on a `w × h` canvas at `(ox, oy)`.
fn windowed(
    p: &Prepared,
    r: Rect,
    (ox, oy): (usize, usize),
    w: usize,
    h: usize,
) -> Result<Vec<Complex32>, LocalAlignError> {
    let hx = hann(r.w);
    let hy = hann(r.h);
    let weight = |x: usize, y: usize| p.feather[(r.y0 + y) * p.width + r.x0 + x] * hx[x] * hy[y];
    let (mut total, mut sum) = (0.0f64, 0.0f64);
    for y in 0..r.h {
        for x in 0..r.w {
            let k = weight(x, y) as f64;
            total += k;
            sum += k * p.luma[(r.y0 + y) * p.width + r.x0 + x] as f64;
        }
    }
    if total <= 0.0 {
        return Err(LocalAlignError::TooLittleOverlap {
            share: 0.0,
            need: 0.0,
        });
    }
    let mean = (sum / total) as f32;
    let mut out = vec![Complex32::default(); w * h];
    for y in 0..r.h {
        for x in 0..r.w {
            let l = p.luma[(r.y0 + y) * p.width + r.x0 + x];
            out[(y + oy) * w + x + ox].re = (l - mean) * weight(x, y);
        }
    }
    Ok(out)
}

/// `a ← conj(a)·b / |conj(a)·b| · G(f)`: the phase of the cross-power spectrum,
/// weighted by the transform of a Gaussian of `sigma_px`.
fn cross_power(a: &mut [Complex32], b: &[Complex32], w: usize, h: usize, sigma_px: f64) {
    let mut max_mag = 0.0f32;
    for (x, y) in a.iter_mut().zip(b) {
        *x = x.conj() * y;
        max_mag = max_mag.max(x.norm());
    }
    // Bins far below the strongest carry only rounding noise; do not amplify them.
    let floor = max_mag * 1e-6;
    let k = -2.0 * (std::f64::consts::PI * sigma_px).powi(2);
    let freq = |i: usize, n: usize| {
        let f = if i <= n / 2 {
            i as f64
        } else {
            i as f64 - n as f64
        };
        f / n as f64
    };
    let gx: Vec<f64> = (0..w).map(|i| (k * freq(i, w).powi(2)).exp()).collect();
    let gy: Vec<f64> = (0..h).map(|i| (k * freq(i, h).powi(2)).exp()).collect();
    for (i, x) in a.iter_mut().enumerate() {
        let m = x.norm();
        *x = if m > floor {
            *x * ((gx[i % w] * gy[i / w]) as f32 / m)
        } else {
            Complex32::default()
        };
    }
}

#[derive(Clone, Copy)]
struct Peak {
    dx: f64,
    dy: f64,
    psr: f64,
}

/// Integer maximum, sub-pixel refinement and PSR of a circular correlation surface.
fn find_peak(s: &[f32], w: usize, h: usize, sigma_px: f64) -> Peak {
    let (imax, &vmax) = s
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap_or((0, &0.0));
    let (px, py) = (imax % w, imax / w);
    let at =
        |x: i64, y: i64| s[(y.rem_euclid(h as i64) as usize) * w + x.rem_euclid(w as i64) as usize];
    let (xi, yi) = (px as i64, py as i64);
    let fx = subpixel(at(xi - 1, yi), vmax, at(xi + 1, yi));
    let fy = subpixel(at(xi, yi - 1), vmax, at(xi, yi + 1));
    // Sidelobe statistics: everything farther than a few peak widths from the peak.
    let excl = exclusion_px(sigma_px) as i64;
    let (mut sum, mut sum2, mut n) = (0.0f64, 0.0f64, 0usize);
    for y in 0..h as i64 {
        let dy = (y - yi).rem_euclid(h as i64);
        let dy = dy.min(h as i64 - dy);
        for x in 0..w as i64 {
            let dx = (x - xi).rem_euclid(w as i64);
            let dx = dx.min(w as i64 - dx);
            if dx <= excl && dy <= excl {
                continue;
            }
            let v = s[y as usize * w + x as usize] as f64;
            sum += v;
            sum2 += v * v;
            n += 1;
        }
    }
    let psr = if n > 1 {
        let mean = sum / n as f64;
        let std = (sum2 / n as f64 - mean * mean).max(0.0).sqrt();
        if std > 0.0 {
            (vmax as f64 - mean) / std
        } else {
            0.0
        }
    } else {
        0.0
    };
    Peak {
        dx: signed_px(px, w) + fx,
        dy: signed_px(py, h) + fy,
        psr,
    }
}

/// Pixel `p` of a circular axis of `n` pixels as a shift: past the middle it
/// is the negative shift it aliases.
fn signed_px(p: usize, n: usize) -> f64 {
    if p > n / 2 {
        p as f64 - n as f64
    } else {
        p as f64
    }
}

/// Half-width (pixels) of the square around a peak that its sidelobes, and
/// other candidate peaks, lie outside: a few peak widths.
fn exclusion_px(sigma_px: f64) -> usize {
    (4.0 * sigma_px).ceil().max(3.0) as usize
}

/// Pixel positions of the `k` highest local maxima (each at least its 8
/// neighbours, on the circular surface) of which no two lie within `excl`
/// pixels of each other in both axes, highest first.
fn local_maxima(s: &[f32], w: usize, h: usize, excl: usize, k: usize) -> Vec<(usize, usize)> {
    // The neighbours' rows and columns, wrapped once per row and column rather
    // than per sample: the scan visits every pixel of the canvas.
    let before = |i: usize, n: usize| if i == 0 { n - 1 } else { i - 1 };
    let after = |i: usize, n: usize| if i + 1 == n { 0 } else { i + 1 };
    let mut maxima: Vec<(f32, usize, usize)> = Vec::new();
    for y in 0..h {
        let rows = [before(y, h) * w, y * w, after(y, h) * w];
        for x in 0..w {
            let v = s[y * w + x];
            let cols = [before(x, w), x, after(x, w)];
            let is_max = rows.iter().enumerate().all(|(r, &row)| {
                cols.iter()
                    .enumerate()
                    .all(|(c, &col)| (r == 1 && c == 1) || v >= s[row + col])
            });
            if is_max && v.is_finite() {
                maxima.push((v, x, y));
            }
        }
    }
    maxima.sort_by(|a, b| b.0.total_cmp(&a.0));
    let apart = |a: usize, b: usize, n: usize| {
        let d = a.abs_diff(b);
        d.min(n - d) > excl
    };
    let mut taken: Vec<(usize, usize)> = Vec::new();
    for (_, x, y) in maxima {
        if taken.len() == k {
            break;
        }
        if taken
            .iter()
            .all(|&(tx, ty)| apart(x, tx, w) || apart(y, ty, h))
        {
            taken.push((x, y));
        }
    }
    taken
}

/// Offset of the maximum of a peak sampled at −1, 0, +1: exact for a Gaussian
/// (log-parabola) where all three samples are positive, a parabola otherwise.
fn subpixel(m: f32, c: f32, p: f32) -> f64 {
    let (m, c, p) = (m as f64, c as f64, p as f64);
    let off = if m > 0.0 && c > 0.0 && p > 0.0 {
        let (lm, lc, lp) = (m.ln(), c.ln(), p.ln());
        let d = lm - 2.0 * lc + lp;
        if d < 0.0 {
            0.5 * (lm - lp) / d
        } else {
            0.0
        }
    } else {
        let d = m - 2.0 * c + p;
        if d < 0.0 {
            0.5 * (m - p) / d
        } else {
            0.0
        }
    };
    off.clamp(-0.5, 0.5)
}

/// Share of the smaller imaged area that is imaged in both frames when the second
/// frame's content is shifted by (dx, dy) canvas pixels.
fn overlap_share(
    a: &Prepared,
    oa: (usize, usize),
    b: &Prepared,
    ob: (usize, usize),
    dx: i64,
    dy: i64,
) -> f64 {
    let count_a = a.valid.iter().filter(|&&v| v).count();
    let count_b = b.valid.iter().filter(|&&v| v).count();
    let mut both = 0usize;
    for y in 0..a.height {
        for x in 0..a.width {
            if !a.valid[y * a.width + x] {
                continue;
            }
            // Canvas position of this ground in the second frame, then its pixel.
            let bx = (x + oa.0) as i64 + dx - ob.0 as i64;
            let by = (y + oa.1) as i64 + dy - ob.1 as i64;
            if bx >= 0
                && by >= 0
                && (bx as usize) < b.width
                && (by as usize) < b.height
                && b.valid[by as usize * b.width + bx as usize]
            {
                both += 1;
            }
        }
    }
    both as f64 / count_a.min(count_b).max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 32 × 32 surface with Gaussian bumps of the given heights at the given
    /// pixels.
    fn bumps(at: &[(usize, usize, f32)]) -> Vec<f32> {
        let n = 32;
        let mut s = vec![0.0f32; n * n];
        for &(bx, by, height) in at {
            for y in 0..n {
                for x in 0..n {
                    let dx = (x as f32 - bx as f32)
                        .abs()
                        .min(n as f32 - (x as f32 - bx as f32).abs());
                    let dy = (y as f32 - by as f32)
                        .abs()
                        .min(n as f32 - (y as f32 - by as f32).abs());
                    s[y * n + x] += height * (-(dx * dx + dy * dy) / 2.0).exp();
                }
            }
        }
        s
    }

    #[test]
    fn local_maxima_are_the_highest_separate_peaks_in_order() {
        // A shoulder beside the highest bump is not a peak of its own; a bump
        // across the wrap-around edge is one peak, not two.
        let s = bumps(&[
            (10, 10, 5.0),
            (12, 10, 1.0),
            (20, 25, 3.0),
            (31, 0, 4.0),
            (0, 16, 2.0),
        ]);
        let found = local_maxima(&s, 32, 32, 3, 3);
        assert_eq!(found, vec![(10, 10), (31, 0), (20, 25)]);
        assert_eq!(local_maxima(&s, 32, 32, 3, 1), vec![(10, 10)]);
        assert_eq!(local_maxima(&s, 32, 32, 3, 10).len(), 4);
    }

    #[test]
    fn a_configuration_outside_its_range_is_refused() {
        for bad in [
            PhaseCorrelationConfig {
                candidates: 0,
                ..Default::default()
            },
            PhaseCorrelationConfig {
                candidates: MAX_CANDIDATES + 1,
                ..Default::default()
            },
            PhaseCorrelationConfig {
                min_confirmed_psr: Some(f64::NAN),
                ..Default::default()
            },
            PhaseCorrelationConfig {
                min_override_psr: -1.0,
                ..Default::default()
            },
        ] {
            assert!(PhaseCorrelation::new(bad.clone()).is_err(), "{bad:?}");
        }
        assert!(PhaseCorrelation::new(PhaseCorrelationConfig::default()).is_ok());
    }

    #[test]
    fn the_reach_is_the_unconfirmed_shift_limit_on_the_shorter_side() {
        let frame = |w, h, gsd_m| NorthUpImage {
            rgb: image::RgbImage::new(w, h),
            gsd_m,
            valid: None,
        };
        let pc = PhaseCorrelation::default();
        let reach = |f: &NorthUpImage| LocalAlign::<NorthUpImage>::reach_m(&pc, f);
        // 40 % of 384 px at 0.25 m a pixel.
        let r = reach(&frame(512, 384, 0.25)).unwrap();
        assert!((r - 38.4).abs() < 1e-9, "{r}");
        assert_eq!(reach(&frame(512, 384, f64::NAN)), None);
        assert_eq!(reach(&frame(0, 384, 0.25)), None);
    }
}
