//! The Levenberg–Marquardt glue: a least-squares problem over a residual
//! closure (central-difference Jacobian), its minimum and the standard
//! errors of the parameters there.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{DMatrix, DVector, Dyn, Owned};

use super::FitError;

struct Problem<F: Fn(&[f64], &mut [f64])> {
    params: DVector<f64>,
    residuals: F,
    m: usize,
    scale: Vec<f64>,
}

impl<F: Fn(&[f64], &mut [f64])> Problem<F> {
    fn eval(&self, p: &DVector<f64>) -> DVector<f64> {
        let mut r = vec![0.0; self.m];
        (self.residuals)(p.as_slice(), &mut r);
        DVector::from_vec(r)
    }
}

impl<F: Fn(&[f64], &mut [f64])> LeastSquaresProblem<f64, Dyn, Dyn> for Problem<F> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.params.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.params.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let r = self.eval(&self.params);
        r.iter().all(|v| v.is_finite()).then_some(r)
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        // Central differences, each step scaled to its parameter.
        let n = self.params.len();
        let mut j = DMatrix::zeros(self.m, n);
        for k in 0..n {
            let h = 1e-6 * self.scale[k];
            let mut up = self.params.clone();
            up[k] += h;
            let mut down = self.params.clone();
            down[k] -= h;
            let col = (self.eval(&up) - self.eval(&down)) / (2.0 * h);
            j.set_column(k, &col);
        }
        j.iter().all(|v| v.is_finite()).then_some(j)
    }
}

pub(super) fn minimize<F: Fn(&[f64], &mut [f64])>(
    start: Vec<f64>,
    scale: Vec<f64>,
    m: usize,
    residuals: F,
) -> Result<Vec<f64>, FitError> {
    let problem = Problem {
        params: DVector::from_vec(start),
        residuals,
        m,
        scale,
    };
    let (solved, report) = LevenbergMarquardt::new()
        .with_patience(200)
        .minimize(problem);
    match report.termination {
        TerminationReason::Converged { .. }
        | TerminationReason::LostPatience
        | TerminationReason::Orthogonal => Ok(solved.params.as_slice().to_vec()),
        other => Err(FitError::NoConvergence(format!("{other:?}"))),
    }
}

/// Standard errors of the parameters `x` of a least-squares problem at its
/// minimum, from the Jacobian (`s² (JᵀJ)⁻¹`, `s²` the residual variance);
/// `None` without degrees of freedom or for a singular problem.
pub(super) fn standard_errors<F: Fn(&[f64], &mut [f64])>(
    x: &[f64],
    scale: &[f64],
    m: usize,
    residuals: F,
) -> Option<Vec<f64>> {
    let n = x.len();
    if m <= n {
        return None;
    }
    let problem = Problem {
        params: DVector::from_vec(x.to_vec()),
        residuals,
        m,
        scale: scale.to_vec(),
    };
    let r = problem.residuals()?;
    let j = problem.jacobian()?;
    let s2 = r.norm_squared() / (m - n) as f64;
    let inv = (j.transpose() * &j).try_inverse()?;
    Some((0..n).map(|k| (s2 * inv[(k, k)]).max(0.0).sqrt()).collect())
}
