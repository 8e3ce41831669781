//! Deterministic pseudo-random inputs for the CPU kernels' tests.

/// `n` values uniform in [−amplitude, amplitude] from an xorshift sequence.
pub fn pseudo_random(n: usize, seed: u32, amplitude: f32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            amplitude * ((s as f32 / u32::MAX as f32) * 2.0 - 1.0)
        })
        .collect()
}
