//! `embedmatch bench-synth`: the optimisers' robustness on synthetic fields.

use anyhow::Context;
use embedmatch_core::align::{LearningRate, Method, PaperConfig};
use embedmatch_sim::robustness::{self, RobustnessConfig, RobustnessReport};
use embedmatch_sim::FrameNoise;

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Frames to align per method.
    #[arg(long, default_value_t = 200)]
    trials: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Embedding dimension (CLIP ViT-B/32: 512).
    #[arg(long, default_value_t = 512)]
    dims: usize,
    /// Frame width on the ground, metres (a 512 px frame at 0.125 m/px).
    #[arg(long, default_value_t = 64.0)]
    frame_m: f64,
    /// Window size, metres (paper: ¼ of the frame).
    #[arg(long, default_value_t = 16.0)]
    window_m: f64,
    /// Stride of the frame's windows, metres (paper: 1/16 of the frame).
    #[arg(long, default_value_t = 4.0)]
    frame_stride_m: f64,
    /// Field cell size, metres.
    #[arg(long, default_value_t = 4.0)]
    cell_m: f64,
    /// Correlation length of the synthetic field, metres.
    #[arg(long, default_value_t = 8.0)]
    corr_m: f64,
    /// Side of the square synthetic field, metres.
    #[arg(long, default_value_t = 256.0)]
    field_m: f64,
    /// Angle between each window's true and observed vector, degrees.
    #[arg(long, default_value_t = 60.0)]
    noise_deg: f64,
    /// Share of windows occluded (one contiguous patch).
    #[arg(long, default_value_t = 0.1)]
    dropout: f64,
    /// Domain shift shared by all windows (tan of the angle it turns vectors by).
    #[arg(long, default_value_t = 0.3)]
    shift: f64,
    /// Initial error as a fraction of the frame width (paper: 0.3, i.e. 19 m).
    #[arg(long, default_value_t = 0.3)]
    init_error_frac: f64,
    /// Radius the truth is assumed within, metres [default: initial error + one cell].
    #[arg(long)]
    emax_m: Option<f64>,
    /// Share of trials with the truth deliberately beyond e_max.
    #[arg(long, default_value_t = 0.0)]
    outside_share: f64,
    /// Methods to run (repeat the option); all when omitted.
    #[arg(long, value_parser = crate::choice::parser::<Method>())]
    method: Vec<Method>,
    /// Include every trial's outcome in the JSON (calibration of the confidence).
    #[arg(long, requires = "json")]
    records: bool,
    /// How the paper optimiser sets its learning rate: `contrast:ALPHA` (α·h² over
    /// the MEA contrast of the e_max disk), `first-step:SHARE` (the first step
    /// this share of the frame width long) or `fixed:RATE` (m² per unit of
    /// gradient).
    #[arg(long, default_value_t = PaperConfig::default().rate)]
    paper_rate: LearningRate,
    /// One JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Run against this field on disk (`.emf` file or region directory) instead of a
    /// generated one; --dims, --cell-m and --field-m are then taken from it.
    #[arg(long)]
    field: Option<std::path::PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let field = match &a.field {
        Some(path) => Some(
            embedmatch_core::field::open_field(path)
                .with_context(|| format!("--field {}", path.display()))?,
        ),
        None => None,
    };
    let mut cfg = RobustnessConfig {
        trials: a.trials,
        seed: a.seed,
        dims: a.dims,
        frame_m: a.frame_m,
        window_m: a.window_m,
        frame_stride_m: a.frame_stride_m,
        cell_m: a.cell_m,
        corr_m: a.corr_m,
        field_m: a.field_m,
        noise: FrameNoise {
            noise_deg: a.noise_deg,
            dropout: a.dropout,
            shift: a.shift,
        },
        init_error_frac: a.init_error_frac,
        emax_m: a.emax_m,
        outside_share: a.outside_share,
        methods: if a.method.is_empty() {
            Method::ALL.to_vec()
        } else {
            a.method
        },
        keep_records: a.records,
        paper_rate: a.paper_rate,
    };
    if let Some(f) = &field {
        let g = f.grid();
        let e = g.extent();
        cfg.dims = g.dims;
        cfg.cell_m = g.cell_m;
        cfg.field_m = e.width().min(e.height());
    }
    let report = robustness::run(&cfg, field.as_deref()).context("bench-synth")?;
    if a.json {
        outln!("{}", serde_json::to_string(&report)?)?;
    } else {
        print_table(&report)?;
    }
    Ok(())
}

fn print_table(r: &RobustnessReport) -> anyhow::Result<()> {
    outln!(
        "synthetic field: D={} corr={} m cell={} m | frame {} m, {} windows of {} m | noise {}°, dropout {}, shift {} | init error {:.1} m, e_max {:.1} m | {} trials",
        r.dims, r.corr_m, r.cell_m, r.frame_m, r.windows_per_frame, r.window_m, r.noise_deg,
        r.dropout, r.shift, r.init_error_m, r.emax_m, r.trials
    )?;
    outln!(
        "{:<7} {:>7} {:>7} {:>7} {:>9} {:>9} {:>8} {:>9} {:>8} {:>9} {:>7}",
        "method",
        "≤0.5m",
        "≤1m",
        "≤2m",
        "median m",
        "p95 m",
        "evals",
        "time ms",
        "accept",
        "precision",
        "recall"
    )?;
    for m in &r.methods {
        outln!(
            "{:<7} {:>6.1}% {:>6.1}% {:>6.1}% {:>9.3} {:>9.3} {:>8.1} {:>9.3} {:>7.1}% {:>8.1}% {:>6.1}%",
            m.method,
            100.0 * m.success_rate_0_5m,
            100.0 * m.success_rate_1m,
            100.0 * m.success_rate_2m,
            m.median_error_m,
            m.p95_error_m,
            m.mean_evaluations + m.mean_confidence_evaluations,
            m.mean_time_ms,
            100.0 * m.accepted as f64 / m.trials.max(1) as f64,
            100.0 * m.accepted_precision,
            100.0 * m.accepted_recall,
        )?;
    }
    Ok(())
}
