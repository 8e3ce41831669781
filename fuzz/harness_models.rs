//! The fuzz targets of the weights importers and the stream request parser
//! (see harness.rs, whose scratch files they use).
#![allow(dead_code)]

use super::harness::{scratch, write};

/// A legacy (zip-less) PyTorch pickle state dict.
pub fn pickle(data: &[u8]) {
    use embedmatch_embed::torch_pickle::read_legacy_state_dict;
    if let Ok(tensors) = read_legacy_state_dict(data) {
        for t in &tensors {
            let _ = t.to_f32().map(|v| v.len());
        }
    }
}

/// `model import` of a wheel (zip) or a bare checkpoint, unknown hash allowed.
pub fn wheel(data: &[u8]) {
    use embedmatch_embed::effnet::import_checkpoint;
    let p = write("in.whl", data);
    let out = scratch().join("out.safetensors");
    let _ = import_checkpoint(&p, &out, true);
    let _ = std::fs::remove_file(&out);
}

/// A safetensors weights file: header, then every tensor's bytes.
pub fn safetensors(data: &[u8]) {
    use embedmatch_embed::weights::SafetensorsFile;
    let p = write("w.safetensors", data);
    if let Ok(f) = SafetensorsFile::open(&p) {
        for e in f.entries() {
            let _ = f.bytes(e).len();
        }
    }
}

/// One line of the JSON-lines stream: the request up to the aligner (frame by
/// path, base64 or frame_raw, EXIF, prior, camera).
pub fn stream(data: &[u8]) {
    use embedmatch_online::stream::parse_request;
    use embedmatch_online::RequestParts;
    let Ok(line) = std::str::from_utf8(data) else {
        return;
    };
    let _ = parse_request(line, &RequestParts::default());
}
