//! Test fixtures shared by the projection's modules: synthetic place pairs whose
//! place and condition live in known dimensions.

use super::super::EmbedderIdentity;
use super::PlacePair;
use rand::{rngs::StdRng, Rng, SeedableRng};
use rand_distr::StandardNormal;

pub(super) fn identity(dims: usize) -> EmbedderIdentity {
    EmbedderIdentity {
        name: "synthetic".into(),
        dims,
        weights_sha256: "00".repeat(32),
        preprocessing: "none".into(),
    }
}

fn unit(mut v: Vec<f32>) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter_mut().for_each(|x| *x /= n);
    v
}

/// Places differ in dims 0..4 (weakly); the condition adds strong noise to
/// dims 4..12 and a little everywhere.
pub(super) fn pairs(n: usize, seed: u64) -> Vec<PlacePair> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut g = || rng.sample::<f64, _>(StandardNormal) as f32;
    (0..n)
        .map(|_| {
            let place: Vec<f32> = (0..12).map(|k| if k < 4 { g() } else { 0.0 }).collect();
            let mut cond = || -> Vec<f32> {
                (0..12)
                    .map(|k| place[k] + if k >= 4 { 3.0 * g() } else { 0.1 * g() })
                    .collect()
            };
            (unit(cond()), unit(cond()))
        })
        .collect()
}
