//! The projection file: JSON of [`Projection`], named by its SHA-256, written
//! atomically and validated on reading.

use super::super::weights::sha256_hex;
use super::{Projection, ProjectionError};
use std::path::{Path, PathBuf};

pub const FORMAT_NAME: &str = "embedmatch-projection";
pub const FORMAT_VERSION: u32 = 1;
/// Where `embedmatch model learn-projection` writes and alignment looks, by hash.
pub const DEFAULT_DIR: &str = "cache/models/projections";

impl Projection {
    /// The file's bytes.
    fn encode(&self) -> Vec<u8> {
        // Plain numbers, strings and vectors: serialising cannot fail.
        serde_json::to_vec(self).expect("a projection serialises")
    }

    /// The SHA-256 its file has (what a field prepared through it records).
    pub fn sha256(&self) -> String {
        sha256_hex(&self.encode())
    }

    /// Writes the file atomically; returns its SHA-256.
    pub fn save(&self, path: &Path) -> Result<String, ProjectionError> {
        let bytes = self.encode();
        embedmatch_core::fsutil::write_atomically(path, &bytes).map_err(|e| {
            ProjectionError::File {
                path: path.display().to_string(),
                detail: e.to_string(),
            }
        })?;
        Ok(sha256_hex(&bytes))
    }

    /// Reads and validates a file; returns it with its SHA-256.
    pub fn load(path: &Path) -> Result<(Self, String), ProjectionError> {
        let err = |detail: String| ProjectionError::File {
            path: path.display().to_string(),
            detail,
        };
        let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let p: Projection = serde_json::from_slice(&bytes)
            .map_err(|e| err(format!("not a projection file: {e}")))?;
        if p.format != FORMAT_NAME {
            return Err(err(format!(
                "format is {:?}, not {FORMAT_NAME:?}",
                p.format
            )));
        }
        if p.version > FORMAT_VERSION {
            return Err(err(format!(
                "version {} is newer than this build reads ({FORMAT_VERSION})",
                p.version
            )));
        }
        if p.dims_in != p.embedder.dims
            || p.dims_out == 0
            || p.dims_out > p.dims_in
            || p.mean.len() != p.dims_in
            || p.matrix.len() != p.dims_in * p.dims_out
        {
            return Err(err(format!(
                "shapes do not agree: {} → {} with a {}-value mean and a {}-value matrix",
                p.dims_in,
                p.dims_out,
                p.mean.len(),
                p.matrix.len()
            )));
        }
        if !p.mean.iter().chain(&p.matrix).all(|v| v.is_finite()) {
            return Err(err("holds non-finite values".into()));
        }
        Ok((p, sha256_hex(&bytes)))
    }
}

/// The default file of the projection with this hash.
pub fn default_path(sha256: &str) -> PathBuf {
    Path::new(DEFAULT_DIR).join(format!("{sha256}.json"))
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{identity, pairs};
    use super::*;

    #[test]
    fn files_round_trip_and_bad_files_are_refused() {
        let p = Projection::learn(identity(12), &pairs(500, 4), 3, 0.01, vec!["a".into()]).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.json");
        let sha = p.save(&path).unwrap();
        let (back, sha2) = Projection::load(&path).unwrap();
        // f32 parameters round-trip exactly; the informative f64 eigenvalues to
        // within serde_json's last digit.
        assert_eq!(
            (&back.mean, &back.matrix, &back.embedder),
            (&p.mean, &p.matrix, &p.embedder)
        );
        for (a, b) in back.eigenvalues.iter().zip(&p.eigenvalues) {
            assert!((a - b).abs() <= 1e-12 * b.abs());
        }
        assert_eq!(sha, sha2);
        let mut wrong = p.clone();
        wrong.matrix.pop();
        std::fs::write(&path, serde_json::to_vec(&wrong).unwrap()).unwrap();
        let e = Projection::load(&path).unwrap_err().to_string();
        assert!(e.contains("shapes do not agree"), "{e}");
        std::fs::write(&path, b"{\"format\": 3").unwrap();
        let e = Projection::load(&path).unwrap_err().to_string();
        assert!(e.contains("not a projection file"), "{e}");
        let e = Projection::load(&dir.path().join("missing.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.json"), "{e}");
    }
}
