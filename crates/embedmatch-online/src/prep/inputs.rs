//! The input imagery of a prep run: opening it as one mosaic, and fingerprinting
//! every file that shapes the field (rasters and the world files beside them).

use super::PrepError;
use embedmatch_core::field::SourceRaster;
use embedmatch_core::geo::raster::external_mask_path;
use embedmatch_core::geo::world_file::find_world_file;
use embedmatch_core::geo::{Crs, Mosaic, OpenOptions};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Decoded-chunk cache per input raster during prep. Bands are read in order, so
/// a small cache keeps the chunks a band shares with the next; many inputs times a
/// large default cache would break the memory bound.
pub const PREP_CACHE_BYTES_PER_RASTER: usize = 64 << 20;

/// Opens `paths` as one mosaic rendered in `target` (None: the inputs' own metric
/// CRS, or the UTM zone of their centre for geographic inputs). `crs` is the CRS of
/// world-file inputs (and overrides the GeoKeys of GeoTIFFs).
pub fn open_mosaic(
    paths: &[PathBuf],
    crs: Option<Crs>,
    target: Option<Crs>,
) -> Result<Mosaic, PrepError> {
    if paths.is_empty() {
        return Err(PrepError::NoInputs);
    }
    let opts = OpenOptions {
        crs,
        cache_bytes: PREP_CACHE_BYTES_PER_RASTER,
        ..OpenOptions::default()
    };
    Ok(Mosaic::open(paths, &opts, target)?)
}

/// Absolute form of `path` (symlinks resolved) for records; the path as given when
/// it cannot be resolved.
pub fn absolute(path: &Path) -> PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
}

/// SHA-256 of every input raster and of the world file or external mask (`.msk`)
/// found beside it, in input order (a raster's side files right after it), hashed
/// in parallel.
pub fn fingerprint(paths: &[PathBuf]) -> Result<Vec<SourceRaster>, PrepError> {
    let files: Vec<PathBuf> = paths
        .iter()
        .flat_map(|p| {
            std::iter::once(p.clone())
                .chain(find_world_file(p))
                .chain(external_mask_path(p))
        })
        .collect();
    files
        .par_iter()
        .map(|p| {
            Ok(SourceRaster {
                path: absolute(p).display().to_string(),
                sha256: sha256_file(p)?,
            })
        })
        .collect()
}

/// Lowercase hex SHA-256 of a file's bytes.
pub fn sha256_file(path: &Path) -> Result<String, PrepError> {
    let (f, _) = embedmatch_core::fsutil::open_regular_capped(path, u64::MAX)
        .map_err(|e| PrepError::io(path, "cannot open", e))?;
    embedmatch_embed::weights::sha256_reader(f).map_err(|e| PrepError::io(path, "cannot read", e))
}

/// The region name under `cache/fields/` for these inputs: the file stem of a single
/// input, else the name of the directory they share, else the first stem with
/// `-mosaic`.
pub fn default_region_name(paths: &[PathBuf]) -> String {
    let stem = |p: &Path| {
        p.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "region".into())
    };
    match paths {
        [] => "region".into(),
        [one] => stem(one),
        [first, rest @ ..] => {
            let parent = absolute(first).parent().map(Path::to_path_buf);
            let shared = parent.as_ref().filter(|dir| {
                rest.iter()
                    .all(|p| absolute(p).parent() == Some(dir.as_path()))
            });
            match shared.and_then(|d| d.file_name()) {
                Some(name) => name.to_string_lossy().into_owned(),
                None => format!("{}-mosaic", stem(first)),
            }
        }
    }
}
