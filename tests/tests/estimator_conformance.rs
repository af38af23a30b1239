//! The estimator's regressions (linfa) against scikit-learn's `LinearRegression` and
//! `SVR(kernel="rbf")` with their defaults, run in the oracle virtualenv, on the same generated
//! data: clip returns of Hopper's scale labelled by Algorithm 1 (the paper's estimator input and
//! target), and a smooth nonlinear relation.
//!
//! Tolerances: least squares has one exact solution, so the two must agree to rounding
//! (1e-9). The SVR is one convex QP solved by two SMO implementations that stop at different
//! points: libsvm when the largest KKT violation is below `tol` (1e-3 by default), linfa at
//! 1e-7. Predictions may differ by O(tol), so with scikit-learn's default `tol` they must agree
//! within 5e-3 and their test MSEs within 2 %; with `tol = 1e-7` on both sides within 1e-4.

use ndarray::{Array1, Array2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_labeler::regression::{Regressor, SvrParams, gamma_scale};
use rlhps_labeler::scaled::ScaledOracle;
use rlhps_shared::config::EstimatorModel;
use serde_json::{Value, json};

struct Data {
    x: Array2<f64>,
    y: Array1<f64>,
    xt: Array2<f64>,
    yt: Array1<f64>,
}

fn returns_labelled_by_algorithm_1(seed: u64) -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut oracle = ScaledOracle::new();
    let mut rows = Vec::new();
    let mut z = Vec::new();
    for _ in 0..700 {
        let (l, r): (f64, f64) = (rng.random_range(0.0..150.0), rng.random_range(0.0..150.0));
        z.push(oracle.label(l, r).unwrap());
        rows.extend([l, r]);
    }
    split(rows, z, 2, 500)
}

fn nonlinear(seed: u64) -> Data {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rows = Vec::new();
    let mut y = Vec::new();
    for _ in 0..600 {
        let v: [f64; 3] = [
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
        ];
        y.push(0.5 + 0.3 * (v[0] * v[1]).sin() + 0.1 * v[2] + rng.random_range(-0.05..0.05));
        rows.extend(v);
    }
    split(rows, y, 3, 400)
}

fn split(rows: Vec<f64>, y: Vec<f64>, d: usize, n_train: usize) -> Data {
    let n = y.len();
    let x = Array2::from_shape_vec((n, d), rows).unwrap();
    Data {
        x: x.slice(ndarray::s![..n_train, ..]).to_owned(),
        y: Array1::from(y[..n_train].to_vec()),
        xt: x.slice(ndarray::s![n_train.., ..]).to_owned(),
        yt: Array1::from(y[n_train..].to_vec()),
    }
}

fn rows(a: &Array2<f64>) -> Value {
    json!(a.rows().into_iter().map(|r| r.to_vec()).collect::<Vec<_>>())
}

fn floats(v: &Value) -> Array1<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn mse(a: &Array1<f64>, b: &Array1<f64>) -> f64 {
    (a - b).mapv(|d| d * d).mean().unwrap()
}

fn max_diff(a: &Array1<f64>, b: &Array1<f64>) -> f64 {
    (a - b).mapv(f64::abs).fold(0.0, |m, &x| m.max(x))
}

fn check(name: &str, d: &Data, sk_tol: f64, svr_tol: f64) {
    let answer = rlhps_tests::oracle::ask_named(
        "sklearn_oracle.py",
        &json!({"x_train": rows(&d.x), "y_train": d.y.to_vec(), "x_test": rows(&d.xt),
                "svr": {"C": 1.0, "epsilon": 0.1, "tol": sk_tol}}),
    )
    .expect("scikit-learn oracle (deploy/rlhps setup installs it)");
    let (sk_lin, sk_svr) = (floats(&answer["linear"]), floats(&answer["svr"]));
    let gamma = answer["gamma"].as_f64().unwrap();
    assert!(
        (gamma_scale(&d.x) - gamma).abs() <= 1e-12 * gamma,
        "{name}: gamma {} vs scikit-learn's {gamma}",
        gamma_scale(&d.x)
    );
    let lin = Regressor::fit(EstimatorModel::Linear, &d.x, &d.y, SvrParams::default()).unwrap();
    let svr = Regressor::fit(EstimatorModel::SvrRbf, &d.x, &d.y, SvrParams::default()).unwrap();
    let (p_lin, p_svr) = (lin.predict(&d.xt), svr.predict(&d.xt));
    let (dl, ds) = (max_diff(&p_lin, &sk_lin), max_diff(&p_svr, &sk_svr));
    let (m_svr, m_sk) = (mse(&p_svr, &d.yt), mse(&sk_svr, &d.yt));
    println!(
        "{name} (scikit-learn {}, tol {sk_tol}): linear max |diff| {dl:.2e}, MSE {:.6} vs {:.6}; \
         SVR max |diff| {ds:.2e}, MSE {m_svr:.6} vs {m_sk:.6}",
        answer["version"],
        mse(&p_lin, &d.yt),
        mse(&sk_lin, &d.yt)
    );
    assert!(dl <= 1e-9, "{name}: linear predictions differ by {dl}");
    assert!(
        ds <= svr_tol,
        "{name}: SVR predictions differ by {ds} (> {svr_tol})"
    );
    assert!(
        (m_svr - m_sk).abs() <= 0.02 * m_sk.max(1e-12),
        "{name}: SVR test MSE {m_svr} vs scikit-learn's {m_sk}"
    );
}

#[test]
fn linfa_fits_match_scikit_learn_on_algorithm_1_labels() {
    let d = returns_labelled_by_algorithm_1(3);
    check("Algorithm 1 labels", &d, 1e-3, 5e-3);
    check("Algorithm 1 labels", &d, 1e-7, 1e-4);
}

#[test]
fn linfa_fits_match_scikit_learn_on_a_nonlinear_relation() {
    let d = nonlinear(4);
    check("nonlinear", &d, 1e-3, 5e-3);
    check("nonlinear", &d, 1e-7, 1e-4);
}
