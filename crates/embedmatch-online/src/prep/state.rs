//! `prep.json`: the plan and provenance of a run, written before any tile, so that
//! `--resume` can check at once that it continues the same computation.

use super::PrepError;
use embedmatch_core::field::{FieldMetadata, TileEntry, MANIFEST_NAME};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

/// File name of the run state inside the output directory.
pub const STATE_NAME: &str = "prep.json";
const STATE_FORMAT: &str = "embedmatch-prep-state";
const STATE_VERSION: u32 = 1;
/// Longest value shown in a resume-mismatch message.
const MAX_SHOWN_VALUE_CHARS: usize = 96;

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
        }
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
    /// A new run; the state was written.
    Fresh(PrepState),
    /// Continues an interrupted run (the stored state, with its original provenance).
    Resumed(PrepState),
    /// The region is already whole.
    Complete(PrepState),
}

/// Claims `dir` for the run described by `new`: a new or empty directory starts
/// fresh; an existing run is continued only with `resume` and identical settings.
pub fn begin(dir: &Path, new: PrepState, resume: bool) -> Result<Start, PrepError> {
    if dir.exists() && !dir.is_dir() {
        return Err(PrepError::State {
            path: dir.to_path_buf(),
            what: "exists and is not a directory".into(),
        });
    }
    // A state file cut short by a kill before it was renamed does not make a run.
    let leftover = format!("{STATE_NAME}.partial");
    let empty = !dir.exists()
        || std::fs::read_dir(dir)
            .map_err(|e| PrepError::io(dir, "cannot list", e))?
            .filter_map(Result::ok)
            .all(|e| e.file_name() == leftover.as_str());
    if empty {
        std::fs::create_dir_all(dir).map_err(|e| PrepError::io(dir, "cannot create", e))?;
        write_state(dir, &new)?;
        return Ok(Start::Fresh(new));
    }
    if !resume {
        return Err(PrepError::OutputExists {
            path: dir.to_path_buf(),
        });
    }
    let path = dir.join(STATE_NAME);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(PrepError::NothingToResume {
                path: dir.to_path_buf(),
            })
        }
        Err(e) => return Err(PrepError::io(&path, "cannot read", e)),
    };
    let stored: PrepState = serde_json::from_str(&text).map_err(|source| PrepError::StateJson {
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
    if dir.join(MANIFEST_NAME).exists() {
        Ok(Start::Complete(stored))
    } else {
        Ok(Start::Resumed(stored))
    }
}

fn write_state(dir: &Path, state: &PrepState) -> Result<(), PrepError> {
    let path = dir.join(STATE_NAME);
    let tmp = dir.join(format!("{STATE_NAME}.partial"));
    let json = serde_json::to_vec_pretty(state).map_err(|source| PrepError::StateEncode {
        path: path.clone(),
        source,
    })?;
    embedmatch_core::fsutil::write_via_temporary(&tmp, &path, &json)
        .map_err(|e| PrepError::io(&tmp, "cannot write", e))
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
