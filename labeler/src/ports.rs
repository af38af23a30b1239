//! The labeler's iceoryx2 ports in the run's domain: segments and acks in, the newest reward
//! weights in, preferences out. Decoding and validation happen here, so the loop only sees
//! messages that fit the run.

use std::path::Path;

use iceoryx2::prelude::*;
use tracing::warn;

use rlhps_shared::config::RunConfig;
use rlhps_shared::objective::Objective;
use rlhps_shared::reward_net::{RewardEnsemble, RewardNetSpec};
use rlhps_shared::services::{
    self, AckSubscriber, CONNECTION_REFRESH, Ipc, PreferencePublisher, SegmentSubscriber,
    WeightsSubscriber,
};
use rlhps_shared::wire;

use crate::outbox::Pending;
use crate::teacher::PoolSegment;

/// What the ports refused or received, for the status file.
#[derive(Debug, Clone, Copy, Default)]
pub struct Received {
    /// Newest agent timestep seen on a segment.
    pub agent_step: u64,
    /// Segments refused (bad version, dimensions, NaN).
    pub rejected_segments: u64,
    /// Labels the predictor acknowledged as rejected.
    pub rejected_labels: u64,
}

/// The labeler's ports.
pub struct Ports {
    _node: Node<Ipc>,
    segments: SegmentSubscriber,
    segment_listener: iceoryx2::port::listener::Listener<Ipc>,
    acks: AckSubscriber,
    preferences: PreferencePublisher,
    preference_notifier: iceoryx2::port::notifier::Notifier<Ipc>,
    weights: WeightsSubscriber,
    spec: RewardNetSpec,
    /// The objective the teacher answers from (`[labeler.teacher] objective`): a segment's
    /// objective values stand in for its true rewards.
    objective: Option<Objective>,
    /// Counters.
    pub received: Received,
}

impl Ports {
    /// Opens the ports of a labeler named `name` in `run_dir`'s domain.
    pub fn open(run_dir: &Path, config: &RunConfig, name: &str) -> anyhow::Result<Self> {
        let (obs_dim, act_dim) = (config.reward_obs_dim(), config.dims().1);
        let node = services::node(run_dir, name)?;
        let segments = services::segment_subscriber(&node, run_dir)?;
        let segment_listener = services::segment_listener(&node, run_dir)?;
        let acks = services::ack_subscriber(&node, run_dir)?;
        let preferences = services::preference_publisher(
            &node,
            run_dir,
            2 * config.agent.segment_len * (obs_dim + act_dim),
        )?;
        let preference_notifier = services::preference_notifier(&node, run_dir)?;
        let weights = services::weights_subscriber(&node, run_dir)?;
        Ok(Self {
            _node: node,
            segments,
            segment_listener,
            acks,
            preferences,
            preference_notifier,
            weights,
            spec: RewardNetSpec::of_run(config),
            objective: config.objective(),
            received: Received::default(),
        })
    }

    /// Waits for the next segment event, at most [`CONNECTION_REFRESH`].
    pub fn wait(&self) {
        let _ = self.segment_listener.timed_wait(|_| {}, CONNECTION_REFRESH);
    }

    /// Every segment that arrived and fits the run; the others are counted and logged.
    pub fn segments(&mut self, keep_qpos: bool) -> Vec<PoolSegment> {
        let mut out = Vec::new();
        loop {
            let sample = match self.segments.receive() {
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
                    if v.header.obs_dim as usize == self.spec.obs_dim
                        && v.header.act_dim as usize == self.spec.act_dim =>
                {
                    // With an objective, the teacher's "true" return is the objective's.
                    let (ret, rewards) = match (self.objective, v.objective) {
                        (None, _) => (v.header.true_return, v.true_rewards),
                        (Some(want), Some((got, values))) if want == got => {
                            (v.header.objective_return, values)
                        }
                        (Some(want), got) => {
                            self.received.rejected_segments += 1;
                            warn!(
                                segment = v.header.segment_id,
                                "rejected: the segment carries objective {}, this labeler's teacher answers from {want}: give the agent and the labeler the same [labeler.teacher] objective (the run's config.toml)",
                                got.map_or("none", |(o, _)| o.name())
                            );
                            continue;
                        }
                    };
                    self.received.agent_step = self.received.agent_step.max(v.header.agent_step);
                    out.push(PoolSegment {
                        id: v.header.segment_id,
                        true_return: ret,
                        true_rewards: rewards.to_vec(),
                        obs: v.obs.to_vec(),
                        act: v.act.to_vec(),
                        len: v.header.len as usize,
                        qpos: if keep_qpos {
                            v.qpos.to_vec()
                        } else {
                            Vec::new()
                        },
                        in_one_episode: v.header.in_one_episode(),
                        arrived: std::time::Instant::now(),
                    });
                }
                Ok(v) => {
                    self.received.rejected_segments += 1;
                    warn!(
                        segment = v.header.segment_id,
                        "rejected: dims {}x{} do not fit {}x{}",
                        v.header.obs_dim,
                        v.header.act_dim,
                        self.spec.obs_dim,
                        self.spec.act_dim
                    );
                }
                Err(e) => {
                    self.received.rejected_segments += 1;
                    warn!(segment = header.segment_id, "rejected segment: {e}");
                }
            }
        }
        out
    }

    /// Label ids the predictor acknowledged since the last call (rejected ones are counted).
    pub fn acks(&mut self) -> Vec<u64> {
        let mut out = Vec::new();
        while let Ok(Some(sample)) = self.acks.receive() {
            match sample.payload().decode() {
                Ok((id, ack)) => {
                    if ack == wire::AckStatus::Rejected {
                        self.received.rejected_labels += 1;
                        warn!(label = id, "the predictor rejected a label");
                    }
                    out.push(id);
                }
                Err(e) => warn!("bad ack: {e}"),
            }
        }
        out
    }

    /// The newest valid reward ensemble published since the last call, if any.
    pub fn newest_weights(&mut self) -> Option<RewardEnsemble> {
        let mut newest = None;
        while let Ok(Some(sample)) = self.weights.receive() {
            let h = *sample.user_header();
            if h.check(sample.payload()).is_ok()
                && h.obs_dim as usize == self.spec.obs_dim
                && h.act_dim as usize == self.spec.act_dim
            {
                newest = RewardEnsemble::from_flat(self.spec.clone(), sample.payload()).ok();
            }
        }
        newest
    }

    /// Publishes one preference; true when a subscriber took it.
    pub fn send(&self, p: &Pending) -> bool {
        let mut sample = match self.preferences.loan_slice_uninit(p.payload.len()) {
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
        let _ = self.preference_notifier.notify();
        ok
    }
}
