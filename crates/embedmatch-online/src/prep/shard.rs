//! Splitting one prep run over many processes (`embedmatch-prep --shard K/N`).
//!
//! The region's tile plan is cut into N parts balanced by imaged area, as a pure
//! function of the plan and the imagery's footprints, and the cut is stored in the
//! run's `prep.json`, so that N processes on N machines, started in any order,
//! write disjoint tiles into one directory on a shared file system. Each shard
//! records what it wrote in `shards/shard-K-of-N.json` (its tiles with their
//! sizes and SHA-256, and the SHA-256 of the `prep.json` it worked to); the
//! finish step ([`super::finish`]) checks them all and writes `region.json` last.

use super::plan::{point_in_polygon, PrepPlan};
use super::PrepError;
use embedmatch_core::field::TileEntry;
use embedmatch_core::geo::SourceFootprint;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Directory of the shard manifests inside a prep output directory.
pub const SHARDS_DIR: &str = "shards";
const SHARD_FORMAT: &str = "embedmatch-prep-shard";
const SHARD_VERSION: u32 = 1;
/// Most shards one run may be split into: far more than machines anyone has, and
/// small enough that a manifest per shard stays a short listing.
pub const MAX_SHARDS: usize = 100_000;
/// Cell centres sampled along each side of a tile to estimate its imaged area.
const AREA_SAMPLES_PER_SIDE: usize = 8;
/// Largest shard manifest read back (bytes): far above a listing of every tile.
const MAX_SHARD_MANIFEST_BYTES: u64 = 64 << 20;

/// One part of a run: shard `index` (numbered from 0, as Slurm array tasks and
/// Kubernetes completion indexes are) of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The file that records this shard as finished.
    pub fn manifest_path(&self, dir: &Path) -> PathBuf {
        dir.join(SHARDS_DIR)
            .join(format!("shard-{}-of-{}.json", self.index, self.count))
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// `K/N` with 0 ≤ K < N ≤ [`MAX_SHARDS`].
    fn from_str(s: &str) -> Result<Self, String> {
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?}: expected K/N, e.g. 0/4 for the first of four"))?;
        let parse = |v: &str, what: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("{s:?}: {what} {v:?} is not a whole number"))
        };
        let (index, count) = (parse(k, "K")?, parse(n, "N")?);
        if count == 0 || count > MAX_SHARDS {
            return Err(format!("{s:?}: N must be 1 to {MAX_SHARDS}"));
        }
        if index >= count {
            return Err(format!(
                "{s:?}: K must be 0 to {} (shards are numbered from 0)",
                count - 1
            ));
        }
        Ok(Shard { index, count })
    }
}

/// Estimated imaged cells of each tile of `plan`: the tile's cells times the
/// fraction of a lattice of sampled cell centres that falls inside some
/// footprint (at least one sample's worth: every kept tile touches imagery).
pub fn imaged_cells(plan: &PrepPlan, footprints: &[SourceFootprint]) -> Vec<f64> {
    let n = AREA_SAMPLES_PER_SIDE;
    plan.tiles
        .iter()
        .map(|t| {
            let pick = |k: usize, len: usize| ((2 * k + 1) * len) / (2 * n);
            let mut inside = 0usize;
            for i in 0..n {
                for j in 0..n {
                    let c = plan
                        .grid
                        .cell_center(t.row0 + pick(i, t.rows), t.col0 + pick(j, t.cols));
                    let imaged = footprints
                        .iter()
                        .any(|f| f.extent.contains(c) && point_in_polygon(c, &f.outline));
                    inside += usize::from(imaged);
                }
            }
            let fraction = inside.max(1) as f64 / (n * n) as f64;
            fraction * (t.rows * t.cols) as f64
        })
        .collect()
}

/// The shard of each tile: contiguous runs of the tile order (neighbouring tiles
/// read the same imagery) cut where the running sum of `weights` crosses each
/// multiple of the total over `count`. Each tile goes to exactly one shard, and
/// no shard exceeds its share by more than one tile's weight.
pub fn partition(weights: &[f64], count: usize) -> Vec<u32> {
    let total: f64 = weights.iter().sum();
    let mut before = 0.0;
    weights
        .iter()
        .map(|&w| {
            let middle = before + 0.5 * w;
            before += w;
            let k = if total > 0.0 {
                (middle / total * count as f64).floor() as usize
            } else {
                0
            };
            k.min(count.saturating_sub(1)) as u32
        })
        .collect()
}

/// What a finished shard wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    pub format: String,
    pub version: u32,
    pub shard: Shard,
    /// SHA-256 of the `prep.json` the shard worked to.
    pub plan_sha256: String,
    pub tiles: Vec<ShardTile>,
}

