//! Model weights from local safetensors files: opening (memory-mapped, header and
//! data extent checked), validation of tensor names, shapes and dtypes against what a
//! model expects *before* any of it is used, conversion to candle tensors, and the
//! SHA-256 that goes into an [`super::EmbedderIdentity`].
//!
//! Weights never come from a hub: only from a path the user gives or from the
//! project's [`MODELS_CACHE_DIR`].

use std::collections::{BTreeSet, HashMap};
use std::fmt::Write as _;
use std::io::Read;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use safetensors::{Dtype, SafeTensorError, SafeTensors};
use sha2::{Digest, Sha256};

/// Default home of imported and user-supplied weights, relative to the working
/// directory (DESIGN.md §2: `cache/` holds fields and imported weights).
pub const MODELS_CACHE_DIR: &str = "cache/models";

/// How many names an error message lists per category before it summarises the rest.
const MAX_NAMES_LISTED: usize = 8;

/// Largest weights file opened: CLIP ViT-B/32 in f32, the largest model here, is
/// about 605 MB; a file several times that is not weights for these models.
pub const MAX_WEIGHTS_BYTES: u64 = 4 << 30;

/// Read buffer for hashing weight files.
const HASH_CHUNK_BYTES: usize = 1 << 20;

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("weights file {path} not found; {how_to_get}")]
    NotFound { path: PathBuf, how_to_get: String },
    #[error("weights file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A header safetensors refuses, said in this module's words (truncated, too
    /// short); safetensors' own error for these carries nothing more.
    #[error("weights file {path} is not a usable safetensors file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("weights file {path} is not a usable safetensors file: {source}: this does not look like a safetensors file")]
    NotSafetensors {
        path: PathBuf,
        #[source]
        source: SafeTensorError,
    },
    #[error("weights file {path} is not a usable safetensors file: {source}")]
    Safetensors {
        path: PathBuf,
        #[source]
        source: SafeTensorError,
    },
    #[error("weights file {path} does not fit {model}: {details}")]
    Mismatch {
        path: PathBuf,
        model: String,
        details: String,
    },
    #[error("weights file {path}, tensor {name}: {reason}")]
    Tensor {
        path: PathBuf,
        name: String,
        reason: String,
    },
    #[error("weights file {path}, tensor {name}: {source}")]
    Candle {
        path: PathBuf,
        name: String,
        #[source]
        source: Box<candle_core::Error>,
    },
}

/// Where to read a model's weights from: the user's path when given, else
/// `cache/models/<cache_file_name>`. A missing file is an error that says how to get
/// it (`how_to_get`, e.g. the import command).
pub fn resolve_weights_path(
    user_path: Option<&Path>,
    cache_file_name: &str,
    how_to_get: &str,
) -> Result<PathBuf, WeightsError> {
    let path = match user_path {
        Some(p) => p.to_path_buf(),
        None => Path::new(MODELS_CACHE_DIR).join(cache_file_name),
    };
    open_weights_file(&path, how_to_get)?;
    Ok(path)
}

/// Opens a weights file the user named: missing is [`WeightsError::NotFound`] with
/// how to get it; a FIFO, a device (a link to `/dev/zero`), a directory or a file
/// over [`MAX_WEIGHTS_BYTES`] is refused as what it is.
fn open_weights_file(path: &Path, how_to_get: &str) -> Result<std::fs::File, WeightsError> {
    match embedmatch_core::fsutil::open_regular_capped(path, MAX_WEIGHTS_BYTES) {
        Ok((file, _)) => Ok(file),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(WeightsError::NotFound {
            path: path.to_path_buf(),
            how_to_get: how_to_get.to_string(),
        }),
        Err(source) => Err(WeightsError::Io {
            path: path.to_path_buf(),
            source,
        }),
    }
}

/// Hex SHA-256 of a file's bytes.
pub fn sha256_file(path: &Path) -> Result<String, WeightsError> {
    let io_err = |source| WeightsError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = open_weights_file(path, "give the path of an existing file")?;
    sha256_reader(file).map_err(io_err)
}

/// Lowercase hex SHA-256 of everything `reader` yields, read in 1 MiB chunks so
/// that multi-gigabyte rasters and weights are hashed in constant memory.
pub fn sha256_reader(mut reader: impl Read) -> std::io::Result<String> {
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; HASH_CHUNK_BYTES];
    loop {
        let n = reader.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    Ok(hex(&hasher.finalize()))
}

