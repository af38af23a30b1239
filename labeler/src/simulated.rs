//! Synthetic teachers that err like people (B-Pref's simulated teachers, `rlhps_shared::teacher`)
//! for the `oracle` and `scaled` kinds. Built only when some `[labeler.teacher]` option is on;
//! with every option off the labeler answers with the untouched [`OracleTeacher`] and
//! [`ScaledOracle`].
//!
//! Each answer follows B-Pref's `RewardModel.get_label` in order, on the clips' true returns
//! `R_left`, `R_right` and true per-step rewards `r_1 .. r_H`:
//!
//! 1. **skip**: both returns below the skip threshold: no label ([`Verdict::Skip`], the budget
//!    is not used up; B-Pref drops the query);
//! 2. **equal**: `|R_left - R_right|` below the equal threshold: `z = 0.5` (B-Pref's label -1,
//!    which overrides the steps below), and nothing else applies;
//! 3. **myopic**: the returns the teacher perceives, `R' = sum_t gamma^(H - t) r_t` (B-Pref
//!    multiplies step `t` by gamma once per later step), else the true returns;
//! 4. **winner**: with `beta`, left wins with probability `sigmoid(beta (R'_left - R'_right))`
//!    (Bradley-Terry; B-Pref's softmax of `beta R'`); without, the larger `R'` wins and near-equal
//!    ones tie (the oracle's tie rule);
//! 5. `oracle`: `z` = 1, 0 or 0.5 for the winner; `scaled`: Algorithm 1 scales the winner's
//!    **true** return on the percentiles of every true return labelled so far (its history is
//!    the outbox's, so a restarted labeler goes on with the same scale; myopia and Boltzmann only
//!    choose the winner); under the `margin` and `bradley-terry` rules (`scaled.rs`) the
//!    strength is the true returns' `|R_left - R_right|` on the spread, on the winner's side;
//! 6. **mistake**: with probability `mistake`, `z -> 1 - z` (B-Pref flips the label);
//! 7. `scaled` only: **z_noise** adds `N(0, z_noise^2)` to `z`, clamped to `[0, 1]`, and
//!    **z_step** rounds `z` to the nearest multiple of the step.
//!
//! Thresholds given as fractions are taken of the mean true return of the pool's clips
//! ([`Context::reference_return`]); one at or below zero is off for the pair, as in B-Pref.
//!
//! Randomness: every answer draws, in this order, a uniform for the winner, a uniform for the
//! mistake and a standard normal for `z_noise`, whether or not the option is on, from a ChaCha8
//! stream keyed by the run's seed, the label's index (labels made so far in the run, every
//! labeler generation counted) and the number of answers already given at that index (pairs
//! skipped, and the estimator's look at its base): the same seed and the same pairs give the same
//! answers, across restarts, and switching one option on does not change the others' draws.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use rlhps_shared::reward_net::sigmoid;
use rlhps_shared::teacher::{TeacherModel, Threshold};
use rlhps_shared::wire::LabelerKind;

#[cfg(doc)]
use crate::oracle::OracleTeacher;
use crate::oracle::{LabelError, Winner, winner};
use crate::scaled::{Rule, ScaledOracle};
use crate::teacher::{Answer, Context, Pair, Teacher, Verdict};

/// Salt of the teachers' random streams (other users of the run's seed draw other streams).
const STREAM_SALT: u64 = u64::from_le_bytes(*b"teachers");

/// The random numbers one answer may use, drawn up front in a fixed order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draws {
    /// Uniform in [0, 1): left wins when below P(left) (with `beta`).
    pub choice: f64,
    /// Uniform in [0, 1): the answer flips when below `mistake`.
    pub mistake: f64,
    /// Standard normal: `z += z_noise * normal` (scaled).
    pub normal: f64,
}

impl Draws {
    /// The draws of the answer `attempt` at label index `label_index` of a run seeded `seed`.
    pub fn keyed(seed: u64, label_index: u64, attempt: u64) -> Draws {
        let mut key = [0u8; 32];
        for (chunk, word) in key
            .chunks_exact_mut(8)
            .zip([seed, label_index, attempt, STREAM_SALT])
        {
            chunk.copy_from_slice(&word.to_le_bytes());
        }
        let mut rng = ChaCha8Rng::from_seed(key);
        Draws {
            choice: rng.random(),
            mistake: rng.random(),
            normal: rng.sample(StandardNormal),
        }
    }
}

