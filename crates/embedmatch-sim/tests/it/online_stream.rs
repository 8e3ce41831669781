//! The JSON-lines stream: one response per request, in order; a bad request gets
//! an error line and the stream goes on.

use crate::online_common::*;
use embedmatch_core::align::AcceptRule;
use embedmatch_online::stream::{run_stream, StreamSummary};
use embedmatch_online::{Aligner, AlignerSettings, LoadedField, RequestParts};
use serde_json::Value;

/// The scene's summer region prepared with the thumbnail embedder under `dir`.
fn thumb_region(fx: &SceneFixture, dir: &std::path::Path) -> std::path::PathBuf {
    fx.prep_summer_region(&ThumbEmbedder::new(), &dir.join("r"), |_, _| true)
}

/// An aligner over `region` with the thumbnail embedder it was prepared with.
fn thumb_aligner(region: &std::path::Path, settings: AlignerSettings) -> Aligner {
    let field = LoadedField::open(region).unwrap();
    Aligner::with_embedder(field, Box::new(ThumbEmbedder::new()), settings).unwrap()
}

/// The command line's defaults: lens and altitude for every request.
fn lens_and_altitude() -> RequestParts {
    RequestParts {
        altitude_m: Some(ALTITUDE_M),
        lens: Some(embedmatch_online::Lens::HfovDeg(FRAME_HFOV_DEG)),
        ..Default::default()
    }
}

/// Runs the stream over `input` with [`lens_and_altitude`]: its summary and
/// every response line as JSON.
fn stream_lines(aligner: &Aligner, input: &str) -> (StreamSummary, Vec<Value>) {
    let mut out = Vec::new();
    let summary = run_stream(aligner, input.as_bytes(), &mut out, &lens_and_altitude()).unwrap();
    let lines = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (summary, lines)
}

