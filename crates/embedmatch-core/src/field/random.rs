//! Smooth random unit-vector fields by random Fourier features.
//!
//! Each of the D components is an independent draw of a stationary Gaussian process
//! with kernel exp(−r²/2L²): a sum of cosines with frequencies from N(0, I/L²)
//! (Rahimi & Recht). After normalisation, the cosine similarity of the field at two
//! points falls off over about L metres — the knob that sets how wide MEA peaks are.
//! The regression tests of the optimisers run on these fields.

use super::{FieldError, Grid, InMemoryField, MAX_DIMS};
use crate::geom::Point;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

/// Number of random Fourier features; enough that the field looks Gaussian and
/// its D components do not visibly share structure.
pub const FEATURES: usize = 256;

#[derive(Clone, Debug)]
pub struct RandomField {
    dims: usize,
    /// Angular frequencies (rad/m) and phases, one per feature.
    freqs: Vec<[f64; 2]>,
    phases: Vec<f64>,
    /// Amplitudes `[dims][FEATURES]`.
    amps: Vec<f32>,
}

impl RandomField {
    pub fn new(dims: usize, corr_m: f64, seed: u64) -> Result<Self, FieldError> {
        if dims == 0 || dims > MAX_DIMS {
            return Err(FieldError::InvalidSynthetic(format!(
                "dims must be 1–{}, got {dims}",
                MAX_DIMS
            )));
        }
        if !(corr_m.is_finite() && corr_m > 0.0) {
            return Err(FieldError::InvalidSynthetic(
                "correlation length must be a positive number of metres".into(),
            ));
        }
        let mut rng = StdRng::seed_from_u64(seed);
        let mut normal = || -> f64 { rng.sample(StandardNormal) };
        let freqs = (0..FEATURES)
            .map(|_| [normal() / corr_m, normal() / corr_m])
            .collect();
        let phases = (0..FEATURES)
            .map(|_| normal().rem_euclid(1.0) * std::f64::consts::TAU)
            .collect();
        let amps = (0..dims * FEATURES).map(|_| normal() as f32).collect();
        Ok(Self {
            dims,
            freqs,
            phases,
            amps,
        })
    }

    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The unit vector of the field at `p`.
    pub fn eval(&self, p: Point, out: &mut [f32]) {
        let mut basis = [0.0f32; FEATURES];
        for (b, (k, ph)) in basis.iter_mut().zip(self.freqs.iter().zip(&self.phases)) {
            *b = (k[0] * p.x + k[1] * p.y + ph).cos() as f32;
        }
        for (o, row) in out.iter_mut().zip(self.amps.chunks_exact(FEATURES)) {
            *o = row.iter().zip(&basis).map(|(a, b)| a * b).sum();
        }
        normalise(out);
    }

    /// The field sampled at the centres of `grid`'s cells (`grid.dims` must match).
    pub fn rasterize(&self, grid: Grid) -> Result<InMemoryField, FieldError> {
        if grid.dims != self.dims {
            return Err(FieldError::InvalidSynthetic(format!(
                "grid wants {}-d vectors, the random field has {}",
                grid.dims, self.dims
            )));
        }
        InMemoryField::from_fn(grid, |p, out| self.eval(p, out))
    }
}

/// Scales `v` to unit length (a zero vector stays zero).
pub fn normalise(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cos(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn similarity_falls_off_over_the_correlation_length() {
        let f = RandomField::new(256, 8.0, 7).unwrap();
        let (mut a, mut b) = (vec![0.0; 256], vec![0.0; 256]);
        let mut mean_at = |r: f64| {
            let mut s = 0.0;
            for i in 0..50 {
                let p = Point::new(i as f64 * 37.0, i as f64 * 11.0);
                f.eval(p, &mut a);
                f.eval(p + Point::new(r, 0.0), &mut b);
                s += cos(&a, &b);
            }
            s / 50.0
        };
        let near = mean_at(2.0);
        let at_l = mean_at(8.0);
        let far = mean_at(40.0);
        // Kernel exp(−r²/2L²): 0.97 at L/4, 0.61 at L, ~0 at 5L.
        assert!(near > 0.9, "{near}");
        assert!((0.45..0.75).contains(&at_l), "{at_l}");
        assert!(far.abs() < 0.15, "{far}");
    }

    #[test]
    fn same_seed_same_field() {
        let a = RandomField::new(8, 5.0, 1).unwrap();
        let b = RandomField::new(8, 5.0, 1).unwrap();
        let (mut va, mut vb) = (vec![0.0; 8], vec![0.0; 8]);
        a.eval(Point::new(3.0, 4.0), &mut va);
        b.eval(Point::new(3.0, 4.0), &mut vb);
        assert_eq!(va, vb);
        assert!(RandomField::new(8, 0.0, 1).is_err());
        assert!(RandomField::new(0, 5.0, 1).is_err());
    }
}
