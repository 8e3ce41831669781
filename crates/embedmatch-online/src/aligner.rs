//! The flight-time pipeline for one frame: rectify, lay windows, embed, align.

use super::calibration::{accept_rule_for, loop_rule_for};
use super::embedders::{check_identity, load_embedder_for, EmbedderOptions};
use super::field_handle::LoadedField;
use super::refine::search_axis;
use super::request::{AlignRequest, FrameInput};
use super::rule_file::{LoadedRuleFile, RuleFileError};
use super::window_weights::{weight_by_distinctiveness, DISTINCTIVENESS_POWER};
use super::OnlineError;
use embedmatch_core::align::scale::{refine_scale, DEFAULT_SCALE_STEP};
use embedmatch_core::align::{align, AcceptRule, AlignConfig, Fix, Method, Prior};
use embedmatch_core::camera::{
    rectify, Camera, Pose, Rectified, RectifyOptions, DEFAULT_MAX_RECTIFIED_PIXELS,
};
use embedmatch_core::field::{copy_patch, EmbeddingField, InMemoryField};
use embedmatch_core::geo::LatLon;
use embedmatch_core::geom::{Extent, Point};
use embedmatch_core::mea::{Mea, WindowSet};
use embedmatch_embed::{Embedder, NorthUpImage};
use std::path::Path;
use std::time::Instant;

/// Default radius of the prior (metres): a little over the paper's 19 m (30 % of a
/// 64 m frame), so that the paper's corrections lie well inside it.
pub const DEFAULT_EMAX_M: f64 = 30.0;
/// Frame window stride as a share of the window side (paper §3: 32 px of 128 px).
pub const PAPER_STRIDE_WINDOW_FRACTION: f64 = 0.25;
/// A window is laid only where the rectified frame images all of it.
pub const DEFAULT_MIN_WINDOW_VALID: f64 = 1.0;
/// At the prior, at least this share of the frame's windows must fall on the
/// field; less means the frame is outside it or over missing tiles.
pub const DEFAULT_MIN_FRAME_COVERAGE: f64 = 0.5;

/// Settings that do not change per frame.
#[derive(Clone, Debug)]
pub struct AlignerSettings {
    /// Frame window stride; `None`: [`default_window_stride`].
    pub window_stride_m: Option<f64>,
    pub min_window_valid: f64,
    pub min_frame_coverage: f64,
    /// Rectification GSD; `None`: the embedder's working GSD if it has one, else
    /// the frame's own GSD at the principal point.
    pub rectify_gsd_m: Option<f64>,
    pub max_rectified_pixels: u64,
    /// Optimiser settings; its acceptance rule is replaced by [`Self::accept`] or
    /// by the calibrated rule of the field's embedder.
    pub align: AlignConfig,
    /// Overrides the calibrated acceptance rule.
    pub accept: Option<AcceptRule>,
    /// After the first fix, align once more with the rectified frame cropped so
    /// that its pixel lattice — and so a CNN's strided feature lattice — is in
    /// phase with the map raster's at the fix. A strided feature map changes with
    /// sub-stride shifts of its input; in phase, the frame's features at the truth
    /// are computed on the same ground lattice as the field's. Assumes the field's
    /// raster corner lies half a window before its first cell centre (how fields
    /// are prepared). Needs an embedder with a working GSD and a feature period.
    pub phase_lock: bool,
    /// Weight the frame's windows by distinctiveness with this exponent
    /// ([`super::window_weights`]) for the scanning methods (`search`, `global`);
    /// `None`: plain mean, as in the paper (always for `paper` and `adam`).
    pub distinctiveness_power: Option<f32>,
}

impl Default for AlignerSettings {
    fn default() -> Self {
        Self {
            window_stride_m: None,
            min_window_valid: DEFAULT_MIN_WINDOW_VALID,
            min_frame_coverage: DEFAULT_MIN_FRAME_COVERAGE,
            rectify_gsd_m: None,
            max_rectified_pixels: DEFAULT_MAX_RECTIFIED_PIXELS,
            align: AlignConfig::default(),
            accept: None,
            phase_lock: false,
            distinctiveness_power: Some(DISTINCTIVENESS_POWER),
        }
    }
}

/// Wall time per stage, milliseconds. Refinement hypotheses add to `rectify`,
/// `embed` and `align`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimings {
    /// Loading: decoding the frame, and in a one-shot run opening the field and
    /// the model (added by the caller, see [`OnlineFix::with_load_ms`]).
    pub load_ms: f64,
    pub rectify_ms: f64,
    pub embed_ms: f64,
    pub align_ms: f64,
    pub total_ms: f64,
}

