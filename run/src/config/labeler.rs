//! `[labeler]` and its sub-tables: pairs, the label schedule and budget, the scaled teacher's
//! rule, the estimator (`[labeler.estimator]`) and the person's page (`[labeler.human]`).
//! (`[labeler.teacher]` is `crate::teacher`.)

use serde::{Deserialize, Serialize};

/// How the labeler picks the pair to ask about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PairSelection {
    /// Uniformly random pairs from the pool (the paper).
    Random,
    /// The most disagreed-upon of several random pairs under the published ensemble.
    Disagreement,
}

/// How the synthetic `scaled` teacher turns the two clips' true returns into z (`[labeler]
/// scaled_rule`; the formulas and edge cases are in `labeler/src/scaled.rs`). Each uses the spread
/// `s = R_max - R_min` of Algorithm 1, the ceil(0.1 N)-th to ceil(0.9 N)-th of the N returns
/// labelled so far, the current pair's included.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ScaledRule {
    /// The paper's Algorithm 1: the winner's return normalised on the spread, `z = 0.5 +- 0.5 n`:
    /// how good the winner is among the returns seen. The default and the paper preset's.
    #[default]
    Algorithm1,
    /// How much better the left clip is: `z = 0.5 + 0.5 clamp((R_left - R_right) / s, -1, 1)`.
    Margin,
    /// The probability a Bradley-Terry teacher would give: `z = sigmoid((R_left - R_right) /
    /// (scaled_tau * s))`.
    BradleyTerry,
}

impl ScaledRule {
    /// Every rule.
    pub const ALL: [ScaledRule; 3] = [
        ScaledRule::Algorithm1,
        ScaledRule::Margin,
        ScaledRule::BradleyTerry,
    ];

    /// The name in the config, on the command line and in the label records.
    pub const fn name(self) -> &'static str {
        match self {
            ScaledRule::Algorithm1 => "algorithm1",
            ScaledRule::Margin => "margin",
            ScaledRule::BradleyTerry => "bradley-terry",
        }
    }

    /// The rule of `name`.
    pub fn from_name(name: &str) -> Option<ScaledRule> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The names, for error messages: `algorithm1, margin, bradley-terry`.
    pub fn names() -> String {
        Self::ALL.map(ScaledRule::name).join(", ")
    }

    /// What a scaled label of `teacher` (`perfect`, `mistake`, `custom:...`) records as its
    /// teacher under this rule: the teacher's name alone under Algorithm 1 (so every label made
    /// before the rules existed reads as Algorithm 1's), else `<teacher>;rule=margin` or
    /// `<teacher>;rule=bradley-terry,tau=<scaled_tau>`.
    pub fn teacher_record(self, teacher: &str, tau: f64) -> String {
        match self {
            ScaledRule::Algorithm1 => teacher.to_string(),
            ScaledRule::Margin => format!("{teacher};rule=margin"),
            ScaledRule::BradleyTerry => format!("{teacher};rule=bradley-terry,tau={tau}"),
        }
    }
}

/// The default `[labeler] scaled_tau`: a Bradley-Terry teacher's temperature as a multiple of
/// the spread. A tenth: a difference of 10 % of the spread is answered 0.73, 30 % 0.95, half the
/// spread or more is all but hard (0.99), so z is graded over the close pairs, where a binary
/// answer says least, and clips far apart stay clear preferences.
pub const DEFAULT_SCALED_TAU: f64 = 0.1;

/// `[labeler]`: pairs, label schedule and budget.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelerConfig {
    /// oracle (RLHP), scaled (RLHPS); the supervisor's `swap-labeler` changes it live.
    pub kind: crate::kind::LabelerKind,
    /// Label budget (the paper: 700 or 1400).
    pub total_labels: u64,
    /// Share of the budget asked for at the start, before training (Christiano: 0.25).
    pub initial_fraction: f64,
    /// How the rest of the budget is spread over the steps: exponential (rl-teacher's, the
    /// paper's runs) or hyperbolic (Christiano et al.'s stated rate, `schedule_scale / (t +
    /// schedule_scale)`); `crate::schedule` has the formulas.
    pub schedule: crate::schedule::ScheduleCurve,
    /// `schedule = "hyperbolic"`: the scale in steps (> 0; Christiano: 2e6).
    pub schedule_scale: f64,
    /// Most recent segments kept to pair from.
    pub pool_size: usize,
    /// Pair selection.
    pub selection: PairSelection,
    /// Candidate pairs scored per query with `selection = "disagreement"`.
    pub disagreement_candidates: usize,
    /// Resend a preference not acknowledged after this many milliseconds.
    pub resend_after_ms: u64,
    /// The human-demonstration estimator (`kind = "estimator"`).
    pub estimator: EstimatorConfig,
    /// `[labeler.human]`: the labeling page of `kind = "human"`.
    pub human: HumanConfig,
    /// `[labeler.teacher]`: how the synthetic kinds err (B-Pref's simulated teachers); all off.
    pub teacher: crate::teacher::TeacherConfig,
    /// How the synthetic `scaled` kind (and the estimator's scaled base) computes z: algorithm1
    /// (the paper's), margin or bradley-terry; every label records it with its teacher.
    pub scaled_rule: ScaledRule,
    /// `scaled_rule = "bradley-terry"`: tau as a multiple of the spread of the returns seen, > 0.
    pub scaled_tau: f64,
}

