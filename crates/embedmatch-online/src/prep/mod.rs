//! Offline pre-embedding (`embedmatch-prep`): georeferenced imagery in, an
//! embedding-field region out (DESIGN.md §2).
//!
//! The run is planned as a pure function of the imagery's footprints and the
//! settings ([`plan`]): a lattice of window centres on multiples of the stride,
//! square tiles of it (those that touch imagery), and bands of whole writer row
//! blocks inside each tile. [`run`] renders each band's imagery (with a context
//! margin) from the [`Mosaic`](embedmatch_core::geo::Mosaic), embeds the windows whose ground
//! is imaged with any [`Embedder`](embedmatch_embed::Embedder), and writes the rows into
//! the tile's crash-safe `.emf` as they are done. Memory is bounded by a few bands,
//! whatever the region's size; an interrupted run resumes block by block to the
//! same bytes, because every band is recomputed from the same pixels.
//!
//! Output directory layout: the region's tiles and `region.json` (written last,
//! so that its presence means the region is whole), plus `prep.json`, the plan and
//! provenance that a resume must agree with.

pub mod coverage;
pub mod embedders;
pub mod estimate;
pub mod finish;
pub mod inputs;
pub mod plan;
pub mod resources;
pub mod run;
pub mod settings;
pub mod shard;
pub mod state;

pub use coverage::{region_coverage, Coverage, HoleComponent};
pub use embedders::{
    default_window_m, load_embedder, EmbedderKind, EmbedderProfile, LoadedEmbedder,
};
pub use embedmatch_embed::colour_stats::ColourStatsEmbedder;
pub use estimate::{estimate_plan, PlanEstimate};
pub use finish::{finish_region, FinishEvent, FinishOutcome};
pub use plan::{BandRender, PrepPlan};
pub use run::{run_prep, PrepEvent, PrepJob, PrepOutcome, RunMode};
pub use settings::{window_and_stride_from_camera, PrepSettings};
pub use shard::Shard;

use std::path::PathBuf;

/// Name of the tool in provenance records.
pub const TOOL_NAME: &str = "embedmatch-prep";

#[derive(Debug, thiserror::Error)]
pub enum PrepError {
    #[error("no input rasters: give at least one GeoTIFF, or a PNG/JPEG/TIFF with a world file and --crs")]
    NoInputs,
    #[error(transparent)]
    Mosaic(#[from] embedmatch_core::geo::MosaicError),
    #[error("{0}")]
    Settings(String),
    #[error("{0}")]
    TooSmall(String),
    #[error("{}: already exists; pass --resume to continue that run, or choose another --out", path.display())]
    OutputExists { path: PathBuf },
    #[error("{}: shard {shard} {}; pass --resume to {}", path.display(), if *finished { "is already finished" } else { "was begun by an earlier run" }, if *finished { "check it and stop" } else { "continue it" })]
    ShardBegun {
        path: PathBuf,
        shard: shard::Shard,
        finished: bool,
    },
    #[error("{}: {} of {count} shards not finished ({}): run them (with --resume where one was stopped), then finish again; nothing was written", path.display(), missing.len(), shown_shards(missing))]
    ShardsUnfinished {
        path: PathBuf,
        count: usize,
        missing: Vec<usize>,
    },
    #[error("{}: shard {shard}: {what}; rerun that shard with --resume, then finish again; nothing was written", path.display())]
    ShardDisagrees {
        path: PathBuf,
        shard: shard::Shard,
        what: String,
    },
    #[error("{}: exists but holds no prep run to resume (no {}); choose another --out", path.display(), state::STATE_NAME)]
    NothingToResume { path: PathBuf },
    #[error("{}: cannot resume: {what} differs (was {was}, now {now}); rerun with the original settings, or choose another --out", path.display())]
    ResumeMismatch {
        path: PathBuf,
        what: String,
        was: String,
        now: String,
    },
    #[error("{}: {what}", path.display())]
    State { path: PathBuf, what: String },
    #[error("embedder {embedder} on {tile} rows {rows:?}: {source}")]
    Embed {
        embedder: String,
        tile: String,
        rows: std::ops::Range<usize>,
        source: embedmatch_embed::EmbedError,
    },
    /// What is wrong with the embedder or its output, with no error under it.
    #[error("embedder: {0}")]
    Embedder(String),
    #[error("embedder: {0}")]
    Load(#[source] Box<embedmatch_embed::registry::LoadError>),
    #[error(transparent)]
    Field(#[from] embedmatch_core::field::FieldError),
    /// The region's grid refused before anything is written.
    #[error("{0}")]
    Grid(#[source] embedmatch_core::field::FieldError),
    #[error("{}: {op}: {error}", path.display())]
    Io {
        path: PathBuf,
        op: &'static str,
        #[source]
        error: std::io::Error,
    },
    #[error("{}: not a prep state file: {source}", path.display())]
    StateJson {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{}: {source}", path.display())]
    StateEncode {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
}

impl From<embedmatch_embed::registry::LoadError> for PrepError {
    fn from(e: embedmatch_embed::registry::LoadError) -> Self {
        PrepError::Load(Box::new(e))
    }
}

/// Shard numbers for a message: all of a few, or the first ones and a count.
fn shown_shards(missing: &[usize]) -> String {
    const SHOWN: usize = 12;
    let head: Vec<String> = missing.iter().take(SHOWN).map(|k| k.to_string()).collect();
    match missing.len().checked_sub(SHOWN) {
        Some(more) if more > 0 => format!("{} and {more} more", head.join(", ")),
        _ => head.join(", "),
    }
}

impl PrepError {
    pub(crate) fn io(path: &std::path::Path, op: &'static str, error: std::io::Error) -> Self {
        PrepError::Io {
            path: path.to_path_buf(),
            op,
            error,
        }
    }
}
