//! Executing a prep plan: per tile, bands rendered on one thread while the previous
//! band is embedded and written on another, rows written as they are done.

use super::coverage::{region_coverage, Coverage};
use super::plan::PrepPlan;
use super::shard::{self, Shard, ShardManifest};
use super::state::{self, PrepState, Start};
use super::{PrepError, PrepSettings};
use embedmatch_core::field::{
    partial_path, write_manifest, EmfInfo, FieldError, FieldMetadata, FieldWriter, Grid, MmapField,
    Provenance, Region, RegionManifest, SourceRaster, TileEntry, DEFAULT_BLOCK_ROWS,
};
use embedmatch_core::geo::raster::VALID;
use embedmatch_core::geo::{Mosaic, MosaicImage};
use embedmatch_embed::{Embedder, NorthUpImage, WindowSpec};
use serde::Serialize;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::time::{Duration, Instant};

/// Bands rendered ahead of the one being embedded. One keeps the model busy while
/// the next band is decoded and resampled, and bounds memory to about three bands.
const PREFETCH_BANDS: usize = 1;

/// One prep run.
pub struct PrepJob<'a> {
    pub mosaic: &'a Mosaic,
    pub embedder: &'a dyn Embedder,
    pub settings: PrepSettings,
    /// Fingerprints of the inputs ([`super::inputs::fingerprint`]).
    pub sources: Vec<SourceRaster>,
    /// Tool, version and reproducing command; its `settings` are filled in from
    /// [`PrepJob::settings`] (entries already there are kept).
    pub provenance: Provenance,
    pub out_dir: PathBuf,
    /// Continue an interrupted run in `out_dir` instead of refusing it.
    pub resume: bool,
    /// Write only this part of the region (and record it in `shards/`), leaving
    /// `region.json` to the finish step; `None` writes the whole region.
    pub shard: Option<Shard>,
    /// Windows per embedder call; `None` embeds a band's windows in one call (what a
    /// dense model needs: one forward pass per band).
    pub windows_per_call: Option<usize>,
    /// Pause after each band (for interruption tests only).
    pub band_delay: Duration,
}

/// Progress of a run, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub enum PrepEvent {
    /// `done` of `total` cells were already written by an earlier run.
    Started { total: usize, done: usize },
    /// This many more cells were written.
    Cells(usize),
}

/// How the run found its output directory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunMode {
    Fresh,
    Resumed,
    AlreadyComplete,
}

/// What a run did.
#[derive(Clone, Debug, Serialize)]
pub struct PrepOutcome {
    pub dir: PathBuf,
    pub mode: RunMode,
    /// The part of the region this run wrote; `None` for the whole region.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    pub grid: Grid,
    /// Tiles this run is responsible for (the shard's, or the region's).
    pub tiles: usize,
    pub skipped_tiles: usize,
    /// Which cells hold embeddings; only for a whole region (a shard alone does
    /// not open as one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coverage: Option<Coverage>,
    /// Cells written by this run (the rest came from an earlier one).
    pub cells_written: usize,
    /// Windows embedded by this run (written cells whose window is imaged).
    pub windows_embedded: usize,
    pub seconds: f64,
    /// Time spent rendering imagery (on the render thread, overlapping the rest).
    pub render_seconds: f64,
    /// Time spent in the embedder.
    pub embed_seconds: f64,
    /// Peak resident memory of the process at the end of the run (VmHWM).
    pub peak_rss_bytes: Option<u64>,
}

impl PrepOutcome {
    pub fn windows_per_second(&self) -> f64 {
        self.windows_embedded as f64 / self.seconds.max(1e-9)
    }

    /// Ground prepped per minute, from the cells this run wrote (one stride² each).
    pub fn km2_per_minute(&self) -> f64 {
        let km2 = self.cells_written as f64 * self.grid.cell_m * self.grid.cell_m / 1e6;
        km2 / (self.seconds.max(1e-9) / 60.0)
    }
}

#[derive(Default)]
struct Counters {
    cells: usize,
    windows: usize,
    render: Duration,
    embed: Duration,
}

