//! Square matrices stored row-major in a flat slice (`n×n` values, entry `(i, j)`
//! at `i * n + j`): transpose, Cholesky factorisation and lower-triangular solves.

/// `Mᵀ` of an `n×n` row-major matrix.
pub fn transpose(m: &[f64], n: usize) -> Vec<f64> {
    let mut t = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..n {
            t[j * n + i] = m[i * n + j];
        }
    }
    t
}

/// The lower-triangular `L` with `B = L Lᵀ` of a symmetric positive definite `B`,
/// or `None` when `B` is not positive definite (a pivot is not positive, or NaN).
/// Only the lower triangle of `B` is read.
pub fn cholesky(b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = b[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s.is_nan() || s <= 0.0 {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// Solves `L X = M` column by column for lower-triangular `L` (forward
/// substitution); `L`'s diagonal must be non-zero, as a Cholesky factor's is.
pub fn solve_lower_columns(l: &[f64], m: &[f64], n: usize) -> Vec<f64> {
    let mut x = vec![0f64; n * n];
    for col in 0..n {
        for i in 0..n {
            let mut s = m[i * n + col];
            for k in 0..i {
                s -= l[i * n + k] * x[k * n + col];
            }
            x[i * n + col] = s / l[i * n + i];
        }
    }
    x
}

/// Solves `Lᵀ X = M` column by column for lower-triangular `L` (back
/// substitution), reading `Lᵀ` from `L` without forming it.
pub fn solve_lower_transposed_columns(l: &[f64], m: &[f64], n: usize) -> Vec<f64> {
    let mut x = vec![0f64; n * n];
    for col in 0..n {
        for i in (0..n).rev() {
            let mut s = m[i * n + col];
            for k in i + 1..n {
                s -= l[k * n + i] * x[k * n + col];
            }
            x[i * n + col] = s / l[i * n + i];
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: [f64; 9] = [4.0, 2.0, -2.0, 2.0, 10.0, 2.0, -2.0, 2.0, 6.0];

    fn mul(a: &[f64], b: &[f64], n: usize) -> Vec<f64> {
        let mut out = vec![0f64; n * n];
        for i in 0..n {
            for j in 0..n {
                out[i * n + j] = (0..n).map(|k| a[i * n + k] * b[k * n + j]).sum();
            }
        }
        out
    }

    #[test]
    fn cholesky_factor_reproduces_the_matrix() {
        let l = cholesky(&B, 3).unwrap();
        assert_eq!(l[1] + l[2] + l[5], 0.0, "upper triangle is zero: {l:?}");
        let back = mul(&l, &transpose(&l, 3), 3);
        for (x, y) in back.iter().zip(&B) {
            assert!((x - y).abs() < 1e-12, "{back:?}");
        }
    }

    #[test]
    fn cholesky_refuses_what_is_not_positive_definite() {
        assert!(cholesky(&[1.0, 2.0, 2.0, 1.0], 2).is_none());
        assert!(cholesky(&[f64::NAN, 0.0, 0.0, 1.0], 2).is_none());
    }

    #[test]
    fn triangular_solves_invert_the_factor() {
        let l = cholesky(&B, 3).unwrap();
        let m: Vec<f64> = (0..9).map(|i| i as f64 - 3.5).collect();
        let x = solve_lower_columns(&l, &m, 3);
        let y = solve_lower_transposed_columns(&l, &m, 3);
        for (got, want) in [(mul(&l, &x, 3), &m), (mul(&transpose(&l, 3), &y, 3), &m)] {
            for (a, b) in got.iter().zip(want) {
                assert!((a - b).abs() < 1e-12, "{got:?}");
            }
        }
        assert_eq!(transpose(&transpose(&m, 3), 3), m);
    }
}
