//! The labeler process: segments in, a bounded pool, pairs on the label schedule, answers by the
//! labeler kind (a [`Teacher`]), preferences out (committed to the outbox first), acks in,
//! resends. [`run`] is the loop; each turn is a few named steps of [`Labeler`].

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tracing::{info, warn};

use rlhps_shared::config::{PairSelection, RunConfig};
use rlhps_shared::reward_net::RewardEnsemble;
use rlhps_shared::wire::{self, LabelerKind, MAGIC, PreferenceHeader, WIRE_VERSION};

use crate::kinds;
use crate::outbox::{Outbox, Pending};
use crate::pool::SegmentPool;
use crate::ports::Ports;
use crate::schedule::LabelSchedule;
use crate::status::{self, LoopFigures, Status};
use crate::teacher::{Answer, Context, Pair, PoolSegment, Teacher, Verdict};

/// Outbox file in the run folder.
pub const OUTBOX_FILE: &str = rlhps_shared::dir::LABELER_OUTBOX;
/// Status file in the run folder.
pub const STATUS_FILE: &str = rlhps_shared::dir::LABELER_STATUS;
/// Most labels made or resent per loop turn, so acks and segments keep flowing.
const BURST: usize = 32;
/// How often the status file is rewritten.
const STATUS_EVERY: Duration = Duration::from_millis(200);

/// Runs the labeler of `run_dir` with answers of `kind` until `stop`.
pub fn run(
    run_dir: &Path,
    config: RunConfig,
    kind: LabelerKind,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let mut labeler = Labeler::open(run_dir, config, kind)?;
    while !stop.load(Ordering::Relaxed) {
        labeler.ports.wait();
        labeler.take_segments();
        labeler.take_acks()?;
        labeler.take_weights();
        labeler.ask_due()?;
        labeler.resend()?;
        labeler.report(false)?;
    }
    labeler.report(true)?;
    info!(
        made = labeler.status.labels_made,
        pending = labeler.status.pending,
        "labeler stopped"
    );
    Ok(())
}

/// The labeler's state between loop turns.
pub struct Labeler {
    config: RunConfig,
    ports: Ports,
    outbox: Outbox,
    pool: SegmentPool<PoolSegment>,
    schedule: LabelSchedule,
    teacher: Box<dyn Teacher>,
    ensemble: Option<RewardEnsemble>,
    ensemble_version: u64,
    rng: ChaCha8Rng,
    status: Status,
    status_path: PathBuf,
    last_status: Instant,
}

impl Labeler {
    /// Opens the outbox, restores what earlier labelers of the run asked, builds the teacher of
    /// `kind` and opens the ports.
    pub fn open(run_dir: &Path, config: RunConfig, kind: LabelerKind) -> anyhow::Result<Self> {
        let lc = &config.labeler;
        let outbox = Outbox::open(&run_dir.join(OUTBOX_FILE))?;
        let teacher = kinds::build(kind, &config, run_dir, &outbox)?;
        let schedule = lc
            .schedule(config.agent.total_timesteps)
            .map_err(|e| anyhow::anyhow!("labeler schedule: {e}"))?;
        let mut pool = SegmentPool::new(lc.pool_size).map_err(|e| anyhow::anyhow!("{e}"))?;
        for (a, b) in outbox.asked_pairs()? {
            pool.mark_asked_ids(a, b);
        }
        let status = Status {
            pid: std::process::id(),
            kind: kind.name().to_string(),
            teacher: teacher.teacher_name().to_string(),
            labels_made: outbox.made_count()?,
            pending: outbox.pending_count()?,
            ..Default::default()
        };
        info!(
            kind = kind.name(),
            teacher = teacher.teacher_name(),
            made = status.labels_made,
            pending = status.pending,
            "labeler started"
        );
        let ports = Ports::open(run_dir, &config, &format!("labeler-{}", kind.name()))?;
        Ok(Self {
            config,
            ports,
            outbox,
            pool,
            schedule,
            teacher,
            ensemble: None,
            ensemble_version: 0,
            rng: ChaCha8Rng::from_os_rng(),
            status,
            status_path: run_dir.join(STATUS_FILE),
            last_status: Instant::now() - STATUS_EVERY,
        })
    }

