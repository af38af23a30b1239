//! A synthetic teacher that errs like a person, through the real binaries: a short RLHP run whose
//! oracle is B-Pref's `mistake` teacher records the teacher beside every label, in the labeler's
//! outbox, its status file and the predictor's database, and it flips exactly the answers its
//! keyed draws say it flips; a run whose oracle is B-Pref's `stoc` teacher answers each pair as
//! its keyed Boltzmann draw says. (The other teachers' draws are keyed too, but what they answer
//! also depends on what the outbox does not record: `skip` and `equal` on the pool's mean clip
//! return, `myopic` on the clips' per-step true rewards, `noisy-slider` on Algorithm 1's
//! history order; their unit tests in `labeler/src/simulated.rs` check them.) Each scaled rule
//! (`margin`, `bradley-terry`) answers through the pipeline, the winner above 0.5, graded, and
//! every label records its rule.

use rlhps_labeler::simulated::Draws;
use rlhps_tests::run::Run;

/// The run's seed (`Run::config`) and the `mistake` preset's probability.
const SEED: u64 = 11;
const MISTAKE: f64 = 0.1;

/// Whether the `mistake` teacher flips the answer at label index `i` (its first attempt there:
/// an oracle-kind teacher never skips, so every index is answered once).
fn flips(i: u64) -> bool {
    Draws::keyed(SEED, i, 0).mistake < MISTAKE
}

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
    // A window of a rollout goes out once, however often the agent republishes while it waits
    // for its first weights: no pair compares a clip with itself (a tie that would hide a flip).
    let same: i64 = db
        .query_row(
            "SELECT COUNT(*) FROM preferences WHERE left_obs = right_obs",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(same, 0, "pairs of one clip with itself");

    let outbox = rusqlite::Connection::open(run.dir.join("labeler-outbox.sqlite")).unwrap();
    let mut stmt = outbox
        .prepare(
            "SELECT created_unix_ms, z, left_return, right_return, teacher FROM made \
             ORDER BY created_unix_ms",
        )
        .unwrap();
    let rows: Vec<(i64, f64, f64, f64, String)> = stmt
        .query_map([], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?))
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows.len() as u64, budget);
    // The label made k-th (k from 0) drew at index k. The outbox orders labels by their creation
    // millisecond only (label ids are random), so the labels of one millisecond span a known
    // range of indices in an unknown order: there the flips must match as a count.
    let want_flips: Vec<u64> = (0..budget).filter(|&i| flips(i)).collect();
    assert!(
        !want_flips.is_empty(),
        "seed {SEED} must flip some of {budget} labels, or a teacher that never errs would pass"
    );
    let (mut start, mut got_flips) = (0usize, 0usize);
    while start < rows.len() {
        let ms = rows[start].0;
        let end = start + rows[start..].iter().take_while(|r| r.0 == ms).count();
        let mut flipped = 0;
        for (_, z, l, r, teacher) in &rows[start..end] {
            assert_eq!(teacher, "mistake");
            let perfect = rlhps_labeler::oracle::oracle_label(*l, *r).unwrap();
            assert_ne!(perfect, 0.5, "a tie hides a flip: returns {l} / {r}");
            if *z != perfect {
                assert_eq!(*z, 1.0 - perfect, "a mistake is z -> 1 - z");
                flipped += 1;
            }
        }
        let want = (start..end).filter(|&i| flips(i as u64)).count();
        assert_eq!(
            flipped, want,
            "labels {start}..{end} (made at {ms} ms): flips at {want_flips:?}"
        );
        got_flips += flipped;
        start = end;
    }
    assert_eq!(got_flips, want_flips.len());
    eprintln!("flipped labels (indices): {want_flips:?}");
}

/// A label of the outbox: creation millisecond, z, left and right true return.
type Made = (i64, f64, f64, f64);

/// Whether the labels `rows` can be given the label indices `indices`, one each, so that each
/// label's z is `want(index, label)` (labels of one millisecond, whose order the outbox does not
/// keep; a handful at most, so a plain search).
fn assignable(rows: &[Made], indices: &[u64], want: &dyn Fn(u64, &Made) -> f64) -> bool {
    let Some((first, rest)) = rows.split_first() else {
        return true;
    };
    (0..indices.len()).any(|k| {
        let mut others = indices.to_vec();
        let i = others.remove(k);
        want(i, first) == first.1 && assignable(rest, &others, want)
    })
}

