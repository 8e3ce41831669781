//! What a prep run will cost, before it runs (`embedmatch-prep --plan-only`):
//! tiles, imaged area, field size per storage dtype, and machine-hours from one
//! band embedded on this machine.
//!
//! The per-window cost is measured, not assumed, because it differs by an order of
//! magnitude between embedders and between CPUs (AVX-512 against AVX2, AMX or
//! not); the band measured is the middle one of the most imaged tile, so that it
//! is representative imagery at the run's own settings.

use super::run::{plan_of, tile_metadata, PrepJob, TileJob};
use super::shard;
use super::PrepError;
use embedmatch_core::field::{FieldMetadata, Grid, Layout, StorageDtype};
use serde::Serialize;
use std::time::Instant;

/// The plan of a run and what it will cost.
#[derive(Clone, Debug, Serialize)]
pub struct PlanEstimate {
    pub grid: Grid,
    pub tiles: usize,
    pub skipped_tiles: usize,
    /// Cells of the kept tiles.
    pub cells: usize,
    /// Cells whose window is estimated to be imaged (what costs embedding time).
    pub imaged_cells: f64,
    pub imaged_km2: f64,
    /// Size of the region's tile files in each storage dtype (the chosen one first).
    pub field_bytes: Vec<FieldSize>,
    /// How the tiles split into the requested number of shards, if one was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shards: Option<ShardLoad>,
    /// One band embedded on this machine, if measured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<Throughput>,
}

#[derive(Clone, Debug, Serialize)]
pub struct FieldSize {
    pub dtype: StorageDtype,
    pub bytes: u64,
}

/// The split of the plan into `count` shards balanced by imaged area.
#[derive(Clone, Debug, Serialize)]
pub struct ShardLoad {
    pub count: usize,
    /// Tiles of the shard with the most imaged cells.
    pub largest_tiles: usize,
    /// Imaged cells of that shard: what sets the run's wall-clock time.
    pub largest_imaged_cells: f64,
}

/// The measured cost of embedding on this machine.
#[derive(Clone, Debug, Serialize)]
pub struct Throughput {
    pub cpu: Option<String>,
    pub threads: usize,
    pub windows: usize,
    pub render_seconds: f64,
    pub embed_seconds: f64,
    /// Windows per second rendering and embedding one after the other: the
    /// estimate is conservative where a run overlaps the two.
    pub windows_per_second: f64,
    /// Peak resident memory of this process after the band (VmHWM): model,
    /// imagery cache and about one band, close to what a run holds.
    pub peak_rss_bytes: Option<u64>,
}

impl PlanEstimate {
    /// Hours of one machine like this one for the whole region.
    pub fn machine_hours(&self) -> Option<f64> {
        let m = self.measured.as_ref()?;
        Some(self.imaged_cells / m.windows_per_second.max(1e-9) / 3600.0)
    }

    /// Wall-clock hours with one machine per shard: the largest shard's.
    pub fn shard_hours(&self) -> Option<f64> {
        let (m, s) = (self.measured.as_ref()?, self.shards.as_ref()?);
        Some(s.largest_imaged_cells / m.windows_per_second.max(1e-9) / 3600.0)
    }
}

/// Plans `job` (nothing is written) and, with `measure`, embeds one band of it.
pub fn estimate_plan(
    job: &PrepJob,
    shards: Option<usize>,
    measure: bool,
) -> Result<PlanEstimate, PrepError> {
    let plan = plan_of(job)?;
    let weights = shard::imaged_cells(&plan, job.mosaic.footprints());
    let imaged_cells: f64 = weights.iter().sum();
    let identity = job.embedder.identity().clone();
    let mut meta = FieldMetadata::new(
        plan.grid.clone(),
        identity,
        job.sources.clone(),
        job.settings.dtype,
    );
    meta.block_rows = plan.block_rows;
    meta.created_utc = None;
    let mut dtypes = vec![job.settings.dtype];
    dtypes.extend(
        [StorageDtype::F32, StorageDtype::F16, StorageDtype::Int8]
            .into_iter()
            .filter(|d| *d != job.settings.dtype),
    );
    let field_bytes = dtypes
        .into_iter()
        .map(|dtype| {
            let bytes = plan
                .tiles
                .iter()
                .map(|t| {
                    let mut m = tile_metadata(&meta, t);
                    m.dtype = dtype;
                    let json_len = serde_json::to_vec(&m).map_or(0, |j| j.len() as u64);
                    Layout::new(&m, json_len).map_or(0, |l| l.file_len())
                })
                .sum();
            FieldSize { dtype, bytes }
        })
        .collect();
    let shards = shards.filter(|&n| n > 1).map(|count| {
        let of = shard::partition(&weights, count);
        let mut load = vec![(0usize, 0.0f64); count];
        for (w, &k) in weights.iter().zip(&of) {
            load[k as usize].0 += 1;
            load[k as usize].1 += w;
        }
        let (largest_tiles, largest_imaged_cells) =
            load.into_iter()
                .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        ShardLoad {
            count,
            largest_tiles,
            largest_imaged_cells,
        }
    });
    let measured = if measure {
        Some(measure_band(job, &plan, &meta, &weights)?)
    } else {
        None
    };
    let cell_km2 = plan.grid.cell_m * plan.grid.cell_m / 1e6;
    Ok(PlanEstimate {
        grid: plan.grid.clone(),
        tiles: plan.tiles.len(),
        skipped_tiles: plan.skipped_tiles,
        cells: plan.planned_cells(),
        imaged_cells,
        imaged_km2: imaged_cells * cell_km2,
        field_bytes,
        shards,
        measured,
    })
}

/// Renders and embeds the middle band of the most imaged tile, timing each.
fn measure_band(
    job: &PrepJob,
    plan: &super::PrepPlan,
    meta: &FieldMetadata,
    weights: &[f64],
) -> Result<Throughput, PrepError> {
    let heaviest = weights
        .iter()
        .enumerate()
        .fold(0, |best, (i, w)| if *w > weights[best] { i } else { best });
    let entry = &plan.tiles[heaviest];
    let bands = plan.bands(entry);
    let rows = bands[bands.len() / 2].clone();
    let tile = TileJob {
        job,
        plan,
        entry,
        meta: tile_metadata(meta, entry),
    };
    let t = Instant::now();
    let band = tile.render(rows.clone(), rows.collect())?;
    let render_seconds = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (_, done) = tile.embed(band)?;
    let embed_seconds = t.elapsed().as_secs_f64();
    let windows = done.centres.len();
    if windows == 0 {
        return Err(PrepError::TooSmall(format!(
            "{}: the band measured holds no imaged window",
            entry.file
        )));
    }
    Ok(Throughput {
        cpu: super::resources::cpu_model(),
        threads: rayon::current_num_threads(),
        windows,
        render_seconds,
        embed_seconds,
        windows_per_second: windows as f64 / (render_seconds + embed_seconds).max(1e-9),
        peak_rss_bytes: super::resources::peak_rss_bytes(),
    })
}
