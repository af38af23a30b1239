//! `docs/analysis/reward_mlp.py`, on which the analyses of `docs/RESULTS.md` rest (the Ant
//! finding's `reward_terms.py` evaluates a run's saved ensemble with its `load_ensemble` and
//! `forward`; `teacher_answers.py` reads the labels with its `load_pairs`), against the Rust
//! ensemble: a short RLHP run of the real binaries, then every member's per-step reward on both
//! clips of every labelled pair of the run, from numpy (the oracle venv, through
//! `oracle/reward_mlp_oracle.py`) and from `RewardEnsemble::member_step_rewards` on the same
//! saved weights, in the same order.
//!
//! Tolerance 1e-5: numpy evaluates the float32 weights in float64, candle in float32. Measured
//! (dev-2c, 2026-12-15, 16 pairs x 2 clips x 3 members x 25 steps = 2,400 rewards of magnitude
//! up to 0.5): max |diff| 6.8e-8 on a file of named tensors, 7.9e-8 on one of the older single
//! `flat` tensor (both formats are read, as `load_ensemble` reads them).

use rlhps_shared::reward_net::{RewardEnsemble, RewardNetSpec};
use rlhps_tests::run::Run;
use serde_json::{Value, json};

const TOL: f64 = 1e-5;

fn floats(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// The ensemble saved at `path`, read as the predictor writes it (spec in the metadata; named
/// tensors `member.<m>.fc1.weight` ..., or the older single `flat` tensor).
fn load(path: &std::path::Path) -> RewardEnsemble {
    let bytes = std::fs::read(path).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let spec: RewardNetSpec =
        serde_json::from_str(&meta.metadata().as_ref().unwrap()["spec"]).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let flat = match st.tensor("flat") {
        Ok(t) => floats(t.data()),
        Err(_) => {
            let mut flat = Vec::new();
            for (name, shape) in spec.named_shapes().unwrap() {
                let t = st.tensor(&name).unwrap();
                assert_eq!(t.shape(), shape.as_slice(), "{name}");
                flat.extend(floats(t.data()));
            }
            flat
        }
    };
    RewardEnsemble::from_flat(spec, &flat).unwrap()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|m| {
            m.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn reward_mlp_py_evaluates_a_runs_ensemble_as_the_rust_ensemble_does() {
    let budget = 16;
    let run = Run::start_with("reward-mlp", &Run::config("oracle", budget, 200_000, 1.0));
    run.wait("the budget stored and weights trained on it", 300, |r| {
        r.predictor("labels_trained_on") >= budget
            && r.dir.join("reward_ensemble.safetensors").is_file()
    });
    // Stopped: the database and the weights no longer change under the two readers.
    let out = run.deploy(&["stop", run.dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let weights = run.dir.join("reward_ensemble.safetensors");
    let ens = load(&weights);

    let answer = rlhps_tests::oracle::ask_named(
        "reward_mlp_oracle.py",
        &json!({"run": std::path::absolute(&run.dir).unwrap(),
                "weights": std::path::absolute(&weights).unwrap()}),
    )
    .expect("reward_mlp.py in the oracle venv");
    let db = rusqlite::Connection::open(run.dir.join("preferences.sqlite")).unwrap();
    let mut stmt = db
        .prepare(
            "SELECT label_id, len, left_obs, left_act, right_obs, right_act FROM preferences \
             ORDER BY seq",
        )
        .unwrap();
    type Row = (i64, usize, Vec<u8>, Vec<u8>, Vec<u8>, Vec<u8>);
    let pairs: Vec<Row> = stmt
        .query_map([], |r| {
            Ok((
                r.get(0)?,
                r.get::<_, i64>(1)? as usize,
                r.get(2)?,
                r.get(3)?,
                r.get(4)?,
                r.get(5)?,
            ))
        })
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert!(pairs.len() as u64 >= budget);
    let ids: Vec<i64> = answer["label_ids"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    assert_eq!(
        ids,
        pairs.iter().map(|p| p.0).collect::<Vec<_>>(),
        "load_pairs' order"
    );
    let (mut worst, mut largest, mut n) = (0.0f64, 0.0f64, 0);
    for (i, (_, len, lo, la, ro, ra)) in pairs.iter().enumerate() {
        for (side, obs, act) in [("left", lo, la), ("right", ro, ra)] {
            let ours = ens
                .member_step_rewards(&floats(obs), &floats(act), *len)
                .unwrap();
            let theirs = rows(&answer[side][i]);
            assert_eq!(ours.len(), theirs.len(), "members");
            for (m, (a, b)) in ours.iter().zip(&theirs).enumerate() {
                assert_eq!(a.len(), b.len(), "steps");
                for (t, (&x, &y)) in a.iter().zip(b).enumerate() {
                    let d = (f64::from(x) - y).abs();
                    assert!(
                        d <= TOL,
                        "pair {i} {side} member {m} step {t}: {x} vs numpy {y}"
                    );
                    worst = worst.max(d);
                    largest = largest.max(y.abs());
                    n += 1;
                }
            }
        }
    }
    println!(
        "reward_mlp.py vs Rust: {n} per-step member rewards, max |diff| {worst:.2e} (largest |r| {largest:.3})"
    );
}
