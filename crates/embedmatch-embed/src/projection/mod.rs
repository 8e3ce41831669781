//! A learned linear map on window vectors that keeps what survives a change of
//! season and drops what does not.
//!
//! An ImageNet feature is as sensitive to a field turning from green to brown as to
//! the field boundary moving, and MEA weighs both alike. Given two co-registered
//! fields of the same ground in two conditions (summer and autumn, two capture
//! dates), the directions to keep are those along which vectors of *different
//! places* differ much and vectors of *the same place* in the two conditions
//! differ little: the generalised eigenvectors of the total scatter `S_t` against
//! the within-place scatter `S_w` (Fisher's discriminant with each place a
//! class). The map is `W (v − μ)`, re-normalised; `W`'s rows are the leading
//! eigenvectors, scaled so that `W S_w Wᵀ = I`.
//!
//! The projection is a file next to the weights ([`Projection::save`]); a field
//! prepared through one records its SHA-256 in the embedder identity, so a frame
//! is only ever compared after the same projection ([`ProjectedEmbedder`]). The
//! eigen-solver is [`embedmatch_core::linalg::symmetric::generalised_eigen`].

mod embedder;
mod file;
#[cfg(test)]
mod fixtures;

pub use embedder::{split_identity, ProjectedEmbedder};
pub use file::{default_path, DEFAULT_DIR, FORMAT_NAME, FORMAT_VERSION};

use super::EmbedderIdentity;
use embedmatch_core::linalg::symmetric::generalised_eigen;
use serde::{Deserialize, Serialize};

/// Ridge on `S_w`, as a share of its mean eigenvalue: without it directions the
/// training pairs happen never to vary along get unbounded weight.
pub const DEFAULT_REGULARISATION: f64 = 0.01;
/// Output dimensions: measured best of 16/32/64 on procedural two-season scenes.
pub const DEFAULT_DIMS: usize = 16;
/// Fewer pairs than this per input dimension leave the scatter matrices noisy.
pub const MIN_PAIRS_PER_DIM: usize = 10;

#[derive(Debug, thiserror::Error)]
pub enum ProjectionError {
    #[error("{path}: {detail}")]
    File { path: String, detail: String },
    #[error("cannot learn a projection: {0}")]
    Learn(String),
    #[error("projection learned for {learned}, the embedder is {embedder}")]
    WrongEmbedder { learned: String, embedder: String },
}

/// The vectors of one place in the two conditions (read from two co-registered
/// fields by [`embedmatch_core::field::place_pairs`]).
pub use embedmatch_core::field::PlacePair;

/// The file's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    pub format: String,
    pub version: u32,
    /// The embedder whose vectors this maps (its identity before projection).
    pub embedder: EmbedderIdentity,
    pub dims_in: usize,
    pub dims_out: usize,
    pub regularisation: f64,
    /// Place pairs it was learned from, and where they came from.
    pub pairs: usize,
    pub trained_on: Vec<String>,
    /// Generalised eigenvalues of the kept directions (between/within ratio).
    pub eigenvalues: Vec<f64>,
    /// μ, `dims_in` values.
    pub mean: Vec<f32>,
    /// W, `dims_out` rows of `dims_in`.
    pub matrix: Vec<f32>,
}

