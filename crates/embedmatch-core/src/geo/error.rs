//! Errors of raster input: every one names the file it is about.

use std::path::{Path, PathBuf};

/// Why a raster could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum RasterError {
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: malformed file: {what}", path.display())]
    Malformed { path: PathBuf, what: String },
    /// A PNG or JPEG the image decoder refuses.
    #[error("{}: malformed file: {source}", path.display())]
    Decode {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("{}: unsupported: {what}", path.display())]
    Unsupported { path: PathBuf, what: String },
    #[error(
        "{}: no georeferencing: the file has no GeoTIFF tags and no world file \
         (.tfw/.pgw/.jgw/.wld) was found; add a world file and give its CRS (e.g. --crs EPSG:4326)",
        path.display()
    )]
    NoGeoreferencing { path: PathBuf },
    #[error(
        "{}: no CRS: the georeferencing names no EPSG code; give one (e.g. --crs EPSG:4326)",
        path.display()
    )]
    NoCrs { path: PathBuf },
    #[error("{}: world file: {what}", path.display())]
    WorldFile { path: PathBuf, what: String },
    #[error("{}: CRS: {source}", path.display())]
    Crs {
        path: PathBuf,
        source: crate::geo::crs::CrsError,
    },
    #[error("{}: too large: {what}", path.display())]
    TooLarge { path: PathBuf, what: String },
    #[error("{}: invalid window request: {what}", path.display())]
    InvalidWindow { path: PathBuf, what: String },
}

/// A problem found while parsing, before the file's path is attached.
#[derive(Debug)]
pub(crate) enum Problem {
    Io(std::io::Error),
    Malformed(String),
    Unsupported(String),
    TooLarge(String),
}

impl Problem {
    pub(crate) fn malformed(what: impl Into<String>) -> Self {
        Problem::Malformed(what.into())
    }

    pub(crate) fn unsupported(what: impl Into<String>) -> Self {
        Problem::Unsupported(what.into())
    }

    /// Names a second file the problem is about (`what` `path`: …), e.g. an
    /// external mask beside the raster.
    pub(crate) fn in_file(self, what: &str, path: &Path) -> Self {
        let p = path.display();
        match self {
            Problem::Io(e) => {
                Problem::Io(std::io::Error::new(e.kind(), format!("{what} {p}: {e}")))
            }
            Problem::Malformed(w) => Problem::Malformed(format!("{what} {p}: {w}")),
            Problem::Unsupported(w) => Problem::Unsupported(format!("{what} {p}: {w}")),
            Problem::TooLarge(w) => Problem::TooLarge(format!("{what} {p}: {w}")),
        }
    }

    /// Attaches the file the problem is about.
    pub(crate) fn at(self, path: &Path) -> RasterError {
        let path = path.to_path_buf();
        match self {
            Problem::Io(source) => RasterError::Io { path, source },
            Problem::Malformed(what) => RasterError::Malformed { path, what },
            Problem::Unsupported(what) => RasterError::Unsupported { path, what },
            Problem::TooLarge(what) => RasterError::TooLarge { path, what },
        }
    }
}

impl From<std::io::Error> for Problem {
    fn from(e: std::io::Error) -> Self {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            Problem::Malformed("file ends early (truncated?)".into())
        } else {
            Problem::Io(e)
        }
    }
}
