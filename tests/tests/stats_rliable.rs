//! The report's statistics (`rlhps_experiment::stats`) against rliable 1.2.0 (Agarwal et al.,
//! 2021), run in the oracle virtualenv by `oracle/rliable_oracle.py`, on generated scores that
//! are not degenerate: three tasks (robots) of different scales, ten runs each, X, Y and a
//! baseline drawn from overlapping distributions, so every P(X > Y) lies strictly between 0 and 1
//! and no interval is the data's min and max.
//!
//! What must agree:
//! - the point estimates (IQM of X pooled over tasks, the IQM of X normalised by each task's
//!   baseline IQM as the report normalises, the mean over tasks of P(X > Y)): to rounding;
//! - the 95 % stratified-bootstrap percentile intervals, to Monte-Carlo tolerance. The two draw
//!   different resamples (ChaCha8 here, numpy's RandomState there), so each bound is a random
//!   estimate of the same quantile of the same bootstrap distribution. Its Monte-Carlo standard
//!   deviation `sd` is measured here from `SEEDS` independent Rust bootstraps at the same number
//!   of resamples; rliable's bound (`np.random.seed` `ORACLE_SEED`, +1, +2: rliable 1.2.0 draws
//!   from the global numpy generator, whatever `random_state` says) must lie within 4 `sd *
//!   sqrt(1 + 1 / SEEDS)` of the Rust bounds' mean (ChaCha8 seeds 1..=SEEDS).
//!
//! Measured (dev-2c, 2026-12-15, rliable 1.2.0, arch 7.2.0): the points agree to rounding; the
//! six bounds differ from rliable's by 0.4 to 1.9 Monte-Carlo sd (IQM [1140.0, 1511.3] there,
//! [1141.4, 1510.5] here, sd 1.5 and 2.3; P(X > Y) [0.610, 0.850] there, [0.606, 0.853] here, sd
//! 0.0023 and 0.0024). Resampling the pooled runs instead of within each task (not stratified)
//! moves the IQM's lower bound by 82 sd.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_experiment::stats::{self, Estimate};
use serde_json::{Value, json};

/// Seed of the generated scores.
const DATA_SEED: u64 = 2021;
/// Resamples for the IQMs (rliable's default is 50 000; 20 000 keeps the oracle to seconds).
const REPS: usize = 20_000;
/// Resamples for P(X > Y): rliable calls scipy's Mann-Whitney U per task and resample (about
/// 1.7 ms a resample here), so fewer; the tolerance follows from the measured spread.
const POI_REPS: usize = 4_000;
/// Rust bootstraps that measure the Monte-Carlo spread.
const SEEDS: u64 = 40;
/// rliable's numpy seed (the normalised IQM takes +1, P(X > Y) +2).
const ORACLE_SEED: u64 = 7;

/// `runs` scores of each task, roughly normal (Irwin-Hall of 4 uniforms) around `centre[k]`
/// with spread `sd[k]`; `[task][run]`.
fn scores(rng: &mut ChaCha8Rng, centre: [f64; 3], sd: [f64; 3], runs: usize) -> Vec<Vec<f64>> {
    (0..3)
        .map(|k| {
            (0..runs)
                .map(|_| {
                    let u: f64 = (0..4).map(|_| rng.random::<f64>()).sum::<f64>() - 2.0;
                    centre[k] + sd[k] * u * 3f64.sqrt()
                })
                .collect()
        })
        .collect()
}

