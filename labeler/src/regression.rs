//! The estimator's regression models, fitted with linfa: ordinary least squares
//! (`linfa-linear`) and epsilon-SVR with a Gaussian kernel (`linfa-svm`), with scikit-learn's
//! defaults as the paper's code used them: `C = 1`, `epsilon = 0.1`, `gamma = "scale"`, i.e.
//! `1 / (n_features * Var(X))` over every element of X (1 when that variance is 0). linfa's
//! Gaussian kernel is `exp(-|x - x'|^2 / width)`, so `width = 1 / gamma`.

use linfa::prelude::*;
use linfa_linear::{FittedLinearRegression, LinearRegression};
use linfa_svm::Svm;
use ndarray::{Array1, Array2, ArrayView1};

use rlhps_shared::config::EstimatorModel;

/// A fitted regression `features -> z`.
pub enum Regressor {
    /// Least squares on the columns that vary (`keep`): a constant column (an observation
    /// dimension that never changes, e.g. Ant's contact forces) makes the normal equations
    /// singular; scikit-learn's least-squares solution gives it weight 0, as dropping it does.
    Linear(FittedLinearRegression<f64>, Vec<usize>),
    /// Epsilon-SVR, RBF kernel.
    Svr(Svm<f64, f64>),
}

/// SVR hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvrParams {
    /// Penalty C.
    pub c: f64,
    /// Width of the epsilon-insensitive tube.
    pub epsilon: f64,
}

impl Default for SvrParams {
    fn default() -> Self {
        Self {
            c: 1.0,
            epsilon: 0.1,
        }
    }
}

/// scikit-learn's `gamma = "scale"`: `1 / (n_features * X.var())`, or 1 when the variance is 0.
pub fn gamma_scale(x: &Array2<f64>) -> f64 {
    let n = x.len() as f64;
    if n == 0.0 {
        return 1.0;
    }
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    if var > 0.0 && var.is_finite() {
        1.0 / (x.ncols() as f64 * var)
    } else {
        1.0
    }
}

