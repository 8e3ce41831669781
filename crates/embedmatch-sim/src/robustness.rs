//! The robustness run behind `embedmatch bench-synth`: many synthetic frames with
//! known truth, aligned from priors at a set distance, scored per method.

use super::{FrameNoise, FrameSynth, RandomField, SynthError};
use embedmatch_core::align::{self, AlignConfig, LearningRate, Method, PaperConfig, Prior};
use embedmatch_core::field::{EmbeddingField, Grid};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::{square_layout, Mea};
use embedmatch_core::stats::percentile_of_sorted;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde::Serialize;
use std::time::Instant;

/// A fix this close to the truth counts as correct for the confidence's precision
/// and recall (the 2 m).
pub const CORRECT_WITHIN_M: f64 = 2.0;

#[derive(Clone, Debug)]
pub struct RobustnessConfig {
    pub trials: usize,
    pub seed: u64,
    pub dims: usize,
    pub frame_m: f64,
    pub window_m: f64,
    pub frame_stride_m: f64,
    pub cell_m: f64,
    pub corr_m: f64,
    /// Side of the generated square field, metres.
    pub field_m: f64,
    pub noise: FrameNoise,
    pub init_error_frac: f64,
    /// Radius the truth is assumed within; `None`: the initial error plus one cell.
    pub emax_m: Option<f64>,
    /// Share of trials whose prior is put beyond e_max on purpose (must be rejected).
    pub outside_share: f64,
    pub methods: Vec<Method>,
    /// Keep every trial's outcome in the report (for calibration and plots).
    pub keep_records: bool,
    /// How the paper optimiser sets its learning rate.
    pub paper_rate: LearningRate,
}

impl Default for RobustnessConfig {
    fn default() -> Self {
        Self {
            trials: 200,
            seed: 1,
            dims: 512,
            frame_m: 64.0,
            window_m: 16.0,
            frame_stride_m: 4.0,
            cell_m: 4.0,
            corr_m: 8.0,
            field_m: 256.0,
            noise: FrameNoise {
                noise_deg: 60.0,
                dropout: 0.1,
                shift: 0.3,
            },
            init_error_frac: 0.3,
            emax_m: None,
            outside_share: 0.0,
            methods: vec![Method::Paper, Method::Adam, Method::Search, Method::Global],
            keep_records: false,
            paper_rate: PaperConfig::default().rate,
        }
    }
}

impl RobustnessConfig {
    pub fn init_error_m(&self) -> f64 {
        self.init_error_frac * self.frame_m
    }

    pub fn emax(&self) -> f64 {
        self.emax_m.unwrap_or(self.init_error_m() + self.cell_m)
    }

    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |s: &str| Err(SynthError::Invalid(s.to_string()));
        let pos = |v: f64| v.is_finite() && v > 0.0;
        const MAX_TRIALS: usize = 1_000_000;
        if self.trials == 0 || self.trials > MAX_TRIALS {
            return Err(SynthError::Invalid(format!(
                "--trials must be 1–{MAX_TRIALS}, got {}",
                self.trials
            )));
        }
        if self.dims == 0 || self.dims > embedmatch_core::field::MAX_DIMS {
            return Err(SynthError::Invalid(format!(
                "--dims must be 1–{}, got {}",
                embedmatch_core::field::MAX_DIMS,
                self.dims
            )));
        }
        for (name, v) in [
            ("--frame-m", self.frame_m),
            ("--window-m", self.window_m),
            ("--frame-stride-m", self.frame_stride_m),
            ("--cell-m", self.cell_m),
            ("--corr-m", self.corr_m),
            ("--field-m", self.field_m),
        ] {
            if !pos(v) {
                return Err(SynthError::Invalid(format!(
                    "{name} must be a positive number of metres, got {v}"
                )));
            }
        }
        if self.window_m > self.frame_m {
            return bad("--window-m is larger than the frame (--frame-m)");
        }
        if !(self.init_error_frac.is_finite() && self.init_error_frac >= 0.0) {
            return bad("--init-error-frac must be a non-negative number");
        }
        if let Some(e) = self.emax_m {
            if !pos(e) {
                return bad("--emax-m must be a positive number of metres");
            }
        }
        if !(self.outside_share.is_finite() && (0.0..=1.0).contains(&self.outside_share)) {
            return bad("--outside-share must be in [0, 1]");
        }
        if self.methods.is_empty() {
            return bad("no method selected");
        }
        self.noise.validate()?;
        // The truth, the prior and the frame around both must fit inside the field.
        let need = self.frame_m + 2.0 * (self.emax() * 2.5 + self.cell_m);
        if self.field_m < need {
            return Err(SynthError::Invalid(format!(
                "--field-m {} is too small for this frame and e_max (needs at least {need:.0} m)",
                self.field_m
            )));
        }
        if (self.field_m / self.cell_m) > 20_000.0 {
            return bad("field would have more than 20000 cells per side");
        }
        Ok(())
    }
}

