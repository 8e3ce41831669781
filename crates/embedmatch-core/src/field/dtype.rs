//! Storage dtypes of an `.emf` file: how one cell's vector is laid out in bytes.
//!
//! Sampling always yields f32; the dtype trades file size against exactness. A cell
//! can also hold *no* embedding (nodata in the source raster): that is marked in the
//! cell itself (a NaN first component, or a NaN scale for int8), so a reader learns
//! it from the same bytes it decodes anyway.

use super::{axpy, dot_and_norm2};
use half::f16;
use half::slice::HalfFloatSliceExt;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Largest magnitude an f16 can hold; larger values cannot be stored as f16.
pub const F16_MAX: f32 = 65504.0;
/// Quantisation levels on each side of zero for int8 storage (−127..=127; −128 unused
/// so that the code is symmetric).
const INT8_LEVELS: f32 = 127.0;
/// Bytes of the per-vector f32 scale that precedes the int8 codes.
const INT8_SCALE_BYTES: usize = 4;
/// Vectors are decoded into stack chunks of this many components, so that decoding
/// never allocates and the f16 path can use the vectorised slice conversion.
const DECODE_CHUNK: usize = 256;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StorageDtype {
    /// IEEE f32, little-endian: exact.
    F32,
    /// IEEE binary16, little-endian: relative error ≤ 2⁻¹¹ per component.
    F16,
    /// One f32 scale `s = max|v| / 127`, then `D` signed bytes `q` with `v ≈ s·q`:
    /// absolute error ≤ `max|v| / 254` per component.
    Int8,
}

impl fmt::Display for StorageDtype {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            StorageDtype::F32 => "f32",
            StorageDtype::F16 => "f16",
            StorageDtype::Int8 => "int8",
        })
    }
}

impl std::str::FromStr for StorageDtype {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "f32" => Ok(StorageDtype::F32),
            "f16" => Ok(StorageDtype::F16),
            "int8" | "i8" => Ok(StorageDtype::Int8),
            _ => Err(format!(
                "unknown storage dtype {s:?} (expected f32, f16 or int8)"
            )),
        }
    }
}

/// Why a vector cannot be stored.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EncodeError {
    /// Component `index` is NaN or infinite.
    NotFinite { index: usize },
    /// Component `index` does not fit the dtype's range.
    OutOfRange { index: usize, value: f32 },
}

impl StorageDtype {
    pub const ALL: [StorageDtype; 3] = [StorageDtype::F32, StorageDtype::F16, StorageDtype::Int8];

    /// Bytes one cell of `dims` components occupies.
    pub fn cell_bytes(self, dims: usize) -> usize {
        match self {
            StorageDtype::F32 => 4 * dims,
            StorageDtype::F16 => 2 * dims,
            StorageDtype::Int8 => INT8_SCALE_BYTES + dims,
        }
    }

    /// Worst-case absolute error per component when storing `v`, given
    /// `max_abs = max|vᵢ|`. Used by tests and by `inspect` to state the bound.
    pub fn error_bound(self, max_abs: f32) -> f32 {
        match self {
            StorageDtype::F32 => 0.0,
            // Half an ulp at 2⁻¹⁰ relative spacing, plus the subnormal floor.
            StorageDtype::F16 => max_abs * f32::powi(2.0, -11) + f32::powi(2.0, -25),
            // Half a quantisation step, plus f32 rounding of the scale and of the
            // decoded product (a few ulps of max|v|).
            StorageDtype::Int8 => max_abs / (2.0 * INT8_LEVELS) + 4.0 * f32::EPSILON * max_abs,
        }
    }