/// One tile a shard wrote.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardTile {
    pub file: String,
    pub bytes: u64,
    pub sha256: String,
}

impl ShardManifest {
    /// Records the finished `tiles` of `shard` in `dir` (their sizes and hashes
    /// read from the files). Written once: a shard manifest that is already
    /// there is left as it is.
    pub fn write(
        dir: &Path,
        shard: Shard,
        plan_sha256: &str,
        tiles: &[&TileEntry],
    ) -> Result<ShardManifest, PrepError> {
        let tiles = tiles
            .iter()
            .map(|t| {
                let path = dir.join(&t.file);
                let bytes = std::fs::metadata(&path)
                    .map_err(|e| PrepError::io(&path, "cannot read", e))?
                    .len();
                Ok(ShardTile {
                    file: t.file.clone(),
                    bytes,
                    sha256: super::inputs::sha256_file(&path)?,
                })
            })
            .collect::<Result<Vec<_>, PrepError>>()?;
        let manifest = ShardManifest {
            format: SHARD_FORMAT.into(),
            version: SHARD_VERSION,
            shard,
            plan_sha256: plan_sha256.into(),
            tiles,
        };
        let path = shard.manifest_path(dir);
        let shards_dir = dir.join(SHARDS_DIR);
        std::fs::create_dir_all(&shards_dir)
            .map_err(|e| PrepError::io(&shards_dir, "cannot create", e))?;
        let json =
            serde_json::to_vec_pretty(&manifest).map_err(|source| PrepError::StateEncode {
                path: path.clone(),
                source,
            })?;
        embedmatch_core::fsutil::write_new_atomically(&path, &json)
            .map_err(|e| PrepError::io(&path, "cannot write", e))?;
        Ok(manifest)
    }

    /// The manifest of `shard` in `dir`, or `None` where the shard has not finished.
    pub fn read(dir: &Path, shard: Shard) -> Result<Option<ShardManifest>, PrepError> {
        let path = shard.manifest_path(dir);
        let text = match embedmatch_core::fsutil::read_text_capped(&path, MAX_SHARD_MANIFEST_BYTES)
        {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(PrepError::io(&path, "cannot read", e)),
        };
        let m: ShardManifest =
            serde_json::from_str(&text).map_err(|source| PrepError::StateJson {
                path: path.clone(),
                source,
            })?;
        if m.format != SHARD_FORMAT || m.version > SHARD_VERSION {
            return Err(PrepError::State {
                path,
                what: format!(
                    "format {:?} version {} is not a shard manifest this build reads",
                    m.format, m.version
                ),
            });
        }
        if m.shard != shard {
            return Err(PrepError::State {
                path,
                what: format!("records shard {}, not {shard}", m.shard),
            });
        }
        Ok(Some(m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_from_k_of_n_numbered_from_zero() {
        assert_eq!(
            "2/4".parse::<Shard>().unwrap(),
            Shard { index: 2, count: 4 }
        );
        assert!("4/4".parse::<Shard>().unwrap_err().contains("0 to 3"));
        assert!("0/0".parse::<Shard>().is_err());
        assert!("1".parse::<Shard>().unwrap_err().contains("K/N"));
        assert!("a/4".parse::<Shard>().is_err());
        assert!("0/1000001".parse::<Shard>().is_err());
    }

    #[test]
    fn every_tile_goes_to_exactly_one_shard_and_shares_are_balanced() {
        // Weights as uneven as real coverage: full tiles, sparse edges, slivers.
        let mut state = 7u64;
        let weights: Vec<f64> = (0..997)
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                match state >> 61 {
                    0 => 4.0,
                    1 | 2 => 1024.0 * ((state >> 20) % 64 + 1) as f64 / 64.0,
                    _ => 1024.0,
                }
            })
            .collect();
        let total: f64 = weights.iter().sum();
        let heaviest = weights.iter().cloned().fold(0.0, f64::max);
        for count in 1..=64 {
            let of = partition(&weights, count);
            assert_eq!(of.len(), weights.len());
            // Contiguous and in order: shard numbers never decrease.
            assert!(of.windows(2).all(|w| w[0] <= w[1]));
            let mut load = vec![0.0; count];
            for (w, &k) in weights.iter().zip(&of) {
                assert!((k as usize) < count);
                load[k as usize] += w;
            }
            let share = total / count as f64;
            for (k, l) in load.iter().enumerate() {
                assert!(
                    (l - share).abs() <= heaviest,
                    "{count} shards: shard {k} has {l}, share {share}"
                );
            }
        }
    }
}