/// A fix with what produced it.
#[derive(Clone, Debug)]
pub struct OnlineFix {
    /// The optimiser's result for the winning hypothesis.
    pub fix: Fix,
    pub lat_lon: Option<LatLon>,
    /// Heading and altitude scale of the winning hypothesis (the request's when
    /// not refined).
    pub heading_deg: f64,
    pub scale: f64,
    pub heading_refined: bool,
    pub scale_refined: bool,
    /// Frame windows of the winning hypothesis.
    pub windows: usize,
    /// MEA evaluations over all hypotheses, confidence scans included.
    pub evaluations: usize,
    pub hypotheses: usize,
    /// Share of the frame's windows on the field at the prior.
    pub coverage: f64,
    pub prior_xy: Point,
    pub timings: StageTimings,
}

impl OnlineFix {
    /// Adds loading time to `load_ms` and `total_ms`.
    pub fn with_load_ms(mut self, load_ms: f64) -> Self {
        self.timings.load_ms += load_ms;
        self.timings.total_ms += load_ms;
        self
    }
}

/// The field and its embedder, loaded once; aligns any number of frames.
pub struct Aligner {
    field: LoadedField,
    embedder: Box<dyn Embedder>,
    working_gsd_m: Option<f64>,
    feature_period_m: Option<f64>,
    settings: AlignerSettings,
    accept: AcceptRule,
    load_ms: f64,
}

/// What one alignment holds fixed across its hypotheses: the frame, its lens,
/// the prior in map coordinates and the request.
struct FrameCase<'a> {
    frame: &'a FrameInput,
    intr: embedmatch_core::camera::Intrinsics,
    prior: Point,
    req: &'a AlignRequest,
}

/// One guess at the pose the request may have wrong: the heading, the altitude
/// scale, whether too little field coverage refuses the frame (only the first
/// guess checks), and the map point a phase-locked crop is anchored at.
#[derive(Clone, Copy)]
struct Guess {
    heading_deg: f64,
    scale: f64,
    check_coverage: bool,
    phase_anchor: Option<Point>,
}

impl Guess {
    /// The pose as the request tells it.
    fn as_told(req: &AlignRequest) -> Guess {
        Guess {
            heading_deg: req.heading_deg,
            scale: 1.0,
            check_coverage: true,
            phase_anchor: None,
        }
    }
}

/// One (heading, scale) hypothesis, aligned.
struct Hypothesis {
    fix: Fix,
    /// The frame's windows as this hypothesis rectified and embedded them.
    set: WindowSet,
    coverage: f64,
    evaluations: usize,
}

impl Aligner {
    /// Opens the field at `path` and loads the embedder it records.
    pub fn open(
        path: &Path,
        options: &EmbedderOptions,
        settings: AlignerSettings,
    ) -> Result<Aligner, OnlineError> {
        let t = Instant::now();
        let field = LoadedField::open(path)?;
        let loaded = load_embedder_for(field.identity(), options)?;
        let source_gsd_m = field.source_gsd_m();
        let mut a = Self::with_embedder(field, loaded.embedder, settings)?;
        a.working_gsd_m = loaded.working_gsd_m.or(source_gsd_m);
        a.feature_period_m = loaded.feature_period_m;
        a.load_ms = ms(t);
        Ok(a)
    }

    /// A field and an embedder already loaded; refuses a model whose identity is
    /// not the field's.
    pub fn with_embedder(
        field: LoadedField,
        embedder: Box<dyn Embedder>,
        settings: AlignerSettings,
    ) -> Result<Aligner, OnlineError> {
        check_identity(field.identity(), embedder.identity())?;
        if let Some(s) = settings.window_stride_m {
            if !(s.is_finite() && s > 0.0) {
                return Err(OnlineError::InvalidRequest(format!(
                    "window stride must be positive, got {s} m"
                )));
            }
        }
        if let Some(g) = settings.rectify_gsd_m {
            if !(g.is_finite() && g > 0.0) {
                return Err(OnlineError::InvalidRequest(format!(
                    "rectification GSD must be positive, got {g} m/px"
                )));
            }
        }
        let accept = settings
            .accept
            .unwrap_or_else(|| accept_rule_for(field.identity(), field.field().grid().window_m));
        Ok(Aligner {
            field,
            embedder,
            working_gsd_m: None,
            feature_period_m: None,
            settings,
            accept,
            load_ms: 0.0,
        })
    }

