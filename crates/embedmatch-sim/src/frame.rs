//! Synthetic frames: the window vectors a drone frame would produce at a true
//! position, degraded the three ways real frames are — independent per-window noise
//! (sensor, small scene changes), occlusion (clouds, a building's shadow, moved
//! objects) and a domain shift shared by every window (another camera, season or
//! time of day).

use super::SynthError;
use embedmatch_core::field::{normalise, RandomField};
use embedmatch_core::geom::Point;
use embedmatch_core::mea::WindowSet;
use rand::rngs::StdRng;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameNoise {
    /// Angle between each window's true and noisy vector, degrees.
    pub noise_deg: f64,
    /// Share of windows occluded, as one contiguous patch, in [0, 1).
    pub dropout: f64,
    /// Strength of the domain shift: tan of the angle it turns a vector by.
    pub shift: f64,
}

impl FrameNoise {
    pub fn validate(&self) -> Result<(), SynthError> {
        if !(self.noise_deg.is_finite() && (0.0..=90.0).contains(&self.noise_deg)) {
            return Err(SynthError::Invalid(
                "noise must be between 0 and 90 degrees".into(),
            ));
        }
        if !(self.dropout.is_finite() && (0.0..1.0).contains(&self.dropout)) {
            return Err(SynthError::Invalid("dropout must be in [0, 1)".into()));
        }
        if !(self.shift.is_finite() && self.shift >= 0.0) {
            return Err(SynthError::Invalid(
                "shift must be a non-negative number".into(),
            ));
        }
        Ok(())
    }
}

/// A fixed feature remapping `v ↦ normalise(v + shift·Rv)` where R permutes and
/// flips components: the same for every window, so its error is correlated across
/// the frame instead of averaging out like per-window noise.
#[derive(Clone, Debug)]
pub struct DomainShift {
    shift: f32,
    perm: Vec<usize>,
    signs: Vec<f32>,
}

impl DomainShift {
    pub fn new(dims: usize, shift: f64, seed: u64) -> Self {
        let mut rng = StdRng::seed_from_u64(seed ^ 0x5eed_d0a1);
        let mut perm: Vec<usize> = (0..dims).collect();
        perm.shuffle(&mut rng);
        let signs = (0..dims)
            .map(|_| if rng.random::<bool>() { 1.0 } else { -1.0 })
            .collect();
        Self {
            shift: shift as f32,
            perm,
            signs,
        }
    }

    pub fn apply(&self, v: &mut [f32]) {
        let orig = v.to_vec();
        for (i, o) in v.iter_mut().enumerate() {
            *o += self.shift * self.signs[i] * orig[self.perm[i]];
        }
        normalise(v);
    }
}

/// Builds synthetic frames on one window layout with one degradation setting.
#[derive(Clone, Debug)]
pub struct FrameSynth {
    pub dims: usize,
    pub offsets: Vec<Point>,
    pub noise: FrameNoise,
    pub shift: Option<DomainShift>,
}

impl FrameSynth {
    pub fn new(
        dims: usize,
        offsets: Vec<Point>,
        noise: FrameNoise,
        seed: u64,
    ) -> Result<Self, SynthError> {
        noise.validate()?;
        let shift = (noise.shift > 0.0).then(|| DomainShift::new(dims, noise.shift, seed));
        Ok(Self {
            dims,
            offsets,
            noise,
            shift,
        })
    }

    /// The frame centred at `truth` over a random field, which has a vector
    /// everywhere: every window not occluded is kept.
    pub fn frame_of(
        &self,
        world: &RandomField,
        truth: Point,
        rng: &mut StdRng,
    ) -> Result<WindowSet, SynthError> {
        self.frame(
            |p, out: &mut [f32]| {
                world.eval(p, out);
                true
            },
            truth,
            rng,
        )
    }

