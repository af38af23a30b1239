//! The human-demonstration estimator (RLHPS with Demo): a base teacher (`scaled`, `oracle` or
//! `human`) answers until `(1 - predict_share) x budget` labels exist; then a regression fitted
//! on every label given so far by anyone but the estimator answers the rest, clamped to [0, 1].
//!
//! Refitting: the model is refitted whenever the number of non-estimated labels in the outbox
//! has changed since the last fit (the base was consulted again, e.g. after a swap back) and,
//! with `features = "clip"`, whenever a newer reward ensemble arrived (the features are the
//! ensemble's predictions, so old and new features must come from the same ensemble).
//!
//! The estimator never answers more than `floor(predict_share x budget)` labels: the count comes
//! from the outbox, so it holds across kills and restarts. Every estimated label is recorded as
//! kind `estimator`; with a synthetic base, the base's own z for the same pair is stored beside
//! it (`made.base_z` in the outbox), so the estimator's error on the labels it really gave can
//! be measured.

use ndarray::{Array1, Array2};
use tracing::info;

use rlhps_shared::config::{EstimatorBase, EstimatorConfig, EstimatorFeatures};
use rlhps_shared::reward_net::RewardEnsemble;
use rlhps_shared::wire::LabelerKind;

use crate::outbox::MadeLabel;
use crate::regression::{Regressor, SvrParams};
use crate::teacher::{Answer, Context, Pair, Teacher, Verdict};

/// Features of a pair for `features`. `None` with `clip` features before any ensemble exists.
pub fn pair_features(
    features: EstimatorFeatures,
    left: ClipRef<'_>,
    right: ClipRef<'_>,
    ensemble: Option<&RewardEnsemble>,
    obs_dim: usize,
) -> Option<Vec<f64>> {
    match features {
        EstimatorFeatures::Returns => Some(vec![left.true_return?, right.true_return?]),
        EstimatorFeatures::Clip => {
            let ens = ensemble?;
            let mut f = vec![predicted_return(ens, left)?, predicted_return(ens, right)?];
            let (ml, mr) = (mean_obs(left, obs_dim), mean_obs(right, obs_dim));
            f.extend(ml.iter().zip(&mr).map(|(a, b)| a - b));
            Some(f)
        }
    }
}

/// A clip as the features see it.
#[derive(Debug, Clone, Copy)]
pub struct ClipRef<'a> {
    /// `[len, obs_dim]`.
    pub obs: &'a [f32],
    /// `[len, act_dim]`.
    pub act: &'a [f32],
    /// Steps.
    pub len: usize,
    /// The true return, where a synthetic teacher knows it.
    pub true_return: Option<f64>,
}

/// A pool segment as the features see it (its true return only for a synthetic base).
fn clip_of(s: &crate::teacher::PoolSegment, synthetic: bool) -> ClipRef<'_> {
    ClipRef {
        obs: &s.obs,
        act: &s.act,
        len: s.len,
        true_return: synthetic.then_some(s.true_return),
    }
}

/// The ensemble's mean predicted return of a clip.
fn predicted_return(ens: &RewardEnsemble, c: ClipRef<'_>) -> Option<f64> {
    let members = ens.member_step_rewards(c.obs, c.act, c.len).ok()?;
    let n = members.len().max(1) as f64;
    Some(
        members
            .iter()
            .map(|m| m.iter().map(|&r| f64::from(r)).sum::<f64>())
            .sum::<f64>()
            / n,
    )
}

/// Mean of each observation coordinate over the clip.
fn mean_obs(c: ClipRef<'_>, obs_dim: usize) -> Vec<f64> {
    let mut m = vec![0.0; obs_dim];
    for row in c.obs.chunks_exact(obs_dim) {
        for (a, &x) in m.iter_mut().zip(row) {
            *a += f64::from(x);
        }
    }
    let n = (c.obs.len() / obs_dim.max(1)).max(1) as f64;
    m.iter_mut().for_each(|a| *a /= n);
    m
}

