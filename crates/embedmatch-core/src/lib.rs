//! embedmatch core: everything about the map, the camera and the search that needs
//! no neural network.
//!
//! Embed Match (Karbowski et al., "Aerial SLAM algorithm with global alignment
//! using satellite imagery", AGH Kraków) embeds the satellite map once, offline,
//! into an [`field::EmbeddingField`]; in flight only the frame is embedded, and its
//! mean embedding alignment ([`mea`]) is maximised over position ([`align`]). This
//! crate holds the geometry ([`geom`]), georeferenced rasters and CRS ([`geo`]),
//! the camera model and rectification ([`camera`]), the field format and its
//! sampling ([`field`]), MEA, the optimisers and the confidence of a fix, and the
//! small dense linear algebra they and the other crates share ([`linalg`]). The
//! embedders live in `embedmatch-embed`; this crate depends on no neural-network,
//! command-line or plotting library.

pub mod align;
pub mod camera;
pub mod field;
pub mod fsutil;
pub mod geo;
pub mod geom;
pub mod identity;
pub mod linalg;
pub mod mea;
pub mod numfmt;
pub mod stats;

pub use identity::EmbedderIdentity;