/// Who answers before the estimator takes over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorBase {
    /// Algorithm 1 (RLHPS with Demo, the paper's).
    Scaled,
    /// The hard synthetic oracle.
    Oracle,
    /// A person in the browser.
    Human,
}

impl EstimatorBase {
    /// The labeler kind that answers as the base.
    pub fn kind(self) -> crate::kind::LabelerKind {
        match self {
            EstimatorBase::Scaled => crate::kind::LabelerKind::Scaled,
            EstimatorBase::Oracle => crate::kind::LabelerKind::Oracle,
            EstimatorBase::Human => crate::kind::LabelerKind::Human,
        }
    }
}

/// The estimator's regression model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorModel {
    /// Ordinary least squares.
    Linear,
    /// Epsilon-SVR with a Gaussian (RBF) kernel, scikit-learn's defaults (the paper's).
    SvrRbf,
}

/// What the estimator's regression reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorFeatures {
    /// The two clips' true returns (the paper's; synthetic bases only).
    Returns,
    /// What exists with a real person: the reward ensemble's predicted returns of both clips and
    /// the difference of the clips' mean observations.
    Clip,
}

/// `[labeler.estimator]`: RLHPS with Demo.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Who answers until (1 - predict_share) x budget labels exist.
    pub base: EstimatorBase,
    /// Share of the budget the estimator answers (the paper: 0.3 and 0.5), in [0, 1).
    pub predict_share: f64,
    /// Regression model.
    pub model: EstimatorModel,
    /// Regression features.
    pub features: EstimatorFeatures,
    /// SVR's C (scikit-learn's default 1).
    pub svr_c: f64,
    /// SVR's epsilon-insensitive tube (scikit-learn's default 0.1).
    pub svr_epsilon: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            base: EstimatorBase::Scaled,
            predict_share: 0.3,
            model: EstimatorModel::SvrRbf,
            features: EstimatorFeatures::Returns,
            svr_c: 1.0,
            svr_epsilon: 0.1,
        }
    }
}

/// The labeling page's port when `[labeler.human] port` is unset (the next free ones above it
/// are tried in turn when it is taken).
pub const DEFAULT_HUMAN_PORT: u16 = 8750;

/// The default `[labeler.human] repeat_share`: one answered pair in twenty is shown again.
pub const DEFAULT_REPEAT_SHARE: f64 = 0.05;

/// `[labeler.human]`: the page a person labels on (served by the labeler).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HumanConfig {
    /// Address to listen on.
    pub bind: String,
    /// TCP port. Unset: [`DEFAULT_HUMAN_PORT`], or the next free one above it when taken (the
    /// URL in labeler-status.json says which); set: exactly that port, else the labeler stops
    /// (0: any free port).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub port: Option<u16>,
    /// Token every request must carry (`rlhps-labeler --token` overrides). Empty: a random
    /// one for the run (kept in the run directory, carried in the printed URL); `"none"`: no
    /// token, allowed only on loopback.
    pub token: String,
    /// Further names the page is reached by (`host` or `host:port`, e.g. behind a proxy);
    /// requests naming any other host are refused.
    pub public_names: Vec<String>,
    /// Pixels across one clip (rendered at the size shown).
    pub width: usize,
    /// Pixels down one clip.
    pub height: usize,
    /// Pairs rendered ahead of the person (3 s an answer needs 1; more absorbs a busy CPU).
    pub ready_ahead: usize,
    /// Share of answered pairs shown again, in [0, 0.5]: to another person when one is labelling,
    /// else to the same one later; the two answers' agreement is in the status (0: none).
    pub repeat_share: f64,
}

impl Default for HumanConfig {
    fn default() -> Self {
        Self {
            bind: "127.0.0.1".into(),
            port: None,
            token: String::new(),
            public_names: Vec::new(),
            width: 320,
            height: 240,
            ready_ahead: 3,
            repeat_share: DEFAULT_REPEAT_SHARE,
        }
    }
}

impl LabelerConfig {
    /// The label schedule of this budget over `total_timesteps` agent steps, validated.
    pub fn schedule(
        &self,
        total_timesteps: u64,
    ) -> Result<crate::schedule::LabelSchedule, crate::schedule::ScheduleError> {
        crate::schedule::LabelSchedule::new(
            self.total_labels,
            self.initial_fraction,
            total_timesteps,
        )?
        .with_curve(self.schedule, self.schedule_scale)
    }
}

impl Default for LabelerConfig {
    fn default() -> Self {
        Self {
            kind: crate::kind::LabelerKind::Scaled,
            total_labels: 1400,
            initial_fraction: 0.25,
            schedule: crate::schedule::ScheduleCurve::Exponential,
            schedule_scale: crate::schedule::DEFAULT_HYPERBOLIC_SCALE,
            pool_size: 200,
            selection: PairSelection::Random,
            disagreement_candidates: 16,
            resend_after_ms: 2000,
            estimator: EstimatorConfig::default(),
            human: HumanConfig::default(),
            teacher: crate::teacher::TeacherConfig::default(),
            scaled_rule: ScaledRule::Algorithm1,
            scaled_tau: DEFAULT_SCALED_TAU,
        }
    }
}
