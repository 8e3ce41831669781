//! `prep.json`: the plan and provenance of a run, written before any tile, so that
//! `--resume` can check at once that it continues the same computation, and the
//! shards of one run ([`super::shard`]) that they work to one plan.

use super::shard::Shard;
use super::PrepError;
use embedmatch_core::field::{partial_path, FieldMetadata, TileEntry, MANIFEST_NAME};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// File name of the run state inside the output directory.
pub const STATE_NAME: &str = "prep.json";
const STATE_FORMAT: &str = "embedmatch-prep-state";
const STATE_VERSION: u32 = 1;
/// Longest value shown in a resume-mismatch message.
const MAX_SHOWN_VALUE_CHARS: usize = 96;
/// Largest state file read back (bytes): a tile entry is about 100 bytes, so this
/// holds the plan of a region of several million tiles.
const MAX_STATE_BYTES: u64 = 1 << 30;

/// Everything that determines the bytes of a region.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrepState {
    pub format: String,
    pub version: u32,
    /// The metadata each tile is written with; its grid is the region lattice.
    pub metadata: FieldMetadata,
    pub tile_cells: usize,
    pub band_rows: usize,
    /// The tiles of the region (those that touch imagery).
    pub tiles: Vec<TileEntry>,
    /// How many shards the tiles are split into (1: one process does them all).
    #[serde(default = "one")]
    pub shard_count: usize,
    /// The shard of each tile, in the order of `tiles` (empty for one shard).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tile_shards: Vec<u32>,
    /// RFC 3339 UTC time the run began: the run's record of when, kept out of
    /// the tiles so that their bytes depend on the inputs and settings only.
    #[serde(default)]
    pub started_utc: String,
}

fn one() -> usize {
    1
}

impl PrepState {
    pub fn new(
        metadata: FieldMetadata,
        tile_cells: usize,
        band_rows: usize,
        tiles: Vec<TileEntry>,
    ) -> Self {
        Self {
            format: STATE_FORMAT.into(),
            version: STATE_VERSION,
            metadata,
            tile_cells,
            band_rows,
            tiles,
            shard_count: 1,
            tile_shards: Vec::new(),
            started_utc: embedmatch_core::field::utc_now_rfc3339(),
        }
    }

    /// The plan split into `count` shards of the given tile assignment
    /// ([`super::shard::partition`]).
    pub fn sharded(mut self, count: usize, tile_shards: Vec<u32>) -> Self {
        debug_assert_eq!(tile_shards.len(), self.tiles.len());
        self.shard_count = count;
        self.tile_shards = if count > 1 { tile_shards } else { Vec::new() };
        self
    }

    /// The tiles `shard` writes (all of them for a run of one shard).
    pub fn tiles_of(&self, shard: Shard) -> Vec<&TileEntry> {
        self.tiles
            .iter()
            .enumerate()
            .filter(|(i, _)| {
                self.tile_shards
                    .get(*i)
                    .map_or(shard.index == 0, |&k| k as usize == shard.index)
            })
            .map(|(_, t)| t)
            .collect()
    }

    /// What a resume must agree on, most telling first: not file paths or the
    /// creation time (the same inputs may be reached by another path), but every
    /// number and hash.
    fn resume_key(&self) -> Vec<(&'static str, Value)> {
        let m = &self.metadata;
        let settings = m
            .provenance
            .as_ref()
            .map(|p| Value::Object(p.settings.clone()))
            .unwrap_or(Value::Null);
        let hashes: Vec<&str> = m.sources.iter().map(|s| s.sha256.as_str()).collect();
        vec![
            ("embedder", to_json(&m.embedder)),
            ("inputs", serde_json::json!(hashes)),
            ("settings", settings),
            ("dtype", to_json(&m.dtype)),
            ("grid", to_json(&m.grid)),
            ("block_rows", m.block_rows.into()),
            ("tile_cells", self.tile_cells.into()),
            ("band_rows", self.band_rows.into()),
            ("tiles", to_json(&self.tiles)),
            ("shard_count", self.shard_count.into()),
            ("tile_shards", to_json(&self.tile_shards)),
        ]
    }
}

/// A plain struct of numbers and strings as JSON (cannot fail for these types).
fn to_json<T: Serialize>(v: &T) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// How a run starts in its output directory.
#[derive(Debug)]
pub enum Start {
    /// A new run (or a shard that had not begun); the state was written or joined.
    Fresh(PrepState),
    /// Continues an interrupted run (the stored state, with its original provenance).
    Resumed(PrepState),
    /// The region (or this shard of it) is already whole.
    Complete(PrepState),
}