/// Labels the estimator answers out of `budget`: `floor(share x budget)`.
pub fn estimated_share(budget: u64, share: f64) -> u64 {
    ((share * budget as f64).floor() as u64).min(budget)
}

/// Labels the base gives before the estimator takes over: the rest of `budget`.
pub fn base_limit(budget: u64, share: f64) -> u64 {
    budget - estimated_share(budget, share)
}

struct Fit {
    model: Regressor,
    labels: usize,
    ensemble_version: u64,
}

/// The estimator teacher.
pub struct Estimator {
    config: EstimatorConfig,
    base: Box<dyn Teacher>,
    obs_dim: usize,
    act_dim: usize,
    fit: Option<Fit>,
}

impl Estimator {
    /// An estimator over `base` for clips of `obs_dim` x `act_dim`.
    pub fn new(
        config: EstimatorConfig,
        base: Box<dyn Teacher>,
        obs_dim: usize,
        act_dim: usize,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            !(config.features == EstimatorFeatures::Returns && config.base == EstimatorBase::Human),
            "estimator features = \"returns\" reads the clips' true returns, which do not exist for \
             a person: use features = \"clip\" (labeler.estimator.features or --features clip)"
        );
        anyhow::ensure!(
            (0.0..1.0).contains(&config.predict_share),
            "labeler.estimator.predict_share = {} must lie in [0, 1)",
            config.predict_share
        );
        Ok(Self {
            config,
            base,
            obs_dim,
            act_dim,
            fit: None,
        })
    }

    fn synthetic_base(&self) -> bool {
        self.config.base != EstimatorBase::Human
    }

    /// Features of a stored label, for fitting.
    fn stored_features(&self, l: &MadeLabel, ens: Option<&RewardEnsemble>) -> Option<Vec<f64>> {
        let (o, a) = (l.len * self.obs_dim, l.len * self.act_dim);
        let clip = |off: usize, ret: f64| -> Option<ClipRef<'_>> {
            let c = l.clips.as_deref()?;
            (c.len() == 2 * (o + a)).then(|| ClipRef {
                obs: &c[off..off + o],
                act: &c[off + o..off + o + a],
                len: l.len,
                true_return: Some(ret),
            })
        };
        match self.config.features {
            EstimatorFeatures::Returns => Some(vec![l.left_return, l.right_return]),
            EstimatorFeatures::Clip => pair_features(
                EstimatorFeatures::Clip,
                clip(0, l.left_return)?,
                clip(o + a, l.right_return)?,
                ens,
                self.obs_dim,
            ),
        }
    }

    /// Refits on the outbox's non-estimated labels when they or the ensemble changed.
    fn refit_if_needed(&mut self, ctx: &Context<'_>) -> anyhow::Result<()> {
        let n = ctx.outbox.count_not_kind(LabelerKind::Estimator.name())? as usize;
        let clip = self.config.features == EstimatorFeatures::Clip;
        if let Some(f) = &self.fit
            && f.labels == n
            && (!clip || f.ensemble_version == ctx.ensemble_version)
        {
            return Ok(());
        }
        let labels = ctx
            .outbox
            .labels_not_kind(LabelerKind::Estimator.name(), clip)?;
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for l in &labels {
            if let Some(f) = self.stored_features(l, ctx.ensemble) {
                rows.push(f);
                y.push(l.z);
            }
        }
        let dims = rows.first().map_or(0, Vec::len);
        let x = Array2::from_shape_vec((rows.len(), dims), rows.concat())?;
        let model = Regressor::fit(
            self.config.model,
            &x,
            &Array1::from(y),
            SvrParams {
                c: self.config.svr_c,
                epsilon: self.config.svr_epsilon,
            },
        )?;
        info!(
            labels = x.nrows(),
            features = dims,
            model = ?self.config.model,
            "estimator fitted"
        );
        self.fit = Some(Fit {
            model,
            labels: n,
            ensemble_version: ctx.ensemble_version,
        });
        Ok(())
    }
}