/// Plans and runs `job`: the region in `job.out_dir`, whole when this returns `Ok`.
pub fn run_prep(
    job: &PrepJob,
    events: &(dyn Fn(PrepEvent) + Sync),
) -> Result<PrepOutcome, PrepError> {
    let started = Instant::now();
    let identity = job.embedder.identity().clone();
    let plan = plan_of(job)?;
    let mut meta = FieldMetadata::new(
        plan.grid.clone(),
        identity,
        job.sources.clone(),
        job.settings.dtype,
    );
    // The wall-clock time goes to prep.json, not into the tiles: their bytes are a
    // function of the inputs and settings, whichever process writes them.
    meta.created_utc = None;
    meta.block_rows = plan.block_rows;
    let mut provenance = job.provenance.clone();
    for (k, v) in job.settings.to_json() {
        provenance.settings.entry(k).or_insert(v);
    }
    meta.provenance = Some(provenance);
    meta.validate()
        .map_err(|what| PrepError::Settings(format!("field metadata: {what}")))?;
    let mut fresh = PrepState::new(meta, plan.tile_cells, plan.band_rows, plan.tiles.clone());
    if let Some(s) = job.shard {
        let weights = shard::imaged_cells(&plan, job.mosaic.footprints());
        fresh = fresh.sharded(s.count, shard::partition(&weights, s.count));
    }
    let (state, mode) = match state::begin(&job.out_dir, fresh, job.resume, job.shard)? {
        Start::Fresh(s) => (s, RunMode::Fresh),
        Start::Resumed(s) => (s, RunMode::Resumed),
        Start::Complete(s) => (s, RunMode::AlreadyComplete),
    };
    let mine = state.tiles_of(job.shard.unwrap_or(Shard { index: 0, count: 1 }));
    let mut counters = Counters::default();
    if mode != RunMode::AlreadyComplete {
        let total = mine.iter().map(|t| t.rows * t.cols).sum();
        let done = mine
            .iter()
            .map(|t| cells_already_done(&job.out_dir, t))
            .sum();
        events(PrepEvent::Started { total, done });
        for entry in &mine {
            let tile = TileJob {
                job,
                plan: &plan,
                entry,
                meta: tile_metadata(&state.metadata, entry),
            };
            tile.run(&mut counters, events)?;
        }
        match job.shard {
            Some(s) => {
                let (_, plan_sha256) = state::read_with_hash(&job.out_dir)?;
                ShardManifest::write(&job.out_dir, s, &plan_sha256, &mine)?;
            }
            None => {
                let manifest = RegionManifest::new(
                    state.metadata.grid.clone(),
                    state.metadata.embedder.clone(),
                    state.tiles.clone(),
                );
                write_manifest(&job.out_dir, &manifest)?;
            }
        }
    }
    let coverage = match job.shard {
        Some(_) => None,
        None => Some(region_coverage(&Region::open(&job.out_dir)?)?),
    };
    Ok(PrepOutcome {
        dir: job.out_dir.clone(),
        mode,
        shard: job.shard,
        grid: state.metadata.grid.clone(),
        tiles: mine.len(),
        skipped_tiles: plan.skipped_tiles,
        coverage,
        cells_written: counters.cells,
        windows_embedded: counters.windows,
        seconds: started.elapsed().as_secs_f64(),
        render_seconds: counters.render.as_secs_f64(),
        embed_seconds: counters.embed.as_secs_f64(),
        peak_rss_bytes: super::resources::peak_rss_bytes(),
    })
}

/// The tiles and bands of `job`'s region; an error where no tile reaches imagery.
pub(crate) fn plan_of(job: &PrepJob) -> Result<PrepPlan, PrepError> {
    let plan = PrepPlan::new(
        job.mosaic.footprints(),
        job.mosaic.extent(),
        &job.mosaic.target_crs().to_string(),
        &job.settings,
        job.embedder.identity().dims,
        DEFAULT_BLOCK_ROWS,
    )?;
    if plan.tiles.is_empty() {
        return Err(PrepError::TooSmall(
            "no tile of the lattice reaches the imagery".into(),
        ));
    }
    Ok(plan)
}

/// The metadata of one tile: the region's, on the tile's block of the lattice.
pub(crate) fn tile_metadata(region: &FieldMetadata, entry: &TileEntry) -> FieldMetadata {
    let mut m = region.clone();
    let origin = region.grid.cell_center(entry.row0, entry.col0);
    m.grid = Grid {
        origin_x: origin.x,
        origin_y: origin.y,
        rows: entry.rows,
        cols: entry.cols,
        ..region.grid.clone()
    };
    m
}

/// Cells of a tile an earlier run finished, as its files say (for the progress bar).
fn cells_already_done(dir: &Path, entry: &TileEntry) -> usize {
    let path = dir.join(&entry.file);
    if path.exists() {
        return entry.rows * entry.cols;
    }
    match EmfInfo::read(&partial_path(&path)) {
        Ok(info) => (0..info.layout.blocks)
            .filter(|&b| info.done[b as usize])
            .map(|b| {
                let (a, e) = info.layout.block_row_range(b);
                (e - a) as usize * entry.cols
            })
            .sum(),
        Err(_) => 0,
    }
}

