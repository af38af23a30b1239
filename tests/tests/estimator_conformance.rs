//! The estimator's regressions (linfa) against scikit-learn's `LinearRegression` and
//! `SVR(kernel="rbf")` with their defaults, run in the oracle virtualenv, on the same generated
//! data: clip returns of Hopper's scale labelled by Algorithm 1 (the paper's estimator input and
//! target), and a smooth nonlinear relation.
//!
//! Tolerances, a small factor above what was measured (`RAYON_NUM_THREADS=1 cargo test
//! --release -p rlhps-tests --test estimator_conformance -- --nocapture`, dev-2c, 2026-12-15,
//! scikit-learn 1.9.1; Algorithm 1 labels / nonlinear):
//!
//! | what | measured | allowed |
//! |---|---|---|
//! | least squares, max abs difference of the predictions | 8.3e-16 / 3.3e-16 | 4e-15 (5x) |
//! | SVR, scikit-learn's default `tol = 1e-3`, predictions | 2.13e-3 / 1.01e-3 | 5e-3 (2.3x) |
//! | SVR, default `tol`, relative test-MSE difference | 0.10 % / 0.19 % | 0.5 % (2.6x) |
//! | SVR, `tol = 1e-7` on both sides, predictions | 7.5e-7 / 1.7e-7 | 2e-6 (2.7x) |
//!
//! Least squares has one exact solution: the two agree to rounding. The SVR is one convex QP
//! solved by two SMO implementations that stop at different points: libsvm when the largest KKT
//! violation is below `tol`, linfa at 1e-7, so predictions differ by O(tol).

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

/// The linear fit's allowed max abs difference of the predictions (module docs).
const LINEAR_TOL: f64 = 4e-15;
/// The SVR's allowed relative difference of the test MSEs at scikit-learn's default `tol`.
const SVR_MSE_REL: f64 = 0.005;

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
    let mse_rel = (m_svr - m_sk).abs() / m_sk.max(1e-12);
    println!(
        "{name} (scikit-learn {}, tol {sk_tol}): linear max |diff| {dl:.2e}, MSE {:.6} vs {:.6}; \
         SVR max |diff| {ds:.2e}, MSE {m_svr:.6} vs {m_sk:.6} (relative {mse_rel:.2e})",
        answer["version"],
        mse(&p_lin, &d.yt),
        mse(&sk_lin, &d.yt)
    );
    assert!(
        dl <= LINEAR_TOL,
        "{name}: linear predictions differ by {dl} (> {LINEAR_TOL})"
    );
    assert!(
        ds <= svr_tol,
        "{name}: SVR predictions differ by {ds} (> {svr_tol})"
    );
    assert!(
        mse_rel <= SVR_MSE_REL,
        "{name}: SVR test MSE {m_svr} vs scikit-learn's {m_sk} (relative {mse_rel} > {SVR_MSE_REL})"
    );
}

#[test]
fn linfa_fits_match_scikit_learn_on_algorithm_1_labels() {
    let d = returns_labelled_by_algorithm_1(3);
    check("Algorithm 1 labels", &d, 1e-3, 5e-3);
    check("Algorithm 1 labels", &d, 1e-7, 2e-6);
}

#[test]
fn linfa_fits_match_scikit_learn_on_a_nonlinear_relation() {
    let d = nonlinear(4);
    check("nonlinear", &d, 1e-3, 5e-3);
    check("nonlinear", &d, 1e-7, 2e-6);
}