impl Regressor {
    /// Fits `model` on rows `x` and targets `y`.
    pub fn fit(
        model: EstimatorModel,
        x: &Array2<f64>,
        y: &Array1<f64>,
        svr: SvrParams,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            x.nrows() == y.len() && x.nrows() >= 2,
            "the estimator needs at least 2 labels to fit (got {})",
            y.len()
        );
        anyhow::ensure!(
            x.iter().chain(y.iter()).all(|v| v.is_finite()),
            "the estimator's training data holds a non-finite value"
        );
        Ok(match model {
            EstimatorModel::Linear => {
                let var = x.var_axis(ndarray::Axis(0), 0.0);
                let keep: Vec<usize> = (0..x.ncols()).filter(|&j| var[j] > 1e-12).collect();
                let xs = x.select(ndarray::Axis(1), &keep);
                let fitted = LinearRegression::new()
                    .fit(&Dataset::new(xs, y.clone()))
                    .map_err(|e| anyhow::anyhow!("fitting the linear estimator: {e}"))?;
                Regressor::Linear(fitted, keep)
            }
            EstimatorModel::SvrRbf => Regressor::Svr(
                Svm::<f64, f64>::params()
                    .c_svr(svr.c, Some(svr.epsilon))
                    .gaussian_kernel(1.0 / gamma_scale(x))
                    .fit(&Dataset::new(x.clone(), y.clone()))
                    .map_err(|e| anyhow::anyhow!("fitting the SVR estimator: {e}"))?,
            ),
        })
    }

    /// The prediction for one row (not clamped).
    pub fn predict_one(&self, row: &[f64]) -> f64 {
        let x = ArrayView1::from(row);
        match self {
            Regressor::Linear(m, keep) => {
                keep.iter()
                    .zip(m.params().iter())
                    .map(|(&j, w)| w * x[j])
                    .sum::<f64>()
                    + m.intercept()
            }
            Regressor::Svr(m) => m.predict(x),
        }
    }

    /// Predictions for every row of `x` (not clamped).
    pub fn predict(&self, x: &Array2<f64>) -> Array1<f64> {
        x.rows()
            .into_iter()
            .map(|r| self.predict_one(r.as_slice().unwrap_or(&r.to_vec())))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data(n: usize, f: impl Fn(f64, f64) -> f64) -> (Array2<f64>, Array1<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let x = Array2::from_shape_fn((n, 2), |_| rng.random_range(-2.0..2.0));
        let y = x.rows().into_iter().map(|r| f(r[0], r[1])).collect();
        (x, y)
    }

    #[test]
    fn least_squares_ignores_a_constant_column() {
        let (x, y) = data(200, |a, b| 0.3 * a - 0.2 * b + 0.5);
        let mut x3 = Array2::zeros((x.nrows(), 3));
        x3.column_mut(0).assign(&x.column(0));
        x3.column_mut(2).assign(&x.column(1));
        let m = Regressor::fit(EstimatorModel::Linear, &x3, &y, SvrParams::default()).unwrap();
        assert!((m.predict_one(&[1.0, 0.0, 1.0]) - 0.6).abs() < 1e-9);
    }

    fn mse(a: &Array1<f64>, b: &Array1<f64>) -> f64 {
        (a - b).mapv(|d| d * d).mean().unwrap_or(f64::NAN)
    }

    #[test]
    fn linear_recovers_a_linear_relation() {
        let (x, y) = data(200, |a, b| 0.3 * a - 0.7 * b + 0.5);
        let m = Regressor::fit(EstimatorModel::Linear, &x, &y, SvrParams::default()).unwrap();
        assert!(mse(&m.predict(&x), &y) < 1e-20);
        assert!((m.predict_one(&[1.0, 1.0]) - 0.1).abs() < 1e-9);
    }

    #[test]
    fn svr_recovers_a_nonlinear_relation_that_linear_cannot() {
        let f = |a: f64, b: f64| (a * b).sin() * 0.4 + 0.5;
        let (x, y) = data(400, f);
        let (xt, yt) = {
            let mut rng = ChaCha8Rng::seed_from_u64(99);
            let xt = Array2::from_shape_fn((200, 2), |_| rng.random_range(-1.5..1.5));
            let yt: Array1<f64> = xt.rows().into_iter().map(|r| f(r[0], r[1])).collect();
            (xt, yt)
        };
        let svr = Regressor::fit(
            EstimatorModel::SvrRbf,
            &x,
            &y,
            SvrParams {
                c: 10.0,
                epsilon: 0.01,
            },
        )
        .unwrap();
        let lin = Regressor::fit(EstimatorModel::Linear, &x, &y, SvrParams::default()).unwrap();
        let (e_svr, e_lin) = (mse(&svr.predict(&xt), &yt), mse(&lin.predict(&xt), &yt));
        assert!(e_svr < 0.003, "SVR test MSE {e_svr}");
        assert!(e_svr * 5.0 < e_lin, "SVR {e_svr} vs linear {e_lin}");
    }

    #[test]
    fn gamma_scale_is_scikit_learns() {
        let x = Array2::from_shape_vec((2, 2), vec![0.0, 2.0, 4.0, 6.0]).unwrap();
        // mean 3, var = (9 + 1 + 1 + 9) / 4 = 5; gamma = 1 / (2 * 5).
        assert!((gamma_scale(&x) - 0.1).abs() < 1e-15);
        assert_eq!(gamma_scale(&Array2::zeros((3, 2))), 1.0);
    }

    #[test]
    fn too_little_or_non_finite_data_is_refused() {
        let x = Array2::from_shape_vec((1, 2), vec![0.0, 1.0]).unwrap();
        assert!(
            Regressor::fit(
                EstimatorModel::Linear,
                &x,
                &Array1::from(vec![0.5]),
                SvrParams::default()
            )
            .is_err()
        );
        let x = Array2::from_shape_vec((2, 2), vec![0.0, f64::NAN, 1.0, 2.0]).unwrap();
        let e = Regressor::fit(
            EstimatorModel::SvrRbf,
            &x,
            &Array1::from(vec![0.5, 1.0]),
            SvrParams::default(),
        );
        assert!(e.is_err());
    }
}
