//! `[labeler.teacher]`: synthetic teachers that err like people, after B-Pref's simulated
//! teachers (Lee, Smith, Abbeel, *B-Pref: Benchmarking Preference-Based RL*, 2021;
//! `rll-research/BPref`, `reward_model.py`, `RewardModel.get_label`). Every option is off by
//! default, and a teacher with every option off answers exactly as the perfect `oracle` and
//! `scaled` kinds do.
//!
//! [`TeacherConfig`] is what the config file and the `rlhps-labeler --teacher-*` flags give;
//! [`TeacherConfig::resolve`] checks it and turns it into a [`TeacherModel`] (a preset's values
//! with the explicit options over them), whose [`TeacherModel::name`] every label records
//! (`perfect`, `stoc`, `custom:beta=1,mistake=0.2`).
//!
//! The presets carry B-Pref's values (its `scripts/*/*/<teacher>/run_*.sh` and
//! `reward_model.py`):
//!
//! | preset | option | B-Pref |
//! |---|---|---|
//! | `stoc` | `beta = 1` | `teacher_beta=1` (B-Pref's scripts call it `noisy`) |
//! | `mistake` | `mistake = 0.1` | `teacher_eps_mistake=0.1` |
//! | `skip` | `skip_fraction = 0.1` | `teacher_eps_skip=0.1` |
//! | `equal` | `equal_fraction = 0.1` | `teacher_eps_equal=0.1` |
//! | `myopic` | `gamma = 0.9` | `teacher_gamma=0.9` |
//! | `noisy-slider` | `z_noise = 0.1, z_step = 0.1` | none (scaled answers only) |
//!
//! The thresholds of `skip` and `equal` as fractions: B-Pref multiplies its `eps_skip` /
//! `eps_equal` by a margin, the mean true return of the agent's last 10 training episodes times
//! `segment / max_episode_steps` (`train_PEBBLE.py`, `on_policy_with_reward_algorithm.py`),
//! i.e. the return of a clip-long stretch of a recent episode. Here the reference is the mean
//! true return of the clips in the labeler's pool when the pair is asked (the most recent
//! `pool_size` segments: 200 x 50 steps by default, about B-Pref's last 10 Hopper episodes), so
//! the same fraction carries across robots. As in B-Pref, a threshold that comes out at or below
//! zero (a robot whose clips lose reward, e.g. HalfCheetah early on) switches that behaviour off
//! for the pair.
//!
//! Other differences from B-Pref, on purpose: its PEBBLE loop (`train_PEBBLE.py`, the updates
//! after the first) multiplies the margin by `eps` before `set_teacher_thres_*` multiplies by it
//! again, so its thresholds there are `eps^2 x margin` (its PrefPPO and the first PEBBLE update
//! use `eps x margin`, as here); it skips when the larger return is not above the threshold (`<=`,
//! here both strictly below); it flips with `rand <= eps` (here `<`, so `mistake = 0` never
//! flips); its perfect teacher gives a tie to the first clip (here 0.5, the oracle's tie rule);
//! its answers are hard labels, where `scaled` answers Algorithm 1's `z` for the drawn winner.

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::kind::LabelerKind;

/// The teacher every label of a synthetic kind that never errs records (`perfect`).
pub const PERFECT: &str = "perfect";

/// Bytes of the wire's `PreferenceHeader::teacher`: the longest teacher name a label can record.
pub const TEACHER_LEN: usize = 96;

/// A named set of teacher options (B-Pref's simulated teachers, plus a slider for `scaled`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TeacherPreset {
    /// Boltzmann-rational (B-Pref's "stoc"): `beta = 1`.
    Stoc,
    /// Flips one answer in ten: `mistake = 0.1`.
    Mistake,
    /// Skips pairs whose clips both return less than 0.1 x the reference: `skip_fraction = 0.1`.
    Skip,
    /// Answers 0.5 when the returns differ by less than 0.1 x the reference:
    /// `equal_fraction = 0.1`.
    Equal,
    /// Weighs the clip's later steps more: `gamma = 0.9`.
    Myopic,
    /// A person's hand on the slider (`scaled` only): `z_noise = 0.1`, `z_step = 0.1`.
    NoisySlider,
}