    /// Rectify straight to this GSD (an embedder's working GSD), and the period
    /// of its feature lattice on the ground (see [`AlignerSettings::phase_lock`]).
    pub fn set_working_scale(&mut self, gsd_m: Option<f64>, feature_period_m: Option<f64>) {
        self.working_gsd_m = gsd_m;
        self.feature_period_m = feature_period_m;
    }

    pub fn field(&self) -> &LoadedField {
        &self.field
    }

    pub fn embedder(&self) -> &dyn Embedder {
        self.embedder.as_ref()
    }

    /// GSD frames are rectified to when the settings do not fix one: the
    /// embedder's working GSD, if it has one (else each frame's own nadir GSD).
    pub fn rectify_gsd_m(&self) -> Option<f64> {
        self.settings.rectify_gsd_m.or(self.working_gsd_m)
    }

    /// Accepts by the field's calibrated rule for a tracking loop
    /// ([`super::loop_rule_for`]) instead of the precision-first one: the loop
    /// weighs each fix by its σ and gates outliers itself.
    pub fn use_loop_rule(&mut self) {
        self.accept = loop_rule_for(self.field.identity(), self.field.field().grid().window_m);
    }

    /// Accepts by `rule` from now on (a rule measured for this field elsewhere,
    /// [`super::rule_file`]).
    pub fn set_accept_rule(&mut self, rule: AcceptRule) {
        self.accept = rule;
    }

    /// Reads a rule file and checks it was measured for this field's embedder
    /// and window.
    pub fn read_rule_file(&self, path: &Path) -> Result<LoadedRuleFile, RuleFileError> {
        LoadedRuleFile::for_field(
            path,
            self.field.identity(),
            self.field.field().grid().window_m,
        )
    }

    pub fn accept_rule(&self) -> AcceptRule {
        self.accept
    }

    /// Milliseconds spent opening the field and loading the model.
    pub fn load_ms(&self) -> f64 {
        self.load_ms
    }

    /// Aligns one frame. The result's `load_ms` is zero: what counts as loading for
    /// this frame (decoding it; in a one-shot run the aligner's own load too) is the
    /// caller's to add with [`OnlineFix::with_load_ms`].
    ///
    /// A row block of the field found damaged while aligning fails the alignment
    /// with the field's error (naming the tile and the block), whatever the
    /// alignment found without it.
    pub fn align_frame(
        &self,
        frame: &FrameInput,
        req: &AlignRequest,
    ) -> Result<OnlineFix, OnlineError> {
        let result = self.align_frame_on_intact_cells(frame, req);
        self.field.field().damage()?;
        result
    }