    /// The frame centred at `truth`. `source` writes the true vector at a map point
    /// and returns false where it has none; such windows are left out.
    pub fn frame<F>(
        &self,
        source: F,
        truth: Point,
        rng: &mut StdRng,
    ) -> Result<WindowSet, SynthError>
    where
        F: Fn(Point, &mut [f32]) -> bool,
    {
        let occluded = self.occluded(rng);
        let mut set = WindowSet::new(self.dims);
        let mut v = vec![0.0f32; self.dims];
        let mut u = vec![0.0f32; self.dims];
        let theta = self.noise.noise_deg.to_radians() as f32;
        for (i, off) in self.offsets.iter().enumerate() {
            if occluded[i] || !source(truth + *off, &mut v) {
                continue;
            }
            normalise(&mut v);
            if let Some(s) = &self.shift {
                s.apply(&mut v);
            }
            if theta > 0.0 {
                // A random direction orthogonal to v, turned into by exactly θ.
                for x in u.iter_mut() {
                    *x = rng.sample::<f32, _>(StandardNormal);
                }
                let d: f32 = u.iter().zip(&v).map(|(a, b)| a * b).sum();
                u.iter_mut().zip(&v).for_each(|(a, b)| *a -= d * b);
                normalise(&mut u);
                v.iter_mut()
                    .zip(&u)
                    .for_each(|(a, b)| *a = theta.cos() * *a + theta.sin() * b);
            }
            set.push(*off, &v)?;
        }
        Ok(set)
    }

    /// A contiguous occluded patch: the windows nearest to a random point.
    fn occluded(&self, rng: &mut StdRng) -> Vec<bool> {
        let n = self.offsets.len();
        let k = (self.noise.dropout * n as f64).round() as usize;
        let mut mask = vec![false; n];
        if k == 0 || n == 0 {
            return mask;
        }
        let centre = self.offsets[rng.random_range(0..n)];
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            self.offsets[a]
                .distance(centre)
                .total_cmp(&self.offsets[b].distance(centre))
        });
        for &i in order.iter().take(k) {
            mask[i] = true;
        }
        mask
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedmatch_core::mea::square_layout;

    fn constant(p: Point, out: &mut [f32]) -> bool {
        out.fill(0.0);
        out[0] = 1.0;
        out[1] = (p.x * 0.01) as f32;
        true
    }

    #[test]
    fn noise_turns_each_vector_by_the_requested_angle() {
        let offs = square_layout(64.0, 16.0, 4.0).unwrap();
        let noise = FrameNoise {
            noise_deg: 30.0,
            ..Default::default()
        };
        let synth = FrameSynth::new(16, offs.clone(), noise, 1).unwrap();
        let clean = FrameSynth::new(16, offs, FrameNoise::default(), 1).unwrap();
        let mut rng = StdRng::seed_from_u64(3);
        let noisy = synth
            .frame(constant, Point::new(0.0, 0.0), &mut rng)
            .unwrap();
        let truth = clean
            .frame(constant, Point::new(0.0, 0.0), &mut rng)
            .unwrap();
        for i in 0..noisy.len() {
            let c: f32 = noisy
                .vector(i)
                .iter()
                .zip(truth.vector(i))
                .map(|(a, b)| a * b)
                .sum();
            assert!((c - 30f32.to_radians().cos()).abs() < 1e-4, "{c}");
        }
    }

    #[test]
    fn dropout_occludes_one_patch_of_the_requested_share() {
        let offs = square_layout(64.0, 16.0, 4.0).unwrap();
        let noise = FrameNoise {
            dropout: 0.3,
            ..Default::default()
        };
        let synth = FrameSynth::new(4, offs, noise, 1).unwrap();
        let mut rng = StdRng::seed_from_u64(9);
        let f = synth
            .frame(constant, Point::new(0.0, 0.0), &mut rng)
            .unwrap();
        assert_eq!(f.len(), 169 - 51);
        assert!(FrameNoise {
            dropout: 1.0,
            ..Default::default()
        }
        .validate()
        .is_err());
        assert!(FrameNoise {
            noise_deg: f64::NAN,
            ..Default::default()
        }
        .validate()
        .is_err());
    }

    #[test]
    fn domain_shift_is_the_same_for_every_window() {
        let s = DomainShift::new(8, 0.5, 4);
        let mut a = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut b = a;
        s.apply(&mut a);
        s.apply(&mut b);
        assert_eq!(a, b);
        let c = a[0];
        // cos of the turn = 1/sqrt(1 + 0.25) unless the permutation fixes index 0.
        assert!((c - 1.0 / 1.25f32.sqrt()).abs() < 1e-5 || (c - 1.0).abs() < 1e-5);
    }
}
