//! RLHPS with Demo through the real binaries: the scaled oracle answers until half the budget
//! exists, then the estimator answers the rest and never more than its share, also across a
//! kill -9 of the labeler; every estimated label has the base's own z beside it in the outbox.

use rlhps_tests::run::Run;

fn by_kind(run: &Run, kind: &str) -> u64 {
    run.db_counts()["by_kind"][kind].as_u64().unwrap_or(0)
}

#[test]
fn estimator_answers_its_share_and_no_more_across_a_kill9_of_the_labeler() {
    let budget = 80;
    // Least squares, not SVR-RBF: fitted on 40 labels of early clips, scikit-learn's SVR defaults
    // (which ours match, labeler/src/regression.rs) sometimes do worse than always answering 0.5
    // (estimator MSE 0.32 in 1 of 17 runs of this test), least squares stayed at or below 0.15.
    let config = Run::config("estimator", budget, 200_000, 0.25)
        + "[labeler.estimator]\nbase = \"scaled\"\npredict_share = 0.5\nmodel = \"linear\"\nfeatures = \"returns\"\n";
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
    assert!(
        err.is_finite() && err < 0.25,
        "estimator MSE against the base {err}"
    );
    let base_rows: i64 = outbox
        .query_row(
            "SELECT count(*) FROM made WHERE kind != 'estimator' AND base_z IS NOT NULL",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(base_rows, 0, "base_z is only beside estimated labels");
}