impl Estimator {
    /// Whether the base answers now: until (1 - share) x budget labels exist, and again once
    /// the estimator's share is used up.
    fn base_answers(&self, ctx: &Context<'_>) -> anyhow::Result<bool> {
        let share = estimated_share(ctx.budget, self.config.predict_share);
        let estimated = ctx.outbox.count_kind(LabelerKind::Estimator.name())?;
        Ok(
            ctx.labels_made < base_limit(ctx.budget, self.config.predict_share)
                || estimated >= share,
        )
    }
}

impl Teacher for Estimator {
    fn kind(&self) -> LabelerKind {
        LabelerKind::Estimator
    }

    fn wanted(&self, scheduled: u64, ctx: &Context<'_>) -> u64 {
        match self.base_answers(ctx) {
            Ok(true) => self.base.wanted(scheduled, ctx),
            _ => scheduled,
        }
    }

    fn accepts(&self, segment: &crate::teacher::PoolSegment) -> bool {
        self.base.accepts(segment)
    }

    fn keeps_qpos(&self) -> bool {
        self.base.keeps_qpos()
    }

    /// The base's: an estimated label learned from the base's (simulated teacher's) labels.
    fn teacher_name(&self) -> &str {
        self.base.teacher_name()
    }

    fn figures(&self, known: crate::status::LoopFigures) -> crate::status::TeacherFigures {
        self.base.figures(known)
    }

    fn person_answers(&self, ctx: &Context<'_>) -> bool {
        // A person base paces the agent while it answers; the regression answers at once.
        self.base.person_answers(ctx) && self.base_answers(ctx).unwrap_or(true)
    }

