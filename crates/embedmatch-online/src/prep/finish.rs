//! The last step of a sharded prep run (`embedmatch-prep --finish DIR`): check
//! that every shard finished, to the same plan, with the tiles it recorded, then
//! write `region.json`, after which the region opens.
//!
//! Nothing is written unless every check passes, so a region whose manifest
//! exists is whole however its shards were scheduled, killed and resumed.

use super::coverage::{region_coverage, Coverage};
use super::shard::{Shard, ShardManifest};
use super::state;
use super::PrepError;
use embedmatch_core::field::{write_manifest, Grid, Region, RegionManifest, MANIFEST_NAME};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What the finish step found and did.
#[derive(Clone, Debug, Serialize)]
pub struct FinishOutcome {
    pub dir: PathBuf,
    /// Whether `region.json` was already there (and agreed with the shards).
    pub already_complete: bool,
    pub shards: usize,
    pub tiles: usize,
    /// Bytes of tile files checked against their recorded SHA-256.
    pub bytes_checked: u64,
    pub grid: Grid,
    pub coverage: Coverage,
    pub seconds: f64,
}

/// Progress of the checks, in tile bytes, for a progress bar.
#[derive(Clone, Copy, Debug)]
pub enum FinishEvent {
    Started { total_bytes: u64 },
    Checked { bytes: u64 },
}

/// Checks the shards of the run in `dir` and writes its `region.json`.
pub fn finish_region(
    dir: &Path,
    events: &(dyn Fn(FinishEvent) + Sync),
) -> Result<FinishOutcome, PrepError> {
    let started = std::time::Instant::now();
    let (plan, plan_sha256) = state::read_with_hash(dir)?;
    let count = plan.shard_count;
    let shards: Vec<Shard> = (0..count).map(|index| Shard { index, count }).collect();
    let mut manifests = Vec::with_capacity(count);
    let mut missing = Vec::new();
    for &s in &shards {
        match ShardManifest::read(dir, s)? {
            Some(m) => manifests.push(m),
            None if count == 1 && dir.join(MANIFEST_NAME).exists() => {
                // A run of one process writes region.json itself, no shard record.
                return already_finished(dir, &plan, started);
            }
            None => missing.push(s.index),
        }
    }
    if !missing.is_empty() {
        return Err(PrepError::ShardsUnfinished {
            path: dir.to_path_buf(),
            count,
            missing,
        });
    }
    for m in &manifests {
        let disagree = |what: String| PrepError::ShardDisagrees {
            path: dir.to_path_buf(),
            shard: m.shard,
            what,
        };
        if m.plan_sha256 != plan_sha256 {
            return Err(disagree(format!(
                "it worked to another {} (SHA-256 {}, the directory's is {plan_sha256})",
                state::STATE_NAME,
                m.plan_sha256
            )));
        }
        let planned: Vec<&str> = plan
            .tiles_of(m.shard)
            .iter()
            .map(|t| t.file.as_str())
            .collect();
        let recorded: Vec<&str> = m.tiles.iter().map(|t| t.file.as_str()).collect();
        if planned != recorded {
            return Err(disagree(format!(
                "it records {} tiles where the plan gives it {}",
                recorded.len(),
                planned.len()
            )));
        }
    }
    let total_bytes = manifests
        .iter()
        .flat_map(|m| &m.tiles)
        .map(|t| t.bytes)
        .sum();
    events(FinishEvent::Started { total_bytes });
    for m in &manifests {
        for t in &m.tiles {
            let path = dir.join(&t.file);
            let bytes = std::fs::symlink_metadata(&path)
                .map_err(|e| PrepError::io(&path, "cannot read", e))?
                .len();
            let sha256 = super::inputs::sha256_file(&path)?;
            if bytes != t.bytes || sha256 != t.sha256 {
                return Err(PrepError::ShardDisagrees {
                    path: dir.to_path_buf(),
                    shard: m.shard,
                    what: format!(
                        "{} is not the file it wrote ({bytes} bytes, SHA-256 {sha256}; recorded {} bytes, {})",
                        t.file, t.bytes, t.sha256
                    ),
                });
            }
            events(FinishEvent::Checked { bytes });
        }
    }
    let manifest = RegionManifest::new(
        plan.metadata.grid.clone(),
        plan.metadata.embedder.clone(),
        plan.tiles.clone(),
    );
    let already_complete = dir.join(MANIFEST_NAME).exists();
    if !already_complete {
        write_manifest(dir, &manifest)?;
    }
    let region = Region::open(dir)?;
    Ok(FinishOutcome {
        dir: dir.to_path_buf(),
        already_complete,
        shards: count,
        tiles: plan.tiles.len(),
        bytes_checked: total_bytes,
        grid: plan.metadata.grid.clone(),
        coverage: region_coverage(&region)?,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The outcome for a directory a single process already made whole.
fn already_finished(
    dir: &Path,
    plan: &state::PrepState,
    started: std::time::Instant,
) -> Result<FinishOutcome, PrepError> {
    let region = Region::open(dir)?;
    Ok(FinishOutcome {
        dir: dir.to_path_buf(),
        already_complete: true,
        shards: 1,
        tiles: plan.tiles.len(),
        bytes_checked: 0,
        grid: plan.metadata.grid.clone(),
        coverage: region_coverage(&region)?,
        seconds: started.elapsed().as_secs_f64(),
    })
}
