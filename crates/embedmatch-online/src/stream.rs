//! `embedmatch align --stream`: JSON lines in, JSON lines out, one response per
//! request, in order. The model and field are loaded once by the caller; a bad
//! request gets an error line (`{"id", "error", "kind"}`) and the stream goes on.
//!
//! A request:
//!
//! ```json
//! {"id": 7, "frame": "f.jpg", "prior": {"lat": 60.4, "lon": 22.46},
//!  "altitude_m": 100, "hfov_deg": 35.5, "heading_deg": 12,
//!  "pitch_deg": 0, "roll_deg": 0, "emax_m": 30, "method": "search",
//!  "refine_heading_deg": 5, "refine_scale": 0.05}
//! ```
//!
//! The frame is one of `frame` (an image file), `frame_base64` (an encoded image
//! inline) or `frame_raw` (`{"path", "width", "height", "offset"}`: raw RGB8
//! pixels in a file, e.g. shared memory written by a camera driver). The prior is
//! `{"lat", "lon"}` or `{"x", "y"}` (map CRS); `"from_exif": true` fills what is
//! missing from the photo's EXIF/XMP. Anything the command line gave is a default.
//! `time_usec` (UNIX epoch microseconds of the frame's exposure) is the frame's
//! time; the MAVLink link ([`super::mavlink`]) stamps what it sends with it.

use super::aligner::Aligner;
use super::refine::RefineSpec;
use super::report::FixReport;
use super::request::{
    check_raw_frame_size, read_frame_file, AlignRequest, FrameInput, Lens, PriorInput, RequestParts,
};
use super::OnlineError;
use embedmatch_core::align::Method;
use embedmatch_core::camera::exif::PhotoMetadata;
use embedmatch_core::geo::LatLon;
use embedmatch_core::geom::Point;
use serde::Deserialize;
use serde_json::{json, Value};
use std::io::{BufRead, Read, Seek, SeekFrom, Write};
use std::path::Path;
use std::time::Instant;

/// Longest request line accepted (bytes): a base64 frame of a few megabytes fits.
pub const MAX_LINE_BYTES: usize = 64 << 20;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Message {
    #[serde(default)]
    id: Option<Value>,
    frame: Option<String>,
    frame_base64: Option<String>,
    frame_raw: Option<RawFrame>,
    prior: Option<PriorMsg>,
    altitude_m: Option<f64>,
    hfov_deg: Option<f64>,
    focal_px: Option<f64>,
    heading_deg: Option<f64>,
    pitch_deg: Option<f64>,
    roll_deg: Option<f64>,
    emax_m: Option<f64>,
    method: Option<Method>,
    refine_heading_deg: Option<f64>,
    refine_scale: Option<f64>,
    #[serde(default)]
    from_exif: bool,
    time_usec: Option<u64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFrame {
    path: String,
    width: u32,
    height: u32,
    #[serde(default)]
    offset: u64,
}

/// A prior as a request gives it: `{"lat", "lon"}` or `{"x", "y"}`, never a mix
/// (which of two positions would be meant is not for the stream to guess).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PriorMsg {
    lat: Option<f64>,
    lon: Option<f64>,
    x: Option<f64>,
    y: Option<f64>,
}

impl PriorMsg {
    fn to_input(&self) -> Result<PriorInput, OnlineError> {
        match (self.lat, self.lon, self.x, self.y) {
            (Some(lat), Some(lon), None, None) => Ok(PriorInput::LatLon(LatLon::new(lat, lon))),
            (None, None, Some(x), Some(y)) => Ok(PriorInput::MapXy(Point::new(x, y))),
            (Some(_), _, Some(_), _)
            | (Some(_), _, _, Some(_))
            | (_, Some(_), Some(_), _)
            | (_, Some(_), _, Some(_)) => Err(OnlineError::InvalidRequest(
                "prior is ambiguous: give lat/lon or x/y, not both".into(),
            )),
            _ => Err(OnlineError::InvalidRequest(
                "prior needs both lat and lon, or both x and y".into(),
            )),
        }
    }
}

/// Counts of a finished stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StreamSummary {
    pub requests: usize,
    pub fixes: usize,
    pub errors: usize,
}