/// One method's scores over all trials.
#[derive(Clone, Debug, Serialize)]
pub struct MethodReport {
    pub method: String,
    pub trials: usize,
    /// Trials whose prior lay beyond e_max on purpose.
    pub outside_trials: usize,
    pub success_rate_0_5m: f64,
    pub success_rate_1m: f64,
    pub success_rate_2m: f64,
    pub median_error_m: f64,
    pub p95_error_m: f64,
    pub mean_evaluations: f64,
    pub mean_confidence_evaluations: f64,
    pub mean_time_ms: f64,
    pub accepted: usize,
    /// Accepted fixes within 2 m, over accepted fixes (1 when none accepted).
    pub accepted_precision: f64,
    /// Correct (within 2 m) fixes that were accepted, over correct fixes.
    pub accepted_recall: f64,
    /// Accepted fixes among the trials whose truth lay beyond e_max.
    pub outside_accepted: usize,
    /// Trials where alignment failed outright (no coverage).
    pub failures: usize,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub records: Vec<TrialRecord>,
}

/// One trial's outcome, kept when [`RobustnessConfig::keep_records`] is set.
#[derive(Clone, Debug, Serialize)]
pub struct TrialRecord {
    pub error_m: f64,
    pub outside: bool,
    pub score: f64,
    pub margin: f64,
    pub z: f64,
    pub on_rim: bool,
    pub accepted: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct RobustnessReport {
    pub trials: usize,
    pub dims: usize,
    pub frame_m: f64,
    pub window_m: f64,
    pub windows_per_frame: usize,
    pub cell_m: f64,
    pub corr_m: f64,
    pub init_error_m: f64,
    pub emax_m: f64,
    pub noise_deg: f64,
    pub dropout: f64,
    pub shift: f64,
    pub methods: Vec<MethodReport>,
}

/// Writes the true vector at a map point; false where there is none.
type VectorSource<'a> = Box<dyn Fn(Point, &mut [f32]) -> bool + Sync + 'a>;

/// One synthetic trial: a frame, its truth and its prior.
struct Trial {
    frame: embedmatch_core::mea::WindowSet,
    truth: Point,
    prior: Point,
    outside: bool,
}

/// Runs the robustness experiment on a field generated from `cfg`, or on `field`
/// when given (frames are then sampled from the field itself).
pub fn run(
    cfg: &RobustnessConfig,
    field: Option<&dyn EmbeddingField>,
) -> Result<RobustnessReport, SynthError> {
    cfg.validate()?;
    let generated;
    let world;
    let (field, source): (&dyn EmbeddingField, VectorSource) = match field {
        Some(f) => {
            let grid = f.grid();
            if grid.dims == 0 {
                return Err(SynthError::Invalid("field has no dimensions".into()));
            }
            (
                f,
                Box::new(move |p, out: &mut [f32]| f.sample(p, out).is_ok()),
            )
        }
        None => {
            world = RandomField::new(cfg.dims, cfg.corr_m, cfg.seed)?;
            let n = (cfg.field_m / cfg.cell_m).floor() as usize + 1;
            let grid = Grid::local(
                Point::new(0.0, (n - 1) as f64 * cfg.cell_m),
                cfg.cell_m,
                cfg.window_m,
                [n, n],
                cfg.dims,
            );
            generated = world.rasterize(grid)?;
            let w = &world;
            (
                &generated,
                Box::new(move |p, out: &mut [f32]| {
                    w.eval(p, out);
                    true
                }),
            )
        }
    };
    let dims = field.dims();
    let offsets = square_layout(cfg.frame_m, cfg.window_m, cfg.frame_stride_m)?;
    let synth = FrameSynth::new(dims, offsets.clone(), cfg.noise, cfg.seed)?;
    let extent = field.grid().extent();
    let emax = cfg.emax();
    let init = cfg.init_error_m();
    let mut rng = StdRng::seed_from_u64(cfg.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let mut trials = Vec::with_capacity(cfg.trials);
    for i in 0..cfg.trials {
        let outside = (i as f64) < cfg.outside_share * cfg.trials as f64;
        let dist = if outside {
            emax * rng.random_range(1.5..2.5)
        } else {
            init
        };
        let inner = extent.shrunk(0.5 * cfg.frame_m + dist + cfg.cell_m);
        if inner.is_empty() {
            return Err(SynthError::Invalid(
                "field is too small for this frame and e_max".into(),
            ));
        }
        let truth = Point::new(
            rng.random_range(inner.min_x..=inner.max_x),
            rng.random_range(inner.min_y..=inner.max_y),
        );
        let a = rng.random_range(0.0..std::f64::consts::TAU);
        let prior = truth + Point::new(a.cos(), a.sin()) * dist;
        let frame = synth.frame(&source, truth, &mut rng)?;
        trials.push(Trial {
            frame,
            truth,
            prior,
            outside,
        });
    }
    let mut config = AlignConfig::default();
    config.paper.frame_width_m = cfg.frame_m;
    config.paper.rate = cfg.paper_rate;
    let methods = cfg
        .methods
        .iter()
        .map(|&m| score_method(field, &trials, m, emax, &config, cfg.keep_records))
        .collect();
    Ok(RobustnessReport {
        trials: cfg.trials,
        dims,
        frame_m: cfg.frame_m,
        window_m: cfg.window_m,
        windows_per_frame: offsets.len(),
        cell_m: field.grid().cell_m,
        corr_m: cfg.corr_m,
        init_error_m: init,
        emax_m: emax,
        noise_deg: cfg.noise.noise_deg,
        dropout: cfg.noise.dropout,
        shift: cfg.noise.shift,
        methods,
    })
}

fn score_method(
    field: &dyn EmbeddingField,
    trials: &[Trial],
    method: Method,
    emax: f64,
    config: &AlignConfig,
    keep_records: bool,
) -> MethodReport {
    let mut records = Vec::new();
    let mut errors = Vec::new();
    let (mut evals, mut conf_evals, mut time_ms) = (0usize, 0usize, 0.0f64);
    let (mut accepted, mut accepted_correct, mut correct) = (0usize, 0usize, 0usize);
    let (mut outside_trials, mut outside_accepted, mut failures) = (0, 0, 0);
    for t in trials {
        let mea = Mea::new(field, &t.frame);
        let prior = Prior {
            position: t.prior,
            emax_m: emax,
        };
        let start = Instant::now();
        let fix = align::align(&mea, method, Some(prior), config);
        time_ms += start.elapsed().as_secs_f64() * 1e3;
        outside_trials += usize::from(t.outside);
        let Ok(fix) = fix else {
            failures += 1;
            continue;
        };
        evals += fix.evaluations;
        conf_evals += fix.confidence_evaluations;
        let err = fix.position.distance(t.truth);
        let ok = err <= CORRECT_WITHIN_M;
        // Beyond e_max a local method cannot succeed; only `global` is scored there.
        if !t.outside || method == Method::Global {
            errors.push(err);
        }
        correct += usize::from(ok);
        if keep_records {
            records.push(TrialRecord {
                error_m: err,
                outside: t.outside,
                score: fix.score,
                margin: fix.confidence.margin,
                z: fix.confidence.z,
                on_rim: fix.confidence.on_rim,
                accepted: fix.confidence.accepted,
            });
        }
        if fix.confidence.accepted {
            accepted += 1;
            accepted_correct += usize::from(ok);
            outside_accepted += usize::from(t.outside);
        }
    }
    let scored = errors.len().max(1) as f64;
    errors.sort_by(f64::total_cmp);
    let rate = |r: f64| errors.iter().filter(|&&e| e <= r).count() as f64 / scored;
    let ran = (trials.len() - failures).max(1) as f64;
    MethodReport {
        method: method.name().to_string(),
        trials: trials.len(),
        outside_trials,
        success_rate_0_5m: rate(0.5),
        success_rate_1m: rate(1.0),
        success_rate_2m: rate(2.0),
        median_error_m: quantile(&errors, 0.5),
        p95_error_m: quantile(&errors, 0.95),
        mean_evaluations: evals as f64 / ran,
        mean_confidence_evaluations: conf_evals as f64 / ran,
        mean_time_ms: time_ms / trials.len().max(1) as f64,
        accepted,
        accepted_precision: if accepted == 0 {
            1.0
        } else {
            accepted_correct as f64 / accepted as f64
        },
        accepted_recall: if correct == 0 {
            0.0
        } else {
            accepted_correct as f64 / correct as f64
        },
        outside_accepted,
        failures,
        records,
    }
}

/// Nearest-rank quantile of sorted values ([`embedmatch_core::stats`]); NaN when
/// there are none.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    percentile_of_sorted(sorted, q).unwrap_or(f64::NAN)
}