#[test]
fn stream_answers_every_line_and_survives_bad_requests() {
    let fx = SceneFixture::new(31).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let region = thumb_region(&fx, dir.path());
    let settings = AlignerSettings {
        accept: Some(AcceptRule {
            min_margin: 0.03,
            min_z: 1.0,
            ..Default::default()
        }),
        ..Default::default()
    };
    let aligner = thumb_aligner(&region, settings);
    let cs = cases(&fx, 2, 5, 10.0, 0.0, 15.0);
    let png = dir.path().join("f0.png");
    let f0 = fx.frame(cs[0].truth);
    f0.rgb.save(&png).unwrap();
    let raw = dir.path().join("f1.rgb");
    let f1 = fx.frame(cs[1].truth);
    std::fs::write(&raw, f1.rgb.as_raw()).unwrap();
    let pose = |c: &Case| {
        format!(
            r#""heading_deg":{},"pitch_deg":{},"roll_deg":{},"prior":{{"x":{},"y":{}}}"#,
            c.truth.heading_deg, c.truth.pitch_deg, c.truth.roll_deg, c.prior.x, c.prior.y
        )
    };
    let input = [
        format!(r#"{{"id":1,"frame":"{}",{}}}"#, png.display(), pose(&cs[0])),
        "this is not json".to_string(),
        format!(
            r#"{{"id":"three","frame":"{}","altitude_m":-4,{}}}"#,
            png.display(),
            pose(&cs[0])
        ),
        String::new(),
        format!(
            r#"{{"id":4,"frame":"/nonexistent/x.jpg",{}}}"#,
            pose(&cs[0])
        ),
        format!(
            r#"{{"id":5,"frame_raw":{{"path":"{}","width":{},"height":{}}},{}}}"#,
            raw.display(),
            FRAME_PX,
            FRAME_PX,
            pose(&cs[1])
        ),
        format!(
            r#"{{"id":6,"frame":"{}","unknown_key":1,{}}}"#,
            png.display(),
            pose(&cs[0])
        ),
    ]
    .join("\n");
    let (summary, lines) = stream_lines(&aligner, &input);
    assert_eq!(lines.len(), 6, "{lines:?}");
    assert_eq!((summary.requests, summary.fixes, summary.errors), (6, 2, 4));
    let fix_error = |v: &Value, c: &Case| {
        let x = v["x"].as_f64().unwrap();
        let y = v["y"].as_f64().unwrap();
        (x - c.truth.position.x).hypot(y - c.truth.position.y)
    };
    assert_eq!(lines[0]["id"], 1);
    assert!(fix_error(&lines[0], &cs[0]) < 1.0, "{}", lines[0]);
    assert!(lines[0]["lat"].as_f64().is_some() && lines[0]["crs"] == "EPSG:32634");
    assert_eq!(lines[1]["kind"], "invalid_request");
    assert_eq!(lines[2]["id"], "three");
    assert!(lines[2]["error"].as_str().unwrap().contains("altitude"));
    assert_eq!(lines[3]["id"], 4);
    assert_eq!(lines[3]["kind"], "frame");
    assert_eq!(lines[4]["id"], 5);
    assert!(fix_error(&lines[4], &cs[1]) < 1.0, "{}", lines[4]);
    assert_eq!(lines[5]["id"], 6);
    assert!(lines[5]["error"].as_str().unwrap().contains("unknown_key"));
}

/// Requests that name what cannot legitimately be a frame, or say contradictory
/// or absurd things: each gets an error line naming the problem, and the stream
/// goes on (a FIFO used to block it forever, `/dev/zero` to be read until memory
/// ran out, a 2³²-pixel-wide raw frame to be allocated).
#[cfg(unix)]
#[test]
fn hostile_requests_get_error_lines_and_the_stream_goes_on() {
    let fx = SceneFixture::new(31).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let region = thumb_region(&fx, dir.path());
    let aligner = thumb_aligner(&region, AlignerSettings::default());
    let cs = cases(&fx, 2, 5, 10.0, 0.0, 15.0);
    let png = dir.path().join("f0.png");
    fx.frame(cs[0].truth).rgb.save(&png).unwrap();
    let fifo = dir.path().join("fifo");
    crate::inputs::make_fifo(&fifo);
    let c = &cs[0];
    let prior = format!(r#""prior":{{"x":{},"y":{}}}"#, c.prior.x, c.prior.y);
    let input = [
        format!(r#"{{"id":1,"frame":"{}",{prior}}}"#, fifo.display()),
        format!(r#"{{"id":2,"frame":"/dev/zero",{prior}}}"#),
        format!(
            r#"{{"id":3,"frame_raw":{{"path":"{}","width":4294967295,"height":4294967295}},{prior}}}"#,
            png.display()
        ),
        format!(
            r#"{{"id":4,"frame":"{}","prior":{{"lat":60.0,"lon":22.0,"x":{},"y":{}}}}}"#,
            png.display(),
            c.prior.x,
            c.prior.y
        ),
        format!(r#"{{"id":5,"frame":"{}","heading_deg":1e308,{prior}}}"#, png.display()),
        format!(r#"{{"id":6,"frame":"{}",{prior}}}"#, png.display()),
    ]
    .join("\n");
    let (summary, lines) = stream_lines(&aligner, &input);
    assert_eq!((summary.requests, summary.errors), (6, 5), "{lines:?}");
    let error = |i: usize| lines[i]["error"].as_str().unwrap_or("").to_string();
    assert!(
        error(0).contains("not a regular file (a FIFO)"),
        "{}",
        error(0)
    );
    assert!(
        error(1).contains("not a regular file (a character device)"),
        "{}",
        error(1)
    );
    assert!(error(2).contains("pixels"), "{}", error(2));
    assert!(error(3).contains("ambiguous"), "{}", error(3));
    assert!(error(4).contains("heading"), "{}", error(4));
    // Numbers are echoed with bounded precision, not as 309 digits.
    assert!(error(4).contains("1e308"), "{}", error(4));
    assert!(error(4).len() < 120, "{}", error(4));
    assert!(lines[5].get("error").is_none(), "{}", lines[5]);
}

/// A writer that fails after its first line: the stream's error says what it had
/// written, and counts only that.
#[test]
fn a_failed_write_stops_the_stream_counting_only_what_was_written() {
    struct FailsAfterOneLine(usize);
    impl std::io::Write for FailsAfterOneLine {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.0 >= 1 {
                return Err(std::io::ErrorKind::StorageFull.into());
            }
            self.0 += buf.iter().filter(|b| **b == b'\n').count();
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let fx = SceneFixture::new(31);
    let dir = tempfile::tempdir().unwrap();
    let region = thumb_region(&fx, dir.path());
    let aligner = thumb_aligner(&region, AlignerSettings::default());
    let input = "not json\nnot json either\nnor this\n";
    let e = run_stream(
        &aligner,
        input.as_bytes(),
        FailsAfterOneLine(0),
        &RequestParts::default(),
    )
    .unwrap_err();
    assert_eq!((e.written.requests, e.written.errors), (2, 1));
    assert!(
        e.to_string()
            .starts_with("stream stopped after writing 0 fixes and 1 error lines"),
        "{e}"
    );
}

/// Puts a NaN into component 1 of one cell of every row block of `tile` and
/// recomputes each block's checksum, as a hostile editor would.
fn poison_every_block(tile: &std::path::Path) {
    use embedmatch_core::field::{EmfInfo, StorageDtype};
    let info = EmfInfo::read(tile).unwrap();
    let l = info.layout;
    let mut bytes = std::fs::read(tile).unwrap();
    let nan: Vec<u8> = match info.meta.dtype {
        StorageDtype::F16 => 0x7e00u16.to_le_bytes().to_vec(),
        StorageDtype::F32 => f32::NAN.to_le_bytes().to_vec(),
        StorageDtype::Int8 => panic!("int8 has no per-component NaN"),
    };
    for b in 0..l.blocks {
        let (row, _) = l.block_row_range(b);
        let col = info.meta.grid.cols as u64 / 2;
        let at = (l.data_offset + row * l.row_bytes + col * l.cell_bytes) as usize + nan.len();
        bytes[at..at + nan.len()].copy_from_slice(&nan);
        let data = &bytes[l.data_offset as usize..];
        let crc = crc32fast::hash(&data[l.block_byte_range(b)]);
        let c = l.crc_offset(b) as usize;
        bytes[c..c + 4].copy_from_slice(&crc.to_le_bytes());
    }
    std::fs::write(tile, bytes).unwrap();
}

/// A region whose tiles carry a NaN in a cell of every row block, checksums
/// fixed: the alignment is refused with the tile and the block named (it used to
/// be moved by the NaN, with no error).
#[test]
fn an_alignment_that_reads_a_poisoned_block_is_refused() {
    let fx = SceneFixture::new(31).with_summer_frames();
    let dir = tempfile::tempdir().unwrap();
    let region = thumb_region(&fx, dir.path());
    for entry in std::fs::read_dir(&region).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "emf") {
            poison_every_block(&p);
        }
    }
    let aligner = thumb_aligner(&region, AlignerSettings::default());
    let c = &cases(&fx, 1, 5, 10.0, 0.0, 15.0)[0];
    let png = dir.path().join("f0.png");
    fx.frame(c.truth).rgb.save(&png).unwrap();
    let line = format!(
        r#"{{"id":1,"frame":"{}","heading_deg":{},"prior":{{"x":{},"y":{}}}}}"#,
        png.display(),
        c.truth.heading_deg,
        c.prior.x,
        c.prior.y
    );
    let defaults = lens_and_altitude();
    let v = embedmatch_online::stream::answer(&aligner, &line, &defaults);
    let e = v["error"].as_str().unwrap_or_else(|| panic!("a fix: {v}"));
    assert!(e.contains(".emf: row block "), "{e}");
    assert!(e.contains("non-finite"), "{e}");
}