/// A stream stopped by an I/O error on its input or output, with what it had
/// written by then (a response counts once it was written).
#[derive(Debug, thiserror::Error)]
#[error("stream stopped after writing {} fixes and {} error lines: {source}", .written.fixes, .written.errors)]
pub struct StreamIoError {
    pub written: StreamSummary,
    #[source]
    pub source: std::io::Error,
}

/// Answers every request line of `input` on `output` (flushed per line) until the
/// input ends. Only an I/O error on `output` (or reading `input`) stops it.
pub fn run_stream<R: BufRead, W: Write>(
    aligner: &Aligner,
    input: R,
    output: W,
    defaults: &RequestParts,
) -> Result<StreamSummary, StreamIoError> {
    for_each_request(input, output, |line| answer(aligner, line, defaults))
}

/// The stream's line handling, whatever answers it: each non-empty line of
/// `input` (at most [`MAX_LINE_BYTES`]) is given to `respond`, and its object is
/// written to `output` as one line, flushed. A line that is too long is answered
/// by an error line without calling `respond`. An I/O error stops it, with the
/// counts of what was written by then.
pub fn for_each_request<R: BufRead, W: Write>(
    input: R,
    output: W,
    mut respond: impl FnMut(&str) -> Value,
) -> Result<StreamSummary, StreamIoError> {
    let mut summary = StreamSummary::default();
    answer_lines(input, output, &mut respond, &mut summary)
        .map(|()| summary)
        .map_err(|source| StreamIoError {
            written: summary,
            source,
        })
}

fn answer_lines<R: BufRead, W: Write>(
    mut input: R,
    mut output: W,
    respond: &mut impl FnMut(&str) -> Value,
    summary: &mut StreamSummary,
) -> std::io::Result<()> {
    let mut line = Vec::new();
    loop {
        line.clear();
        let n = (&mut input)
            .take(MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut line)?;
        if n == 0 {
            break;
        }
        let too_long = line.len() > MAX_LINE_BYTES && !line.ends_with(b"\n");
        if too_long {
            // Skip the rest of the oversized line.
            let mut sink = Vec::new();
            input.read_until(b'\n', &mut sink)?;
        }
        let text = String::from_utf8_lossy(&line);
        if text.trim().is_empty() {
            continue;
        }
        summary.requests += 1;
        let response = if too_long {
            error_line(
                None,
                &OnlineError::InvalidRequest(format!(
                    "request line longer than {MAX_LINE_BYTES} bytes"
                )),
            )
        } else {
            respond(text.trim())
        };
        write_response(&mut output, &response)?;
        // Counted once written: a summary never reports an answer nobody got.
        if response.get("error").is_some() {
            summary.errors += 1;
        } else {
            summary.fixes += 1;
        }
    }
    Ok(())
}

/// One response line, flushed, so that a failed write is this response's.
fn write_response<W: Write>(output: &mut W, response: &Value) -> std::io::Result<()> {
    serde_json::to_writer(&mut *output, response)?;
    output.write_all(b"\n")?;
    output.flush()
}

/// The response to one request line: a fix, or an error line.
pub fn answer(aligner: &Aligner, line: &str, defaults: &RequestParts) -> Value {
    answer_request(aligner, line, defaults).to_json()
}

/// One request, answered: what a caller that acts on fixes (the MAVLink link)
/// needs besides the JSON line.
#[derive(Debug)]
pub struct Answered {
    /// The request's `id`, when the line was JSON with one.
    pub id: Option<Value>,
    /// The request's `time_usec`, when given.
    pub time_usec: Option<u64>,
    /// The fix and the complete request it was aligned with, or why not.
    pub outcome: Result<(FixReport, AlignRequest), OnlineError>,
}

impl Answered {
    /// The stream's response object: the fix plus `id`, or `{"id", "error", "kind"}`.
    pub fn to_json(&self) -> Value {
        match &self.outcome {
            Ok((report, _)) => {
                let mut v = serde_json::to_value(report)
                    .unwrap_or_else(|e| json!({"error": e.to_string()}));
                if let (Some(obj), Some(id)) = (v.as_object_mut(), self.id.clone()) {
                    obj.insert("id".into(), id);
                }
                v
            }
            Err(e) => error_line(self.id.clone(), e),
        }
    }
}