/// A myopic teacher's return of a clip: `sum_{t=1..H} gamma^(H - t) r_t` (the last step counts
/// fully, the first `gamma^(H-1)`).
pub fn myopic_return(rewards: &[f32], gamma: f64) -> f64 {
    rewards
        .iter()
        .fold(0.0, |acc, &r| acc * gamma + f64::from(r))
}

/// What a clip gives the teacher: its true return and its per-step true rewards.
#[derive(Debug, Clone, Copy)]
pub struct ClipReturns<'a> {
    /// Sum of the true rewards, as the agent computed it.
    pub true_return: f64,
    /// `[len]` true per-step rewards.
    pub rewards: &'a [f32],
}

impl<'a> ClipReturns<'a> {
    /// A pool segment's.
    pub fn of(s: &'a crate::teacher::PoolSegment) -> Self {
        Self {
            true_return: s.true_return,
            rewards: &s.true_rewards,
        }
    }
}

/// The kind the simulated teacher answers as.
#[derive(Debug, Clone)]
enum Base {
    Oracle,
    Scaled(ScaledOracle),
}

/// A synthetic teacher with B-Pref's errors, answering as `oracle` or `scaled`.
#[derive(Debug, Clone)]
pub struct SimulatedTeacher {
    model: TeacherModel,
    name: String,
    seed: u64,
    base: Base,
    /// `(label index, answers given at it)` of the last answer.
    last: Option<(u64, u64)>,
    /// Pairs declined (skip threshold) since the process started.
    skipped: u64,
}

impl SimulatedTeacher {
    /// A teacher of `kind` (oracle or scaled) erring as `model`, recording `name`, with the run's
    /// `seed`; `history` is every true return labelled so far (the scaled oracle's `R`) and
    /// `rule` the scaled oracle's rule (unused by kind oracle).
    pub fn new(
        kind: LabelerKind,
        model: TeacherModel,
        name: String,
        seed: u64,
        history: Vec<f64>,
        rule: Rule,
    ) -> anyhow::Result<Self> {
        model
            .check_kind(kind)
            .map_err(|fix| anyhow::anyhow!("kind {}: {fix}", kind.name()))?;
        let base = match kind {
            LabelerKind::Oracle => Base::Oracle,
            LabelerKind::Scaled => Base::Scaled(ScaledOracle::with_rule(rule, history)?),
            other => anyhow::bail!(
                "a simulated teacher answers as oracle or scaled, not {}",
                other.name()
            ),
        };
        Ok(Self {
            model,
            name,
            seed,
            base,
            last: None,
            skipped: 0,
        })
    }

    /// The attempt number of the next answer at `label_index`.
    fn attempt(&mut self, label_index: u64) -> u64 {
        let attempt = match self.last {
            Some((i, n)) if i == label_index => n + 1,
            _ => 0,
        };
        self.last = Some((label_index, attempt));
        attempt
    }

