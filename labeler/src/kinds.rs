//! Which teacher answers for each labeler kind: [`build`] makes the kind's [`Teacher`] from the
//! run config (oracle and scaled with their rule and simulated errors, the estimator over its
//! base, a person's page), restored from the outbox; an objective teacher wraps a synthetic one
//! under the name its labels record.

use rlhps_shared::wire::LabelerKind;

use crate::outbox::Outbox;
use crate::status::{LoopFigures, TeacherFigures};
use crate::teacher::{Context, Pair, PoolSegment, Teacher, Verdict};

/// A synthetic teacher answering from an objective (`[labeler.teacher] objective`): the
/// teacher itself, unchanged (the pool's returns are already the objective's, `ports`), under
/// a name that says so (`perfect;objective=backflip`).
struct ObjectiveTeacher {
    inner: Box<dyn Teacher>,
    name: String,
}

impl Teacher for ObjectiveTeacher {
    fn kind(&self) -> LabelerKind {
        self.inner.kind()
    }
    fn answer(&mut self, pair: Pair<'_>, ctx: &Context<'_>) -> anyhow::Result<Verdict> {
        self.inner.answer(pair, ctx)
    }
    fn wanted(&self, scheduled: u64, ctx: &Context<'_>) -> u64 {
        self.inner.wanted(scheduled, ctx)
    }
    fn accepts(&self, segment: &PoolSegment) -> bool {
        self.inner.accepts(segment)
    }
    fn keeps_qpos(&self) -> bool {
        self.inner.keeps_qpos()
    }
    fn teacher_name(&self) -> &str {
        &self.name
    }
    fn figures(&self, known: LoopFigures) -> TeacherFigures {
        self.inner.figures(known)
    }
    fn person_answers(&self, ctx: &Context<'_>) -> bool {
        self.inner.person_answers(ctx)
    }
}

/// What a label of `teacher` answering from `objective` records: `<teacher>;objective=<name>`
/// (the teacher's name alone without an objective).
pub fn objective_record(
    teacher: &str,
    objective: Option<rlhps_shared::objective::Objective>,
) -> String {
    match objective {
        Some(o) => format!("{teacher};objective={o}"),
        None => teacher.to_string(),
    }
}

/// The teacher of `kind` for a run, restored from the outbox (the scaled oracle's history).
pub fn build(
    kind: LabelerKind,
    config: &rlhps_shared::config::RunConfig,
    run_dir: &std::path::Path,
    outbox: &Outbox,
) -> anyhow::Result<Box<dyn Teacher>> {
    Ok(match kind {
        LabelerKind::Oracle | LabelerKind::Scaled => {
            let t = &config.labeler.teacher;
            let model = t.resolve().map_err(crate::error::misconfigured)?;
            model.check_kind(kind).map_err(|fix| {
                crate::error::misconfigured(format!("kind {}: {fix}", kind.name()))
            })?;
            // The scaled kind's rule (`[labeler] scaled_rule`), recorded with the teacher; kind
            // oracle answers 1, 0 or 0.5 whatever the rule.
            let rule = crate::scaled::Rule::of(&config.labeler);
            let name = match kind {
                LabelerKind::Scaled => rule.record(&model.name(t.preset)),
                _ => model.name(t.preset),
            };
            let teacher: Box<dyn Teacher> = match (kind, model.is_perfect()) {
                // Every option off: today's teachers, untouched.
                (LabelerKind::Oracle, true) => Box::new(crate::oracle::OracleTeacher),
                (_, true) => Box::new(crate::scaled::ScaledOracle::with_rule(
                    rule,
                    outbox.returns()?,
                )?),
                (_, false) => Box::new(crate::simulated::SimulatedTeacher::new(
                    kind,
                    model,
                    name,
                    config.seed,
                    outbox.returns()?,
                    rule,
                )?),
            };
            match t.objective {
                Some(o) => {
                    let name = objective_record(teacher.teacher_name(), Some(o));
                    anyhow::ensure!(
                        name.len() <= rlhps_shared::wire::TEACHER_LEN,
                        "the teacher's record {name} is longer than {} bytes: give the teacher's options with fewer digits",
                        rlhps_shared::wire::TEACHER_LEN
                    );
                    Box::new(ObjectiveTeacher {
                        inner: teacher,
                        name,
                    })
                }
                None => teacher,
            }
        }
        LabelerKind::Estimator => {
            let e = &config.labeler.estimator;
            let base = e.base.kind();
            anyhow::ensure!(
                base != LabelerKind::Estimator,
                "the estimator's base cannot be the estimator"
            );
            let (obs_dim, act_dim) = (config.reward_obs_dim(), config.dims().1);
            Box::new(crate::estimator::Estimator::new(
                e.clone(),
                build(base, config, run_dir, outbox)?,
                obs_dim,
                act_dim,
            )?)
        }
        LabelerKind::Human => Box::new(crate::human::HumanLabeler::start(
            run_dir,
            config,
            &run_dir.join(rlhps_shared::dir::LABELER_OUTBOX),
            human_limit(config),
        )?),
    })
}

