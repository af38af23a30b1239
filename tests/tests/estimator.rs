//! RLHPS with Demo through the real binaries: the scaled oracle answers until half the budget
//! exists, then the estimator answers the rest and never more than its share, also across a
//! kill -9 of the labeler; every estimated label has the base's own z beside it in the outbox,
//! and is scikit-learn's `SVR(kernel="rbf")` fitted on the base's labels of that run.

use rlhps_tests::run::Run;
use serde_json::json;

/// The SVR predictions may differ from scikit-learn's (both at `tol = 1e-7`) by this much: the
/// tolerance of `tests/tests/estimator_conformance.rs` (measured 7.5e-7 there). It also covers
/// the wire's float32 z (the outbox stores the f32 answer: up to 3e-8 off below 1). Measured
/// here: 5.6e-8 and 9.0e-8 in two runs (dev-2c, 2026-12-15).
const SVR_TOL: f64 = 2e-6;

fn by_kind(run: &Run, kind: &str) -> u64 {
    run.db_counts()["by_kind"][kind].as_u64().unwrap_or(0)
}

#[test]
fn estimator_answers_its_share_and_no_more_across_a_kill9_of_the_labeler() {
    let budget = 80;
    // SVR-RBF (the default and the paper's model) with its defaults, C = 1 and epsilon = 0.1.
    let config = Run::config("estimator", budget, 200_000, 0.25)
        + "[labeler.estimator]\nbase = \"scaled\"\npredict_share = 0.5\nmodel = \"svr-rbf\"\nfeatures = \"returns\"\n";
    let run = Run::start_with("estimator", &config);
    run.wait("the first estimated labels", 240, |r| {
        by_kind(r, "estimator") >= 3
    });
    let before = by_kind(&run, "estimator");
    assert!(
        before < budget / 2,
        "the kill should land inside the estimator's share"
    );
    let old = run.kill9("labeler");
    run.wait_restarted("labeler", old);
    run.wait("the whole budget in the database", 300, |r| {
        r.db_counts()["labels"].as_u64().unwrap_or(0) >= budget
    });
    assert_eq!(by_kind(&run, "scaled"), budget / 2, "{}", run.db_counts());
    assert_eq!(
        by_kind(&run, "estimator"),
        budget / 2,
        "{}",
        run.db_counts()
    );
    assert!(
        by_kind(&run, "estimator") > before,
        "the restarted labeler estimated too"
    );

    let outbox = rusqlite::Connection::open(run.dir.join("labeler-outbox.sqlite")).unwrap();
    let (n, with_base, err): (i64, i64, f64) = outbox
        .query_row(
            "SELECT count(*), count(base_z), avg((z - base_z) * (z - base_z)) FROM made WHERE kind = 'estimator'",
            [],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )
        .unwrap();
    assert_eq!((n, with_base), (budget as i64 / 2, budget as i64 / 2));

    // Every estimated z is scikit-learn's SVR, fitted on the 40 base labels in the outbox (the
    // estimator's training set: features the clips' true returns, target z, in the outbox's
    // order), predicting the estimated pairs, clamped to [0, 1] as the estimator clamps;
    // whatever its MSE against the base (printed).
    let select = |sql: &str| -> Vec<(f64, f64, f64)> {
        outbox
            .prepare(sql)
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap()
    };
    let base = select(
        "SELECT left_return, right_return, z FROM made WHERE kind != 'estimator' ORDER BY rowid",
    );
    let estimated = select(
        "SELECT left_return, right_return, z FROM made WHERE kind = 'estimator' ORDER BY rowid",
    );
    assert_eq!(base.len() as u64, budget / 2);
    let x = |rows: &[(f64, f64, f64)]| rows.iter().map(|r| [r.0, r.1]).collect::<Vec<_>>();
    let answer = rlhps_tests::oracle::ask_named(
        "sklearn_oracle.py",
        &json!({"x_train": x(&base), "y_train": base.iter().map(|r| r.2).collect::<Vec<_>>(),
                "x_test": x(&estimated), "svr": {"C": 1.0, "epsilon": 0.1, "tol": 1e-7}}),
    )
    .expect("scikit-learn oracle (deploy/rlhps setup installs it)");
    let sk: Vec<f64> = answer["svr"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().clamp(0.0, 1.0))
        .collect();
    assert_eq!(sk.len(), estimated.len());
    let worst = estimated
        .iter()
        .zip(&sk)
        .map(|(r, s)| (r.2 - s).abs())
        .fold(0.0f64, f64::max);
    println!(
        "estimated labels: max |z - scikit-learn SVR| {worst:.2e} over {}; MSE against the base {err:.4}",
        estimated.len()
    );
    for (r, s) in estimated.iter().zip(&sk) {
        assert!(
            (r.2 - s).abs() <= SVR_TOL,
            "estimated z {} for returns {} / {}: scikit-learn's SVR answers {s}",
            r.2,
            r.0,
            r.1
        );
    }
    let base_rows: i64 = outbox
        .query_row(
            "SELECT count(*) FROM made WHERE kind != 'estimator' AND base_z IS NOT NULL",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(base_rows, 0, "base_z is only beside estimated labels");
}
