//! The labeler process: segments in, a bounded pool, pairs on the label schedule, answers by the
//! labeler kind, preferences out (committed to the outbox first), acks in, resends.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tracing::{info, warn};

use rlhps_shared::config::{PairSelection, RunConfig};
use rlhps_shared::reward_net::{RewardEnsemble, RewardNetSpec};
use rlhps_shared::services::{self, BACKPRESSURE_TIMEOUT, CONNECTION_REFRESH};
use rlhps_shared::wire::{self, LabelerKind, MAGIC, PreferenceHeader, WIRE_VERSION};

use crate::human::{HumanLabeler, HumanSegment};
use crate::oracle::oracle_label;
use crate::outbox::{Outbox, Pending};
use crate::pool::{PoolItem, SegmentPool};
use crate::scaled::ScaledOracle;
use crate::schedule::LabelSchedule;

/// Outbox file in the run folder.
pub const OUTBOX_FILE: &str = "labeler-outbox.sqlite";
/// Status file in the run folder.
pub const STATUS_FILE: &str = "labeler-status.json";
/// Most labels made or resent per loop turn, so acks and segments keep flowing.
const BURST: usize = 32;

/// What the labeler reports in `labeler-status.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Status {
    /// Process id.
    pub pid: u32,
    /// Kind answering now.
    pub kind: String,
    /// Labels made in this run (all kinds, all labeler generations).
    pub labels_made: u64,
    /// Labels sent but not yet acknowledged.
    pub pending: u64,
    /// Segments in the pool.
    pub pool: usize,
    /// Newest agent timestep seen.
    pub agent_step: u64,
    /// Segments refused since start (bad version, dimensions, NaN).
    pub rejected_segments: u64,
    /// Labels the predictor refused.
    pub rejected_labels: u64,
    /// The labeling page (kind human).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// Pairs rendered and waiting for the person (kind human).
    #[serde(default)]
    pub ready_pairs: usize,
    /// Segments not shown to the person because they cross an episode reset (kind human).
    #[serde(default)]
    pub skipped_across_reset: u64,
    /// Pairs rendered since start (kind human).
    #[serde(default)]
    pub rendered_pairs: usize,
    /// Median and p99 ms from a pair's newer segment arriving to both clips ready (kind human).
    #[serde(default)]
    pub arrival_to_ready_ms: [f64; 2],
    /// Median and p99 ms from a pair's hand-over to the renderer to both clips ready.
    #[serde(default)]
    pub render_ms: [f64; 2],
}

/// Median and 99th percentile (nearest rank) of `v`; zeros when empty.
fn median_p99(mut v: Vec<f64>) -> [f64; 2] {
    if v.is_empty() {
        return [0.0, 0.0];
    }
    v.sort_by(f64::total_cmp);
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    [rank(0.5), rank(0.99)]
}

/// A segment as the pool keeps it.
pub struct PoolSegment {
    id: u64,
    true_return: f64,
    obs: Vec<f32>,
    act: Vec<f32>,
    len: usize,
    /// `[len, nq]`, kept for the human kind only (the others never draw).
    qpos: Vec<f32>,
    arrived: Instant,
}

impl PoolItem for PoolSegment {
    fn id(&self) -> u64 {
        self.id
    }
}

fn write_status(path: &Path, status: &Status) {
    if let Err(e) = rlhps_shared::files::write_json_atomic(path, status) {
        warn!("writing {}: {e}", path.display());
    }
}