/// Hex SHA-256 of bytes in memory.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// Lowercase hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        // Writing to a String cannot fail.
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// One tensor's header entry, with where its bytes lie in the file.
#[derive(Clone, Debug)]
pub struct TensorEntry {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    byte_start: usize,
    byte_len: usize,
}

/// A memory-mapped safetensors file whose header has been parsed and whose tensor
/// data extents have been checked against the file length (a truncated or padded
/// file is refused at open).
pub struct SafetensorsFile {
    path: PathBuf,
    mmap: memmap2::Mmap,
    entries: Vec<TensorEntry>,
    index: HashMap<String, usize>,
}

impl std::fmt::Debug for SafetensorsFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafetensorsFile")
            .field("path", &self.path)
            .field("tensors", &self.entries.len())
            .finish()
    }
}

impl SafetensorsFile {
    pub fn open(path: &Path) -> Result<Self, WeightsError> {
        let file = open_weights_file(path, "give the path of an existing .safetensors file")?;
        // SAFETY: the map is read-only; a file changed under us by another process
        // can at worst give wrong numbers, which the caller's checks and hash cover.
        let mmap = unsafe { memmap2::Mmap::map(&file) }.map_err(|source| WeightsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let parsed = SafeTensors::deserialize(&mmap)
            .map_err(|e| format_error(path.to_path_buf(), e, mmap.len()))?;
        let base = mmap.as_ptr() as usize;
        let mut entries: Vec<TensorEntry> = parsed
            .iter()
            .map(|(name, view)| TensorEntry {
                name: name.to_string(),
                dtype: view.dtype(),
                shape: view.shape().to_vec(),
                byte_start: view.data().as_ptr() as usize - base,
                byte_len: view.data().len(),
            })
            .collect();
        entries.sort_by(|a, b| a.name.cmp(&b.name));
        let index = entries
            .iter()
            .enumerate()
            .map(|(i, e)| (e.name.clone(), i))
            .collect();
        drop(parsed);
        Ok(Self {
            path: path.to_path_buf(),
            mmap,
            entries,
            index,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// All tensors, sorted by name.
    pub fn entries(&self) -> &[TensorEntry] {
        &self.entries
    }

    pub fn entry(&self, name: &str) -> Option<&TensorEntry> {
        self.index.get(name).map(|&i| &self.entries[i])
    }

    /// The raw little-endian bytes of a tensor.
    pub fn bytes(&self, entry: &TensorEntry) -> &[u8] {
        &self.mmap[entry.byte_start..entry.byte_start + entry.byte_len]
    }

    /// A tensor as a candle tensor of `dtype` on `device`.
    pub fn to_candle(
        &self,
        name: &str,
        dtype: DType,
        device: &Device,
    ) -> Result<Tensor, WeightsError> {
        let tensor_err = |reason: String| WeightsError::Tensor {
            path: self.path.clone(),
            name: name.to_string(),
            reason,
        };
        let entry = self
            .entry(name)
            .ok_or_else(|| tensor_err("not in the file".into()))?;
        let src_dtype = candle_dtype(entry.dtype)
            .ok_or_else(|| tensor_err(format!("unsupported dtype {:?}", entry.dtype)))?;
        Tensor::from_raw_buffer(self.bytes(entry), src_dtype, &entry.shape, device)
            .and_then(|t| t.to_dtype(dtype))
            .map_err(|source| WeightsError::Candle {
                path: self.path.clone(),
                name: name.to_string(),
                source: Box::new(source),
            })
    }

    /// Check the file against what a model expects. Every expected tensor must be
    /// present with its shape and an allowed dtype; any other tensor whose name starts
    /// with one of `owned_prefixes` (the model's part of the file) is unexpected,
    /// unless listed in `ignored`. Everything wrong goes into one error.
    pub fn check(&self, expect: &Expectation<'_>) -> Result<(), WeightsError> {
        let mut missing = Vec::new();
        let mut misshaped = Vec::new();
        let mut bad_dtype = Vec::new();
        for t in expect.tensors {
            match self.entry(&t.name) {
                None => missing.push(t.name.clone()),
                Some(e) if e.shape != t.shape => misshaped.push(format!(
                    "{} is {:?}, expected {:?}",
                    t.name, e.shape, t.shape
                )),
                Some(e) if !expect.dtypes.contains(&e.dtype) => {
                    bad_dtype.push(format!("{} is {:?}", t.name, e.dtype))
                }
                Some(_) => {}
            }
        }
        let expected_names: BTreeSet<&str> =
            expect.tensors.iter().map(|t| t.name.as_str()).collect();
        let unexpected: Vec<String> = self
            .entries
            .iter()
            .map(|e| e.name.as_str())
            .filter(|n| expect.owned_prefixes.iter().any(|p| n.starts_with(p)))
            .filter(|n| !expected_names.contains(n) && !expect.ignored.contains(n))
            .map(str::to_string)
            .collect();
        if missing.is_empty()
            && misshaped.is_empty()
            && bad_dtype.is_empty()
            && unexpected.is_empty()
        {
            return Ok(());
        }
        let mut parts = Vec::new();
        if let Some(note) = &expect.diagnose(self, missing.len()) {
            parts.push(note.clone());
        }
        let allowed: Vec<String> = expect.dtypes.iter().map(|d| format!("{d:?}")).collect();
        for (what, list) in [
            ("missing", &missing),
            ("mis-shaped", &misshaped),
            (&*format!("not {}", allowed.join("/")), &bad_dtype),
            ("unexpected", &unexpected),
        ] {
            if !list.is_empty() {
                parts.push(format!("{} {what}: {}", list.len(), summarise(list)));
            }
        }
        Err(WeightsError::Mismatch {
            path: self.path.clone(),
            model: expect.model.to_string(),
            details: parts.join("; "),
        })
    }
}

/// Explains, for a tensor at an index of the file, why it does not fit (or `None`).
pub type Diagnosis = dyn Fn(&SafetensorsFile, usize) -> Option<String>;

/// What a model needs from a weights file; see [`SafetensorsFile::check`].
pub struct Expectation<'a> {
    /// Human name of the model, for messages.
    pub model: &'a str,
    pub tensors: &'a [ExpectedTensor],
    pub dtypes: &'a [Dtype],
    pub owned_prefixes: &'a [&'a str],
    pub ignored: &'a [&'a str],
    /// Optional explanation of a wholesale mismatch (e.g. "this is a text-only
    /// checkpoint"), given the file and the number of missing tensors.
    pub diagnosis: Option<&'a Diagnosis>,
}

impl Expectation<'_> {
    fn diagnose(&self, file: &SafetensorsFile, missing: usize) -> Option<String> {
        self.diagnosis.and_then(|f| f(file, missing))
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExpectedTensor {
    pub name: String,
    pub shape: Vec<usize>,
}

impl ExpectedTensor {
    pub fn new(name: impl Into<String>, shape: &[usize]) -> Self {
        Self {
            name: name.into(),
            shape: shape.to_vec(),
        }
    }
}

/// `a, b, c and 12 more`.
fn summarise(names: &[String]) -> String {
    let shown: Vec<&str> = names
        .iter()
        .take(MAX_NAMES_LISTED)
        .map(String::as_str)
        .collect();
    let mut s = shown.join(", ");
    if names.len() > MAX_NAMES_LISTED {
        let _ = write!(s, " and {} more", names.len() - MAX_NAMES_LISTED);
    }
    s
}

fn candle_dtype(d: Dtype) -> Option<DType> {
    Some(match d {
        Dtype::F32 => DType::F32,
        Dtype::F16 => DType::F16,
        Dtype::BF16 => DType::BF16,
        Dtype::F64 => DType::F64,
        Dtype::U8 => DType::U8,
        Dtype::U32 => DType::U32,
        Dtype::I64 => DType::I64,
        _ => return None,
    })
}

fn format_error(path: PathBuf, e: SafeTensorError, file_len: usize) -> WeightsError {
    let reason = match e {
        SafeTensorError::MetadataIncompleteBuffer => format!(
            "the header's tensor data does not end where the file ends ({file_len} bytes): \
             the file is truncated or has trailing bytes"
        ),
        SafeTensorError::HeaderTooSmall | SafeTensorError::InvalidHeaderLength => format!(
            "the file ({file_len} bytes) is too short for its declared header: truncated, or \
             not safetensors at all"
        ),
        SafeTensorError::HeaderTooLarge
        | SafeTensorError::InvalidHeader(_)
        | SafeTensorError::InvalidHeaderDeserialization(_) => {
            return WeightsError::NotSafetensors { path, source: e }
        }
        other => {
            return WeightsError::Safetensors {
                path,
                source: other,
            }
        }
    };
    WeightsError::Format { path, reason }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_file(tensors: &[(&str, Vec<usize>)]) -> tempfile::NamedTempFile {
        let data: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
            .iter()
            .map(|(n, s)| {
                let count: usize = s.iter().product();
                let bytes: Vec<u8> = (0..count).flat_map(|i| (i as f32).to_le_bytes()).collect();
                (n.to_string(), bytes, s.clone())
            })
            .collect();
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = data
            .iter()
            .map(|(n, b, s)| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), b)
                        .expect("valid view"),
                )
            })
            .collect();
        let bytes = safetensors::serialize(views, None).expect("serialize");
        let f = tempfile::NamedTempFile::new().expect("tempfile");
        std::fs::write(f.path(), bytes).expect("write");
        f
    }

    fn expectation<'a>(tensors: &'a [ExpectedTensor]) -> Expectation<'a> {
        Expectation {
            model: "test model",
            tensors,
            dtypes: &[Dtype::F32],
            owned_prefixes: &["m."],
            ignored: &["m.ignored"],
            diagnosis: None,
        }
    }

    #[test]
    fn check_reports_missing_misshaped_and_unexpected_in_one_error() {
        let f = write_file(&[
            ("m.a", vec![2, 3]),
            ("m.b", vec![4]),
            ("m.extra", vec![1]),
            ("m.ignored", vec![1]),
            ("other.x", vec![1]),
        ]);
        let file = SafetensorsFile::open(f.path()).expect("open");
        let want = [
            ExpectedTensor::new("m.a", &[2, 3]),
            ExpectedTensor::new("m.b", &[5]),
            ExpectedTensor::new("m.c", &[1]),
        ];
        let err = file
            .check(&expectation(&want))
            .expect_err("mismatch")
            .to_string();
        assert!(err.contains("1 missing: m.c"), "{err}");
        assert!(err.contains("m.b is [4], expected [5]"), "{err}");
        assert!(err.contains("1 unexpected: m.extra"), "{err}");
        assert!(
            !err.contains("other.x") && !err.contains("m.ignored"),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1);
    }

    #[test]
    fn check_accepts_an_exact_file_and_loads_values() {
        let f = write_file(&[("m.a", vec![2, 3])]);
        let file = SafetensorsFile::open(f.path()).expect("open");
        let want = [ExpectedTensor::new("m.a", &[2, 3])];
        file.check(&expectation(&want)).expect("fits");
        let t = file
            .to_candle("m.a", DType::F32, &Device::Cpu)
            .expect("tensor");
        let v: Vec<f32> = t.flatten_all().and_then(|t| t.to_vec1()).expect("vec");
        assert_eq!(v, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn truncated_file_is_refused_at_open() {
        let f = write_file(&[("m.a", vec![16, 16])]);
        let bytes = std::fs::read(f.path()).expect("read");
        std::fs::write(f.path(), &bytes[..bytes.len() - 10]).expect("truncate");
        let err = SafetensorsFile::open(f.path())
            .expect_err("truncated")
            .to_string();
        assert!(err.contains("truncated"), "{err}");
        std::fs::write(f.path(), &bytes[..5]).expect("truncate header");
        let err = SafetensorsFile::open(f.path())
            .expect_err("truncated")
            .to_string();
        assert!(err.contains("too short"), "{err}");
    }

    #[test]
    fn a_file_that_is_not_safetensors_keeps_the_safetensors_error_as_its_source() {
        let f = tempfile::NamedTempFile::new().expect("temp file");
        std::fs::write(f.path(), b"not a safetensors file at all").expect("write");
        let err = SafetensorsFile::open(f.path()).expect_err("junk");
        assert!(matches!(err, WeightsError::NotSafetensors { .. }), "{err}");
        let source = std::error::Error::source(&err).expect("a source");
        assert!(source.is::<SafeTensorError>(), "{source}");
        assert_eq!(
            err.to_string(),
            format!(
                "weights file {} is not a usable safetensors file: {source}: this does not look like a safetensors file",
                f.path().display()
            )
        );
    }

    #[test]
    fn missing_weights_name_how_to_get_them() {
        let err = resolve_weights_path(
            Some(Path::new("/nonexistent/w.safetensors")),
            "x.safetensors",
            "run `embedmatch model import`",
        )
        .expect_err("missing")
        .to_string();
        assert!(err.contains("/nonexistent/w.safetensors"), "{err}");
        assert!(err.contains("embedmatch model import"), "{err}");
    }

    #[test]
    fn sha256_matches_known_digest() {
        let f = tempfile::NamedTempFile::new().expect("tempfile");
        std::fs::write(f.path(), b"abc").expect("write");
        assert_eq!(
            sha256_file(f.path()).expect("hash"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
