//! The paper's table "MSEs of Preference Estimations" from real runs: for each run, the labels
//! its synthetic teacher gave (kind `scaled` or `oracle`, from the labeler's outbox) with both
//! clips (from the predictor's database), split at random into a training and a test part
//! (50/50 and 70/30, as the paper), the estimator fitted on the training part and its squared
//! errors measured on the test part. Reported per robot as the mean and standard deviation of
//! the squared errors over every test pair of every run, as the paper's table does.
//!
//! `features = "clip"` needs a reward ensemble: one is trained on the training part only
//! (never on the test pairs), with the predictor's loss and learning rate from the run's config,
//! so no test label leaks into the features.

use std::path::Path;

use anyhow::Context as _;
use ndarray::{Array1, Array2};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rusqlite::{Connection, OpenFlags};
use serde::Serialize;

use rlhps_shared::config::{EstimatorFeatures, EstimatorModel, RunConfig};
use rlhps_shared::envs::Robot;
use rlhps_shared::reward_net::{Clip, EnsembleTrainer, LabelLoss, LabeledPair, RewardNetSpec};

use crate::estimator::{ClipRef, pair_features};
use crate::regression::{Regressor, SvrParams};
use rlhps_shared::dir::LABELER_OUTBOX as OUTBOX_FILE;

/// One synthetic label with both clips.
#[derive(Debug, Clone)]
pub struct Labelled {
    /// The teacher's z.
    pub z: f64,
    /// True returns of both clips.
    pub returns: [f64; 2],
    /// Left clip `[len, obs_dim]` and `[len, act_dim]`.
    pub left: (Vec<f32>, Vec<f32>),
    /// Right clip.
    pub right: (Vec<f32>, Vec<f32>),
    /// Steps per clip.
    pub len: usize,
}

/// A run's synthetic labels.
#[derive(Debug, Clone)]
pub struct RunLabels {
    /// The run's config.
    pub config: RunConfig,
    /// Its labels, in the order they were made.
    pub labels: Vec<Labelled>,
}

