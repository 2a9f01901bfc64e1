//! Continuous Lyapunov equation `P Am + Amᵀ P = -Q` (the paper's eq. 10).
//!
//! Solved through its Kronecker form `(I ⊗ Amᵀ + Amᵀ ⊗ I) vec(P) = -vec(Q)` with an LU
//! factorisation: exact to rounding for the state sizes flight-control models have (n of a few
//! dozen at most), and short enough to check by eye.

use nalgebra::DMatrix;

use super::ModelError;

/// Solves `P a + aᵀ P = -q` for a Hurwitz `a` and symmetric `q`; the result is symmetric.
///
/// ```
/// use nalgebra::DMatrix;
/// let a = DMatrix::from_row_slice(2, 2, &[-1.0, 0.0, 0.0, -2.0]);
/// let p = adaptmc::model::lyapunov(&a, &DMatrix::identity(2, 2)).unwrap();
/// assert!((p[(0, 0)] - 0.5).abs() < 1e-12 && (p[(1, 1)] - 0.25).abs() < 1e-12);
/// ```
pub fn lyapunov(a: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, ModelError> {
    let n = a.nrows();
    if !a.is_square() || q.shape() != (n, n) {
        return Err(ModelError::Shape(format!(
            "Lyapunov equation needs square matrices of one size, got Am {}x{} and Q {}x{}",
            a.nrows(),
            a.ncols(),
            q.nrows(),
            q.ncols()
        )));
    }
    if let Some(re) = max_real_eigenvalue(a).filter(|re| *re >= 0.0) {
        return Err(ModelError::NotHurwitz(re));
    }
    let at = a.transpose();
    let eye = DMatrix::<f64>::identity(n, n);
    let kron = eye.kronecker(&at) + at.kronecker(&eye);
    let rhs = -DMatrix::from_column_slice(n * n, 1, q.as_slice());
    let vec_p = kron
        .lu()
        .solve(&rhs)
        .ok_or_else(|| ModelError::Singular("Lyapunov system".into()))?;
    let p = DMatrix::from_column_slice(n, n, vec_p.as_slice());
    Ok((&p + p.transpose()) * 0.5)
}

/// Largest real part of the eigenvalues of `a`, or `None` when they cannot be computed.
pub fn max_real_eigenvalue(a: &DMatrix<f64>) -> Option<f64> {
    let eig = a.clone().complex_eigenvalues();
    let max = eig.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
    max.is_finite().then_some(max)
}

/// Frobenius norm of `P a + aᵀ P + q`: zero for an exact solution.
pub fn residual(a: &DMatrix<f64>, q: &DMatrix<f64>, p: &DMatrix<f64>) -> f64 {
    (p * a + a.transpose() * p + q).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A random Hurwitz matrix: a random matrix shifted left past its largest eigenvalue.
    fn hurwitz(n: usize, entries: &[f64]) -> DMatrix<f64> {
        let m = DMatrix::from_row_slice(n, n, &entries[..n * n]);
        let shift = max_real_eigenvalue(&m).unwrap() + 0.5;
        m - DMatrix::identity(n, n) * shift.max(0.0)
    }

    #[test]
    fn rejects_unstable_matrix() {
        let a = DMatrix::from_row_slice(2, 2, &[0.1, 1.0, 0.0, -1.0]);
        let err = lyapunov(&a, &DMatrix::identity(2, 2)).unwrap_err();
        assert!(matches!(err, ModelError::NotHurwitz(_)), "{err}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(40))]
        #[test]
        fn residual_is_tiny_up_to_twelve_states(
            n in 1usize..=12,
            entries in proptest::collection::vec(-1.0f64..1.0, 144),
        ) {
            let a = hurwitz(n, &entries);
            let q = DMatrix::identity(n, n);
            let p = lyapunov(&a, &q).unwrap();
            let scale = p.norm().max(1.0);
            prop_assert!(residual(&a, &q, &p) / scale < 1e-10, "residual {}", residual(&a, &q, &p));
            prop_assert!(p.clone().symmetric_eigenvalues().min() > 0.0);
        }
    }
}