    fn answer(&mut self, pair: Pair<'_>, ctx: &Context<'_>) -> anyhow::Result<Verdict> {
        if self.base_answers(ctx)? {
            return self.base.answer(pair, ctx);
        }
        let synthetic = self.synthetic_base();
        let Some(x) = pair_features(
            self.config.features,
            clip_of(pair.left, synthetic),
            clip_of(pair.right, synthetic),
            ctx.ensemble,
            self.obs_dim,
        ) else {
            // Clip features before the first ensemble: no label yet; the pair is not wasted on
            // a guess.
            return Ok(Verdict::Skip);
        };
        self.refit_if_needed(ctx)?;
        let Some(fit) = &self.fit else {
            return Ok(Verdict::Skip);
        };
        let z = fit.model.predict_one(&x);
        let z = if z.is_finite() {
            z.clamp(0.0, 1.0)
        } else {
            0.5
        };
        let base_z = if self.synthetic_base() {
            match self.base.answer(pair, ctx)? {
                Verdict::Label(a) => Some(a.z),
                Verdict::Skip | Verdict::Offered => None,
            }
        } else {
            None
        };
        Ok(Verdict::Label(Answer {
            z,
            kind: LabelerKind::Estimator,
            base_z,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::outbox::{Outbox, Pending};
    use crate::teacher::PoolSegment;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rlhps_shared::config::EstimatorModel;
    use rlhps_shared::reward_net::RewardNetSpec;
    use rlhps_shared::wire::{MAGIC, PreferenceHeader, WIRE_VERSION};

    const OBS: usize = 3;
    const ACT: usize = 1;
    const LEN: usize = 4;

    /// A base that answers 0.25 and counts how often it was asked.
    struct FixedBase(LabelerKind, u32);

    impl Teacher for FixedBase {
        fn kind(&self) -> LabelerKind {
            self.0
        }
        fn answer(&mut self, _: Pair<'_>, _: &Context<'_>) -> anyhow::Result<Verdict> {
            self.1 += 1;
            Ok(Verdict::Label(Answer {
                z: 0.25,
                kind: self.0,
                base_z: None,
            }))
        }
    }

    struct TmpOutbox(std::path::PathBuf);
    impl Drop for TmpOutbox {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }

    fn outbox(name: &str) -> (Outbox, TmpOutbox) {
        let p =
            std::env::temp_dir().join(format!("rlhps-est-{name}-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&p);
        (Outbox::open(&p).unwrap(), TmpOutbox(p))
    }

    fn segment(rng: &mut ChaCha8Rng, id: u64) -> PoolSegment {
        PoolSegment {
            id,
            true_return: rng.random_range(-5.0..5.0),
            true_rewards: Vec::new(),
            obs: (0..LEN * OBS)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            act: (0..LEN * ACT)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect(),
            len: LEN,
            qpos: Vec::new(),
            in_one_episode: true,
            arrived: std::time::Instant::now(),
        }
    }

    fn add(o: &mut Outbox, id: u64, kind: LabelerKind, z: f64, l: &PoolSegment, r: &PoolSegment) {
        let mut payload = l.obs.clone();
        payload.extend(&l.act);
        payload.extend(&r.obs);
        payload.extend(&r.act);
        let p = Pending {
            header: PreferenceHeader {
                magic: MAGIC,
                version: WIRE_VERSION,
                label_id: id,
                left_segment_id: l.id,
                right_segment_id: r.id,
                created_unix_ms: 0,
                z: z as f32,
                kind: kind.id(),
                robot: 0,
                len: LEN as u32,
                obs_dim: OBS as u32,
                act_dim: ACT as u32,
                teacher: rlhps_shared::wire::teacher_field("perfect").unwrap(),
            },
            payload,
        };
        o.add(&p, kind.name(), l.true_return, r.true_return, None)
            .unwrap();
    }

    fn config(base: EstimatorBase, features: EstimatorFeatures) -> EstimatorConfig {
        EstimatorConfig {
            base,
            predict_share: 0.3,
            model: EstimatorModel::Linear,
            features,
            ..Default::default()
        }
    }

    fn ctx<'a>(o: &'a Outbox, ens: Option<&'a RewardEnsemble>) -> Context<'a> {
        Context {
            labels_made: o.made_count().unwrap(),
            budget: 100,
            ensemble: ens,
            ensemble_version: 1,
            outbox: o,
            reference_return: f64::NAN,
        }
    }

    fn answer_of(v: Verdict) -> Answer {
        match v {
            Verdict::Label(a) => a,
            Verdict::Skip | Verdict::Offered => panic!("no label"),
        }
    }

    #[test]
    fn the_base_answers_first_then_the_estimator_its_share_and_no_more() {
        let (mut o, _t) = outbox("share");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut est = Estimator::new(
            config(EstimatorBase::Scaled, EstimatorFeatures::Returns),
            Box::new(FixedBase(LabelerKind::Scaled, 0)),
            OBS,
            ACT,
        )
        .unwrap();
        let mut kinds = Vec::new();
        for id in 0..120u64 {
            let (l, r) = (segment(&mut rng, 2 * id), segment(&mut rng, 2 * id + 1));
            let a = answer_of(
                est.answer(
                    Pair {
                        left: &l,
                        right: &r,
                    },
                    &ctx(&o, None),
                )
                .unwrap(),
            );
            // A linear relation the estimator must learn from the base's labels.
            let z = if a.kind == LabelerKind::Estimator {
                a.z
            } else {
                (0.5 + 0.05 * (l.true_return - r.true_return)).clamp(0.0, 1.0)
            };
            add(&mut o, id, a.kind, z, &l, &r);
            kinds.push(a.kind);
            if a.kind == LabelerKind::Estimator {
                assert_eq!(
                    a.base_z,
                    Some(0.25),
                    "the synthetic base's z is kept beside"
                );
                let want = (0.5 + 0.05 * (l.true_return - r.true_return)).clamp(0.0, 1.0);
                assert!((a.z - want).abs() < 0.06, "{} vs {want}", a.z);
            }
        }
        // 70 base labels, then 30 estimated; past the budget the base is asked again.
        assert!(kinds[..70].iter().all(|&k| k == LabelerKind::Scaled));
        assert!(kinds[70..100].iter().all(|&k| k == LabelerKind::Estimator));
        assert!(kinds[100..].iter().all(|&k| k == LabelerKind::Scaled));
        assert_eq!(o.count_kind("estimator").unwrap(), 30);
        // A restarted estimator (same outbox) does not answer beyond its share.
        let mut again = Estimator::new(
            config(EstimatorBase::Scaled, EstimatorFeatures::Returns),
            Box::new(FixedBase(LabelerKind::Scaled, 0)),
            OBS,
            ACT,
        )
        .unwrap();
        let (l, r) = (segment(&mut rng, 999), segment(&mut rng, 1000));
        let mut c = ctx(&o, None);
        c.labels_made = 75;
        let a = answer_of(
            again
                .answer(
                    Pair {
                        left: &l,
                        right: &r,
                    },
                    &c,
                )
                .unwrap(),
        );
        assert_eq!(a.kind, LabelerKind::Scaled);
    }

    #[test]
    fn after_a_swap_from_a_person_it_fits_the_human_labels_with_clip_features() {
        let (mut o, _t) = outbox("human");
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let spec = RewardNetSpec {
            obs_dim: OBS,
            act_dim: ACT,
            hidden: 8,
            members: 2,
            activation: Default::default(),
            action_squares: false,
        };
        let ens = RewardEnsemble::new(spec, 3).unwrap();
        // A person judged 70 pairs by the first observation coordinate.
        let truth = |l: &PoolSegment, r: &PoolSegment| {
            let m = |s: &PoolSegment| {
                s.obs
                    .iter()
                    .step_by(OBS)
                    .map(|&x| f64::from(x))
                    .sum::<f64>()
                    / LEN as f64
            };
            (0.5 + 0.4 * (m(l) - m(r))).clamp(0.0, 1.0)
        };
        for id in 0..70u64 {
            let (l, r) = (segment(&mut rng, 2 * id), segment(&mut rng, 2 * id + 1));
            add(&mut o, id, LabelerKind::Human, truth(&l, &r), &l, &r);
        }
        let base = FixedBase(LabelerKind::Human, 0);
        let mut est = Estimator::new(
            config(EstimatorBase::Human, EstimatorFeatures::Clip),
            Box::new(base),
            OBS,
            ACT,
        )
        .unwrap();
        let (l, r) = (segment(&mut rng, 500), segment(&mut rng, 501));
        // Before any ensemble, clip features do not exist: no guess.
        assert_eq!(
            est.answer(
                Pair {
                    left: &l,
                    right: &r
                },
                &ctx(&o, None)
            )
            .unwrap(),
            Verdict::Skip
        );
        for k in 0..20u64 {
            let (l, r) = (
                segment(&mut rng, 600 + 2 * k),
                segment(&mut rng, 601 + 2 * k),
            );
            let a = answer_of(
                est.answer(
                    Pair {
                        left: &l,
                        right: &r,
                    },
                    &ctx(&o, Some(&ens)),
                )
                .unwrap(),
            );
            assert_eq!(a.kind, LabelerKind::Estimator);
            assert_eq!(
                a.base_z, None,
                "a person's z for an unasked pair does not exist"
            );
            assert!(
                (a.z - truth(&l, &r)).abs() < 1e-3,
                "{} vs {}",
                a.z,
                truth(&l, &r)
            );
        }
    }

    #[test]
    fn returns_features_with_a_human_base_are_refused() {
        let e = Estimator::new(
            config(EstimatorBase::Human, EstimatorFeatures::Returns),
            Box::new(FixedBase(LabelerKind::Human, 0)),
            OBS,
            ACT,
        );
        let msg = format!("{:#}", e.err().unwrap());
        assert!(msg.contains("features = \"clip\""), "{msg}");
        let mut c = rlhps_shared::config::RunConfig::default();
        c.labeler.estimator = config(EstimatorBase::Human, EstimatorFeatures::Returns);
        assert!(c.validate().unwrap_err().to_string().contains("clip"));
    }

    #[test]
    fn share_is_floored_and_bounded() {
        assert_eq!(estimated_share(1400, 0.3), 420);
        assert_eq!(estimated_share(1400, 0.5), 700);
        assert_eq!(estimated_share(7, 0.5), 3);
        assert_eq!(estimated_share(10, 0.0), 0);
    }
}
