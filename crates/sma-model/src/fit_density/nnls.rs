//! Lawson–Hanson non-negative least squares on the normal equations, the
//! solver of the density fit.

use nalgebra::{DMatrix, DVector};

use crate::fit::FitError;

/// Non-negative least squares on the normal equations: minimises
/// `½ yᵀ G y − hᵀ y` over `y ≥ 0` (Lawson and Hanson, 1974, ch. 23, with
/// the Gram matrix in place of the design matrix). `G` must be positive
/// definite.
pub fn nnls_gram(g: &DMatrix<f64>, h: &DVector<f64>) -> Result<DVector<f64>, FitError> {
    let n = h.len();
    let mut x = DVector::<f64>::zeros(n);
    let mut passive = vec![false; n];
    let scale = h.amax().max(g.amax()).max(f64::MIN_POSITIVE);
    let tol = 1e-12 * scale;
    let solve = |passive: &[bool]| -> Result<DVector<f64>, FitError> {
        let idx: Vec<usize> = (0..n).filter(|&i| passive[i]).collect();
        let gp = DMatrix::from_fn(idx.len(), idx.len(), |r, c| g[(idx[r], idx[c])]);
        let hp = DVector::from_fn(idx.len(), |r, _| h[idx[r]]);
        let z = match gp.clone().cholesky() {
            Some(ch) => ch.solve(&hp),
            None => gp.lu().solve(&hp).ok_or_else(|| {
                FitError::NoConvergence("a singular subproblem in the NNLS".into())
            })?,
        };
        let mut s = DVector::zeros(n);
        for (r, &i) in idx.iter().enumerate() {
            s[i] = z[r];
        }
        Ok(s)
    };
    for _ in 0..(3 * n).max(30) {
        let w = h - g * &x;
        let Some((j, wj)) = (0..n)
            .filter(|&i| !passive[i])
            .map(|i| (i, w[i]))
            .max_by(|a, b| a.1.total_cmp(&b.1))
        else {
            return Ok(x);
        };
        if wj <= tol {
            return Ok(x);
        }
        passive[j] = true;
        let mut inner = 0;
        loop {
            inner += 1;
            if inner > 3 * n {
                return Err(FitError::NoConvergence(
                    "the NNLS active set did not settle".into(),
                ));
            }
            let s = solve(&passive)?;
            if (0..n).filter(|&i| passive[i]).all(|i| s[i] > 0.0) {
                x = s;
                break;
            }
            let mut alpha = f64::INFINITY;
            for i in (0..n).filter(|&i| passive[i] && s[i] <= 0.0) {
                alpha = alpha.min(x[i] / (x[i] - s[i]));
            }
            x += (&s - &x) * alpha;
            let floor = 1e-14 * x.amax();
            for i in 0..n {
                if passive[i] && x[i] <= floor {
                    passive[i] = false;
                    x[i] = 0.0;
                }
            }
            if !passive.iter().any(|&p| p) {
                break;
            }
        }
    }
    Err(FitError::NoConvergence(
        "the NNLS took too many iterations".into(),
    ))
}
