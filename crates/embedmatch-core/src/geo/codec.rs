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
    /// libtiff's LZMA: an .xz stream per chunk (LZMA2, after a delta filter).
    Lzma,
    /// One WebP image per chunk (RGB or RGBA, 8-bit).
    Webp,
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
            34925 => Compression::Lzma,
            50001 => Compression::Webp,
            34887 => return Err(Problem::unsupported("LERC compression (34887)")),
            50002 => return Err(Problem::unsupported("JPEG XL compression (50002)")),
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
            Compression::Lzma => "LZMA",
            Compression::Webp => "WEBP",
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
        Compression::Lzma => xz(raw, expected)?,
        Compression::Jpeg | Compression::Webp => {
            return Err(Problem::malformed(format!(
                "{} chunk passed to the byte decoder",
                compression.name()
            )))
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

/// Bytes of the .xz stream header, and the magic it starts with.
const XZ_STREAM_HEADER: usize = 12;
const XZ_MAGIC: [u8; 6] = [0xFD, b'7', b'z', b'X', b'Z', 0];
const XZ_FILTER_DELTA: u8 = 0x03;
const XZ_FILTER_LZMA2: u8 = 0x21;

/// Decodes a libtiff LZMA chunk: an .xz stream whose blocks hold LZMA2 data,
/// optionally after a delta filter. The LZMA2 chunk headers are walked first and
/// the sizes they declare summed, so that the decoder (which keeps its whole output
/// in memory) is only run on data that expands to at most `expected` bytes.
fn xz(raw: &[u8], expected: usize) -> Result<Vec<u8>, Problem> {
    let bad = |what: &str| Problem::malformed(format!("LZMA chunk: {what}"));
    if raw.len() < XZ_STREAM_HEADER || raw[..6] != XZ_MAGIC {
        return Err(bad("not an .xz stream"));
    }
    let check_size = match raw[7] & 0x0F {
        0 => 0,
        1 => 4,
        4 => 8,
        10 => 32,
        c => return Err(bad(&format!("unknown check type {c}"))),
    };
    let mut at = XZ_STREAM_HEADER;
    let mut out = Vec::with_capacity(expected);
    while out.len() < expected {
        let size_byte = *raw.get(at).ok_or_else(|| bad("ends before its data"))?;
        if size_byte == 0 {
            break; // the index: no more blocks
        }
        let header_len = (usize::from(size_byte) + 1) * 4;
        let header = raw
            .get(at..at + header_len)
            .ok_or_else(|| bad("block header truncated"))?;
        let delta = xz_block_filters(header).map_err(|w| bad(&w))?;
        at += header_len;
        let data = raw.get(at..).unwrap_or_default();
        let (lzma2_len, unpacked) = lzma2_extent(data).map_err(|w| bad(&w))?;
        if unpacked > (expected - out.len()) as u64 {
            return Err(bad(&format!(
                "expands to more than the {expected} bytes of the chunk"
            )));
        }
        let start = out.len();
        lzma_rs::lzma2_decompress(&mut &data[..lzma2_len], &mut out)
            .map_err(|e| bad(&e.to_string()))?;
        if let Some(distance) = delta {
            let block = &mut out[start..];
            for i in distance..block.len() {
                block[i] = block[i].wrapping_add(block[i - distance]);
            }
        }
        // The block's padding to four bytes, then its check (not verified: the
        // chunk's size and the TIFF's own structure bound what it can do).
        at += lzma2_len;
        at = at.div_ceil(4) * 4 + check_size;
    }
    out.truncate(expected);
    Ok(out)
}

/// The delta distance of an .xz block header's filter chain (delta? then LZMA2).
fn xz_block_filters(header: &[u8]) -> Result<Option<usize>, String> {
    let flags = header[1];
    let n_filters = usize::from(flags & 0x03) + 1;
    let mut at = 2;
    // Optional compressed and uncompressed sizes (variable-length integers).
    for present in [flags & 0x40 != 0, flags & 0x80 != 0] {
        if present {
            while *header.get(at).ok_or("block header truncated")? & 0x80 != 0 {
                at += 1;
            }
            at += 1;
        }
    }
    let mut delta = None;
    for i in 0..n_filters {
        let id = *header.get(at).ok_or("block header truncated")?;
        let props_len = usize::from(*header.get(at + 1).ok_or("block header truncated")?);
        let props = header
            .get(at + 2..at + 2 + props_len)
            .ok_or("block header truncated")?;
        at += 2 + props_len;
        match (id, props) {
            (XZ_FILTER_DELTA, [d]) if i + 1 < n_filters => delta = Some(usize::from(*d) + 1),
            (XZ_FILTER_LZMA2, [_]) if i + 1 == n_filters => {}
            _ => return Err(format!("filter {id:#x} (delta and LZMA2 are supported)")),
        }
    }
    Ok(delta)
}

/// The length of an LZMA2 stream (through its end marker) and the bytes its
/// chunk headers say it unpacks to.
fn lzma2_extent(data: &[u8]) -> Result<(usize, u64), String> {
    let mut at = 0;
    let mut unpacked = 0u64;
    let be16 = |at: usize| -> Result<usize, String> {
        data.get(at..at + 2)
            .map(|b| usize::from(u16::from_be_bytes([b[0], b[1]])))
            .ok_or_else(|| "LZMA2 data truncated".to_string())
    };
    loop {
        let control = *data.get(at).ok_or("LZMA2 data has no end marker")?;
        match control {
            0 => return Ok((at + 1, unpacked)),
            1 | 2 => {
                let n = be16(at + 1)? + 1;
                unpacked += n as u64;
                at += 3 + n;
            }
            0x80..=0xFF => {
                let n = ((usize::from(control & 0x1F) << 16) | be16(at + 1)?) + 1;
                let packed = be16(at + 3)? + 1;
                let props = usize::from(control >= 0xC0);
                unpacked += n as u64;
                at += 5 + props + packed;
            }
            c => return Err(format!("bad LZMA2 control byte {c:#x}")),
        }
    }
}

/// Decodes a WEBP chunk to `width`×`height` pixels of `samples` (3 or 4) bytes.
/// A chunk without alpha in a four-sample image is opaque; alpha in a
/// three-sample image is dropped.
pub(crate) fn decode_webp(
    raw: &[u8],
    width: usize,
    height: usize,
    samples: usize,
) -> Result<Vec<u8>, Problem> {
    guarded("WEBP", || {
        decode_webp_unguarded(raw, width, height, samples)
    })
}

fn decode_webp_unguarded(
    raw: &[u8],
    width: usize,
    height: usize,
    samples: usize,
) -> Result<Vec<u8>, Problem> {
    let err = |e: image_webp::DecodingError| Problem::malformed(format!("WEBP chunk: {e}"));
    let mut dec = image_webp::WebPDecoder::new(std::io::Cursor::new(raw)).map_err(err)?;
    let (w, h) = dec.dimensions();
    if (w as usize, h as usize) != (width, height) {
        return Err(Problem::malformed(format!(
            "WEBP chunk is {w}×{h}, the chunk is {width}×{height}"
        )));
    }
    if dec.is_animated() {
        return Err(Problem::malformed("WEBP chunk is an animation"));
    }
    let has_alpha = dec.has_alpha();
    let channels = if has_alpha { 4 } else { 3 };
    let need = width * height * channels;
    dec.set_memory_limit(need.saturating_mul(2).max(1 << 20));
    let mut buf = vec![0u8; need];
    dec.read_image(&mut buf).map_err(err)?;
    Ok(match (channels, samples) {
        (c, s) if c == s => buf,
        (3, 4) => buf
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], u8::MAX])
            .collect(),
        (4, 3) => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        _ => {
            return Err(Problem::unsupported(format!(
                "WEBP in a {samples}-sample image (3 or 4 are supported)"
            )))
        }
    })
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

    /// An .xz stream of one block holding one uncompressed LZMA2 chunk of `data`.
    fn xz_stored(data: &[u8]) -> Vec<u8> {
        let mut s = XZ_MAGIC.to_vec();
        s.extend([0, 0, 0, 0, 0, 0]); // flags (no check), CRC32 (not verified)
        s.extend([0x02, 0x00, XZ_FILTER_LZMA2, 0x01, 0x16, 0, 0, 0, 0, 0, 0, 0]);
        let n = (data.len() - 1) as u16;
        s.push(0x01);
        s.extend(n.to_be_bytes());
        s.extend(data);
        s.push(0x00);
        s
    }

    #[test]
    fn lzma_chunks_decode_and_cannot_expand_past_the_chunk() {
        let data: Vec<u8> = (0..100u8).collect();
        let raw = xz_stored(&data);
        assert_eq!(decompress(Compression::Lzma, &raw, 100).unwrap(), data);
        let e = decompress(Compression::Lzma, &raw, 50).unwrap_err();
        assert!(
            matches!(&e, Problem::Malformed(w) if w.contains("expands to more than the 50 bytes")),
            "{e:?}"
        );
        let mut bad = raw.clone();
        bad[14] = 0x03; // the delta filter as the last one
        assert!(matches!(
            decompress(Compression::Lzma, &bad, 100),
            Err(Problem::Malformed(w)) if w.contains("filter 0x3")
        ));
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