    /// [`Aligner::align_frame`] before the damage check: damaged cells read as
    /// holes.
    fn align_frame_on_intact_cells(
        &self,
        frame: &FrameInput,
        req: &AlignRequest,
    ) -> Result<OnlineFix, OnlineError> {
        let start = Instant::now();
        req.validate()?;
        let prior = req.prior.to_map(self.field.crs())?;
        self.check_prior_near_field(prior, req)?;
        let intr = req.lens.intrinsics(frame.rgb.width(), frame.rgb.height())?;
        let case = FrameCase {
            frame,
            intr,
            prior,
            req,
        };
        let mut timings = StageTimings::default();
        let mut evaluations = 0usize;
        let mut hypotheses = 0usize;
        let mut run = |heading: f64,
                       scale: f64,
                       timings: &mut StageTimings,
                       check: bool,
                       anchor: Option<Point>| {
            hypotheses += 1;
            let guess = Guess {
                heading_deg: heading,
                scale,
                check_coverage: check,
                phase_anchor: anchor,
            };
            let h = self.hypothesis(&case, guess, timings);
            if let Ok(h) = &h {
                evaluations += h.evaluations;
            }
            h
        };
        let base = run(req.heading_deg, 1.0, &mut timings, true, None)?;
        let (mut heading, mut scale) = (req.heading_deg, 1.0);
        let mut best = base;
        if let Some(half) = req.refine.heading_deg {
            let mut found: Vec<(f64, Hypothesis)> = Vec::new();
            let (h, _) = search_axis(heading, half, best.fix.score, |h| {
                Ok(run(h, scale, &mut timings, false, None).ok().map(|hyp| {
                    let s = hyp.fix.score;
                    found.push((h, hyp));
                    s
                }))
            })?;
            if let Some(i) = found.iter().position(|(x, _)| *x == h) {
                heading = h;
                best = found.swap_remove(i).1;
            }
        }
        let mut scale_evaluations = 0;
        if let Some(half) = req.refine.scale {
            let t = Instant::now();
            let reach = best.set.scaled(1.0 + half);
            let patch = self.patch_for(prior, req.emax_m, &reach);
            let field: &dyn EmbeddingField = match &patch {
                Some(p) => p,
                None => self.field.field(),
            };
            if let Some(refined) = refine_scale(
                field,
                &best.set,
                best.fix.position,
                half,
                DEFAULT_SCALE_STEP,
                self.settings.align.search.refine_levels,
            ) {
                scale_evaluations = refined.evaluations;
                if refined.score > best.fix.score {
                    scale = refined.scale;
                    best.fix.position = refined.position;
                    best.fix.score = refined.score;
                }
            }
            timings.align_ms += ms(t);
        }
        if self.phase_lock_period().is_some() {
            let anchor = best.fix.position;
            if let Ok(locked) = run(heading, scale, &mut timings, false, Some(anchor)) {
                best = locked;
            }
        }
        let lat_lon = match self.field.crs() {
            Some(crs) => Some(crs.xy_to_wgs84(best.fix.position.x, best.fix.position.y)?),
            None => None,
        };
        timings.total_ms = ms(start);
        Ok(OnlineFix {
            lat_lon,
            heading_deg: heading.rem_euclid(360.0),
            scale,
            heading_refined: req.refine.heading_deg.is_some(),
            scale_refined: req.refine.scale.is_some(),
            windows: best.set.len(),
            evaluations: evaluations + scale_evaluations,
            hypotheses,
            coverage: best.coverage,
            prior_xy: prior,
            timings,
            fix: best.fix,
        })
    }

    /// Rectifies and embeds the frame under one heading and altitude scale: its
    /// window set and the share of its windows on the field.
    fn embed_hypothesis(
        &self,
        case: &FrameCase<'_>,
        guess: Guess,
        timings: &mut StageTimings,
    ) -> Result<(WindowSet, f64), OnlineError> {
        let &FrameCase {
            frame,
            intr,
            prior,
            req,
        } = case;
        let Guess {
            heading_deg,
            scale,
            check_coverage,
            phase_anchor,
        } = guess;
        let t = Instant::now();
        let pose = Pose {
            position: prior,
            altitude_m: req.altitude_m * scale,
            heading_deg,
            pitch_deg: req.pitch_deg,
            roll_deg: req.roll_deg,
        };
        let camera = Camera::new(intr, pose)?;
        let gsd = self
            .settings
            .rectify_gsd_m
            .or(self.working_gsd_m)
            .unwrap_or_else(|| camera.gsd_at_principal_point_m());
        let options = RectifyOptions {
            max_pixels: self.settings.max_rectified_pixels,
            ..RectifyOptions::at_gsd(gsd)
        };
        let mut rect = rectify(&frame.rgb, frame.valid.as_ref(), &camera, &options)?;
        let grid = self.field.field().grid();
        if let (Some(anchor), Some(period)) = (phase_anchor, self.phase_lock_period()) {
            let map_corner = Point::new(
                grid.origin_x - grid.window_m / 2.0,
                grid.origin_y + grid.window_m / 2.0,
            );
            rect = crop_to_phase(rect, anchor, map_corner, period);
        }
        let stride = self
            .settings
            .window_stride_m
            .unwrap_or_else(|| default_window_stride(grid.window_m, grid.cell_m));
        let windows = rect.windows(grid.window_m, stride, self.settings.min_window_valid)?;
        timings.rectify_ms += ms(t);
        if windows.offsets_m.is_empty() {
            return Err(OnlineError::InvalidRequest(format!(
                "the rectified frame ({:.0} m × {:.0} m at {gsd:.3} m/px) holds no whole {:.0} m window",
                rect.image.rgb.width() as f64 * gsd,
                rect.image.rgb.height() as f64 * gsd,
                grid.window_m
            )));
        }
        let coverage = self.coverage_at(prior, &windows.offsets_m);
        if check_coverage && coverage < self.settings.min_frame_coverage {
            return Err(OnlineError::NoCoverage {
                x: prior.x,
                y: prior.y,
                detail: format!(
                    "{:.0} % of the frame's {} windows fall on the field, at least {:.0} % needed",
                    100.0 * coverage,
                    windows.offsets_m.len(),
                    100.0 * self.settings.min_frame_coverage
                ),
            });
        }

        let t = Instant::now();
        let vectors = self.embedder.embed_windows(&rect.image, &windows.spec)?;
        timings.embed_ms += ms(t);

        let t = Instant::now();
        let dims = self.embedder.identity().dims;
        if vectors.len() != windows.offsets_m.len() * dims {
            return Err(OnlineError::Embed(embedmatch_embed::EmbedError::Model(
                format!(
                    "{} values for {} windows of {dims} dims",
                    vectors.len(),
                    windows.offsets_m.len()
                ),
            )));
        }
        let mut set = WindowSet::new(dims);
        for (off, v) in windows.offsets_m.iter().zip(vectors.chunks_exact(dims)) {
            set.push(*off, v).map_err(OnlineError::Vectors)?;
        }
        // The paper's local optimisers keep its plain mean: the weighted surface
        // helped them on the 60 demo frames (adam 72 → 77 % within 5 m) but cost
        // adam four of ten frames within 5 m on a 400 m test scene, where a few
        // heavy windows make the surface rugged for gradient ascent.
        let scanning = matches!(req.method, Method::Search | Method::Global);
        if let Some(power) = self.settings.distinctiveness_power.filter(|_| scanning) {
            let side = self.field.field().grid().window_m;
            set = weight_by_distinctiveness(set, side, power).map_err(OnlineError::Vectors)?;
        }
        timings.align_ms += ms(t);
        Ok((set, coverage))
    }

