//! Decompression of one TIFF chunk (strip or tile) and undoing its predictor.
//!
//! Every decoder is bounded by the chunk's expected size, so a corrupt or hostile
//! chunk cannot make it allocate more than the chunk should hold.

use super::error::Problem;
use std::io::Read;

/// TIFF compression schemes this reader decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Compression {
    None,
    Lzw,
    Jpeg,
    Deflate,
    PackBits,
    Zstd,
}

impl Compression {
    pub(crate) fn from_code(code: u64) -> Result<Self, Problem> {
        Ok(match code {
            1 => Compression::None,
            5 => Compression::Lzw,
            7 => Compression::Jpeg,
            8 | 32946 => Compression::Deflate,
            32773 => Compression::PackBits,
            50000 => Compression::Zstd,
            6 => return Err(Problem::unsupported("old-style JPEG compression (6)")),
            c => return Err(Problem::unsupported(format!("compression scheme {c}"))),
        })
    }

    /// Whether the chunk's own stream decides its colour space and components
    /// (so a chunk must be decoded to know whether the file can be shown).
    pub(crate) fn colour_in_stream(self) -> bool {
        matches!(self, Compression::Jpeg)
    }

    pub(crate) fn name(self) -> &'static str {
        match self {
            Compression::None => "none",
            Compression::Lzw => "LZW",
            Compression::Jpeg => "JPEG",
            Compression::Deflate => "DEFLATE",
            Compression::PackBits => "PackBits",
            Compression::Zstd => "ZSTD",
        }
    }
}

/// Runs a third-party decoder, turning a panic on a corrupt chunk into an error: a
/// user's file must never abort the program.
fn guarded<T>(what: &str, f: impl FnOnce() -> Result<T, Problem>) -> Result<T, Problem> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|_| {
        Err(Problem::malformed(format!(
            "the {what} decoder failed on a corrupt chunk"
        )))
    })
}

/// Decompresses a non-JPEG chunk to exactly `expected` bytes.
pub(crate) fn decompress(
    compression: Compression,
    raw: &[u8],
    expected: usize,
) -> Result<Vec<u8>, Problem> {
    guarded(compression.name(), || {
        decompress_unguarded(compression, raw, expected)
    })
}

fn decompress_unguarded(
    compression: Compression,
    raw: &[u8],
    expected: usize,
) -> Result<Vec<u8>, Problem> {
    let out = match compression {
        Compression::None => raw.get(..expected).map(<[u8]>::to_vec).unwrap_or_default(),
        Compression::Deflate => {
            read_bounded(flate2::read::ZlibDecoder::new(raw), expected, "DEFLATE")?
        }
        Compression::Zstd => {
            let dec = ruzstd::decoding::StreamingDecoder::new(raw)
                .map_err(|e| Problem::malformed(format!("ZSTD chunk: {e}")))?;
            read_bounded(dec, expected, "ZSTD")?
        }
        Compression::Lzw => lzw(raw, expected)?,
        Compression::PackBits => packbits(raw, expected)?,
        Compression::Jpeg => {
            return Err(Problem::malformed("JPEG chunk passed to the byte decoder"))
        }
    };
    if out.len() < expected {
        return Err(Problem::malformed(format!(
            "{} chunk holds {} bytes, expected {expected} (truncated or corrupt)",
            compression.name(),
            out.len()
        )));
    }
    Ok(out)
}

fn read_bounded(r: impl Read, expected: usize, what: &str) -> Result<Vec<u8>, Problem> {
    let mut out = Vec::with_capacity(expected);
    r.take(expected as u64)
        .read_to_end(&mut out)
        .map_err(|e| Problem::malformed(format!("{what} chunk: {e}")))?;
    Ok(out)
}

fn lzw(raw: &[u8], expected: usize) -> Result<Vec<u8>, Problem> {
    let mut dec = weezl::decode::Decoder::with_tiff_size_switch(weezl::BitOrder::Msb, 8);
    let mut out = vec![0u8; expected];
    let mut input = raw;
    let mut filled = 0;
    while filled < expected {
        let r = dec.decode_bytes(input, &mut out[filled..]);
        filled += r.consumed_out;
        input = &input[r.consumed_in..];
        match r.status {
            Ok(weezl::LzwStatus::Done) | Ok(weezl::LzwStatus::NoProgress) => break,
            Ok(weezl::LzwStatus::Ok) => {
                if r.consumed_in == 0 && r.consumed_out == 0 {
                    break;
                }
            }
            Err(e) => return Err(Problem::malformed(format!("LZW chunk: {e}"))),
        }
    }
    out.truncate(filled);
    Ok(out)
}

fn packbits(raw: &[u8], expected: usize) -> Result<Vec<u8>, Problem> {
    let mut out = Vec::with_capacity(expected);
    let mut i = 0;
    while i < raw.len() && out.len() < expected {
        let n = raw[i] as i8;
        i += 1;
        if n >= 0 {
            let len = n as usize + 1;
            let lit = raw
                .get(i..i + len)
                .ok_or_else(|| Problem::malformed("PackBits chunk ends inside a literal run"))?;
            out.extend_from_slice(lit);
            i += len;
        } else if n != -128 {
            let b = *raw
                .get(i)
                .ok_or_else(|| Problem::malformed("PackBits chunk ends inside a repeat run"))?;
            out.extend(std::iter::repeat_n(b, (1 - n as isize) as usize));
            i += 1;
        }
    }
    out.truncate(expected);
    Ok(out)
}

/// The colour space a JPEG stream is coded in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum JpegColour {
    YCbCr,
    Rgb,
    Grey,
}

/// A decoded JPEG chunk with its components interleaved and not colour-converted.
pub(crate) struct JpegPixels {
    pub width: usize,
    pub height: usize,
    pub components: usize,
    pub colour: JpegColour,
    pub data: Vec<u8>,
}