impl TeacherPreset {
    /// Every preset.
    pub const ALL: [TeacherPreset; 6] = [
        TeacherPreset::Stoc,
        TeacherPreset::Mistake,
        TeacherPreset::Skip,
        TeacherPreset::Equal,
        TeacherPreset::Myopic,
        TeacherPreset::NoisySlider,
    ];

    /// The name in the config, on the command line and in the label records.
    pub const fn name(self) -> &'static str {
        match self {
            TeacherPreset::Stoc => "stoc",
            TeacherPreset::Mistake => "mistake",
            TeacherPreset::Skip => "skip",
            TeacherPreset::Equal => "equal",
            TeacherPreset::Myopic => "myopic",
            TeacherPreset::NoisySlider => "noisy-slider",
        }
    }

    /// The preset of `name`.
    pub fn from_name(name: &str) -> Option<TeacherPreset> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The preset's options.
    pub fn model(self) -> TeacherModel {
        let off = TeacherModel::default();
        match self {
            TeacherPreset::Stoc => TeacherModel {
                beta: Some(1.0),
                ..off
            },
            TeacherPreset::Mistake => TeacherModel {
                mistake: 0.1,
                ..off
            },
            TeacherPreset::Skip => TeacherModel {
                skip: Some(Threshold::Fraction(0.1)),
                ..off
            },
            TeacherPreset::Equal => TeacherModel {
                equal: Some(Threshold::Fraction(0.1)),
                ..off
            },
            TeacherPreset::Myopic => TeacherModel {
                gamma: Some(0.9),
                ..off
            },
            // A person's slider answer: the hand lands about 0.1 (one tenth of the scale, 1 SD)
            // from where they meant, and they settle on round positions, 11 of them (0, 0.1, ...,
            // 1, a 0-10 rating) although the page's slider has steps of 0.01.
            TeacherPreset::NoisySlider => TeacherModel {
                z_noise: 0.1,
                z_step: Some(0.1),
                ..off
            },
        }
    }
}

/// `[labeler.teacher]`: how a synthetic teacher (`oracle`, `scaled`, and the estimator's
/// synthetic base) errs. Every option is off when absent.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// A named set of options (stoc, mistake, skip, equal, myopic, noisy-slider); the options
    /// below override its values.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub preset: Option<TeacherPreset>,
    /// Boltzmann rationality: P(left) = sigmoid(beta (R_left - R_right)), > 0; absent or inf:
    /// perfectly rational.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub beta: Option<f64>,
    /// Myopia: a clip's return as sum_t gamma^(H - t) r_t, in (0, 1]; absent or 1: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// Probability that an answer is flipped (z -> 1 - z), in [0, 1].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mistake: Option<f64>,
    /// Skip a pair whose two true returns are both below this return (no label, no budget).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skip_threshold: Option<f64>,
    /// The skip threshold as a fraction of the mean true return of the pool's clips, >= 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skip_fraction: Option<f64>,
    /// Answer 0.5 when the true returns differ by less than this, >= 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub equal_threshold: Option<f64>,
    /// The equal threshold as a fraction of the mean true return of the pool's clips, >= 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub equal_fraction: Option<f64>,
    /// `scaled` only: Gaussian SD added to z (then clamped to [0, 1]), >= 0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub z_noise: Option<f64>,
    /// `scaled` only: z rounded to this resolution (a slider's), in (0, 1], dividing 1.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub z_step: Option<f64>,
    /// Answer from this objective's clip returns instead of the environment's reward (backward,
    /// backflip, jump; `rlhps_run::objective`); the labels record it (`perfect;objective=jump`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objective: Option<crate::objective::Objective>,
}

/// A threshold on clip returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Threshold {
    /// A return, as given.
    Return(f64),
    /// This fraction of the reference return (the mean true return of the pool's clips).
    Fraction(f64),
}

impl Threshold {
    /// The threshold for a pair asked when the reference return is `reference`.
    pub fn value(self, reference: f64) -> f64 {
        match self {
            Threshold::Return(t) => t,
            Threshold::Fraction(f) => f * reference,
        }
    }
}

/// The resolved teacher: what each answer goes through. `TeacherModel::default()` is the perfect
/// teacher.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TeacherModel {
    /// Boltzmann rationality (None: perfectly rational).
    pub beta: Option<f64>,
    /// Myopia (None: gamma = 1).
    pub gamma: Option<f64>,
    /// Probability of a flipped answer.
    pub mistake: f64,
    /// Pairs whose returns are both below it are skipped.
    pub skip: Option<Threshold>,
    /// Returns closer than it are answered 0.5.
    pub equal: Option<Threshold>,
    /// Gaussian SD on a scaled z.
    pub z_noise: f64,
    /// A scaled z's resolution.
    pub z_step: Option<f64>,
}