    /// New segments into the pool.
    fn take_segments(&mut self) {
        for s in self.ports.segments(self.teacher.keeps_qpos()) {
            if self.teacher.accepts(&s) {
                self.pool.push(s);
            } else {
                self.status.skipped_across_reset += 1;
            }
        }
        self.status.agent_step = self.ports.received.agent_step;
        self.status.rejected_segments = self.ports.received.rejected_segments;
    }

    /// Acks clear the outbox.
    fn take_acks(&mut self) -> anyhow::Result<()> {
        for id in self.ports.acks() {
            self.outbox.acked(id)?;
        }
        self.status.rejected_labels = self.ports.received.rejected_labels;
        Ok(())
    }

    /// The newest reward ensemble, for disagreement-based selection and the estimator.
    fn take_weights(&mut self) {
        if let Some(e) = self.ports.newest_weights() {
            self.ensemble = Some(e);
            self.ensemble_version += 1;
        }
    }

    /// A pair of pool indices to ask next, by the configured selection rule.
    fn pick_pair(&mut self) -> Option<(usize, usize)> {
        let lc = &self.config.labeler;
        match (lc.selection, &self.ensemble) {
            (PairSelection::Disagreement, Some(ens)) => {
                self.pool
                    .disagreement_pair(&mut self.rng, lc.disagreement_candidates, |s| {
                        ens.member_step_rewards(&s.obs, &s.act, s.len)
                            .ok()
                            .map(|m| {
                                m.iter()
                                    .map(|r| r.iter().map(|&x| f64::from(x)).sum())
                                    .collect()
                            })
                    })
            }
            _ => self.pool.random_pair(&mut self.rng),
        }
    }

    /// Asks the teacher for the labels the schedule has due (a person: as many as it wants, up
    /// to the budget), committing and sending each answer given at once.
    fn ask_due(&mut self) -> anyhow::Result<()> {
        let scheduled = self
            .schedule
            .due(self.status.agent_step, self.status.labels_made);
        let reference_return = if self.pool.is_empty() {
            f64::NAN
        } else {
            self.pool.iter().map(|s| s.true_return).sum::<f64>() / self.pool.len() as f64
        };
        let ctx = Context {
            labels_made: self.status.labels_made,
            budget: self.config.labeler.total_labels,
            ensemble: self.ensemble.as_ref(),
            ensemble_version: self.ensemble_version,
            outbox: &self.outbox,
            reference_return,
        };
        self.status.person = self.teacher.person_answers(&ctx);
        self.status.due = self.schedule.wanted_by(self.status.agent_step);
        let due = self.teacher.wanted(scheduled, &ctx) as usize;
        let mut out_of_pairs = false;
        for _ in 0..due.min(BURST) {
            let Some((i, j)) = self.pick_pair() else {
                out_of_pairs = true;
                break;
            };
            let label_id: u64 = self.rng.random();
            let (Some(left), Some(right)) = (self.pool.get(i), self.pool.get(j)) else {
                break;
            };
            let labelled = if left.len != right.len {
                None
            } else {
                let ctx = Context {
                    labels_made: self.status.labels_made,
                    budget: self.config.labeler.total_labels,
                    ensemble: self.ensemble.as_ref(),
                    ensemble_version: self.ensemble_version,
                    outbox: &self.outbox,
                    reference_return,
                };
                match self
                    .teacher
                    .answer(Pair { left, right }, &ctx)
                    .context("labelling")?
                {
                    Verdict::Label(a) => Some((
                        message(
                            &self.config,
                            label_id,
                            left,
                            right,
                            a,
                            self.teacher.teacher_name(),
                        )?,
                        a,
                        left.true_return,
                        right.true_return,
                    )),
                    Verdict::Skip | Verdict::Offered => None,
                }
            };
            self.pool.mark_asked(i, j);
            if let Some((p, answer, lr, rr)) = labelled {
                self.commit_and_send(&p, answer, lr, rr)?;
            }
        }
        if out_of_pairs != self.status.out_of_pairs {
            info!(
                out_of_pairs,
                pool = self.pool.len(),
                "{}",
                if out_of_pairs {
                    "every pair of the pool was asked: waiting for new segments"
                } else {
                    "new pairs to ask"
                }
            );
        }
        self.status.out_of_pairs = out_of_pairs;
        Ok(())
    }