    /// Rectifies, embeds and aligns the frame under one heading and altitude scale.
    fn hypothesis(
        &self,
        case: &FrameCase<'_>,
        guess: Guess,
        timings: &mut StageTimings,
    ) -> Result<Hypothesis, OnlineError> {
        let (set, coverage) = self.embed_hypothesis(case, guess, timings)?;
        let (prior, req) = (case.prior, case.req);
        let t = Instant::now();
        let patch = self.patch_for(prior, req.emax_m, &set);
        let field: &dyn EmbeddingField = match &patch {
            Some(p) => p,
            None => self.field.field(),
        };
        let mea = Mea::new(field, &set);
        let config = AlignConfig {
            accept: self.accept,
            ..self.settings.align.clone()
        };
        let fix = align(
            &mea,
            req.method,
            Some(Prior {
                position: prior,
                emax_m: req.emax_m,
            }),
            &config,
        )?;
        timings.align_ms += ms(t);
        let evaluations = mea.evaluations();
        Ok(Hypothesis {
            evaluations,
            set,
            coverage,
            fix,
        })
    }

    /// The frame's window vectors with their offsets, as alignment would use them
    /// at the request's prior (for figures and diagnostics).
    pub fn frame_windows(
        &self,
        frame: &FrameInput,
        req: &AlignRequest,
    ) -> Result<WindowSet, OnlineError> {
        req.validate()?;
        let prior = req.prior.to_map(self.field.crs())?;
        self.check_prior_near_field(prior, req)?;
        let intr = req.lens.intrinsics(frame.rgb.width(), frame.rgb.height())?;
        let mut timings = StageTimings::default();
        let case = FrameCase {
            frame,
            intr,
            prior,
            req,
        };
        let (set, _) = self.embed_hypothesis(&case, Guess::as_told(req), &mut timings)?;
        Ok(set)
    }

    /// The field's cells every MEA evaluation of this alignment can read (the
    /// e_max disk, the windows' reach and a cell for interpolation), decoded once
    /// into memory; `None` when that would not be smaller than the field.
    fn patch_for(&self, prior: Point, emax_m: f64, set: &WindowSet) -> Option<InMemoryField> {
        let field = self.field.field();
        let g = field.grid();
        let reach = set
            .offsets()
            .iter()
            .map(|o| o.x.abs().max(o.y.abs()))
            .fold(0.0, f64::max);
        let r = emax_m + reach + 2.0 * g.cell_m;
        let cells = (2.0 * r / g.cell_m + 1.0).powi(2);
        if !(r.is_finite() && cells < 0.5 * g.cells() as f64) {
            return None;
        }
        copy_patch(
            field,
            Extent {
                min_x: prior.x - r,
                max_x: prior.x + r,
                min_y: prior.y - r,
                max_y: prior.y + r,
            },
        )
    }

