//! Deterministic hashing and value noise: every pixel of a scene is a pure function
//! of its position and the seed, so renders are identical whatever the tiling or
//! thread count.

/// A well-mixed 64-bit hash of a seed and two lattice coordinates (SplitMix64
/// finaliser over a combined key).
#[inline]
pub fn hash2(seed: u64, x: i64, y: i64) -> u64 {
    let mut z = seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform value in [0, 1) from [`hash2`].
#[inline]
pub fn unit2(seed: u64, x: i64, y: i64) -> f64 {
    (hash2(seed, x, y) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A uniform value in [0, 1) from a hash.
#[inline]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Derives an independent stream seed from a base seed and a label.
pub fn derive(seed: u64, label: u64) -> u64 {
    hash2(seed, label as i64, 0x5EED)
}

#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// Smooth value noise in [-1, 1] with unit lattice spacing.
#[inline]
pub fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let (tx, ty) = (fade(x - xf), fade(y - yf));
    let v00 = unit2(seed, xi, yi);
    let v10 = unit2(seed, xi + 1, yi);
    let v01 = unit2(seed, xi, yi + 1);
    let v11 = unit2(seed, xi + 1, yi + 1);
    let top = v00 + (v10 - v00) * tx;
    let bot = v01 + (v11 - v01) * tx;
    2.0 * (top + (bot - top) * ty) - 1.0
}

/// Fractal sum of `octaves` value-noise layers; `scale` is the wavelength of the
/// first octave in metres. Roughly in [-1, 1].
#[inline]
pub fn fbm(seed: u64, x: f64, y: f64, scale: f64, octaves: u32) -> f64 {
    let mut sum = 0.0;
    let mut amp = 1.0;
    let mut norm = 0.0;
    let mut f = 1.0 / scale;
    for o in 0..octaves {
        // Offsetting each octave hides the lattice alignment of the layers.
        let off = f64::from(o) * 17.31;
        sum += amp * value_noise(seed.wrapping_add(u64::from(o)), x * f + off, y * f - off);
        norm += amp;
        amp *= 0.5;
        f *= 2.03;
    }
    sum / norm
}

/// Smooth Hermite step from 0 at `e0` to 1 at `e1`.
#[inline]
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_noise_is_continuous_and_bounded() {
        let mut prev = value_noise(7, 0.0, 0.3);
        for i in 1..2000 {
            let v = value_noise(7, i as f64 * 0.01, 0.3);
            assert!((-1.0..=1.0).contains(&v));
            assert!((v - prev).abs() < 0.05, "jump at {i}");
            prev = v;
        }
    }

    #[test]
    fn unit_values_are_spread() {
        let mean: f64 = (0..10_000).map(|i| unit2(3, i, -i)).sum::<f64>() / 10_000.0;
        assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
        assert_ne!(hash2(1, 2, 3), hash2(1, 3, 2));
    }
}