#[test]
fn a_run_with_preset_stoc_answers_with_its_keyed_boltzmann_draws() {
    let budget = 32;
    let beta = rlhps_shared::teacher::TeacherPreset::Stoc
        .model()
        .beta
        .expect("stoc is Boltzmann-rational");
    let config =
        Run::config("oracle", budget, 200_000, 1.0) + "[labeler.teacher]\npreset = \"stoc\"\n";
    let run = Run::start_with("teachers-stoc", &config);
    run.wait("the whole budget in the database", 300, |r| {
        r.db_counts()["labels"].as_u64().unwrap_or(0) >= budget
    });
    let outbox = rusqlite::Connection::open(run.dir.join("labeler-outbox.sqlite")).unwrap();
    let mut stmt = outbox
        .prepare(
            "SELECT created_unix_ms, z, left_return, right_return, teacher FROM made \
             ORDER BY created_unix_ms",
        )
        .unwrap();
    let rows: Vec<(Made, String)> = stmt
        .query_map([], |r| {
            Ok(((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?), r.get(4)?))
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(rows.len() as u64, budget);
    assert!(rows.iter().all(|(_, t)| t == "stoc"));
    let rows: Vec<Made> = rows.into_iter().map(|(m, _)| m).collect();
    // B-Pref's stoc teacher: left wins when the index's keyed uniform is below
    // sigmoid(beta (R_left - R_right)); z is 1 or 0, never 0.5.
    let want = |i: u64, m: &Made| {
        let p_left = rlhps_shared::reward_net::sigmoid(beta * (m.2 - m.3));
        if Draws::keyed(SEED, i, 0).choice < p_left {
            1.0
        } else {
            0.0
        }
    };
    let mut start = 0usize;
    while start < rows.len() {
        let ms = rows[start].0;
        let end = start + rows[start..].iter().take_while(|r| r.0 == ms).count();
        let indices: Vec<u64> = (start as u64..end as u64).collect();
        assert!(
            assignable(&rows[start..end], &indices, &want),
            "labels {start}..{end} (made at {ms} ms) are not the keyed draws' answers: {:?}",
            &rows[start..end]
        );
        start = end;
    }
    // How often the draw went against the larger return (what a perfect teacher never does).
    let against = rows
        .iter()
        .filter(|m| m.1 != rlhps_labeler::oracle::oracle_label(m.2, m.3).unwrap())
        .count();
    println!(
        "stoc: {budget} labels as keyed, {against} against the larger return, {} creation-ms groups",
        {
            let mut ms: Vec<i64> = rows.iter().map(|m| m.0).collect();
            ms.dedup();
            ms.len()
        }
    );
}

#[test]
fn each_scaled_rule_answers_through_the_pipeline_and_every_label_records_it() {
    // Algorithm 1 answers from the winner's return alone; margin and bradley-terry from the
    // difference of the two returns: the winner always gets z > 0.5, and close pairs get graded
    // answers, not only 0, 0.5 and 1.
    let budget = 24;
    for (rule, record) in [
        ("margin", "perfect;rule=margin"),
        ("bradley-terry", "perfect;rule=bradley-terry,tau=0.25"),
    ] {
        let config = Run::config("scaled", budget, 200_000, 1.0).replace(
            "[labeler]\n",
            &format!("[labeler]\nscaled_rule = \"{rule}\"\nscaled_tau = 0.25\n"),
        );
        assert!(config.contains(rule));
        let run = Run::start_with(&format!("rule-{rule}"), &config);
        run.wait("the whole budget in the database", 300, |r| {
            r.db_counts()["labels"].as_u64().unwrap_or(0) >= budget
        });
        let counts = run.db_counts();
        assert_eq!(
            counts["by_teacher"][record].as_u64(),
            Some(budget),
            "{rule}: {counts}"
        );
        let outbox = rusqlite::Connection::open(run.dir.join("labeler-outbox.sqlite")).unwrap();
        let rows: Vec<(f64, f64, f64, String)> = outbox
            .prepare("SELECT z, left_return, right_return, teacher FROM made")
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(rows.len() as u64, budget, "{rule}");
        let mut graded = 0;
        for (z, l, r, teacher) in &rows {
            assert_eq!(teacher, record);
            assert!((0.0..=1.0).contains(z), "{rule}: z = {z}");
            if l != r {
                assert_eq!(*z > 0.5, l > r, "{rule}: z = {z} for returns {l} / {r}");
                assert_ne!(*z, 0.5, "{rule}: a tie for returns {l} / {r}");
            }
            if *z > 0.0 && *z < 1.0 && *z != 0.5 {
                graded += 1;
            }
        }
        assert!(graded > 0, "{rule}: every answer hard: {rows:?}");
        // The spread a rule divides by moves as labels come, so strength is monotone in the gap
        // only at one spread; the extremes still order: the pair furthest apart is answered at
        // least as strongly as the closest.
        let strength = |(z, ..): &(f64, f64, f64, String)| (z - 0.5).abs();
        let gap = |(_, l, r, _): &(f64, f64, f64, String)| (l - r).abs();
        let far = rows
            .iter()
            .max_by(|a, b| gap(a).total_cmp(&gap(b)))
            .unwrap();
        let close = rows
            .iter()
            .min_by(|a, b| gap(a).total_cmp(&gap(b)))
            .unwrap();
        assert!(
            strength(far) >= strength(close),
            "{rule}: far {far:?} weaker than close {close:?}"
        );
    }
}