    /// The feature period when phase locking applies: enabled, and the frame is
    /// rectified at the embedder's working GSD (no resampling inside the model).
    fn phase_lock_period(&self) -> Option<f64> {
        let period = self.feature_period_m?;
        let working = self.working_gsd_m?;
        let used = self.settings.rectify_gsd_m.unwrap_or(working);
        (self.settings.phase_lock && (used - working).abs() <= 1e-9 * working).then_some(period)
    }

    /// Refuses a prior so far from the field that no frame around it, wherever in
    /// e_max, can see the field: the camera sees at most
    /// [`PRIOR_REACH_ALTITUDES`] altitudes away (a 160° field of view). Without
    /// this, a prior in the wrong CRS or unit gets a rectification error about
    /// pixel counts instead of saying where it is.
    fn check_prior_near_field(&self, prior: Point, req: &AlignRequest) -> Result<(), OnlineError> {
        let extent = self.field.field().grid().extent();
        let d = extent.distance_to(prior);
        let reach = req.emax_m + PRIOR_REACH_ALTITUDES * req.altitude_m;
        if d > reach {
            return Err(OnlineError::NoCoverage {
                x: prior.x,
                y: prior.y,
                detail: format!(
                    "the prior is {:.3e} m from the field's extent ({:.0}..{:.0} × {:.0}..{:.0}), more than e_max plus what the camera can see",
                    d, extent.min_x, extent.max_x, extent.min_y, extent.max_y
                ),
            });
        }
        Ok(())
    }

    /// Share of window centres, placed at `position`, where the field has data.
    fn coverage_at(&self, position: Point, offsets: &[Point]) -> f64 {
        let field = self.field.field();
        let mut scratch = vec![0.0f32; field.dims()];
        let hits = offsets
            .iter()
            .filter(|&&o| field.sample(position + o, &mut scratch).is_ok())
            .count();
        hits as f64 / offsets.len().max(1) as f64
    }
}

/// Crops whole pixels off the top and left of a rectified frame so that, with its
/// nadir at `anchor`, its top-left corner lies on the map raster's lattice of
/// `period` metres through `map_corner` (to within half a pixel).
fn crop_to_phase(rect: Rectified, anchor: Point, map_corner: Point, period: f64) -> Rectified {
    let g = rect.image.gsd_m;
    let steps = (period / g).round().max(1.0);
    let corner = anchor + Point::new(-rect.nadir_px[0] * g, rect.nadir_px[1] * g);
    let kx = ((map_corner.x - corner.x).rem_euclid(period) / g).round() % steps;
    let ky = ((corner.y - map_corner.y).rem_euclid(period) / g).round() % steps;
    let (w, h) = rect.image.rgb.dimensions();
    let (kx, ky) = (kx as u32, ky as u32);
    if kx == 0 && ky == 0 || kx >= w || ky >= h {
        return rect;
    }
    let rgb = image::imageops::crop_imm(&rect.image.rgb, kx, ky, w - kx, h - ky).to_image();
    let valid = rect
        .image
        .valid
        .as_ref()
        .map(|v| image::imageops::crop_imm(v, kx, ky, w - kx, h - ky).to_image());
    let shift = [f64::from(kx), f64::from(ky)];
    Rectified {
        image: NorthUpImage {
            rgb,
            gsd_m: g,
            valid,
        },
        nadir_px: [rect.nadir_px[0] - shift[0], rect.nadir_px[1] - shift[1]],
        principal_px: [
            rect.principal_px[0] - shift[0],
            rect.principal_px[1] - shift[1],
        ],
        camera_xy: rect.camera_xy,
    }
}

/// The paper's stride (a quarter of the window: 32 px for 128 px windows), rounded
/// to a whole number of field cells so that, at lattice positions, every window
/// still reads a stored vector. A field finer than that keeps its fine lattice
/// for the scan and sub-cell refinement without multiplying the windows.
pub fn default_window_stride(window_m: f64, cell_m: f64) -> f64 {
    let cells = (PAPER_STRIDE_WINDOW_FRACTION * window_m / cell_m)
        .round()
        .max(1.0);
    cells * cell_m
}

/// How far from its nadir, in altitudes, a camera can see the ground: tan 80°
/// (a 160° field of view, or a tilt that steep).
const PRIOR_REACH_ALTITUDES: f64 = 5.7;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