/// Shortest text that reads back as `x`.
fn num(x: f64) -> String {
    format!("{x}")
}

impl TeacherModel {
    /// Whether every option is off (the perfect teacher of the `oracle` and `scaled` kinds).
    pub fn is_perfect(&self) -> bool {
        *self == TeacherModel::default()
    }

    /// Whether the model sets an option that only a scaled answer has (`z_noise`, `z_step`).
    pub fn shapes_z(&self) -> bool {
        self.z_noise > 0.0 || self.z_step.is_some()
    }

    /// The name every label of this teacher records: `perfect`, a preset's name when the options
    /// are exactly the preset's, else `custom:` and the options that are on, in a fixed order,
    /// e.g. `custom:beta=1,mistake=0.2`.
    pub fn name(&self, preset: Option<TeacherPreset>) -> String {
        if self.is_perfect() {
            return PERFECT.into();
        }
        if let Some(p) = preset
            && p.model() == *self
        {
            return p.name().into();
        }
        if let Some(p) = TeacherPreset::ALL.into_iter().find(|p| p.model() == *self) {
            return p.name().into();
        }
        let mut parts = Vec::new();
        if let Some(b) = self.beta {
            parts.push(format!("beta={}", num(b)));
        }
        if let Some(g) = self.gamma {
            parts.push(format!("gamma={}", num(g)));
        }
        if self.mistake > 0.0 {
            parts.push(format!("mistake={}", num(self.mistake)));
        }
        for (key, t) in [("skip", self.skip), ("equal", self.equal)] {
            match t {
                Some(Threshold::Return(v)) => parts.push(format!("{key}_threshold={}", num(v))),
                Some(Threshold::Fraction(f)) => parts.push(format!("{key}_fraction={}", num(f))),
                None => {}
            }
        }
        if self.z_noise > 0.0 {
            parts.push(format!("z_noise={}", num(self.z_noise)));
        }
        if let Some(s) = self.z_step {
            parts.push(format!("z_step={}", num(s)));
        }
        format!("custom:{}", parts.join(","))
    }

    /// Whether the teacher can answer as `kind`; the error says what to change.
    pub fn check_kind(&self, kind: LabelerKind) -> Result<(), String> {
        match kind {
            LabelerKind::Human if !self.is_perfect() => Err(
                "[labeler.teacher] simulates a person's errors for the synthetic kinds (oracle, scaled): \
                 a person errs by themselves; remove the teacher options or use kind oracle or scaled"
                    .into(),
            ),
            LabelerKind::Oracle if self.shapes_z() => Err(
                "labeler.teacher.z_noise / z_step shape the scaled oracle's slider answer, and kind oracle \
                 answers 1, 0 or 0.5: use kind scaled, or remove z_noise and z_step (preset noisy-slider is for scaled)"
                    .into(),
            ),
            _ => Ok(()),
        }
    }
}

impl TeacherConfig {
    /// Whether no option and no preset is given.
    pub fn is_empty(&self) -> bool {
        *self == TeacherConfig::default()
    }