/// Labels a person gives at most in a run: the budget, less the estimator's share when the
/// estimator has the person as its base.
pub fn human_limit(config: &rlhps_shared::config::RunConfig) -> u64 {
    let budget = config.labeler.total_labels;
    if config.labeler.kind == LabelerKind::Estimator {
        crate::estimator::base_limit(budget, config.labeler.estimator.predict_share)
    } else {
        budget
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::teacher::PERFECT;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rlhps_shared::config::RunConfig;

    struct TmpDir(std::path::PathBuf);

    impl Drop for TmpDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn tmp(name: &str) -> TmpDir {
        let d = std::env::temp_dir().join(format!("rlhps-kinds-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TmpDir(d)
    }

    fn segment(rng: &mut ChaCha8Rng, id: u64) -> PoolSegment {
        let true_rewards: Vec<f32> = (0..4).map(|_| rng.random_range(-1.0..2.0)).collect();
        PoolSegment {
            id,
            true_return: true_rewards.iter().map(|&r| f64::from(r)).sum(),
            true_rewards,
            obs: Vec::new(),
            act: Vec::new(),
            len: 4,
            qpos: Vec::new(),
            in_one_episode: true,
            arrived: std::time::Instant::now(),
        }
    }

    fn config(teacher: &str) -> RunConfig {
        RunConfig::parse(&format!("[labeler.teacher]\n{teacher}"), "test").unwrap()
    }

    /// `pairs` answers of the teacher of `kind` built for `config`, asked the way the service
    /// asks: the label index is the count of labels made, which a skip does not advance.
    fn run(kind: LabelerKind, config: &RunConfig, pairs: usize) -> (Vec<Verdict>, String) {
        let dir = tmp(&format!("{}-{pairs}", kind.name()));
        let outbox = Outbox::open(&dir.0.join("outbox.sqlite")).unwrap();
        let mut t = build(kind, config, &dir.0, &outbox).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut made = 0;
        let mut out = Vec::new();
        for i in 0..pairs as u64 {
            let (l, r) = (segment(&mut rng, 2 * i), segment(&mut rng, 2 * i + 1));
            let ctx = Context {
                labels_made: made,
                budget: 10_000,
                ensemble: None,
                ensemble_version: 0,
                outbox: &outbox,
                reference_return: 2.0,
            };
            let v = t
                .answer(
                    Pair {
                        left: &l,
                        right: &r,
                    },
                    &ctx,
                )
                .unwrap();
            if matches!(v, Verdict::Label(_)) {
                made += 1;
            }
            out.push(v);
        }
        (out, t.teacher_name().to_string())
    }

    #[test]
    fn the_default_config_builds_todays_teachers() {
        let (got, name) = run(LabelerKind::Oracle, &RunConfig::default(), 500);
        assert_eq!(name, PERFECT);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for v in &got {
            let (l, r) = (segment(&mut rng, 0), segment(&mut rng, 1));
            let want = crate::oracle::oracle_label(l.true_return, r.true_return).unwrap();
            assert!(matches!(v, Verdict::Label(a) if a.z.to_bits() == want.to_bits()));
        }
        let (got, name) = run(LabelerKind::Scaled, &RunConfig::default(), 500);
        assert_eq!(name, PERFECT);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut reference = crate::scaled::ScaledOracle::new();
        for v in &got {
            let (l, r) = (segment(&mut rng, 0), segment(&mut rng, 1));
            let want = reference.label(l.true_return, r.true_return).unwrap();
            assert!(matches!(v, Verdict::Label(a) if a.z.to_bits() == want.to_bits()));
        }
    }

    #[test]
    fn a_preset_names_the_teacher_and_is_deterministic() {
        let c = config("preset = \"stoc\"\n");
        let (a, name) = run(LabelerKind::Scaled, &c, 300);
        assert_eq!(name, "stoc");
        let (b, _) = run(LabelerKind::Scaled, &c, 300);
        assert_eq!(a, b, "the same seed and pairs give the same answers");
        let mut other = c.clone();
        other.seed += 1;
        let (d, _) = run(LabelerKind::Scaled, &other, 300);
        assert_ne!(a, d, "another seed draws otherwise");
    }

    #[test]
    fn the_scaled_rule_answers_and_is_recorded_with_the_teacher() {
        let c = RunConfig::parse("[labeler]\nscaled_rule = \"margin\"\n", "test").unwrap();
        let (got, name) = run(LabelerKind::Scaled, &c, 200);
        assert_eq!(name, "perfect;rule=margin");
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut reference =
            crate::scaled::ScaledOracle::with_rule(crate::scaled::Rule::Margin, []).unwrap();
        for v in &got {
            let (l, r) = (segment(&mut rng, 0), segment(&mut rng, 1));
            let want = reference.label(l.true_return, r.true_return).unwrap();
            assert!(matches!(v, Verdict::Label(a) if a.z.to_bits() == want.to_bits()));
        }
        let c = RunConfig::parse(
            "[labeler]\nscaled_rule = \"bradley-terry\"\nscaled_tau = 0.2\n[labeler.teacher]\npreset = \"mistake\"\n",
            "test",
        )
        .unwrap();
        let (_, name) = run(LabelerKind::Scaled, &c, 10);
        assert_eq!(name, "mistake;rule=bradley-terry,tau=0.2");
        // Kind oracle answers hard whatever the rule, and records the teacher alone.
        let (got, name) = run(LabelerKind::Oracle, &c, 50);
        assert_eq!(name, "mistake");
        assert!(
            got.iter()
                .all(|v| matches!(v, Verdict::Label(a) if [0.0, 0.5, 1.0].contains(&a.z)))
        );
    }

    #[test]
    fn an_objective_teacher_answers_as_its_rule_and_says_so() {
        // The pool's returns are already the objective's (ports.rs): each kind, perfect or weak,
        // answers exactly as without the objective, under a name that records it.
        for (teacher, kind, want) in [
            ("", LabelerKind::Oracle, "perfect;objective=backflip"),
            ("", LabelerKind::Scaled, "perfect;objective=backflip"),
            (
                "preset = \"mistake\"\n",
                LabelerKind::Scaled,
                "mistake;objective=backflip",
            ),
        ] {
            let plain = config(teacher);
            let with = config(&format!("{teacher}objective = \"backflip\"\n"));
            // 230 pairs: a folder of its own (`run`'s is per kind and count).
            let (a, name_a) = run(kind, &plain, 230);
            let (b, name_b) = run(kind, &with, 230);
            assert_eq!(a, b, "{want}");
            assert_eq!(name_b, want);
            assert_eq!(name_a, objective_record(&name_a, None));
        }
        // A person answers from what they see: no objective with kind human.
        let e = RunConfig::parse(
            "[labeler]\nkind = \"human\"\n[labeler.teacher]\nobjective = \"jump\"\n",
            "test",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("labeler.teacher.objective") && e.contains("synthetic"),
            "{e}"
        );
        let e = RunConfig::parse(
            "env = \"swimmer\"\n[labeler.teacher]\nobjective = \"backflip\"\n",
            "test",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("not defined for swimmer"), "{e}");
    }

    #[test]
    fn skipped_pairs_use_up_no_budget() {
        // Clip returns lie in [-4, 8); a threshold of 2 skips about a quarter of the pairs.
        let c = config("skip_threshold = 2.0\n");
        let (got, name) = run(LabelerKind::Oracle, &c, 2000);
        assert_eq!(name, "custom:skip_threshold=2");
        let skipped = got.iter().filter(|v| **v == Verdict::Skip).count();
        let labels = got
            .iter()
            .filter(|v| matches!(v, Verdict::Label(_)))
            .count();
        assert_eq!(skipped + labels, 2000);
        assert!((200..1000).contains(&skipped), "{skipped}");
    }

    #[test]
    fn kind_and_options_that_do_not_fit_are_misconfigurations() {
        let c = config("preset = \"noisy-slider\"\n");
        let dir = tmp("misfit");
        let outbox = Outbox::open(&dir.0.join("outbox.sqlite")).unwrap();
        let e = build(LabelerKind::Oracle, &c, &dir.0, &outbox)
            .err()
            .unwrap();
        assert!(crate::error::is_misconfigured(&e), "{e:#}");
        assert!(format!("{e:#}").contains("use kind scaled"), "{e:#}");
    }
}