/// Claims `dir` for the run described by `new`.
///
/// A whole run (`shard` `None`) starts fresh in a new or empty directory; an
/// existing run is continued only with `resume` and identical settings. A shard
/// joins the plan it finds (the first shard to arrive writes it; every other must
/// agree with it on everything, shard count included) and needs `resume` only
/// where it had itself begun.
pub fn begin(
    dir: &Path,
    new: PrepState,
    resume: bool,
    shard: Option<Shard>,
) -> Result<Start, PrepError> {
    if dir.exists() && !dir.is_dir() {
        return Err(PrepError::State {
            path: dir.to_path_buf(),
            what: "exists and is not a directory".into(),
        });
    }
    let Some(shard) = shard else {
        return begin_whole(dir, new, resume);
    };
    let state_path = dir.join(STATE_NAME);
    let stored = if state_path.exists() {
        read_agreeing(dir, &new)?
    } else if holds_only_leftovers(dir)? {
        std::fs::create_dir_all(dir).map_err(|e| PrepError::io(dir, "cannot create", e))?;
        if write_state_new(dir, &new)? {
            new
        } else {
            // Another shard wrote the plan first.
            read_agreeing(dir, &new)?
        }
    } else {
        return Err(PrepError::OutputExists {
            path: dir.to_path_buf(),
        });
    };
    let finished = shard.manifest_path(dir).exists();
    let begun = finished
        || stored.tiles_of(shard).iter().any(|t| {
            let path = dir.join(&t.file);
            path.exists() || partial_path(&path).exists()
        });
    if begun && !resume {
        return Err(PrepError::ShardBegun {
            path: dir.to_path_buf(),
            shard,
            finished,
        });
    }
    Ok(if finished {
        Start::Complete(stored)
    } else if begun {
        Start::Resumed(stored)
    } else {
        Start::Fresh(stored)
    })
}

fn begin_whole(dir: &Path, new: PrepState, resume: bool) -> Result<Start, PrepError> {
    if holds_only_leftovers(dir)? {
        std::fs::create_dir_all(dir).map_err(|e| PrepError::io(dir, "cannot create", e))?;
        write_state(dir, &new)?;
        return Ok(Start::Fresh(new));
    }
    if !resume {
        return Err(PrepError::OutputExists {
            path: dir.to_path_buf(),
        });
    }
    if !dir.join(STATE_NAME).exists() {
        return Err(PrepError::NothingToResume {
            path: dir.to_path_buf(),
        });
    }
    let stored = read_agreeing(dir, &new)?;
    if dir.join(MANIFEST_NAME).exists() {
        Ok(Start::Complete(stored))
    } else {
        Ok(Start::Resumed(stored))
    }
}

/// Whether `dir` is absent or holds nothing but temporary files a killed writer
/// of the state left (which do not make a run).
fn holds_only_leftovers(dir: &Path) -> Result<bool, PrepError> {
    if !dir.exists() {
        return Ok(true);
    }
    let leftover = format!("{STATE_NAME}.partial");
    let hidden = format!(".{STATE_NAME}.partial-");
    Ok(std::fs::read_dir(dir)
        .map_err(|e| PrepError::io(dir, "cannot list", e))?
        .filter_map(Result::ok)
        .all(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name == leftover.as_str() || name.starts_with(&hidden)
        }))
}

/// The state stored in `dir`, checked to describe the same run as `new`.
pub fn read_agreeing(dir: &Path, new: &PrepState) -> Result<PrepState, PrepError> {
    let stored = read(dir)?;
    let difference = stored
        .resume_key()
        .into_iter()
        .zip(new.resume_key())
        .find_map(|((name, a), (_, b))| first_difference(&a, &b, name));
    if let Some((what, was, now)) = difference {
        return Err(PrepError::ResumeMismatch {
            path: dir.to_path_buf(),
            what: describe(&what),
            was: shown(&was),
            now: shown(&now),
        });
    }
    Ok(stored)
}

/// The state stored in `dir` (its `prep.json`).
pub fn read(dir: &Path) -> Result<PrepState, PrepError> {
    read_with_hash(dir).map(|(s, _)| s)
}

