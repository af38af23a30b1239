//! A synthetic teacher that errs like a person, through the real binaries: a short RLHP run whose
//! oracle is B-Pref's `mistake` teacher records the teacher beside every label, in the labeler's
//! outbox, its status file and the predictor's database, and each of its answers is the perfect
//! oracle's or its flip.

use rlhps_tests::run::Run;

#[test]
fn a_run_with_preset_mistake_records_the_teacher_of_every_label() {
    let budget = 16;
    let config =
        Run::config("oracle", budget, 200_000, 1.0) + "[labeler.teacher]\npreset = \"mistake\"\n";
    let run = Run::start_with("teachers", &config);
    run.wait("the whole budget in the database", 300, |r| {
        r.db_counts()["labels"].as_u64().unwrap_or(0) >= budget
    });
    let counts = run.db_counts();
    assert_eq!(
        counts["by_teacher"]["mistake"].as_u64(),
        Some(budget),
        "{counts}"
    );
    assert_eq!(
        counts["by_kind"]["oracle"].as_u64(),
        Some(budget),
        "{counts}"
    );
    run.wait("the labeler's status naming its teacher", 30, |r| {
        r.status("labeler-status.json")["teacher"] == "mistake"
    });

    let db = rusqlite::Connection::open(run.dir.join("preferences.sqlite")).unwrap();
    let teachers: Vec<String> = db
        .prepare("SELECT DISTINCT teacher FROM preferences")
        .unwrap()
        .query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(teachers, ["mistake"]);

    let outbox = rusqlite::Connection::open(run.dir.join("labeler-outbox.sqlite")).unwrap();
    let mut stmt = outbox
        .prepare("SELECT z, left_return, right_return, teacher FROM made")
        .unwrap();
    let rows: Vec<(f64, f64, f64, String)> = stmt
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows.len() as u64, budget);
    for (z, l, r, teacher) in rows {
        assert_eq!(teacher, "mistake");
        let perfect = rlhps_labeler::oracle::oracle_label(l, r).unwrap();
        assert!(
            z == perfect || z == 1.0 - perfect,
            "z {z} for returns {l} / {r}"
        );
    }
}