/// zune's error text (its Display is its Debug) without the newline that ends
/// some of its I/O errors, which would break the one-line error.
fn zune_text(e: &impl std::fmt::Debug) -> String {
    format!("{e:?}").trim_end().to_string()
}

/// Decodes a JPEG chunk, merging the file's shared tables (TIFF tag 347) first.
/// Colour conversion is left to the caller, which knows the TIFF photometric.
pub(crate) fn decode_jpeg(
    raw: &[u8],
    tables: Option<&[u8]>,
    max_width: usize,
    max_height: usize,
) -> Result<JpegPixels, Problem> {
    guarded("JPEG", || {
        decode_jpeg_unguarded(raw, tables, max_width, max_height)
    })
}

fn decode_jpeg_unguarded(
    raw: &[u8],
    tables: Option<&[u8]>,
    max_width: usize,
    max_height: usize,
) -> Result<JpegPixels, Problem> {
    use zune_core::bytestream::ZCursor;
    use zune_core::colorspace::ColorSpace;
    use zune_core::options::DecoderOptions;
    let stream = match tables {
        // The tables are a JPEG stream of their own: SOI, tables, EOI. Drop their EOI
        // and the chunk's SOI so that the two make one stream.
        Some(t) if t.len() >= 4 && raw.len() >= 2 && raw[..2] == [0xFF, 0xD8] => {
            let mut s = Vec::with_capacity(t.len() + raw.len());
            s.extend_from_slice(&t[..t.len() - 2]);
            s.extend_from_slice(&raw[2..]);
            s
        }
        _ => raw.to_vec(),
    };
    // The default size limits are replaced by the chunk's own size: a chunk can never
    // legitimately be bigger than that.
    let options = DecoderOptions::default()
        .set_max_width(max_width.max(1))
        .set_max_height(max_height.max(1))
        .set_strict_mode(false);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(stream), options);
    dec.decode_headers()
        .map_err(|e| Problem::malformed(format!("JPEG chunk header: {}", zune_text(&e))))?;
    let input = dec
        .input_colorspace()
        .ok_or_else(|| Problem::malformed("JPEG chunk has no colour space"))?;
    let colour = match input {
        ColorSpace::YCbCr => JpegColour::YCbCr,
        ColorSpace::RGB => JpegColour::Rgb,
        // Four components without an Adobe transform (what libtiff writes for RGBA):
        // the samples as stored, like RGB, with no colour conversion.
        ColorSpace::CMYK => JpegColour::Rgb,
        ColorSpace::Luma => JpegColour::Grey,
        other => {
            return Err(Problem::unsupported(format!(
                "JPEG chunk in colour space {other:?}"
            )))
        }
    };
    dec.set_options(options.jpeg_set_out_colorspace(input));
    let data = dec
        .decode()
        .map_err(|e| Problem::malformed(format!("JPEG chunk: {}", zune_text(&e))))?;
    let info = dec
        .info()
        .ok_or_else(|| Problem::malformed("JPEG chunk has no frame header"))?;
    let width = usize::from(info.width);
    let height = usize::from(info.height);
    let components = input.num_components();
    if components == 0 || data.len() < width * height * components {
        return Err(Problem::malformed("JPEG chunk decoded to too few samples"));
    }
    Ok(JpegPixels {
        width,
        height,
        components,
        colour,
        data,
    })
}

/// Undoes TIFF predictor 2 (horizontal differencing) on 8-bit samples, row by row.
pub(crate) fn undo_predictor_u8(data: &mut [u8], row_samples: usize, spp: usize) {
    if row_samples == 0 {
        return;
    }
    for row in data.chunks_mut(row_samples) {
        for i in spp..row.len() {
            row[i] = row[i].wrapping_add(row[i - spp]);
        }
    }
}

/// Undoes TIFF predictor 2 on 16-bit samples, row by row.
pub(crate) fn undo_predictor_u16(data: &mut [u16], row_samples: usize, spp: usize) {
    if row_samples == 0 {
        return;
    }
    for row in data.chunks_mut(row_samples) {
        for i in spp..row.len() {
            row[i] = row[i].wrapping_add(row[i - spp]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packbits_decodes_the_specification_example() {
        // From the TIFF 6.0 specification, section 9.
        let raw = [
            0xFE, 0xAA, 0x02, 0x80, 0x00, 0x2A, 0xFD, 0xAA, 0x03, 0x80, 0x00, 0x2A, 0x22, 0xF7,
            0xAA,
        ];
        let want = [
            0xAA, 0xAA, 0xAA, 0x80, 0x00, 0x2A, 0xAA, 0xAA, 0xAA, 0xAA, 0x80, 0x00, 0x2A, 0x22,
            0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA, 0xAA,
        ];
        assert_eq!(packbits(&raw, want.len()).unwrap(), want);
    }

    #[test]
    fn predictor_restores_a_ramp() {
        let mut d = vec![10u8, 20, 1, 1, 1, 1, 5, 6, 1, 1, 1, 1];
        undo_predictor_u8(&mut d, 6, 2);
        assert_eq!(d, vec![10, 20, 11, 21, 12, 22, 5, 6, 6, 7, 7, 8]);
    }

    #[test]
    fn short_deflate_chunk_is_an_error() {
        let mut enc = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut enc, &[7u8; 100]).unwrap();
        let raw = enc.finish().unwrap();
        assert_eq!(
            decompress(Compression::Deflate, &raw, 100).unwrap(),
            vec![7u8; 100]
        );
        assert!(matches!(
            decompress(Compression::Deflate, &raw, 200),
            Err(Problem::Malformed(_))
        ));
    }
}
