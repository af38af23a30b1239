//! The one interface every labeler kind answers behind: a [`Teacher`] gets a pair of segments
//! from the pool and returns a [`Verdict`]. The process loop (`service`) owns the pool, the
//! schedule, the outbox and the ports; a kind only decides the answer.

use rlhps_shared::reward_net::RewardEnsemble;
use rlhps_shared::wire::LabelerKind;

use crate::outbox::Outbox;
use crate::status::{LoopFigures, TeacherFigures};

/// The teacher name of a synthetic kind that never errs.
pub use rlhps_shared::teacher::PERFECT;

/// A segment as the pool keeps it.
#[derive(Debug, Clone, PartialEq)]
pub struct PoolSegment {
    /// The agent's segment id.
    pub id: u64,
    /// Sum of the true rewards (synthetic teachers only; never shown to a person).
    pub true_return: f64,
    /// `[len]` true per-step rewards (a myopic synthetic teacher weighs them; `simulated.rs`).
    pub true_rewards: Vec<f32>,
    /// `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// `[len, act_dim]`.
    pub act: Vec<f32>,
    /// Steps.
    pub len: usize,
    /// `[len, nq]`, kept only for a teacher that draws the clips ([`Teacher::keeps_qpos`]).
    pub qpos: Vec<f32>,
    /// Whether the clip lies inside one episode (a clip across a reset is a teleport on screen).
    pub in_one_episode: bool,
    /// When it arrived.
    pub arrived: std::time::Instant,
}

impl crate::pool::PoolItem for PoolSegment {
    fn id(&self) -> u64 {
        self.id
    }
}

/// A pair to answer: z is the weight on `left`.
#[derive(Debug, Clone, Copy)]
pub struct Pair<'a> {
    /// The left (first) clip.
    pub left: &'a PoolSegment,
    /// The right (second) clip.
    pub right: &'a PoolSegment,
}

/// What a teacher may consult besides the pair.
pub struct Context<'a> {
    /// Labels made in this run so far, every kind and labeler generation.
    pub labels_made: u64,
    /// The run's label budget.
    pub budget: u64,
    /// The newest reward ensemble from the predictor, once one arrived.
    pub ensemble: Option<&'a RewardEnsemble>,
    /// How many ensembles arrived so far (changes whenever `ensemble` does).
    pub ensemble_version: u64,
    /// Every label made so far, on disk.
    pub outbox: &'a Outbox,
    /// Mean true return of the clips in the pool (NaN when it is empty): the reference of a
    /// simulated teacher's skip and equal thresholds given as fractions.
    pub reference_return: f64,
}

/// One label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Answer {
    /// Weight on the left clip, in [0, 1].
    pub z: f64,
    /// Who gave it (an estimator's base answers as itself).
    pub kind: LabelerKind,
    /// For an estimated label whose base is synthetic: the base's own z for the same pair.
    pub base_z: Option<f64>,
}

/// A teacher's decision on a pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// A label.
    Label(Answer),
    /// No label for this pair (it does not use up the budget).
    Skip,
    /// Handed to a person; the answer, if any, reaches the outbox later by its own path.
    Offered,
}

/// A labeler kind.
pub trait Teacher {
    /// The kind, as the status file and the logs name it.
    fn kind(&self) -> LabelerKind;

    /// Answers `pair`.
    fn answer(&mut self, pair: Pair<'_>, ctx: &Context<'_>) -> anyhow::Result<Verdict>;

    /// Pairs to ask now, of the `scheduled` ones the label schedule has due. A synthetic teacher
    /// follows the schedule; a person is asked ahead of it, up to the budget.
    fn wanted(&self, scheduled: u64, _ctx: &Context<'_>) -> u64 {
        scheduled
    }

    /// Whether `segment` may be put to this teacher (a person never sees a clip across a reset).
    fn accepts(&self, _segment: &PoolSegment) -> bool {
        true
    }

    /// Whether the pool must keep the segments' qpos (to draw them).
    fn keeps_qpos(&self) -> bool {
        false
    }

    /// The teacher every label of this kind records (`perfect`, a preset's name, `custom:...`,
    /// `human`); see `rlhps_shared::teacher`.
    fn teacher_name(&self) -> &str {
        PERFECT
    }

    /// This teacher's own figures for the status file, from what the loop knows (the loop
    /// merges them: `status::merge`).
    fn figures(&self, _known: LoopFigures) -> TeacherFigures {
        TeacherFigures::default()
    }

    /// A person gives the answers now (the agent paces itself to them).
    fn person_answers(&self, _ctx: &Context<'_>) -> bool {
        false
    }
}
