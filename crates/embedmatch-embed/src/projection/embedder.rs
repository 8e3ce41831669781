//! [`ProjectedEmbedder`]: an embedder followed by a projection, with an identity
//! that names the projection so fields and frames only meet after the same one.

use super::super::{EmbedError, EmbedResult, Embedder, EmbedderIdentity, NorthUpImage, WindowSpec};
use super::{Projection, ProjectionError};

/// Marker between the inner embedder's preprocessing and the projection's hash in
/// a projected embedder's identity.
const IDENTITY_MARKER: &str = "; projection sha256:";

/// For a projected embedder's identity: the inner embedder's preprocessing and the
/// projection's SHA-256.
pub fn split_identity(preprocessing: &str) -> Option<(&str, &str)> {
    let (inner, rest) = preprocessing.rsplit_once(IDENTITY_MARKER)?;
    let hash = rest.split_whitespace().next()?;
    Some((inner, hash))
}

/// An embedder followed by a projection.
pub struct ProjectedEmbedder {
    inner: Box<dyn Embedder>,
    projection: Projection,
    identity: EmbedderIdentity,
}

impl ProjectedEmbedder {
    /// Refuses a projection learned for another embedder.
    pub fn new(
        inner: Box<dyn Embedder>,
        projection: Projection,
        sha256: &str,
    ) -> Result<Self, ProjectionError> {
        let id = inner.identity();
        if *id != projection.embedder {
            return Err(ProjectionError::WrongEmbedder {
                learned: describe(&projection.embedder),
                embedder: describe(id),
            });
        }
        let identity = EmbedderIdentity {
            name: id.name.clone(),
            dims: projection.dims_out,
            weights_sha256: id.weights_sha256.clone(),
            preprocessing: format!(
                "{}{IDENTITY_MARKER}{sha256} {}→{}",
                id.preprocessing, projection.dims_in, projection.dims_out
            ),
        };
        Ok(Self {
            inner,
            projection,
            identity,
        })
    }
}

fn describe(id: &EmbedderIdentity) -> String {
    format!(
        "{} ({}-d, weights {}…, {})",
        id.name,
        id.dims,
        &id.weights_sha256[..id.weights_sha256.len().min(12)],
        id.preprocessing
    )
}

impl Embedder for ProjectedEmbedder {
    fn identity(&self) -> &EmbedderIdentity {
        &self.identity
    }

    fn embed_windows(&self, image: &NorthUpImage, windows: &WindowSpec) -> EmbedResult<Vec<f32>> {
        let raw = self.inner.embed_windows(image, windows)?;
        let (din, dout) = (self.projection.dims_in, self.projection.dims_out);
        let mut out = vec![0f32; raw.len() / din * dout];
        for (i, (v, o)) in raw
            .chunks_exact(din)
            .zip(out.chunks_exact_mut(dout))
            .enumerate()
        {
            if !self.projection.apply(v, o) {
                return Err(EmbedError::Model(format!(
                    "window {i} projects to a zero vector"
                )));
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_names_the_projection() {
        let pre = "v1; taps block10; projection sha256:abcd 112→16";
        assert_eq!(split_identity(pre), Some(("v1; taps block10", "abcd")));
        assert_eq!(split_identity("v1; taps block10"), None);
    }
}