    /// The answer to `(left, right)`: `None` to skip, else `z`, with the pool's mean clip return
    /// `reference` and the random numbers `draws` (module docs for the steps).
    ///
    /// Errors with [`LabelError::NonFiniteReturn`] when a return is NaN or infinite (nothing is
    /// recorded).
    pub fn judge(
        &mut self,
        left: ClipReturns<'_>,
        right: ClipReturns<'_>,
        reference: f64,
        draws: Draws,
    ) -> Result<Option<f64>, LabelError> {
        let m = self.model;
        let (l, r) = (left.true_return, right.true_return);
        winner(l, r)?;
        // 1. Skip: both below the threshold (B-Pref: the larger is not above it).
        if let Some(t) = m.skip {
            let th = t.value(reference);
            let on = matches!(t, Threshold::Return(_)) || th > 0.0;
            if on && l < th && r < th {
                self.skipped += 1;
                return Ok(None);
            }
        }
        // 2. Equal: closer than the threshold.
        if let Some(t) = m.equal {
            let th = t.value(reference);
            if th > 0.0 && (l - r).abs() < th {
                if let Base::Scaled(s) = &mut self.base {
                    s.record(l, r)?;
                }
                return Ok(Some(0.5));
            }
        }
        // 3. What the teacher perceives.
        let (pl, pr) = match m.gamma {
            Some(g) => (
                myopic_return(left.rewards, g),
                myopic_return(right.rewards, g),
            ),
            None => (l, r),
        };
        // 4. Who wins.
        let win = match m.beta {
            None => winner(pl, pr)?,
            Some(beta) => {
                if draws.choice < sigmoid(beta * (pl - pr)) {
                    Winner::Left
                } else {
                    Winner::Right
                }
            }
        };
        // 5. The kind's answer for that winner.
        let mut z = match &mut self.base {
            Base::Oracle => match win {
                Winner::Left => 1.0,
                Winner::Right => 0.0,
                Winner::Equal => 0.5,
            },
            Base::Scaled(s) => s.label_winner(l, r, win)?,
        };
        // 6. A mistake.
        if draws.mistake < m.mistake {
            z = 1.0 - z;
        }
        // 7. The slider.
        if m.z_noise > 0.0 {
            z = (z + m.z_noise * draws.normal).clamp(0.0, 1.0);
        }
        if let Some(step) = m.z_step {
            let levels = (1.0 / step).round();
            z = ((z * levels).round() / levels).clamp(0.0, 1.0);
        }
        Ok(Some(z))
    }
}

impl Teacher for SimulatedTeacher {
    fn kind(&self) -> LabelerKind {
        match self.base {
            Base::Oracle => LabelerKind::Oracle,
            Base::Scaled(_) => LabelerKind::Scaled,
        }
    }

    fn teacher_name(&self) -> &str {
        &self.name
    }

    fn answer(&mut self, pair: Pair<'_>, ctx: &Context<'_>) -> anyhow::Result<Verdict> {
        let attempt = self.attempt(ctx.labels_made);
        let draws = Draws::keyed(self.seed, ctx.labels_made, attempt);
        let kind = self.kind();
        Ok(
            match self.judge(
                ClipReturns::of(pair.left),
                ClipReturns::of(pair.right),
                ctx.reference_return,
                draws,
            )? {
                None => Verdict::Skip,
                Some(z) => Verdict::Label(Answer {
                    z,
                    kind,
                    base_z: None,
                }),
            },
        )
    }