/// Parses and aligns one request line; `defaults` fill what it does not give.
pub fn answer_request(aligner: &Aligner, line: &str, defaults: &RequestParts) -> Answered {
    let msg: Message = match serde_json::from_str(line) {
        Ok(m) => m,
        Err(e) => {
            // Echo the id if the line is JSON at all.
            let id = serde_json::from_str::<Value>(line)
                .ok()
                .and_then(|v| v.get("id").cloned());
            return Answered {
                id,
                time_usec: None,
                outcome: Err(OnlineError::RequestJson(e)),
            };
        }
    };
    Answered {
        id: msg.id.clone(),
        time_usec: msg.time_usec,
        outcome: handle(aligner, msg, defaults),
    }
}

fn error_line(id: Option<Value>, e: &OnlineError) -> Value {
    json!({"id": id, "error": e.to_string(), "kind": e.kind()})
}

fn handle(
    aligner: &Aligner,
    msg: Message,
    defaults: &RequestParts,
) -> Result<(FixReport, AlignRequest), OnlineError> {
    let t = Instant::now();
    let (frame, req) = prepare(msg, defaults)?;
    let decode_ms = t.elapsed().as_secs_f64() * 1e3;
    let fix = aligner.align_frame(&frame, &req)?.with_load_ms(decode_ms);
    Ok((FixReport::new(&fix, aligner.field().crs_name()), req))
}

/// Parses one request line as the stream does, up to the point where the
/// aligner takes over: the JSON, the frame (by path, base64 or `frame_raw`), its
/// EXIF/XMP when asked for, the prior and the camera. What a request can make
/// the process do before any alignment (used by the fuzzing harness).
pub fn parse_request(
    line: &str,
    defaults: &RequestParts,
) -> Result<(FrameInput, AlignRequest), OnlineError> {
    let msg: Message = serde_json::from_str(line).map_err(OnlineError::RequestJson)?;
    prepare(msg, defaults)
}

fn prepare(
    msg: Message,
    defaults: &RequestParts,
) -> Result<(FrameInput, AlignRequest), OnlineError> {
    let (frame, bytes) = read_frame(&msg)?;
    let lens = match (msg.hfov_deg, msg.focal_px) {
        (Some(_), Some(_)) => {
            return Err(OnlineError::InvalidRequest(
                "give hfov_deg or focal_px, not both".into(),
            ))
        }
        (Some(d), None) => Some(Lens::HfovDeg(d)),
        (None, Some(f)) => Some(Lens::FocalPx(f)),
        (None, None) => None,
    };
    let mut parts = RequestParts {
        prior: msg.prior.as_ref().map(PriorMsg::to_input).transpose()?,
        altitude_m: msg.altitude_m,
        lens,
        heading_deg: msg.heading_deg,
        pitch_deg: msg.pitch_deg,
        roll_deg: msg.roll_deg,
        emax_m: msg.emax_m,
        method: msg.method,
        refine: RefineSpec {
            heading_deg: msg.refine_heading_deg,
            scale: msg.refine_scale,
        },
    };
    if msg.from_exif {
        let bytes = bytes.ok_or_else(|| {
            OnlineError::InvalidRequest("from_exif needs an encoded frame, not frame_raw".into())
        })?;
        let meta =
            PhotoMetadata::parse(&bytes, "frame").map_err(|source| OnlineError::FrameExif {
                source_name: "frame".into(),
                source,
            })?;
        parts.fill_from_photo(&meta, frame.rgb.width());
    }
    let req = parts.or(defaults).build()?;
    Ok((frame, req))
}