    /// Commits a label to the outbox, then sends it.
    fn commit_and_send(
        &mut self,
        p: &Pending,
        answer: Answer,
        left_return: f64,
        right_return: f64,
    ) -> anyhow::Result<()> {
        // Durable before it leaves: a kill after this line loses nothing.
        self.outbox
            .add(
                p,
                answer.kind.name(),
                left_return,
                right_return,
                answer.base_z,
            )
            .context("recording a label")?;
        self.status.labels_made += 1;
        if self.ports.send(p) {
            self.outbox.sent(p.header.label_id)?;
        }
        Ok(())
    }

    /// Resends what is not acknowledged.
    fn resend(&mut self) -> anyhow::Result<()> {
        for p in self
            .outbox
            .due(self.config.labeler.resend_after_ms, BURST)?
        {
            if self.ports.send(&p) {
                self.outbox.sent(p.header.label_id)?;
            }
        }
        Ok(())
    }

    /// Rewrites the status file every [`STATUS_EVERY`] (or now, with `now`).
    fn report(&mut self, now: bool) -> anyhow::Result<()> {
        if !now && self.last_status.elapsed() < STATUS_EVERY {
            return Ok(());
        }
        // A person's answers reach the outbox from the page's server.
        self.status.labels_made = self.outbox.made_count()?;
        self.status.pending = self.outbox.pending_count()?;
        self.status.pool = self.pool.len();
        let figures = self.teacher.figures(LoopFigures::of(&self.status));
        status::merge(&mut self.status, figures);
        if let Err(e) = rlhps_shared::files::write_json_private(&self.status_path, &self.status) {
            warn!("writing {}: {e}", self.status_path.display());
        }
        self.last_status = Instant::now();
        Ok(())
    }
}

/// The preference message for an answer of `teacher`.
fn message(
    config: &RunConfig,
    label_id: u64,
    left: &PoolSegment,
    right: &PoolSegment,
    a: Answer,
    teacher: &str,
) -> anyhow::Result<Pending> {
    let (obs_dim, act_dim) = (config.reward_obs_dim(), config.dims().1);
    let mut payload = Vec::with_capacity(2 * left.len * (obs_dim + act_dim));
    payload.extend_from_slice(&left.obs);
    payload.extend_from_slice(&left.act);
    payload.extend_from_slice(&right.obs);
    payload.extend_from_slice(&right.act);
    let teacher = wire::teacher_field(teacher).ok_or_else(|| {
        anyhow::anyhow!(
            "teacher name {teacher:?} must be 1 to {} printable ASCII bytes",
            wire::TEACHER_LEN
        )
    })?;
    Ok(Pending {
        header: PreferenceHeader {
            magic: MAGIC,
            version: WIRE_VERSION,
            label_id,
            left_segment_id: left.id,
            right_segment_id: right.id,
            created_unix_ms: rlhps_shared::files::unix_ms(),
            z: a.z as f32,
            kind: a.kind.id(),
            robot: wire::robot_id(config.env),
            len: left.len as u32,
            obs_dim: obs_dim as u32,
            act_dim: act_dim as u32,
            teacher,
        },
        payload,
    })
}
