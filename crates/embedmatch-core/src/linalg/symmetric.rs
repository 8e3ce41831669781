//! Eigen-solvers for symmetric matrices (row-major `n×n`, as in [`super::square`]):
//! the generalised problem that learning a projection poses, the cyclic Jacobi
//! method it reduces to, and the power iteration a PCA basis needs for its three
//! leading axes.

use super::square::{cholesky, solve_lower_columns, solve_lower_transposed_columns, transpose};

/// Jacobi sweeps before giving up: a symmetric matrix of the sizes used here
/// converges in well under twenty.
const JACOBI_MAX_SWEEPS: usize = 100;
/// Jacobi stops when the off-diagonal Frobenius norm is this share of the whole.
const JACOBI_TOLERANCE: f64 = 1e-13;
/// Off-diagonal entries this small are already zero for the rotation.
const JACOBI_NEGLIGIBLE: f64 = 1e-300;

/// Solves `A v = λ B v` for symmetric `A` and symmetric positive definite `B`
/// (both `n×n`, row-major): Cholesky `B = L Lᵀ`, Jacobi on `L⁻¹ A L⁻ᵀ`, back-
/// substitution. Returns eigenvalues and eigenvectors as columns, `Vᵀ B V = I`;
/// `None` when `B` is not positive definite or Jacobi does not converge.
pub fn generalised_eigen(a: &[f64], b: &[f64], n: usize) -> Option<(Vec<f64>, Vec<f64>)> {
    let l = cholesky(b, n)?;
    // C = L⁻¹ A L⁻ᵀ: solve L X = A, then L Cᵀ = Xᵀ (C is symmetric).
    let x = solve_lower_columns(&l, a, n);
    let xt = transpose(&x, n);
    let c = solve_lower_columns(&l, &xt, n);
    let (values, u) = jacobi_eigen(&c, n)?;
    // V = L⁻ᵀ U: solve Lᵀ V = U.
    Some((values, solve_lower_transposed_columns(&l, &u, n)))
}

