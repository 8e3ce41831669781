//! The inner loops of sampling and MEA, with a runtime switch to AVX2+FMA where the
//! CPU has it: the default x86-64 target only promises SSE2, and a dense scan is
//! nothing but these loops.

/// `v·f`.
#[inline]
pub fn dot(v: &[f32], f: &[f32]) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { dot_avx2(v, f) };
        }
    }
    dot_portable(v, f)
}

/// `(v·f, f·f)` in one pass.
#[inline]
pub fn dot_and_norm2(v: &[f32], f: &[f32]) -> (f32, f32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { dot_and_norm2_avx2(v, f) };
        }
    }
    dot_and_norm2_portable(v, f)
}

const LANES: usize = 16;

#[inline(always)]
fn dot_portable(v: &[f32], f: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let vc = v.chunks_exact(LANES);
    let fc = f.chunks_exact(LANES);
    let tail: f32 = vc
        .remainder()
        .iter()
        .zip(fc.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (a, b) in vc.zip(fc) {
        for k in 0..LANES {
            acc[k] = a[k].mul_add(b[k], acc[k]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

#[inline(always)]
fn dot_and_norm2_portable(v: &[f32], f: &[f32]) -> (f32, f32) {
    let mut dot = [0.0f32; LANES];
    let mut nn = [0.0f32; LANES];
    let vc = v.chunks_exact(LANES);
    let fc = f.chunks_exact(LANES);
    let (vr, fr) = (vc.remainder(), fc.remainder());
    for (a, b) in vc.zip(fc) {
        for k in 0..LANES {
            dot[k] = a[k].mul_add(b[k], dot[k]);
            nn[k] = b[k].mul_add(b[k], nn[k]);
        }
    }
    let mut d: f32 = dot.iter().sum();
    let mut n: f32 = nn.iter().sum();
    for (a, b) in vr.iter().zip(fr) {
        d += a * b;
        n += b * b;
    }
    (d, n)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_avx2(v: &[f32], f: &[f32]) -> f32 {
    dot_portable(v, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_and_norm2_avx2(v: &[f32], f: &[f32]) -> (f32, f32) {
    dot_and_norm2_portable(v, f)
}

/// Adds `w × v` to `out`.
#[inline]
pub fn axpy(w: f32, v: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { axpy_avx2(w, v, out) };
            return;
        }
    }
    axpy_portable(w, v, out)
}

#[inline(always)]
fn axpy_portable(w: f32, v: &[f32], out: &mut [f32]) {
    for (o, x) in out.iter_mut().zip(v) {
        *o = w.mul_add(*x, *o);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_avx2(w: f32, v: &[f32], out: &mut [f32]) {
    axpy_portable(w, v, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_agree_with_the_naive_sums() {
        let v: Vec<f32> = (0..517).map(|i| (i as f32 * 0.37).sin()).collect();
        let f: Vec<f32> = (0..517).map(|i| (i as f32 * 0.11).cos()).collect();
        let d: f32 = v.iter().zip(&f).map(|(a, b)| a * b).sum();
        let n: f32 = f.iter().map(|b| b * b).sum();
        assert!((dot(&v, &f) - d).abs() < 1e-3);
        let (d2, n2) = dot_and_norm2(&v, &f);
        assert!((d2 - d).abs() < 1e-3 && (n2 - n).abs() < 1e-3);
        let mut out = f.clone();
        axpy(2.0, &v, &mut out);
        assert!((out[100] - (f[100] + 2.0 * v[100])).abs() < 1e-6);
    }
}