    /// Writes `v` (or, with `v = None`, the nodata marker) into `out`
    /// (`cell_bytes(dims)` long).
    pub fn encode(self, v: Option<&[f32]>, dims: usize, out: &mut [u8]) -> Result<(), EncodeError> {
        debug_assert_eq!(out.len(), self.cell_bytes(dims));
        let Some(v) = v else {
            out.fill(0);
            match self {
                StorageDtype::F32 | StorageDtype::Int8 => {
                    out[..4].copy_from_slice(&f32::NAN.to_le_bytes())
                }
                StorageDtype::F16 => out[..2].copy_from_slice(&f16::NAN.to_bits().to_le_bytes()),
            }
            return Ok(());
        };
        debug_assert_eq!(v.len(), dims);
        if let Some(index) = v.iter().position(|x| !x.is_finite()) {
            return Err(EncodeError::NotFinite { index });
        }
        match self {
            StorageDtype::F32 => {
                for (o, x) in out.chunks_exact_mut(4).zip(v) {
                    o.copy_from_slice(&x.to_le_bytes());
                }
            }
            StorageDtype::F16 => {
                if let Some(index) = v.iter().position(|x| x.abs() > F16_MAX) {
                    return Err(EncodeError::OutOfRange {
                        index,
                        value: v[index],
                    });
                }
                for (o, x) in out.chunks_exact_mut(2).zip(v) {
                    o.copy_from_slice(&f16::from_f32(*x).to_bits().to_le_bytes());
                }
            }
            StorageDtype::Int8 => {
                let max_abs = v.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                let scale = max_abs / INT8_LEVELS;
                out[..INT8_SCALE_BYTES].copy_from_slice(&scale.to_le_bytes());
                let inv = if scale > 0.0 { 1.0 / scale } else { 0.0 };
                for (o, x) in out[INT8_SCALE_BYTES..].iter_mut().zip(v) {
                    let q = (x * inv).round().clamp(-INT8_LEVELS, INT8_LEVELS) as i8;
                    *o = q as u8;
                }
            }
        }
        Ok(())
    }

    /// Decodes a cell into `out`. Returns `false` for a nodata cell.
    pub fn decode(self, bytes: &[u8], out: &mut [f32]) -> bool {
        out.fill(0.0);
        self.accumulate(bytes, &mut [(1.0, out)])
    }

    /// Whether a stored cell holds an embedding; reads only its first bytes.
    #[inline]
    pub fn is_present(self, bytes: &[u8]) -> bool {
        match self {
            StorageDtype::F32 | StorageDtype::Int8 => {
                !f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]).is_nan()
            }
            StorageDtype::F16 => !f16::from_bits(u16::from_le_bytes([bytes[0], bytes[1]])).is_nan(),
        }
    }

    /// For every `(w, out)` adds `w ×` the decoded cell to `out`. Returns `false`,
    /// leaving every `out` untouched, for a nodata cell.
    #[inline]
    pub fn accumulate(self, bytes: &[u8], terms: &mut [(f32, &mut [f32])]) -> bool {
        if !self.is_present(bytes) {
            return false;
        }
        match self {
            StorageDtype::F32 => accumulate_f32(bytes, terms),
            StorageDtype::F16 => accumulate_f16(bytes, terms),
            StorageDtype::Int8 => accumulate_int8(bytes, terms),
        }
        true
    }
}

impl StorageDtype {
    /// `(v·c, c·c)` for the decoded cell `c`, or `None` for a nodata cell: what MEA
    /// needs of a cell on a lattice node, without materialising `c` for f32.
    #[inline]
    pub fn dot_and_norm2(self, bytes: &[u8], v: &[f32]) -> Option<(f32, f32)> {
        if !self.is_present(bytes) {
            return None;
        }
        #[cfg(target_endian = "little")]
        if self == StorageDtype::F32 {
            if let Ok(c) = bytemuck::try_cast_slice::<u8, f32>(bytes) {
                return Some(dot_and_norm2(v, c));
            }
        }
        let (scale, payload) = match self {
            StorageDtype::Int8 => {
                let (s, codes) = bytes.split_at(INT8_SCALE_BYTES);
                (f32::from_le_bytes([s[0], s[1], s[2], s[3]]), codes)
            }
            _ => (1.0, bytes),
        };
        let mut buf = [0.0f32; DECODE_CHUNK];
        let (mut dot, mut norm2) = (0.0f32, 0.0f32);
        for (start, vs) in (0..v.len())
            .step_by(DECODE_CHUNK)
            .zip(v.chunks(DECODE_CHUNK))
        {
            let n = vs.len();
            let out = &mut buf[..n];
            out.fill(0.0);
            let chunk = match self {
                StorageDtype::F32 => &payload[4 * start..4 * (start + n)],
                StorageDtype::F16 => &payload[2 * start..2 * (start + n)],
                StorageDtype::Int8 => &payload[start..start + n],
            };
            match self {
                StorageDtype::F32 => accumulate_f32(chunk, &mut [(1.0, out)]),
                StorageDtype::F16 => accumulate_f16(chunk, &mut [(1.0, out)]),
                StorageDtype::Int8 => {
                    for (q, x) in chunk.iter().zip(out.iter_mut()) {
                        *x = (*q as i8) as f32;
                    }
                }
            }
            let (d, nn) = dot_and_norm2(vs, &buf[..n]);
            dot += d;
            norm2 += nn;
        }
        Some((scale * dot, scale * scale * norm2))
    }
}