/// A band's imagery and which of its windows are imaged.
pub(crate) struct RenderedBand {
    rows: Range<usize>,
    /// Tile-local rows to write, ascending.
    missing: Vec<usize>,
    image: MosaicImage,
    /// Per missing row × column: whether the cell's window is imaged enough.
    valid: Vec<bool>,
    /// Window centres (metres from the image's top-left) of the valid cells, in
    /// row-major order.
    centres: Vec<[f64; 2]>,
}

pub(crate) struct TileJob<'a> {
    pub job: &'a PrepJob<'a>,
    pub plan: &'a PrepPlan,
    pub entry: &'a TileEntry,
    pub meta: FieldMetadata,
}

impl TileJob<'_> {
    fn run(
        &self,
        counters: &mut Counters,
        events: &(dyn Fn(PrepEvent) + Sync),
    ) -> Result<(), PrepError> {
        let path = self.job.out_dir.join(&self.entry.file);
        if path.exists() {
            // Finished by an earlier run: kept only if it is the tile this run makes.
            let done = MmapField::open(&path)?;
            if let Some(field) = done.metadata().first_difference(&self.meta) {
                return Err(FieldError::MetadataMismatch { path, field }.into());
            }
            return Ok(());
        }
        let writer = FieldWriter::create(&path, self.meta.clone())?;
        let missing = writer.missing_rows();
        let bands: Vec<(Range<usize>, Vec<usize>)> = self
            .plan
            .bands(self.entry)
            .into_iter()
            .map(|b| {
                let m: Vec<usize> = missing.iter().copied().filter(|r| b.contains(r)).collect();
                (b, m)
            })
            .filter(|(_, m)| !m.is_empty())
            .collect();
        let mut render_time = Duration::ZERO;
        let result = std::thread::scope(|s| {
            let (tx, rx) = sync_channel::<Result<RenderedBand, PrepError>>(PREFETCH_BANDS);
            let render_time = &mut render_time;
            let producer = s.spawn(move || {
                for (rows, missing) in bands {
                    let t = Instant::now();
                    let band = self.render(rows, missing);
                    *render_time += t.elapsed();
                    let failed = band.is_err();
                    if tx.send(band).is_err() || failed {
                        break;
                    }
                }
            });
            let mut result = Ok(());
            for band in &rx {
                if let Err(e) =
                    band.and_then(|b| self.embed_and_write(&writer, b, counters, events))
                {
                    result = Err(e);
                    break;
                }
                if !self.job.band_delay.is_zero() {
                    std::thread::sleep(self.job.band_delay);
                }
            }
            drop(rx);
            if producer.join().is_err() {
                result = Err(PrepError::Embedder("the render thread panicked".into()));
            }
            result
        });
        counters.render += render_time;
        result?;
        writer.finish()?;
        Ok(())
    }

    /// The imagery of tile-local `rows` and which windows of the `missing` ones
    /// are imaged enough to embed.
    pub(crate) fn render(
        &self,
        rows: Range<usize>,
        missing: Vec<usize>,
    ) -> Result<RenderedBand, PrepError> {
        let r = self.plan.band_render(self.entry, rows.clone());
        let image = self
            .job
            .mosaic
            .render(r.top_left, r.width, r.height, self.plan.gsd_m)?;
        let counts = ValidCounts::new(&image);
        let g = &self.plan.grid;
        let gsd = self.plan.gsd_m;
        let half = 0.5 * g.window_m;
        let min_cover = self.job.settings.min_window_coverage;
        let cols = self.entry.cols;
        let mut valid = Vec::with_capacity(missing.len() * cols);
        let mut centres = Vec::new();
        for &row in &missing {
            for col in 0..cols {
                let c = g.cell_center(self.entry.row0 + row, self.entry.col0 + col);
                let (x, y) = (c.x - r.top_left.x, r.top_left.y - c.y);
                let cover = counts.fraction(
                    (x - half) / gsd,
                    (y - half) / gsd,
                    (x + half) / gsd,
                    (y + half) / gsd,
                );
                let ok = cover >= min_cover;
                valid.push(ok);
                if ok {
                    centres.push([x, y]);
                }
            }
        }
        Ok(RenderedBand {
            rows,
            missing,
            image,
            valid,
            centres,
        })
    }

    fn embed_and_write(
        &self,
        writer: &FieldWriter,
        band: RenderedBand,
        counters: &mut Counters,
        events: &(dyn Fn(PrepEvent) + Sync),
    ) -> Result<(), PrepError> {
        let dims = self.meta.grid.dims;
        let cols = self.entry.cols;
        let t = Instant::now();
        let (vectors, band) = self.embed(band)?;
        counters.embed += t.elapsed();
        counters.windows += band.centres.len();
        let mut next = vectors.chunks_exact(dims);
        let mut values = vec![0.0f32; cols * dims];
        for (k, &row) in band.missing.iter().enumerate() {
            let mask = &band.valid[k * cols..(k + 1) * cols];
            for (c, &ok) in mask.iter().enumerate() {
                let dst = &mut values[c * dims..(c + 1) * dims];
                if ok {
                    let v = next.next().ok_or_else(|| {
                        PrepError::Embedder("fewer vectors than imaged windows".into())
                    })?;
                    dst.copy_from_slice(v);
                } else {
                    dst.fill(0.0);
                }
            }
            let all = mask.iter().all(|v| *v);
            writer.write_row_masked(row, &values, (!all).then_some(mask))?;
            counters.cells += cols;
            events(PrepEvent::Cells(cols));
        }
        Ok(())
    }

    /// The vectors of the band's imaged windows, in the order of its centres
    /// (the band comes back without its image, which the embedder consumed).
    pub(crate) fn embed(&self, band: RenderedBand) -> Result<(Vec<f32>, BandWindows), PrepError> {
        let dims = self.meta.grid.dims;
        let embedder = self.job.embedder;
        let RenderedBand {
            rows,
            missing,
            image,
            valid,
            centres,
        } = band;
        let mut vectors = Vec::with_capacity(centres.len() * dims);
        if !centres.is_empty() {
            let image = NorthUpImage {
                rgb: image.rgb,
                gsd_m: image.gsd_m,
                valid: Some(image.valid),
            };
            let per_call = self.job.windows_per_call.unwrap_or(centres.len()).max(1);
            for chunk in centres.chunks(per_call) {
                let spec = WindowSpec {
                    side_m: self.plan.grid.window_m,
                    centres_m: chunk.to_vec(),
                };
                let v =
                    embedder
                        .embed_windows(&image, &spec)
                        .map_err(|source| PrepError::Embed {
                            embedder: embedder.identity().name.clone(),
                            tile: self.entry.file.clone(),
                            rows: rows.clone(),
                            source,
                        })?;
                if v.len() != chunk.len() * dims {
                    return Err(PrepError::Embedder(format!(
                        "{} returned {} values for {} windows of {dims} dims",
                        embedder.identity().name,
                        v.len(),
                        chunk.len()
                    )));
                }
                vectors.extend_from_slice(&v);
            }
        }
        Ok((
            vectors,
            BandWindows {
                missing,
                valid,
                centres,
            },
        ))
    }
}