    fn figures(&self, _known: crate::status::LoopFigures) -> crate::status::TeacherFigures {
        crate::status::TeacherFigures {
            teacher_skipped: Some(self.skipped),
            page: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::oracle::oracle_label;
    use rlhps_shared::teacher::{TeacherConfig, TeacherPreset};

    const N: usize = 10_000;

    /// `n` pairs of generated clips: 5 steps each, rewards in [-1, 2).
    fn clips(n: usize, seed: u64) -> Vec<(Vec<f32>, Vec<f32>)> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let mut clip = || (0..5).map(|_| rng.random_range(-1.0..2.0)).collect();
                (clip(), clip())
            })
            .collect()
    }

    fn ret(r: &[f32]) -> f64 {
        r.iter().map(|&x| f64::from(x)).sum()
    }

    fn cr(r: &[f32]) -> ClipReturns<'_> {
        ClipReturns {
            true_return: ret(r),
            rewards: r,
        }
    }

    fn teacher(kind: LabelerKind, model: TeacherModel) -> SimulatedTeacher {
        SimulatedTeacher::new(
            kind,
            model,
            model.name(None),
            7,
            Vec::new(),
            Rule::Algorithm1,
        )
        .unwrap()
    }

    /// Answers of `t` to every pair, the draws keyed by the pair's index.
    fn answers(t: &mut SimulatedTeacher, pairs: &[(Vec<f32>, Vec<f32>)]) -> Vec<Option<f64>> {
        pairs
            .iter()
            .enumerate()
            .map(|(i, (l, r))| {
                t.judge(cr(l), cr(r), 3.0, Draws::keyed(7, i as u64, 0))
                    .unwrap()
            })
            .collect()
    }

    /// `|count - n p| <= 4.5 sd` of a binomial(n, p).
    fn within_binomial(count: usize, n: usize, p: f64) -> bool {
        let sd = (n as f64 * p * (1.0 - p)).sqrt();
        (count as f64 - n as f64 * p).abs() <= 4.5 * sd.max(0.5)
    }

    #[test]
    fn every_option_off_is_the_perfect_oracle_and_scaled_bit_for_bit() {
        let pairs = clips(N, 1);
        let mut o = teacher(LabelerKind::Oracle, TeacherModel::default());
        let mut s = teacher(LabelerKind::Scaled, TeacherModel::default());
        let mut reference = ScaledOracle::new();
        for (i, (l, r)) in pairs.iter().enumerate() {
            let d = Draws::keyed(7, i as u64, 0);
            let want = oracle_label(ret(l), ret(r)).unwrap();
            let got = o.judge(cr(l), cr(r), 3.0, d).unwrap().unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "oracle pair {i}");
            let want = reference.label(ret(l), ret(r)).unwrap();
            let got = s.judge(cr(l), cr(r), 3.0, d).unwrap().unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "scaled pair {i}");
        }
    }

    #[test]
    fn mistake_flips_a_fifth_of_the_answers() {
        let pairs = clips(N, 2);
        let model = TeacherModel {
            mistake: 0.2,
            ..Default::default()
        };
        for kind in [LabelerKind::Oracle, LabelerKind::Scaled] {
            let perfect = answers(&mut teacher(kind, TeacherModel::default()), &pairs);
            let noisy = answers(&mut teacher(kind, model), &pairs);
            // A flip of 0.5 is 0.5: count the answers where a flip shows.
            let (mut shown, mut flipped) = (0, 0);
            for (p, n) in perfect.iter().zip(&noisy) {
                let (p, n) = (p.unwrap(), n.unwrap());
                if p == 0.5 {
                    assert_eq!(n, 0.5);
                    continue;
                }
                shown += 1;
                if p != n {
                    assert_eq!(n, 1.0 - p, "a mistake is z -> 1 - z");
                    flipped += 1;
                }
            }
            assert!(shown > N * 9 / 10, "{kind:?}: {shown}");
            assert!(
                within_binomial(flipped, shown, 0.2),
                "{kind:?}: {flipped} of {shown}"
            );
        }
    }

    #[test]
    fn mistake_flips_the_new_rules_answers_too() {
        // Under margin and bradley-terry, a mistake is z -> 1 - z of the rule's own answer, with
        // the same draws as under Algorithm 1.
        let pairs = clips(2000, 6);
        let model = TeacherModel {
            mistake: 0.2,
            ..Default::default()
        };
        for rule in [Rule::Margin, Rule::BradleyTerry { tau: 0.1 }] {
            let make = |m: TeacherModel| {
                SimulatedTeacher::new(LabelerKind::Scaled, m, "x".into(), 7, Vec::new(), rule)
                    .unwrap()
            };
            let perfect = answers(&mut make(TeacherModel::default()), &pairs);
            let noisy = answers(&mut make(model), &pairs);
            let mut reference = ScaledOracle::with_rule(rule, []).unwrap();
            for (i, ((p, n), (l, r))) in perfect.iter().zip(&noisy).zip(&pairs).enumerate() {
                let (p, n) = (p.unwrap(), n.unwrap());
                assert_eq!(
                    p.to_bits(),
                    reference.label(ret(l), ret(r)).unwrap().to_bits()
                );
                let flipped = Draws::keyed(7, i as u64, 0).mistake < 0.2;
                assert_eq!(n, if flipped { 1.0 - p } else { p }, "{rule:?} pair {i}");
            }
        }
    }

    #[test]
    fn beta_one_answers_with_sigmoid_probabilities() {
        // Fixed return differences d: left must win with probability sigmoid(d).
        let model = TeacherModel {
            beta: Some(1.0),
            ..Default::default()
        };
        let mut t = teacher(LabelerKind::Oracle, model);
        for d in [-3.0f32, -1.0, 0.0, 0.5, 2.0] {
            let (l, r) = ([d], [0.0f32]);
            let left_wins = (0..N)
                .filter(|&i| {
                    t.judge(cr(&l), cr(&r), 0.0, Draws::keyed(3, i as u64, 0))
                        .unwrap()
                        == Some(1.0)
                })
                .count();
            let p = sigmoid(f64::from(d));
            assert!(
                within_binomial(left_wins, N, p),
                "d {d}: {left_wins} vs p {p}"
            );
        }
        // A huge beta is the perfect oracle.
        let mut sharp = teacher(
            LabelerKind::Oracle,
            TeacherModel {
                beta: Some(1e9),
                ..Default::default()
            },
        );
        let pairs = clips(500, 3);
        let perfect = answers(
            &mut teacher(LabelerKind::Oracle, TeacherModel::default()),
            &pairs,
        );
        assert_eq!(answers(&mut sharp, &pairs), perfect);
    }

    #[test]
    fn scaled_scales_the_drawn_winner() {
        // beta so small that the winner is a coin flip: about half the scaled answers land on
        // the side of the clip with the smaller return.
        let pairs = clips(N, 4);
        let mut t = teacher(
            LabelerKind::Scaled,
            TeacherModel {
                beta: Some(1e-9),
                ..Default::default()
            },
        );
        let got = answers(&mut t, &pairs);
        let mut against = 0;
        for (i, ((l, r), z)) in pairs.iter().zip(&got).enumerate() {
            let z = z.unwrap();
            assert!((0.0..=1.0).contains(&z));
            let drawn_left = Draws::keyed(7, i as u64, 0).choice < 0.5;
            // z is on the drawn winner's side (or 0.5 when its return is below R_min).
            assert!(z == 0.5 || (z > 0.5) == drawn_left, "pair {i}: z {z}");
            if drawn_left != (ret(l) > ret(r)) {
                against += 1;
            }
        }
        assert!(within_binomial(against, N, 0.5), "{against}");
    }

    #[test]
    fn skip_below_the_threshold_and_never_a_label() {
        let model = TeacherModel {
            skip: Some(Threshold::Return(1.0)),
            ..Default::default()
        };
        let mut t = teacher(LabelerKind::Scaled, model);
        let d = Draws::keyed(0, 0, 0);
        let (lo, mid, hi) = ([0.5f32], [0.99f32], [1.5f32]);
        assert_eq!(t.judge(cr(&lo), cr(&mid), 0.0, d), Ok(None));
        assert!(t.judge(cr(&lo), cr(&hi), 0.0, d).unwrap().is_some());
        assert!(t.judge(cr(&hi), cr(&lo), 0.0, d).unwrap().is_some());
        // Skipped pairs are not in the scaled history; the status counts them.
        assert!(matches!(&t.base, Base::Scaled(s) if s.len() == 4));
        let figures = t.figures(crate::status::LoopFigures::default());
        assert_eq!(figures.teacher_skipped, Some(1));
        // As a fraction of the reference: 0.1 x 20 = 2; a reference <= 0 switches it off.
        let mut f = teacher(
            LabelerKind::Oracle,
            TeacherModel {
                skip: Some(Threshold::Fraction(0.1)),
                ..Default::default()
            },
        );
        assert_eq!(f.judge(cr(&hi), cr(&lo), 20.0, d), Ok(None));
        assert_eq!(f.judge(cr(&hi), cr(&lo), -20.0, d), Ok(Some(1.0)));
        assert_eq!(f.judge(cr(&hi), cr(&lo), f64::NAN, d), Ok(Some(1.0)));
    }

    #[test]
    fn equal_below_the_threshold_is_half() {
        let model = TeacherModel {
            equal: Some(Threshold::Fraction(0.1)),
            mistake: 1.0,
            ..Default::default()
        };
        for kind in [LabelerKind::Oracle, LabelerKind::Scaled] {
            let mut t = teacher(kind, model);
            let d = Draws::keyed(0, 0, 0);
            // Threshold 0.1 x 10 = 1: returns 1.5 and 0.6 are closer (equal, no mistake after);
            // 2.0 and 0.5 are not (then the certain mistake flips the answer).
            assert_eq!(t.judge(cr(&[1.5]), cr(&[0.6]), 10.0, d), Ok(Some(0.5)));
            assert_eq!(t.judge(cr(&[2.0]), cr(&[0.5]), 10.0, d), Ok(Some(0.0)));
        }
    }

    #[test]
    fn myopic_weights_later_steps() {
        // gamma^(H - t): [1, 0, 0] -> 0.81, [0, 0, 1] -> 1.
        assert!((myopic_return(&[1.0, 0.0, 0.0], 0.9) - 0.81).abs() < 1e-12);
        assert_eq!(myopic_return(&[0.0, 0.0, 1.0], 0.9), 1.0);
        assert!((myopic_return(&[1.0, 2.0, 3.0], 0.5) - (0.25 + 1.0 + 3.0)).abs() < 1e-12);
        // Early reward 1.2 against late reward 1.0: the perfect teacher prefers the early clip
        // (larger sum), the myopic one the late clip.
        let early = [1.2f32, 0.0, 0.0];
        let late = [0.0f32, 0.0, 1.0];
        let d = Draws::keyed(0, 0, 0);
        let mut perfect = teacher(LabelerKind::Oracle, TeacherModel::default());
        let mut myopic = teacher(LabelerKind::Oracle, TeacherPreset::Myopic.model());
        assert_eq!(perfect.judge(cr(&early), cr(&late), 0.0, d), Ok(Some(1.0)));
        assert_eq!(myopic.judge(cr(&early), cr(&late), 0.0, d), Ok(Some(0.0)));
    }

    #[test]
    fn z_step_rounds_and_z_noise_stays_in_the_unit_interval() {
        let pairs = clips(N, 5);
        let step = TeacherModel {
            z_step: Some(0.1),
            ..Default::default()
        };
        let exact = answers(
            &mut teacher(LabelerKind::Scaled, TeacherModel::default()),
            &pairs,
        );
        let stepped = answers(&mut teacher(LabelerKind::Scaled, step), &pairs);
        for (e, s) in exact.iter().zip(&stepped) {
            let (e, s) = (e.unwrap(), s.unwrap());
            assert!((e - s).abs() <= 0.05 + 1e-12, "{e} -> {s}");
            assert_eq!(s, (s * 10.0).round() / 10.0, "{s} is on the grid");
        }
        let noisy = TeacherModel {
            z_noise: 0.3,
            ..Default::default()
        };
        let got = answers(&mut teacher(LabelerKind::Scaled, noisy), &pairs);
        let mut clamped = 0;
        for (i, (e, g)) in exact.iter().zip(&got).enumerate() {
            let (e, g) = (e.unwrap(), g.unwrap());
            assert!((0.0..=1.0).contains(&g), "{g}");
            // z + 0.3 N(0, 1) with this answer's normal draw, clamped.
            let want = e + 0.3 * Draws::keyed(7, i as u64, 0).normal;
            assert!(
                (g - want.clamp(0.0, 1.0)).abs() < 1e-12,
                "pair {i}: {e} -> {g}"
            );
            clamped += usize::from(g == 0.0 || g == 1.0);
        }
        assert!(clamped > 0 && clamped < N, "{clamped}");
    }

    #[test]
    fn draws_are_deterministic_given_seed_index_and_attempt() {
        assert_eq!(Draws::keyed(1, 2, 3), Draws::keyed(1, 2, 3));
        assert_ne!(Draws::keyed(1, 2, 3), Draws::keyed(1, 2, 4));
        assert_ne!(Draws::keyed(1, 2, 3), Draws::keyed(1, 3, 3));
        assert_ne!(Draws::keyed(1, 2, 3), Draws::keyed(2, 2, 3));
        let d = Draws::keyed(9, 0, 0);
        assert!((0.0..1.0).contains(&d.choice) && (0.0..1.0).contains(&d.mistake));
        let mut t = teacher(LabelerKind::Oracle, TeacherModel::default());
        assert_eq!((t.attempt(5), t.attempt(5), t.attempt(6)), (0, 1, 0));
    }

    #[test]
    fn oracle_refuses_z_options() {
        let model = TeacherConfig {
            preset: Some(TeacherPreset::NoisySlider),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let e = SimulatedTeacher::new(
            LabelerKind::Oracle,
            model,
            "x".into(),
            0,
            Vec::new(),
            Rule::Algorithm1,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("use kind scaled"), "{e}");
    }

    #[test]
    fn non_finite_returns_are_errors() {
        let mut t = teacher(LabelerKind::Scaled, TeacherPreset::Stoc.model());
        let bad = ClipReturns {
            true_return: f64::NAN,
            rewards: &[],
        };
        assert!(
            t.judge(bad, cr(&[1.0]), 0.0, Draws::keyed(0, 0, 0))
                .is_err()
        );
        assert!(matches!(&t.base, Base::Scaled(s) if s.is_empty()));
    }
}