/// The frame and, when it came encoded, its bytes (for EXIF).
fn read_frame(msg: &Message) -> Result<(FrameInput, Option<Vec<u8>>), OnlineError> {
    let given = [
        msg.frame.is_some(),
        msg.frame_base64.is_some(),
        msg.frame_raw.is_some(),
    ]
    .iter()
    .filter(|&&b| b)
    .count();
    if given != 1 {
        return Err(OnlineError::InvalidRequest(
            "give exactly one of frame, frame_base64, frame_raw".into(),
        ));
    }
    if let Some(path) = &msg.frame {
        let bytes = read_frame_file(Path::new(path))?;
        return Ok((FrameInput::decode(&bytes, path)?, Some(bytes)));
    }
    if let Some(b64) = &msg.frame_base64 {
        let bytes = decode_base64(b64).map_err(|what| OnlineError::Frame {
            source_name: "frame_base64".into(),
            what,
        })?;
        return Ok((FrameInput::decode(&bytes, "frame_base64")?, Some(bytes)));
    }
    let raw = msg.frame_raw.as_ref().ok_or_else(|| {
        OnlineError::InvalidRequest("give exactly one of frame, frame_base64, frame_raw".into())
    })?;
    check_raw_frame_size(raw.width, raw.height, &raw.path)?;
    let len = u64::from(raw.width) * u64::from(raw.height) * 3;
    let bytes = read_span(Path::new(&raw.path), raw.offset, len).map_err(|source| {
        OnlineError::FrameSpan {
            source_name: raw.path.clone(),
            len,
            offset: raw.offset,
            source,
        }
    })?;
    Ok((
        FrameInput::from_raw_rgb(raw.width, raw.height, bytes, &raw.path)?,
        None,
    ))
}

fn read_span(path: &Path, offset: u64, len: u64) -> std::io::Result<Vec<u8>> {
    // Shared memory (`/dev/shm`) is a regular file; the read is capped by `len`.
    let (mut f, _) = embedmatch_core::fsutil::open_regular_capped(path, u64::MAX)?;
    f.seek(SeekFrom::Start(offset))?;
    let mut buf = Vec::new();
    f.take(len).read_to_end(&mut buf)?;
    if buf.len() as u64 != len {
        return Err(std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            format!("only {} bytes there", buf.len()),
        ));
    }
    Ok(buf)
}

/// Standard base64 (RFC 4648, `+/`, optional `=` padding; whitespace ignored).
pub fn decode_base64(text: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(text.len() / 4 * 3);
    let mut acc = 0u32;
    let mut bits = 0u32;
    let mut padding = false;
    for (i, c) in text.bytes().enumerate() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            b'=' => {
                padding = true;
                continue;
            }
            b' ' | b'\n' | b'\r' | b'\t' => continue,
            _ => return Err(format!("not base64: byte {c:#04x} at {i}")),
        };
        if padding {
            return Err(format!("base64 data after padding at {i}"));
        }
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    if bits >= 6 {
        return Err("base64 data ends in the middle of a byte".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trips_known_vectors() {
        assert_eq!(decode_base64("").unwrap(), b"");
        assert_eq!(decode_base64("Zg==").unwrap(), b"f");
        assert_eq!(decode_base64("Zm9v").unwrap(), b"foo");
        assert_eq!(decode_base64("Zm9vYg==").unwrap(), b"foob");
        assert_eq!(decode_base64("Zm9v\nYmFy").unwrap(), b"foobar");
        assert!(decode_base64("Zm9v!").is_err());
        assert!(decode_base64("Zg==Zg").is_err());
        assert!(decode_base64("Z").is_err());
    }

    #[test]
    fn priors_parse_as_lat_lon_or_xy() {
        let prior = |json: &str| {
            let m: Message = serde_json::from_str(json).unwrap();
            m.prior.unwrap().to_input()
        };
        let xy = prior(r#"{"frame":"a","prior":{"x":1,"y":2}}"#);
        assert!(matches!(xy, Ok(PriorInput::MapXy(_))));
        let ll = prior(r#"{"frame":"a","prior":{"lat":1,"lon":2}}"#);
        assert!(matches!(ll, Ok(PriorInput::LatLon(_))));
        let both = prior(r#"{"frame":"a","prior":{"lat":1,"lon":2,"x":1,"y":2}}"#);
        assert!(both.unwrap_err().to_string().contains("ambiguous"));
        let half = prior(r#"{"frame":"a","prior":{"lat":1,"y":2}}"#);
        assert!(half.is_err());
        assert!(serde_json::from_str::<Message>(r#"{"frame":"a","altitude":3}"#).is_err());
    }
}