impl Projection {
    /// Learns from pairs of unit vectors of the same place in two conditions.
    pub fn learn(
        embedder: EmbedderIdentity,
        pairs: &[PlacePair],
        dims_out: usize,
        regularisation: f64,
        trained_on: Vec<String>,
    ) -> Result<Self, ProjectionError> {
        let d = embedder.dims;
        let bad = |m: String| Err(ProjectionError::Learn(m));
        if dims_out == 0 || dims_out > d {
            return bad(format!("output dimensions must be 1–{d}, got {dims_out}"));
        }
        if !(regularisation.is_finite() && regularisation > 0.0) {
            return bad(format!(
                "regularisation must be positive, got {regularisation}"
            ));
        }
        if pairs.len() < MIN_PAIRS_PER_DIM * d {
            return bad(format!(
                "{} place pairs for {d}-d vectors, at least {} needed",
                pairs.len(),
                MIN_PAIRS_PER_DIM * d
            ));
        }
        if let Some(i) = pairs.iter().position(|(a, b)| a.len() != d || b.len() != d) {
            return bad(format!("pair {i} does not hold two {d}-d vectors"));
        }
        let n = pairs.len() as f64;
        let mut mean = vec![0f64; d];
        for (a, b) in pairs {
            for k in 0..d {
                mean[k] += (a[k] as f64 + b[k] as f64) / (2.0 * n);
            }
        }
        let mut total = vec![0f64; d * d];
        let mut within = vec![0f64; d * d];
        let (mut xa, mut xb, mut dw) = (vec![0f64; d], vec![0f64; d], vec![0f64; d]);
        for (a, b) in pairs {
            for k in 0..d {
                xa[k] = a[k] as f64 - mean[k];
                xb[k] = b[k] as f64 - mean[k];
                dw[k] = a[k] as f64 - b[k] as f64;
            }
            for i in 0..d {
                for j in i..d {
                    total[i * d + j] += xa[i] * xa[j] + xb[i] * xb[j];
                    within[i * d + j] += dw[i] * dw[j];
                }
            }
        }
        for i in 0..d {
            for j in i..d {
                total[i * d + j] /= 2.0 * n;
                within[i * d + j] /= 2.0 * n;
                total[j * d + i] = total[i * d + j];
                within[j * d + i] = within[i * d + j];
            }
        }
        if !(total.iter().chain(&within).all(|v| v.is_finite())) {
            return bad("the vectors hold non-finite values".into());
        }
        let ridge = regularisation * (0..d).map(|i| within[i * d + i]).sum::<f64>() / d as f64;
        if ridge.is_nan() || ridge <= 0.0 {
            return bad("the two conditions' vectors are identical: nothing to learn".into());
        }
        for i in 0..d {
            within[i * d + i] += ridge;
        }
        let (values, vectors) = generalised_eigen(&total, &within, d)
            .ok_or_else(|| ProjectionError::Learn("eigen decomposition failed".into()))?;
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&i, &j| values[j].total_cmp(&values[i]));
        let keep = &order[..dims_out];
        let vectors = &vectors;
        let matrix = keep
            .iter()
            .flat_map(|&c| (0..d).map(move |r| vectors[r * d + c] as f32))
            .collect();
        Ok(Self {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            embedder,
            dims_in: d,
            dims_out,
            regularisation,
            pairs: pairs.len(),
            trained_on,
            eigenvalues: keep.iter().map(|&c| values[c]).collect(),
            mean: mean.iter().map(|&m| m as f32).collect(),
            matrix,
        })
    }

    /// `out = W (v − μ)`, L2-normalised; `false` when the result has no direction.
    pub fn apply(&self, v: &[f32], out: &mut [f32]) -> bool {
        debug_assert_eq!(v.len(), self.dims_in);
        debug_assert_eq!(out.len(), self.dims_out);
        for (o, row) in out.iter_mut().zip(self.matrix.chunks_exact(self.dims_in)) {
            *o = row
                .iter()
                .zip(v.iter().zip(&self.mean))
                .map(|(w, (x, m))| w * (x - m))
                .sum();
        }
        let norm = out.iter().map(|x| x * x).sum::<f32>().sqrt();
        if !(norm.is_finite() && norm > 0.0) {
            return false;
        }
        out.iter_mut().for_each(|x| *x /= norm);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::{identity, pairs};
    use super::*;

    fn cos(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn the_learned_map_keeps_place_and_drops_condition() {
        let train = pairs(2000, 1);
        let p = Projection::learn(identity(12), &train, 4, DEFAULT_REGULARISATION, vec![]).unwrap();
        // The kept directions live in the place dims.
        for row in p.matrix.chunks_exact(12) {
            let place: f32 = row[..4].iter().map(|w| w * w).sum();
            let rest: f32 = row[4..].iter().map(|w| w * w).sum();
            assert!(place > 20.0 * rest, "row {row:?}");
        }
        // Same place, other condition: more similar than another place after
        // projection, and much more so than before.
        let test = pairs(300, 2);
        let (mut same_raw, mut same_proj, mut other_proj) = (0.0, 0.0, 0.0);
        let (mut a, mut b, mut c) = (vec![0f32; 4], vec![0f32; 4], vec![0f32; 4]);
        for (i, (x, y)) in test.iter().enumerate() {
            let z = &test[(i + 1) % test.len()].1;
            assert!(p.apply(x, &mut a) && p.apply(y, &mut b) && p.apply(z, &mut c));
            same_raw += cos(x, y);
            same_proj += cos(&a, &b);
            other_proj += cos(&a, &c);
        }
        let n = test.len() as f32;
        println!(
            "same place raw {:.3}, projected {:.3}; other place projected {:.3}",
            same_raw / n,
            same_proj / n,
            other_proj / n
        );
        assert!(same_proj / n > 0.9, "{}", same_proj / n);
        assert!(same_raw / n < 0.5, "{}", same_raw / n);
        assert!(other_proj / n < 0.2, "{}", other_proj / n);
    }

    #[test]
    fn learning_refuses_too_few_pairs_and_bad_dims() {
        let few = pairs(50, 5);
        let e = Projection::learn(identity(12), &few, 4, 0.01, vec![]).unwrap_err();
        assert!(e.to_string().contains("at least 120 needed"), "{e}");
        let e = Projection::learn(identity(12), &pairs(500, 5), 13, 0.01, vec![]).unwrap_err();
        assert!(e.to_string().contains("1–12"), "{e}");
        let same: Vec<_> = pairs(500, 6)
            .into_iter()
            .map(|(a, _)| (a.clone(), a))
            .collect();
        let e = Projection::learn(identity(12), &same, 4, 0.01, vec![]).unwrap_err();
        assert!(e.to_string().contains("identical"), "{e}");
    }
}