fn accumulate_f32(bytes: &[u8], terms: &mut [(f32, &mut [f32])]) {
    // The data section is page-aligned and cells are 4·D bytes, so on little-endian
    // machines the mapped bytes are the f32 values themselves.
    #[cfg(target_endian = "little")]
    if let Ok(v) = bytemuck::try_cast_slice::<u8, f32>(bytes) {
        for (w, out) in terms.iter_mut() {
            axpy(*w, v, out);
        }
        return;
    }
    let mut buf = [0.0f32; DECODE_CHUNK];
    for (chunk_index, chunk) in bytes.chunks(4 * DECODE_CHUNK).enumerate() {
        let n = chunk.len() / 4;
        for (b, x) in chunk.chunks_exact(4).zip(buf.iter_mut()) {
            *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        let start = chunk_index * DECODE_CHUNK;
        for (w, out) in terms.iter_mut() {
            axpy(*w, &buf[..n], &mut out[start..start + n]);
        }
    }
}

fn accumulate_f16(bytes: &[u8], terms: &mut [(f32, &mut [f32])]) {
    let mut buf = [0.0f32; DECODE_CHUNK];
    let mut halves = [f16::ZERO; DECODE_CHUNK];
    for (chunk_index, chunk) in bytes.chunks(2 * DECODE_CHUNK).enumerate() {
        let n = chunk.len() / 2;
        for (b, h) in chunk.chunks_exact(2).zip(halves.iter_mut()) {
            *h = f16::from_bits(u16::from_le_bytes([b[0], b[1]]));
        }
        halves[..n].convert_to_f32_slice(&mut buf[..n]);
        let start = chunk_index * DECODE_CHUNK;
        for (w, out) in terms.iter_mut() {
            axpy(*w, &buf[..n], &mut out[start..start + n]);
        }
    }
}

fn accumulate_int8(bytes: &[u8], terms: &mut [(f32, &mut [f32])]) {
    let (scale, codes) = bytes.split_at(INT8_SCALE_BYTES);
    let scale = f32::from_le_bytes([scale[0], scale[1], scale[2], scale[3]]);
    let mut buf = [0.0f32; DECODE_CHUNK];
    for (chunk_index, chunk) in codes.chunks(DECODE_CHUNK).enumerate() {
        let n = chunk.len();
        for (q, x) in chunk.iter().zip(buf.iter_mut()) {
            *x = (*q as i8) as f32;
        }
        let start = chunk_index * DECODE_CHUNK;
        for (w, out) in terms.iter_mut() {
            axpy(*w * scale, &buf[..n], &mut out[start..start + n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn round_trip(dtype: StorageDtype, v: &[f32]) -> Vec<f32> {
        let mut bytes = vec![0u8; dtype.cell_bytes(v.len())];
        dtype.encode(Some(v), v.len(), &mut bytes).unwrap();
        let mut out = vec![0.0; v.len()];
        assert!(dtype.decode(&bytes, &mut out));
        out
    }

    proptest! {
        #[test]
        fn decoding_stays_within_the_stated_bound(
            v in proptest::collection::vec(-2.0f32..2.0, 1..700),
        ) {
            let max_abs = v.iter().fold(0.0f32, |m, x| m.max(x.abs()));
            for dtype in StorageDtype::ALL {
                let back = round_trip(dtype, &v);
                let bound = dtype.error_bound(max_abs);
                for (a, b) in v.iter().zip(&back) {
                    prop_assert!((a - b).abs() <= bound, "{dtype}: {a} -> {b}, bound {bound}");
                }
            }
        }
    }

    #[test]
    fn f32_is_exact_and_unaligned_input_takes_the_portable_path() {
        let v: Vec<f32> = (0..300).map(|i| (i as f32 * 0.37).sin()).collect();
        assert_eq!(round_trip(StorageDtype::F32, &v), v);
        // Shift by one byte so the slice cannot be cast in place.
        let mut bytes = vec![0u8; 1 + 4 * v.len()];
        StorageDtype::F32
            .encode(Some(&v), v.len(), &mut bytes[1..])
            .unwrap();
        let mut out = vec![0.0; v.len()];
        assert!(StorageDtype::F32.decode(&bytes[1..], &mut out));
        assert_eq!(out, v);
    }

    #[test]
    fn nodata_cells_decode_to_false_and_leave_the_output_alone() {
        for dtype in StorageDtype::ALL {
            let mut bytes = vec![0u8; dtype.cell_bytes(5)];
            dtype.encode(None, 5, &mut bytes).unwrap();
            let mut out = [7.0f32; 5];
            assert!(!dtype.accumulate(&bytes, &mut [(1.0, &mut out)]), "{dtype}");
            assert_eq!(out, [7.0; 5]);
        }
    }

    #[test]
    fn unstorable_values_are_refused() {
        let mut bytes = vec![0u8; 12];
        assert_eq!(
            StorageDtype::F32.encode(Some(&[0.0, f32::NAN, 1.0]), 3, &mut bytes),
            Err(EncodeError::NotFinite { index: 1 })
        );
        let mut bytes = vec![0u8; 6];
        assert_eq!(
            StorageDtype::F16.encode(Some(&[0.0, 1.0, 1e6]), 3, &mut bytes),
            Err(EncodeError::OutOfRange {
                index: 2,
                value: 1e6
            })
        );
    }

    #[test]
    fn dot_and_norm_match_the_decoded_vector() {
        let v: Vec<f32> = (0..600).map(|i| (i as f32 * 0.11).cos()).collect();
        let c: Vec<f32> = (0..600).map(|i| (i as f32 * 0.07).sin()).collect();
        for dtype in StorageDtype::ALL {
            let mut bytes = vec![0u8; dtype.cell_bytes(c.len())];
            dtype.encode(Some(&c), c.len(), &mut bytes).unwrap();
            let mut decoded = vec![0.0; c.len()];
            dtype.decode(&bytes, &mut decoded);
            let want_dot: f32 = v.iter().zip(&decoded).map(|(a, b)| a * b).sum();
            let want_nn: f32 = decoded.iter().map(|x| x * x).sum();
            let (dot, nn) = dtype.dot_and_norm2(&bytes, &v).unwrap();
            assert!(
                (dot - want_dot).abs() < 1e-3 * want_nn,
                "{dtype}: {dot} vs {want_dot}"
            );
            assert!(
                (nn - want_nn).abs() < 1e-4 * want_nn,
                "{dtype}: {nn} vs {want_nn}"
            );
            dtype.encode(None, c.len(), &mut bytes).unwrap();
            assert_eq!(dtype.dot_and_norm2(&bytes, &v), None);
        }
    }

    #[test]
    fn zero_vector_is_stored_as_int8() {
        assert_eq!(round_trip(StorageDtype::Int8, &[0.0; 4]), vec![0.0; 4]);
    }

    #[test]
    fn dtype_names_parse() {
        for d in StorageDtype::ALL {
            assert_eq!(d.to_string().parse::<StorageDtype>(), Ok(d));
        }
        assert!("f64".parse::<StorageDtype>().is_err());
    }
}