/// Which of a band's cells were embedded, once its image is gone.
pub(crate) struct BandWindows {
    /// Tile-local rows, ascending.
    pub missing: Vec<usize>,
    /// Per missing row × column: whether the cell's window was embedded.
    pub valid: Vec<bool>,
    /// Centres of the embedded windows.
    pub centres: Vec<[f64; 2]>,
}

/// Summed-area table of a band's validity mask.
struct ValidCounts {
    w: usize,
    h: usize,
    sums: Vec<u32>,
}

impl ValidCounts {
    fn new(image: &MosaicImage) -> Self {
        let (w, h) = (image.valid.width() as usize, image.valid.height() as usize);
        let mut sums = vec![0u32; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0u32;
            for x in 0..w {
                row += u32::from(image.valid.get_pixel(x as u32, y as u32).0[0] == VALID);
                sums[(y + 1) * (w + 1) + x + 1] = sums[y * (w + 1) + x + 1] + row;
            }
        }
        Self { w, h, sums }
    }

    /// Fraction of valid pixels in the pixel box [x0, x1) × [y0, y1) (pixel
    /// coordinates, rounded to whole pixels; outside the image counts as invalid).
    fn fraction(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> f64 {
        let area = ((x1 - x0).round() * (y1 - y0).round()).max(1.0);
        let clamp = |v: f64, n: usize| (v.round().max(0.0) as usize).min(n);
        let (a, b) = (clamp(x0, self.w), clamp(x1, self.w));
        let (c, d) = (clamp(y0, self.h), clamp(y1, self.h));
        if a >= b || c >= d {
            return 0.0;
        }
        let s = |x: usize, y: usize| i64::from(self.sums[y * (self.w + 1) + x]);
        let n = s(b, d) - s(a, d) - s(b, c) + s(a, c);
        n as f64 / area
    }
}
