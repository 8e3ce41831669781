//! Which model and preprocessing produced a set of embeddings.

use serde::{Deserialize, Serialize};

/// What produced a set of embeddings; recorded in every field so that a frame is
/// never compared with vectors from another model or preprocessing.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EmbedderIdentity {
    /// e.g. `clip-vit-b32`, `effnet-lite0`, `synthetic`.
    pub name: String,
    pub dims: usize,
    /// SHA-256 (hex) of the weights file the model was loaded from.
    pub weights_sha256: String,
    /// Everything about input preparation that changes the vectors (resize filter,
    /// normalisation, feature layer, working GSD), in a stable textual form.
    pub preprocessing: String,
}

impl EmbedderIdentity {
    /// An identity that only has a name (and 112 dims): what rules keyed by
    /// embedder name look at.
    pub fn named(name: &str) -> EmbedderIdentity {
        EmbedderIdentity {
            name: name.into(),
            dims: 112,
            weights_sha256: String::new(),
            preprocessing: String::new(),
        }
    }
}