fn floats(b: &[u8]) -> Vec<f32> {
    b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Reads the synthetic labels of `run_dir` (outbox joined with the predictor's database).
pub fn load_run(run_dir: &Path) -> anyhow::Result<RunLabels> {
    let config = RunConfig::load(&run_dir.join(rlhps_shared::dir::CONFIG))
        .with_context(|| format!("{} is not a run folder", run_dir.display()))?;
    let outbox = run_dir.join(OUTBOX_FILE);
    let db = run_dir.join("preferences.sqlite");
    for f in [&outbox, &db] {
        anyhow::ensure!(
            f.is_file(),
            "{} is missing: is {} a pipeline run?",
            f.display(),
            run_dir.display()
        );
    }
    let conn = Connection::open_with_flags(&outbox, OpenFlags::SQLITE_OPEN_READ_ONLY)?;
    conn.execute(
        "ATTACH DATABASE ?1 AS p",
        [db.to_str().context("run folder path is not UTF-8")?],
    )?;
    let mut stmt = conn.prepare(
        "SELECT m.z, m.left_return, m.right_return, q.len, q.left_obs, q.left_act, q.right_obs, q.right_act
         FROM made m JOIN p.preferences q ON q.label_id = m.label_id
         WHERE m.kind IN ('scaled', 'oracle') ORDER BY m.rowid",
    )?;
    let labels = stmt
        .query_map([], |r| {
            Ok(Labelled {
                z: r.get(0)?,
                returns: [r.get(1)?, r.get(2)?],
                len: r.get::<_, i64>(3)? as usize,
                left: (
                    floats(&r.get::<_, Vec<u8>>(4)?),
                    floats(&r.get::<_, Vec<u8>>(5)?),
                ),
                right: (
                    floats(&r.get::<_, Vec<u8>>(6)?),
                    floats(&r.get::<_, Vec<u8>>(7)?),
                ),
            })
        })?
        .collect::<Result<Vec<_>, _>>()?;
    Ok(RunLabels { config, labels })
}

/// Squared errors of `model` on `features` for one random split of `run` with `test_share` of
/// the labels held out (`seed` fixes the split and the ensemble's initialisation).
pub fn squared_errors(
    run: &RunLabels,
    model: EstimatorModel,
    features: EstimatorFeatures,
    test_share: f64,
    seed: u64,
) -> anyhow::Result<Vec<f64>> {
    let p = predictions(run, model, features, test_share, seed)?;
    Ok(p.predicted
        .iter()
        .zip(&p.test)
        .map(|(z_hat, &i)| (z_hat - run.labels[i].z).powi(2))
        .collect())
}

/// The random split of `n` labels: `(test, train)` label indices, `test_share` of them (at least
/// one, and two left to train on) held out; `seed` fixes it.
pub fn split(n: usize, test_share: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let n_test = ((n as f64 * test_share).round() as usize).clamp(1, n.saturating_sub(2).max(1));
    let train = order.split_off(n_test.min(n));
    (order, train)
}

/// What the estimator answered on one split's test part.
#[derive(Debug, Clone, PartialEq)]
pub struct Predictions {
    /// Indices of the held-out labels in `RunLabels::labels`.
    pub test: Vec<usize>,
    /// Indices of the labels fitted on.
    pub train: Vec<usize>,
    /// The fitted model's answer for each test label, clamped to [0, 1] as the estimator does.
    pub predicted: Vec<f64>,
}

/// The estimator's answers on the test part of one split (see [`squared_errors`]). Only the
/// training labels reach the regression and, with clip features, the reward ensemble.
pub fn predictions(
    run: &RunLabels,
    model: EstimatorModel,
    features: EstimatorFeatures,
    test_share: f64,
    seed: u64,
) -> anyhow::Result<Predictions> {
    let n = run.labels.len();
    anyhow::ensure!(n >= 10, "only {n} synthetic labels: too few to split");
    let (test, train) = split(n, test_share, seed);
    let (test, train) = (&test[..], &train[..]);
    let obs_dim = run.config.reward_obs_dim();
    let ensemble = match features {
        EstimatorFeatures::Returns => None,
        EstimatorFeatures::Clip => Some(train_ensemble(run, train, seed)?),
    };
    let row = |l: &Labelled| {
        pair_features(
            features,
            clip_ref(&l.left, l.len, l.returns[0]),
            clip_ref(&l.right, l.len, l.returns[1]),
            ensemble.as_ref(),
            obs_dim,
        )
        .context("features of a stored label")
    };
    let matrix = |idx: &[usize]| -> anyhow::Result<(Array2<f64>, Array1<f64>)> {
        let rows = idx
            .iter()
            .map(|&i| row(&run.labels[i]))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let d = rows.first().map_or(0, Vec::len);
        Ok((
            Array2::from_shape_vec((rows.len(), d), rows.concat())?,
            idx.iter().map(|&i| run.labels[i].z).collect(),
        ))
    };
    let (x, y) = matrix(train)?;
    let (xt, _) = matrix(test)?;
    let e = &run.config.labeler.estimator;
    let fitted = Regressor::fit(
        model,
        &x,
        &y,
        SvrParams {
            c: e.svr_c,
            epsilon: e.svr_epsilon,
        },
    )?;
    Ok(Predictions {
        test: test.to_vec(),
        train: train.to_vec(),
        predicted: fitted
            .predict(&xt)
            .iter()
            .map(|p| p.clamp(0.0, 1.0))
            .collect(),
    })
}

fn clip_ref(c: &(Vec<f32>, Vec<f32>), len: usize, ret: f64) -> ClipRef<'_> {
    ClipRef {
        obs: &c.0,
        act: &c.1,
        len,
        true_return: Some(ret),
    }
}

/// A reward ensemble trained on the `train` labels only.
fn train_ensemble(
    run: &RunLabels,
    train: &[usize],
    seed: u64,
) -> anyhow::Result<rlhps_shared::reward_net::RewardEnsemble> {
    let p = &run.config.predictor;
    let spec = RewardNetSpec::of_run(&run.config);
    let (obs_dim, act_dim) = (spec.obs_dim, spec.act_dim);
    let loss = LabelLoss::from(p);
    let pairs = train
        .iter()
        .map(|&i| {
            let l = &run.labels[i];
            let clip = |c: &(Vec<f32>, Vec<f32>)| {
                Clip::new(c.0.clone(), c.1.clone(), l.len, obs_dim, act_dim)
            };
            Ok(LabeledPair::new(
                clip(&l.left)?,
                clip(&l.right)?,
                l.z as f32,
            )?)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let refs: Vec<&LabeledPair> = pairs.iter().collect();
    let mut trainer = EnsembleTrainer::new(spec, seed, p.learning_rate, loss)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    for _ in 0..TRAIN_EPOCHS {
        trainer.train_epoch(&refs, p.batch_size, &mut rng)?;
    }
    Ok(rlhps_shared::reward_net::RewardEnsemble::from_flat(
        trainer.ensemble().spec().clone(),
        &trainer.to_flat()?,
    )?)
}

/// Epochs of ensemble training for the clip features (the predictor trains about this many
/// over a run's label set by its end).
pub const TRAIN_EPOCHS: usize = 40;

/// One cell of the table.
#[derive(Debug, Clone, Serialize)]
pub struct MseCell {
    /// Robot.
    pub robot: String,
    /// Features.
    pub features: String,
    /// Model.
    pub model: String,
    /// Share of the labels held out.
    pub test_share: f64,
    /// Runs pooled.
    pub runs: usize,
    /// Test pairs pooled.
    pub pairs: usize,
    /// Mean squared error.
    pub mean: f64,
    /// Standard deviation of the squared errors.
    pub std: f64,
}

/// The table for `runs`: every robot among them x features x model x split.
pub fn table(runs: &[RunLabels], seed: u64) -> anyhow::Result<Vec<MseCell>> {
    let mut out = Vec::new();
    for robot in Robot::ALL {
        let mine: Vec<&RunLabels> = runs.iter().filter(|r| r.config.env == robot).collect();
        if mine.is_empty() {
            continue;
        }
        for features in [EstimatorFeatures::Returns, EstimatorFeatures::Clip] {
            for model in [EstimatorModel::Linear, EstimatorModel::SvrRbf] {
                for test_share in [0.5, 0.3] {
                    let mut errs = Vec::new();
                    for r in &mine {
                        errs.extend(squared_errors(r, model, features, test_share, seed)?);
                    }
                    let n = errs.len() as f64;
                    let mean = errs.iter().sum::<f64>() / n;
                    let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt();
                    out.push(MseCell {
                        robot: robot.to_string(),
                        features: name_features(features).into(),
                        model: name_model(model).into(),
                        test_share,
                        runs: mine.len(),
                        pairs: errs.len(),
                        mean,
                        std,
                    });
                }
            }
        }
    }
    Ok(out)
}

fn name_features(f: EstimatorFeatures) -> &'static str {
    match f {
        EstimatorFeatures::Returns => "returns",
        EstimatorFeatures::Clip => "clip",
    }
}

fn name_model(m: EstimatorModel) -> &'static str {
    match m {
        EstimatorModel::Linear => "linear",
        EstimatorModel::SvrRbf => "svr-rbf",
    }
}

/// The paper's Table (mean / standard deviation; 70/30 split is the paper's fit; values as
/// printed in the paper for its five scenarios).
pub const PAPER: [(&str, [f64; 4]); 5] = [
    ("walker2d", [0.0514, 0.0752, 0.0099, 0.0184]),
    ("hopper", [0.0688, 0.0383, 0.0122, 0.0716]),
    ("swimmer", [0.0239, 0.0397, 0.0737, 0.0665]),
    ("ant", [0.0356, 0.0846, 0.0637, 0.1210]),
    ("halfcheetah", [0.0607, 0.0769, 0.0725, 0.0870]),
];

/// The table as markdown, the paper's values beside.
pub fn markdown(cells: &[MseCell]) -> String {
    let mut s = String::from(
        "| robot | features | split (train/test) | runs | test pairs | linear mean | linear SD | SVR-RBF mean | SVR-RBF SD | paper linear | paper SVR |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for c in cells.iter().filter(|c| c.model == "linear") {
        let Some(svr) = cells.iter().find(|d| {
            d.model == "svr-rbf"
                && d.robot == c.robot
                && d.features == c.features
                && d.test_share == c.test_share
        }) else {
            continue;
        };
        let paper = PAPER
            .iter()
            .find(|(r, _)| *r == c.robot)
            .map(|(_, v)| {
                (
                    format!("{:.4} ± {:.4}", v[0], v[1]),
                    format!("{:.4} ± {:.4}", v[2], v[3]),
                )
            })
            .unwrap_or_default();
        let split = format!(
            "{:.0}/{:.0}",
            100.0 * (1.0 - c.test_share),
            100.0 * c.test_share
        );
        s.push_str(&format!(
            "| {} | {} | {split} | {} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {} | {} |\n",
            c.robot,
            c.features,
            c.runs,
            c.pairs,
            c.mean,
            c.std,
            svr.mean,
            svr.std,
            paper.0,
            paper.1
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    /// `n` synthetic Hopper labels of 5-step clips: random observations and actions, z a noisy
    /// function of the clips (so the fits have something to learn).
    fn run_labels(n: usize, seed: u64) -> RunLabels {
        let config = RunConfig::default();
        let (obs_dim, act_dim, _) = config.dims();
        let len = 5;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let clip = |rng: &mut ChaCha8Rng| -> (Vec<f32>, Vec<f32>) {
            let obs = (0..len * obs_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let act = (0..len * act_dim)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            (obs, act)
        };
        let labels = (0..n)
            .map(|_| {
                let (left, right) = (clip(&mut rng), clip(&mut rng));
                let ret = |c: &(Vec<f32>, Vec<f32>)| c.0.iter().map(|&x| f64::from(x)).sum::<f64>();
                let returns = [ret(&left), ret(&right)];
                let z = (0.5 + 0.1 * (returns[0] - returns[1]) + rng.random_range(-0.05..0.05))
                    .clamp(0.0, 1.0);
                Labelled {
                    z,
                    returns,
                    left,
                    right,
                    len,
                }
            })
            .collect();
        RunLabels { config, labels }
    }

    #[test]
    fn splits_are_disjoint_cover_every_label_and_hold_out_the_share() {
        for n in [10, 11, 57, 200] {
            for (share, seed) in [(0.5, 1), (0.3, 2), (0.3, 3)] {
                let (test, train) = split(n, share, seed);
                assert_eq!(
                    test.len(),
                    (n as f64 * share).round() as usize,
                    "n {n} share {share}"
                );
                let mut all: Vec<usize> = test.iter().chain(&train).copied().collect();
                all.sort_unstable();
                assert_eq!(all, (0..n).collect::<Vec<_>>(), "disjoint and complete");
                assert_eq!(split(n, share, seed), (test.clone(), train), "seeded");
            }
            assert_ne!(
                split(n, 0.5, 1).0,
                split(n, 0.5, 2).0,
                "another seed, another split"
            );
        }
        // At least one held out and two to train on, whatever the share.
        assert_eq!(split(10, 0.0, 1).0.len(), 1);
        assert_eq!(split(10, 1.0, 1).1.len(), 2);
    }

    #[test]
    fn no_test_label_reaches_the_fit_or_the_clip_features_ensemble() {
        let run = run_labels(40, 5);
        for features in [EstimatorFeatures::Returns, EstimatorFeatures::Clip] {
            for model in [EstimatorModel::Linear, EstimatorModel::SvrRbf] {
                let p = predictions(&run, model, features, 0.3, 9).unwrap();
                assert_eq!(p.test.len(), 12);
                assert_eq!((p.test.len() + p.train.len()), 40);
                assert!(p.test.iter().all(|i| !p.train.contains(i)));
                // Rewriting every held-out label's z changes nothing the estimator answers:
                // neither the regression nor the ensemble behind the clip features saw them.
                let mut other = run.clone();
                for &i in &p.test {
                    other.labels[i].z = 1.0 - other.labels[i].z;
                }
                let q = predictions(&other, model, features, 0.3, 9).unwrap();
                assert_eq!(p, q, "{features:?} {model:?}: a test label leaked");
                // The squared errors are against the (rewritten) held-out labels.
                let errs = squared_errors(&other, model, features, 0.3, 9).unwrap();
                for ((e, z_hat), &i) in errs.iter().zip(&q.predicted).zip(&q.test) {
                    assert_eq!(*e, (z_hat - other.labels[i].z).powi(2));
                }
                // And the check can fail: rewriting one training label's z changes the answers.
                let mut third = run.clone();
                let t = p.train[0];
                third.labels[t].z = 1.0 - third.labels[t].z;
                let r = predictions(&third, model, features, 0.3, 9).unwrap();
                assert_ne!(
                    p.predicted, r.predicted,
                    "{features:?} {model:?}: a training label is used"
                );
            }
        }
    }
}