/// `[task][run]` as rliable's matrix, runs x tasks.
fn matrix(tasks: &[Vec<f64>]) -> Value {
    let runs = tasks[0].len();
    json!(
        (0..runs)
            .map(|r| tasks.iter().map(|t| t[r]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

fn est(v: &Value) -> Estimate {
    Estimate {
        value: v["value"].as_f64().unwrap(),
        lo: v["lo"].as_f64().unwrap(),
        hi: v["hi"].as_f64().unwrap(),
    }
}

fn mean_sd(x: &[f64]) -> (f64, f64) {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    let v = x.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / (x.len() - 1) as f64;
    (m, v.sqrt())
}

/// Checks the Rust estimates `ours(seed)` against rliable's `theirs`.
fn agree(
    name: &str,
    theirs: Estimate,
    ours: impl Fn(u64) -> Estimate,
    data_min: f64,
    data_max: f64,
) {
    let runs: Vec<Estimate> = (1..=SEEDS).map(&ours).collect();
    let value = runs[0].value;
    assert!(
        (value - theirs.value).abs() <= 1e-12 * theirs.value.abs().max(1.0),
        "{name}: point estimate {value} vs rliable's {}",
        theirs.value
    );
    for (bound, pick) in [
        ("lo", (|e: &Estimate| e.lo) as fn(&Estimate) -> f64),
        ("hi", |e: &Estimate| e.hi),
    ] {
        let (m, sd) = mean_sd(&runs.iter().map(pick).collect::<Vec<_>>());
        let t = pick(&theirs);
        let tol = 4.0 * sd * (1.0 + 1.0 / SEEDS as f64).sqrt();
        println!(
            "{name} {bound}: rliable {t:.6}, ours {m:.6} (mean of {SEEDS} seeds; Monte-Carlo sd {sd:.2e}), \
             |diff| {:.2e} = {:.2} sd, allowed {tol:.2e}",
            (t - m).abs(),
            (t - m).abs() / sd
        );
        assert!(sd > 0.0, "{name} {bound}: the bootstrap did not vary");
        assert!(
            (t - m).abs() <= tol,
            "{name} {bound}: rliable {t} vs ours {m} (sd {sd}, allowed {tol})"
        );
    }
    // Not degenerate: the interval is inside the data's range and not a point.
    let e = runs[0];
    assert!(
        data_min < e.lo && e.lo < e.value && e.value < e.hi && e.hi < data_max,
        "{name}: degenerate {e:?} for data in [{data_min}, {data_max}]"
    );
}

#[test]
fn iqm_intervals_and_probability_of_improvement_match_rliable() {
    let mut rng = ChaCha8Rng::seed_from_u64(DATA_SEED);
    let x = scores(&mut rng, [2500.0, 1200.0, 300.0], [600.0, 500.0, 200.0], 10);
    let y = scores(&mut rng, [2200.0, 1000.0, 280.0], [600.0, 500.0, 200.0], 10);
    let base = scores(&mut rng, [2000.0, 1100.0, 250.0], [500.0, 400.0, 100.0], 10);
    let answer = rlhps_tests::oracle::ask_named(
        "rliable_oracle.py",
        &json!({"x": matrix(&x), "y": matrix(&y), "base": matrix(&base),
                "reps": REPS, "poi_reps": POI_REPS, "seed": ORACLE_SEED}),
    )
    .expect("rliable oracle (deploy/rlhps setup installs it from deploy/requirements-oracle.txt)");
    println!("rliable {}", answer["version"]);

    let range = |tasks: &[Vec<f64>]| {
        let all = tasks.iter().flatten();
        (
            all.clone().copied().fold(f64::INFINITY, f64::min),
            all.copied().fold(f64::NEG_INFINITY, f64::max),
        )
    };
    let (lo, hi) = range(&x);
    agree(
        "IQM",
        est(&answer["iqm"]),
        |s| stats::stratified(&x, stats::iqm, REPS, s),
        lo,
        hi,
    );

    // The report's normalisation: each run over its robot's baseline IQM, pooled over robots.
    let norm: Vec<Vec<f64>> = x
        .iter()
        .zip(&base)
        .map(|(t, b)| {
            let m = stats::iqm(b);
            t.iter().map(|v| v / m).collect()
        })
        .collect();
    let (lo, hi) = range(&norm);
    agree(
        "normalised IQM",
        est(&answer["normalised_iqm"]),
        |s| stats::stratified(&norm, stats::iqm, REPS, s),
        lo,
        hi,
    );

    let pairs: Vec<(Vec<f64>, Vec<f64>)> = x.iter().cloned().zip(y.iter().cloned()).collect();
    for (a, b) in &pairs {
        let p = stats::prob_greater(a, b);
        assert!(0.0 < p && p < 1.0, "degenerate task: P = {p}");
    }
    agree(
        "P(X > Y)",
        est(&answer["poi"]),
        |s| stats::probability_of_improvement(&pairs, POI_REPS, s),
        0.0,
        1.0,
    );
}