/// Runs the labeler of `run_dir` with answers of `kind` until `stop`.
pub fn run(
    run_dir: &Path,
    config: RunConfig,
    kind: LabelerKind,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    if kind == LabelerKind::Estimator {
        return Err(crate::error::misconfigured(format!(
            "labeler kind '{}' is not built yet: use oracle, scaled or human",
            kind.name()
        )));
    }
    let lc = &config.labeler;
    let (obs_dim, act_dim, _) = config.env.dims();
    let mut outbox = Outbox::open(&run_dir.join(OUTBOX_FILE))?;
    let human = if kind == LabelerKind::Human {
        Some(HumanLabeler::start(
            run_dir,
            &config,
            &run_dir.join(OUTBOX_FILE),
            None,
        )?)
    } else {
        None
    };
    let mut scaled =
        ScaledOracle::with_history(outbox.returns()?).map_err(|e| anyhow::anyhow!("{e}"))?;
    let schedule = LabelSchedule::new(
        lc.total_labels,
        lc.initial_fraction,
        config.agent.total_timesteps,
    )
    .map_err(|e| anyhow::anyhow!("labeler schedule: {e}"))?;
    let mut pool: SegmentPool<PoolSegment> =
        SegmentPool::new(lc.pool_size).map_err(|e| anyhow::anyhow!("{e}"))?;
    for (a, b) in outbox.asked_pairs()? {
        pool.mark_asked_ids(a, b);
    }
    let mut rng = ChaCha8Rng::from_os_rng();
    let mut status = Status {
        pid: std::process::id(),
        kind: kind.name().to_string(),
        labels_made: outbox.made_count()?,
        pending: outbox.pending_count()?,
        url: human.as_ref().map(|h| h.url().to_string()),
        ..Default::default()
    };
    info!(
        kind = kind.name(),
        made = status.labels_made,
        pending = status.pending,
        "labeler started"
    );

    let node = services::node(run_dir, &format!("labeler-{}", kind.name()))?;
    let segs = services::segments(&node, run_dir)?;
    let seg_sub = segs
        .subscriber_builder()
        .buffer_size(services::SEGMENT_BUFFER)
        .create()
        .map_err(|e| services::port_err("subscriber", "segments", e))?;
    let seg_listener = services::events(&node, run_dir, "segments")?
        .listener_builder()
        .create()
        .map_err(|e| services::port_err("listener", "segments", e))?;
    let ack_sub = services::acks(&node, run_dir)?
        .subscriber_builder()
        .buffer_size(services::ACK_BUFFER)
        .create()
        .map_err(|e| services::port_err("subscriber", "acks", e))?;
    let max_len = config.agent.segment_len;
    let pref_pub = services::preferences(&node, run_dir)?
        .publisher_builder()
        .initial_max_slice_len(2 * max_len * (obs_dim + act_dim))
        .set_backpressure_handler(|info: &BackpressureInfo| {
            // A stalled or killed predictor must not block the labeler: the label stays in
            // the outbox and is resent.
            if info.elapsed_time < BACKPRESSURE_TIMEOUT {
                BackpressureAction::Retry
            } else {
                BackpressureAction::DiscardDataAndFail
            }
        })
        .create()
        .map_err(|e| services::port_err("publisher", "preferences", e))?;
    let pref_notifier = services::events(&node, run_dir, "preferences")?
        .notifier_builder()
        .create()
        .map_err(|e| services::port_err("notifier", "preferences", e))?;
    let weights_sub = services::reward_weights(&node, run_dir)?
        .subscriber_builder()
        .create()
        .map_err(|e| services::port_err("subscriber", "reward-weights", e))?;
    let spec = RewardNetSpec {
        obs_dim,
        act_dim,
        hidden: config.predictor.hidden,
        members: config.predictor.members,
    };
    let mut ensemble: Option<RewardEnsemble> = None;

    let send = |p: &Pending| -> bool {
        let mut sample = match pref_pub.loan_slice_uninit(p.payload.len()) {
            Ok(s) => s,
            Err(e) => {
                warn!("loaning a preference sample: {e:?}");
                return false;
            }
        };
        *sample.user_header_mut() = p.header;
        let ok = match sample.write_from_slice(&p.payload).send() {
            Ok(delivered) => delivered > 0,
            Err(e) => {
                warn!(
                    label = p.header.label_id,
                    "sending a preference: {e:?} (kept for resend)"
                );
                false
            }
        };
        let _ = pref_notifier.notify();
        ok
    };

    let status_path = run_dir.join(STATUS_FILE);
    let mut last_status = Instant::now() - Duration::from_secs(10);
    while !stop.load(Ordering::Relaxed) {
        let _ = seg_listener.timed_wait(|_| {}, CONNECTION_REFRESH);

        // Segments into the pool.
        loop {
            let sample = match seg_sub.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    warn!("receiving a segment: {e:?}");
                    break;
                }
            };
            let header = *sample.user_header();
            match header.decode(sample.payload()) {
                Ok(v)
                    if v.header.obs_dim as usize == obs_dim
                        && v.header.act_dim as usize == act_dim =>
                {
                    status.agent_step = status.agent_step.max(v.header.agent_step);
                    if human.is_some() && !v.header.in_one_episode() {
                        // A clip across a reset is a teleport: never shown to a person.
                        status.skipped_across_reset += 1;
                        continue;
                    }
                    pool.push(PoolSegment {
                        id: v.header.segment_id,
                        true_return: v.header.true_return,
                        obs: v.obs.to_vec(),
                        act: v.act.to_vec(),
                        len: v.header.len as usize,
                        qpos: if human.is_some() {
                            v.qpos.to_vec()
                        } else {
                            Vec::new()
                        },
                        arrived: Instant::now(),
                    });
                }
                Ok(v) => {
                    status.rejected_segments += 1;
                    warn!(
                        segment = v.header.segment_id,
                        "rejected: dims {}x{} do not fit {}",
                        v.header.obs_dim,
                        v.header.act_dim,
                        config.env
                    );
                }
                Err(e) => {
                    status.rejected_segments += 1;
                    warn!(segment = header.segment_id, "rejected segment: {e}");
                }
            }
        }
        // Acks clear the outbox.
        while let Ok(Some(sample)) = ack_sub.receive() {
            match sample.payload().decode() {
                Ok((id, ack)) => {
                    if ack == wire::AckStatus::Rejected {
                        status.rejected_labels += 1;
                        warn!(label = id, "the predictor rejected a label");
                    }
                    outbox.acked(id)?;
                }
                Err(e) => warn!("bad ack: {e}"),
            }
        }
        // Latest weights, for disagreement-based selection.
        while let Ok(Some(sample)) = weights_sub.receive() {
            let h = *sample.user_header();
            if h.check(sample.payload()).is_ok()
                && h.obs_dim as usize == obs_dim
                && h.act_dim as usize == act_dim
            {
                ensemble = RewardEnsemble::from_flat(spec.clone(), sample.payload()).ok();
            }
        }

        // The person: pairs rendered ahead, up to the budget, whatever the schedule says; the
        // answers are committed to the outbox by the page's server and sent by the resend below.
        if let Some(h) = &human {
            h.set_loop_status(status.agent_step, status.skipped_across_reset);
            for _ in 0..h.wants(status.labels_made) {
                let Some((i, j)) = pool.random_pair(&mut rng) else {
                    break;
                };
                let (Some(left), Some(right)) = (pool.get(i), pool.get(j)) else {
                    break;
                };
                if left.len == right.len {
                    let seg = |s: &PoolSegment| HumanSegment {
                        id: s.id,
                        true_return: s.true_return,
                        len: s.len,
                        obs: s.obs.clone(),
                        act: s.act.clone(),
                        qpos: s.qpos.clone(),
                        arrived: s.arrived,
                    };
                    h.offer(seg(left), seg(right));
                }
                pool.mark_asked(i, j);
            }
        }
        // New labels on the schedule.
        let due = if human.is_some() {
            0
        } else {
            schedule.due(status.agent_step, status.labels_made) as usize
        };
        for _ in 0..due.min(BURST) {
            let pair = match (lc.selection, &ensemble) {
                (PairSelection::Disagreement, Some(ens)) => {
                    pool.disagreement_pair(&mut rng, lc.disagreement_candidates, |s| {
                        ens.member_step_rewards(&s.obs, &s.act, s.len)
                            .ok()
                            .map(|m| {
                                m.iter()
                                    .map(|r| r.iter().map(|&x| f64::from(x)).sum())
                                    .collect()
                            })
                    })
                }
                _ => pool.random_pair(&mut rng),
            };
            let Some((i, j)) = pair else { break };
            let (Some(left), Some(right)) = (pool.get(i), pool.get(j)) else {
                break;
            };
            if left.len != right.len {
                pool.mark_asked(i, j);
                continue;
            }
            let z = match kind {
                LabelerKind::Oracle => oracle_label(left.true_return, right.true_return),
                _ => scaled.label(left.true_return, right.true_return),
            }
            .map_err(|e| anyhow::anyhow!("labelling: {e}"))?;
            let mut payload = Vec::with_capacity(2 * left.len * (obs_dim + act_dim));
            payload.extend_from_slice(&left.obs);
            payload.extend_from_slice(&left.act);
            payload.extend_from_slice(&right.obs);
            payload.extend_from_slice(&right.act);
            let p = Pending {
                header: PreferenceHeader {
                    magic: MAGIC,
                    version: WIRE_VERSION,
                    label_id: rng.random(),
                    left_segment_id: left.id,
                    right_segment_id: right.id,
                    created_unix_ms: rlhps_shared::files::unix_ms(),
                    z: z as f32,
                    kind: kind.id(),
                    robot: wire::robot_id(config.env),
                    len: left.len as u32,
                    obs_dim: obs_dim as u32,
                    act_dim: act_dim as u32,
                },
                payload,
            };
            let (lr, rr) = (left.true_return, right.true_return);
            // Durable before it leaves: a kill after this line loses nothing.
            outbox
                .add(&p, kind.name(), lr, rr)
                .context("recording a label")?;
            pool.mark_asked(i, j);
            status.labels_made += 1;
            if send(&p) {
                outbox.sent(p.header.label_id)?;
            }
        }
        // Resend what is not acknowledged.
        for p in outbox.due(lc.resend_after_ms, BURST)? {
            if send(&p) {
                outbox.sent(p.header.label_id)?;
            }
        }

        if last_status.elapsed() >= Duration::from_millis(200) {
            status.labels_made = outbox.made_count()?;
            if let Some(h) = &human {
                status.ready_pairs = h.counts().ready;
                let times = h.ready_times();
                status.rendered_pairs = times.len();
                status.arrival_to_ready_ms = median_p99(times.iter().map(|t| t.0).collect());
                status.render_ms = median_p99(times.iter().map(|t| t.1).collect());
            }
            status.pending = outbox.pending_count()?;
            status.pool = pool.len();
            write_status(&status_path, &status);
            last_status = Instant::now();
        }
    }
    status.pending = outbox.pending_count()?;
    status.pool = pool.len();
    write_status(&status_path, &status);
    info!(
        made = status.labels_made,
        pending = status.pending,
        "labeler stopped"
    );
    Ok(())
}