    /// The preset's values with the explicit options over them, checked. An explicit
    /// `skip_threshold` or `skip_fraction` replaces the preset's skip (and so for equal).
    pub fn resolve(&self) -> Result<TeacherModel, ConfigError> {
        let invalid = |field, value: f64, fix| {
            Err(ConfigError::Invalid {
                field,
                value: value.to_string(),
                fix,
            })
        };
        let mut m = self.preset.map(TeacherPreset::model).unwrap_or_default();
        if let Some(b) = self.beta {
            if b.is_nan() || b <= 0.0 {
                return invalid(
                    "labeler.teacher.beta",
                    b,
                    "must be > 0 (Boltzmann rationality; remove it, or set inf, for a perfectly rational teacher)",
                );
            }
            m.beta = b.is_finite().then_some(b);
        }
        if let Some(g) = self.gamma {
            if !(g > 0.0 && g <= 1.0) {
                return invalid(
                    "labeler.teacher.gamma",
                    g,
                    "must lie in (0, 1] (1: no myopia; B-Pref's myopic teacher: 0.9)",
                );
            }
            m.gamma = (g < 1.0).then_some(g);
        }
        if let Some(p) = self.mistake {
            if !(0.0..=1.0).contains(&p) {
                return invalid(
                    "labeler.teacher.mistake",
                    p,
                    "is a probability: it must lie in [0, 1] (B-Pref's mistake teacher: 0.1)",
                );
            }
            m.mistake = p;
        }
        for (key, absolute, fraction, slot) in [
            (
                "skip",
                self.skip_threshold,
                self.skip_fraction,
                &mut m.skip as &mut Option<Threshold>,
            ),
            (
                "equal",
                self.equal_threshold,
                self.equal_fraction,
                &mut m.equal,
            ),
        ] {
            let (abs_field, frac_field) = if key == "skip" {
                (
                    "labeler.teacher.skip_threshold",
                    "labeler.teacher.skip_fraction",
                )
            } else {
                (
                    "labeler.teacher.equal_threshold",
                    "labeler.teacher.equal_fraction",
                )
            };
            match (absolute, fraction) {
                (Some(t), Some(_)) => {
                    return invalid(
                        abs_field,
                        t,
                        "give either the threshold (a return) or the fraction (of the pool's mean clip return), not both",
                    );
                }
                (Some(t), None) => {
                    let ok = t.is_finite() && (key == "skip" || t >= 0.0);
                    if !ok {
                        return invalid(
                            abs_field,
                            t,
                            "must be a finite return (and at least 0 for equal_threshold)",
                        );
                    }
                    *slot = (key == "skip" || t > 0.0).then_some(Threshold::Return(t));
                }
                (None, Some(f)) => {
                    if !(f.is_finite() && f >= 0.0) {
                        return invalid(
                            frac_field,
                            f,
                            "must be a finite fraction >= 0 (B-Pref's skip and equal teachers: 0.1)",
                        );
                    }
                    *slot = (f > 0.0).then_some(Threshold::Fraction(f));
                }
                (None, None) => {}
            }
        }
        if let Some(s) = self.z_noise {
            if !(s.is_finite() && s >= 0.0) {
                return invalid(
                    "labeler.teacher.z_noise",
                    s,
                    "is a standard deviation: it must be finite and at least 0 (noisy-slider: 0.1)",
                );
            }
            m.z_noise = s;
        }
        if let Some(s) = self.z_step {
            let steps = 1.0 / s;
            if !(s > 0.0 && s <= 1.0 && (steps - steps.round()).abs() < 1e-9) {
                return invalid(
                    "labeler.teacher.z_step",
                    s,
                    "must lie in (0, 1] and divide 1 (e.g. 0.1, 0.05, 0.25), so that 0, 0.5 and 1 stay answers",
                );
            }
            m.z_step = Some(s);
        }
        let name = m.name(self.preset);
        if name.len() > TEACHER_LEN {
            return Err(ConfigError::Invalid {
                field: "labeler.teacher",
                value: name,
                fix: "the teacher's name must fit 96 bytes: give the options with fewer digits",
            });
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_carry_bprefs_values_and_names() {
        let cfg = |p| TeacherConfig {
            preset: Some(p),
            ..Default::default()
        };
        for p in TeacherPreset::ALL {
            let m = cfg(p).resolve().unwrap();
            assert_eq!(m, p.model());
            assert_eq!(m.name(Some(p)), p.name());
            assert_eq!(TeacherPreset::from_name(p.name()), Some(p));
        }
        assert_eq!(TeacherPreset::Stoc.model().beta, Some(1.0));
        assert_eq!(TeacherPreset::Mistake.model().mistake, 0.1);
        assert_eq!(
            TeacherPreset::Skip.model().skip,
            Some(Threshold::Fraction(0.1))
        );
        assert_eq!(
            TeacherPreset::Equal.model().equal,
            Some(Threshold::Fraction(0.1))
        );
        assert_eq!(TeacherPreset::Myopic.model().gamma, Some(0.9));
        let slider = TeacherPreset::NoisySlider.model();
        assert_eq!((slider.z_noise, slider.z_step), (0.1, Some(0.1)));
    }

    #[test]
    fn empty_is_perfect_and_off_values_are_off() {
        let m = TeacherConfig::default().resolve().unwrap();
        assert!(m.is_perfect());
        assert_eq!(m.name(None), "perfect");
        let off = TeacherConfig {
            beta: Some(f64::INFINITY),
            gamma: Some(1.0),
            mistake: Some(0.0),
            equal_threshold: Some(0.0),
            skip_fraction: Some(0.0),
            z_noise: Some(0.0),
            ..Default::default()
        };
        assert!(off.resolve().unwrap().is_perfect());
    }

    #[test]
    fn explicit_options_override_the_preset_and_name_it_custom() {
        let c = TeacherConfig {
            preset: Some(TeacherPreset::Stoc),
            mistake: Some(0.1),
            ..Default::default()
        };
        let m = c.resolve().unwrap();
        assert_eq!((m.beta, m.mistake), (Some(1.0), 0.1));
        assert_eq!(m.name(c.preset), "custom:beta=1,mistake=0.1");
        let c = TeacherConfig {
            preset: Some(TeacherPreset::Skip),
            skip_threshold: Some(-5.0),
            ..Default::default()
        };
        let m = c.resolve().unwrap();
        assert_eq!(m.skip, Some(Threshold::Return(-5.0)));
        assert_eq!(m.name(c.preset), "custom:skip_threshold=-5");
        // Explicit options equal to a preset's are named after it.
        let c = TeacherConfig {
            gamma: Some(0.9),
            ..Default::default()
        };
        assert_eq!(c.resolve().unwrap().name(None), "myopic");
        // A preset whose option is switched off is perfect.
        let c = TeacherConfig {
            preset: Some(TeacherPreset::Mistake),
            mistake: Some(0.0),
            ..Default::default()
        };
        assert_eq!(c.resolve().unwrap().name(c.preset), "perfect");
    }

    #[test]
    fn bad_values_name_the_field_and_the_fix() {
        let err = |c: TeacherConfig| c.resolve().unwrap_err().to_string();
        let e = err(TeacherConfig {
            beta: Some(0.0),
            ..Default::default()
        });
        assert!(
            e.contains("labeler.teacher.beta") && e.contains("> 0"),
            "{e}"
        );
        let e = err(TeacherConfig {
            mistake: Some(1.5),
            ..Default::default()
        });
        assert!(e.contains("mistake") && e.contains("[0, 1]"), "{e}");
        let e = err(TeacherConfig {
            gamma: Some(0.0),
            ..Default::default()
        });
        assert!(e.contains("gamma") && e.contains("(0, 1]"), "{e}");
        let e = err(TeacherConfig {
            skip_threshold: Some(1.0),
            skip_fraction: Some(0.1),
            ..Default::default()
        });
        assert!(e.contains("not both"), "{e}");
        let e = err(TeacherConfig {
            equal_threshold: Some(-1.0),
            ..Default::default()
        });
        assert!(e.contains("equal_threshold"), "{e}");
        let e = err(TeacherConfig {
            z_step: Some(0.3),
            ..Default::default()
        });
        assert!(e.contains("divide 1"), "{e}");
        let e = err(TeacherConfig {
            z_noise: Some(f64::NAN),
            ..Default::default()
        });
        assert!(e.contains("z_noise"), "{e}");
        let e = err(TeacherConfig {
            beta: Some(0.123_456_789_012_345_6),
            gamma: Some(0.123_456_789_012_345_6),
            mistake: Some(0.123_456_789_012_345_6),
            skip_threshold: Some(0.123_456_789_012_345_6),
            ..Default::default()
        });
        assert!(e.contains("96 bytes"), "{e}");
    }

    #[test]
    fn kinds_that_cannot_take_the_options() {
        let slider = TeacherPreset::NoisySlider.model();
        assert!(slider.check_kind(LabelerKind::Scaled).is_ok());
        let e = slider.check_kind(LabelerKind::Oracle).unwrap_err();
        assert!(e.contains("use kind scaled"), "{e}");
        assert!(
            TeacherPreset::Mistake
                .model()
                .check_kind(LabelerKind::Oracle)
                .is_ok()
        );
        let e = TeacherPreset::Mistake
            .model()
            .check_kind(LabelerKind::Human)
            .unwrap_err();
        assert!(e.contains("oracle or scaled"), "{e}");
        assert!(
            TeacherModel::default()
                .check_kind(LabelerKind::Human)
                .is_ok()
        );
    }
}
