//! embedmatch: global alignment of a drone's down-facing camera frame to a
//! georeferenced satellite map by window embeddings — Embed Match (Karbowski et al.,
//! "Aerial SLAM algorithm with global alignment using satellite imagery", AGH Kraków).
//!
//! The satellite side is embedded once, offline, into an [`field::EmbeddingField`];
//! in flight only the frame is embedded ([`embed`]) and its mean embedding alignment
//! ([`mea`]) is maximised over position ([`align`]).

pub mod align;
pub mod camera;
pub mod embed;
pub mod error_line;
pub mod field;
pub mod fsutil;
pub mod geo;
pub mod geom;
pub mod mea;
pub mod online;
pub mod prep;
pub mod slam;
pub mod synth;
pub mod viz;