/// Cyclic Jacobi rotations until the off-diagonal mass is negligible. Returns
/// eigenvalues (in no particular order) and orthonormal eigenvectors as columns;
/// `None` when it does not converge. Slow for large `n` but accurate, and a
/// fixed order of rotations gives the same bits every time.
pub fn jacobi_eigen(m: &[f64], n: usize) -> Option<(Vec<f64>, Vec<f64>)> {
    let mut a = m.to_vec();
    let mut v = vec![0f64; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let scale: f64 = a
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    for _sweep in 0..JACOBI_MAX_SWEEPS {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum::<f64>()
            .sqrt();
        if off <= JACOBI_TOLERANCE * scale {
            return Some(((0..n).map(|i| a[i * n + i]).collect(), v));
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq.abs() <= JACOBI_NEGLIGIBLE {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let akp = a[k * n + p];
                    let akq = a[k * n + q];
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let apk = a[p * n + k];
                    let aqk = a[q * n + k];
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let vkp = v[k * n + p];
                    let vkq = v[k * n + q];
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    None
}

/// Leading eigenvector and eigenvalue of a symmetric positive semi-definite
/// matrix (a covariance) after `iterations` steps. The start vector is a fixed
/// function of `seed`, not a random draw, and the sign is fixed so that the
/// largest entry is positive: the same matrix always gives the same vector (a
/// PCA-RGB figure its colours). Give a different seed per deflated component.
pub fn power_iteration(m: &[f64], n: usize, seed: u64, iterations: usize) -> (Vec<f64>, f64) {
    let mut v: Vec<f64> = (0..n)
        .map(|i| 1.0 + ((i as u64 * 7919 + seed * 104_729) % 97) as f64 / 97.0)
        .collect();
    let norm = |v: &mut Vec<f64>| {
        let s = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if s > 0.0 {
            v.iter_mut().for_each(|x| *x /= s);
        }
        s
    };
    norm(&mut v);
    let mut lambda = 0.0;
    let mut w = vec![0.0; n];
    for _ in 0..iterations {
        for (a, wa) in w.iter_mut().enumerate() {
            *wa = m[a * n..(a + 1) * n]
                .iter()
                .zip(&v)
                .map(|(x, y)| x * y)
                .sum();
        }
        std::mem::swap(&mut v, &mut w);
        lambda = norm(&mut v);
    }
    let big = v
        .iter()
        .copied()
        .fold(0.0f64, |a, x| if x.abs() > a.abs() { x } else { a });
    if big < 0.0 {
        v.iter_mut().for_each(|x| *x = -*x);
    }
    (v, lambda)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::StdRng, Rng, SeedableRng};
    use rand_distr::StandardNormal;

    /// `Mᵀ M + ridge I` of a random `n×n` `M`: symmetric, positive definite for a
    /// positive ridge.
    fn gram(n: usize, ridge: f64, rng: &mut StdRng) -> Vec<f64> {
        let m: Vec<f64> = (0..n * n).map(|_| rng.sample(StandardNormal)).collect();
        let mut g = vec![0f64; n * n];
        for i in 0..n {
            for j in 0..n {
                g[i * n + j] = (0..n).map(|k| m[k * n + i] * m[k * n + j]).sum::<f64>()
                    + if i == j { ridge } else { 0.0 };
            }
        }
        g
    }

    #[test]
    fn generalised_eigenvectors_are_b_orthonormal() {
        let n = 6;
        let mut rng = StdRng::seed_from_u64(3);
        let (a, b) = (gram(n, 0.0, &mut rng), gram(n, 0.5, &mut rng));
        let (values, v) = generalised_eigen(&a, &b, n).unwrap();
        for c in 0..n {
            // A v = λ B v
            for i in 0..n {
                let av: f64 = (0..n).map(|k| a[i * n + k] * v[k * n + c]).sum();
                let bv: f64 = (0..n).map(|k| b[i * n + k] * v[k * n + c]).sum();
                assert!(
                    (av - values[c] * bv).abs() < 1e-8,
                    "{av} vs {}",
                    values[c] * bv
                );
            }
            for d in 0..n {
                let vbv: f64 = (0..n)
                    .map(|i| {
                        v[i * n + c] * (0..n).map(|k| b[i * n + k] * v[k * n + d]).sum::<f64>()
                    })
                    .sum();
                let want = if c == d { 1.0 } else { 0.0 };
                assert!((vbv - want).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn generalised_eigen_refuses_an_indefinite_b() {
        let a = [2.0, 0.0, 0.0, 1.0];
        let b = [1.0, 0.0, 0.0, -1.0];
        assert!(generalised_eigen(&a, &b, 2).is_none());
    }

    #[test]
    fn jacobi_diagonalises_with_orthonormal_vectors() {
        let n = 5;
        let m = gram(n, 0.1, &mut StdRng::seed_from_u64(9));
        let (values, v) = jacobi_eigen(&m, n).unwrap();
        for c in 0..n {
            for i in 0..n {
                let mv: f64 = (0..n).map(|k| m[i * n + k] * v[k * n + c]).sum();
                assert!((mv - values[c] * v[i * n + c]).abs() < 1e-10);
            }
            for d in 0..n {
                let dot: f64 = (0..n).map(|i| v[i * n + c] * v[i * n + d]).sum();
                assert!((dot - if c == d { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn power_iteration_finds_the_leading_axis_with_a_fixed_sign() {
        // Eigenvalues 4 (along ±(0.6, −0.8, 0)), 1 and 0.25.
        let q = [[0.6, -0.8, 0.0], [0.8, 0.6, 0.0], [0.0, 0.0, 1.0]];
        let lambda = [4.0, 1.0, 0.25];
        let mut m = vec![0f64; 9];
        for i in 0..3 {
            for j in 0..3 {
                m[i * 3 + j] = (0..3).map(|k| lambda[k] * q[k][i] * q[k][j]).sum();
            }
        }
        let (v, l) = power_iteration(&m, 3, 1, 200);
        assert!((l - 4.0).abs() < 1e-12, "{l}");
        // The largest entry comes out positive, whichever sign the start favours.
        for (got, want) in v.iter().zip([-0.6, 0.8, 0.0]) {
            assert!((got - want).abs() < 1e-12, "{v:?}");
        }
        assert_eq!(power_iteration(&m, 3, 1, 200), (v, l));
    }
}