/// The state stored in `dir` and the SHA-256 of its file: what every shard of
/// the run records, so that the finish step can tell they worked to one plan.
pub fn read_with_hash(dir: &Path) -> Result<(PrepState, String), PrepError> {
    let path = dir.join(STATE_NAME);
    let bytes = match embedmatch_core::fsutil::read_regular_capped(&path, MAX_STATE_BYTES) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(PrepError::NothingToResume {
                path: dir.to_path_buf(),
            })
        }
        Err(e) => return Err(PrepError::io(&path, "cannot read", e)),
    };
    let stored: PrepState =
        serde_json::from_slice(&bytes).map_err(|source| PrepError::StateJson {
            path: path.clone(),
            source,
        })?;
    if stored.format != STATE_FORMAT || stored.version > STATE_VERSION {
        return Err(PrepError::State {
            path,
            what: format!(
                "format {:?} version {} is not one this build continues",
                stored.format, stored.version
            ),
        });
    }
    if stored.shard_count == 0
        || (stored.shard_count > 1 && stored.tile_shards.len() != stored.tiles.len())
        || stored
            .tile_shards
            .iter()
            .any(|&k| k as usize >= stored.shard_count)
    {
        return Err(PrepError::State {
            path,
            what: "its shard assignment does not match its tiles".into(),
        });
    }
    Ok((stored, embedmatch_embed::weights::sha256_hex(&bytes)))
}

fn encode(path: &Path, state: &PrepState) -> Result<Vec<u8>, PrepError> {
    serde_json::to_vec_pretty(state).map_err(|source| PrepError::StateEncode {
        path: path.to_path_buf(),
        source,
    })
}

fn write_state(dir: &Path, state: &PrepState) -> Result<(), PrepError> {
    let path = dir.join(STATE_NAME);
    let tmp = dir.join(format!("{STATE_NAME}.partial"));
    let json = encode(&path, state)?;
    embedmatch_core::fsutil::write_via_temporary(&tmp, &path, &json)
        .map_err(|e| PrepError::io(&tmp, "cannot write", e))
}

/// Writes the state unless another process already has; `false` if it had.
fn write_state_new(dir: &Path, state: &PrepState) -> Result<bool, PrepError> {
    let path = dir.join(STATE_NAME);
    let json = encode(&path, state)?;
    embedmatch_core::fsutil::write_new_atomically(&path, &json)
        .map_err(|e| PrepError::io(&path, "cannot write", e))
}

/// The first dotted path where two JSON values differ, with both values there.
fn first_difference(a: &Value, b: &Value, path: &str) -> Option<(String, Value, Value)> {
    let sub = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let (p, q) = (
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                );
                first_difference(p, q, &sub(k))
            })
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (p, q))| first_difference(p, q, &sub(&i.to_string()))),
        _ if a == b => None,
        _ => Some((path.to_string(), a.clone(), b.clone())),
    }
}

/// Names a resume-key path in the user's terms.
fn describe(path: &str) -> String {
    let named = [
        ("settings.window_m", "the window (--window-m)"),
        ("settings.stride_m", "the stride (--stride-m)"),
        ("settings.gsd_m", "the render GSD (--gsd)"),
        ("settings.tile_m", "the tile size (--tile-m)"),
        ("settings.context_m", "the context margin"),
        ("settings.dtype", "the storage dtype (--dtype)"),
        ("dtype", "the storage dtype (--dtype)"),
        ("embedder.name", "the embedder (--embedder)"),
        (
            "embedder.weights_sha256",
            "the embedder's weights (--weights)",
        ),
        ("embedder.preprocessing", "the embedder's preprocessing"),
        ("inputs", "the input rasters"),
        ("grid.crs", "the map CRS"),
        ("grid", "the region lattice"),
        ("tiles", "the region's tiles"),
        ("shard_count", "the shard count (N of --shard K/N)"),
        ("tile_shards", "the split of the tiles into shards"),
    ];
    named
        .iter()
        .find(|(p, _)| path == *p || path.starts_with(&format!("{p}.")))
        .map(|(_, n)| n.to_string())
        .unwrap_or_else(|| path.to_string())
}

fn shown(v: &Value) -> String {
    let s = match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    if s.chars().count() > MAX_SHOWN_VALUE_CHARS {
        let head: String = s.chars().take(MAX_SHOWN_VALUE_CHARS).collect();
        format!("{head}…")
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn differences_are_found_and_named() {
        let a = json!({"settings": {"stride_m": 4.0, "gsd_m": 0.25}, "inputs": ["aa"]});
        let b = json!({"settings": {"stride_m": 8.0, "gsd_m": 0.25}, "inputs": ["aa"]});
        let (p, was, now) = first_difference(&a, &b, "").unwrap();
        assert_eq!(describe(&p), "the stride (--stride-m)");
        assert_eq!((shown(&was), shown(&now)), ("4.0".into(), "8.0".into()));
        let c = json!({"settings": {"stride_m": 4.0, "gsd_m": 0.25}, "inputs": ["aa", "bb"]});
        let (p, _, _) = first_difference(&a, &c, "").unwrap();
        assert_eq!(describe(&p), "the input rasters");
        assert!(first_difference(&a, &a.clone(), "").is_none());
    }
}
