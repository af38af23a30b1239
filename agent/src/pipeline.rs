//! The agent's side of the three-process pipeline (`--reward learned`): segments cut from each
//! rollout go to the labeler; the newest reward-ensemble weights come from the predictor.

use std::path::Path;

use iceoryx2::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tracing::{info, warn};

use rlhps_shared::reward_net::{RewardEnsemble, RewardNetSpec};
use rlhps_shared::services::{self, Ipc, SegmentPublisher, WeightsSubscriber};
use rlhps_shared::wire::{self, MAGIC, SegmentHeader, WIRE_VERSION};

use crate::explore::Explorer;
use crate::ppo::{RawSteps, Trainer};

/// Ports and counters of the agent's pipeline side.
pub struct Pipeline {
    _node: Node<Ipc>,
    segments: SegmentPublisher,
    notifier: iceoryx2::port::notifier::Notifier<Ipc>,
    weights: WeightsSubscriber,
    spec: RewardNetSpec,
    id_base: u64,
    next_id: u64,
    rng: ChaCha8Rng,
    /// The rollout the windows in `sent_windows` were cut from (its last agent step) and the
    /// window starts already published from it: a window goes out once, so no two segments
    /// (distinct ids) carry the same steps and no pair compares a clip with itself.
    sent_from: Option<u64>,
    sent_windows: std::collections::HashSet<usize>,
    /// Segments published.
    pub published: u64,
    /// Weight messages refused (wrong version, dims, NaN).
    pub rejected_weights: u64,
}

impl Pipeline {
    /// Opens the agent's ports in the run's domain.
    pub fn open(run_dir: &Path, trainer: &Trainer) -> anyhow::Result<Self> {
        let node = services::node(run_dir, "agent")?;
        let (_, act_dim, nq) = trainer.config.dims();
        let obs_dim = trainer.config.reward_obs_dim();
        let len = trainer.config.agent.segment_len;
        let objective = usize::from(trainer.config.objective().is_some());
        let segments = services::segment_publisher(
            &node,
            run_dir,
            len * (obs_dim + act_dim + 1 + nq + objective),
        )?;
        let notifier = services::segment_notifier(&node, run_dir)?;
        let weights = services::weights_subscriber(&node, run_dir)?;
        let start = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        Ok(Self {
            _node: node,
            segments,
            notifier,
            weights,
            spec: RewardNetSpec::of_run(&trainer.config),
            id_base: (start & 0xff_ffff_ffff) << 24,
            next_id: 0,
            rng: ChaCha8Rng::seed_from_u64(trainer.config.seed ^ start),
            sent_from: None,
            sent_windows: std::collections::HashSet::new(),
            published: 0,
            rejected_weights: 0,
        })
    }

    /// Takes the newest valid weights, if any came; returns whether the ensemble changed.
    pub fn poll_weights(&mut self, trainer: &mut Trainer) -> bool {
        let mut changed = false;
        loop {
            let sample = match self.weights.receive() {
                Ok(Some(s)) => s,
                Ok(None) => break,
                Err(e) => {
                    warn!("receiving weights: {e:?}");
                    break;
                }
            };
            let h = *sample.user_header();
            let fits = h.obs_dim as usize == self.spec.obs_dim
                && h.act_dim as usize == self.spec.act_dim
                && h.hidden as usize == self.spec.hidden
                && h.members as usize == self.spec.members;
            match h.check(sample.payload()) {
                Ok(()) if fits && h.weights_version > trainer.ensemble_version => {
                    match RewardEnsemble::from_flat(self.spec.clone(), sample.payload()) {
                        Ok(e) => {
                            trainer.ensemble = Some(e);
                            trainer.ensemble_version = h.weights_version;
                            changed = true;
                        }
                        Err(e) => {
                            self.rejected_weights += 1;
                            warn!("rejected weights v{}: {e}", h.weights_version);
                        }
                    }
                }
                Ok(()) if fits => {}
                Ok(()) => {
                    self.rejected_weights += 1;
                    warn!(
                        "rejected weights v{}: net {}x{} h{} m{} does not fit this agent's {:?}",
                        h.weights_version, h.obs_dim, h.act_dim, h.hidden, h.members, self.spec
                    );
                }
                Err(e) => {
                    self.rejected_weights += 1;
                    warn!("rejected weights: {e}");
                }
            }
        }
        if changed {
            info!(version = trainer.ensemble_version, "new reward weights");
        }
        changed
    }

    /// Cuts up to `segments_per_rollout` random windows of `segment_len` steps (inside one
    /// episode where the rollout has such windows) from the last rollout and publishes them with
    /// their true returns and qpos. A window goes out once per rollout, however often this is
    /// called for it (the agent republishes while it waits for weights or for its person):
    /// returns how many went out, 0 once every window of the rollout has.
    pub fn publish_segments(&mut self, trainer: &Trainer) -> anyhow::Result<usize> {
        let raw = trainer.raw();
        let cfg = &trainer.config.agent;
        let len = cfg.segment_len;
        let n = raw.true_rewards.len();
        if n < len {
            return Ok(0);
        }
        let rollout = raw.agent_step.last().copied();
        if self.sent_from != rollout {
            self.sent_from = rollout;
            self.sent_windows.clear();
        }
        let (open, flags) = open_windows(&raw.done, len, &self.sent_windows);
        let picked = rand::seq::index::sample(
            &mut self.rng,
            open.len(),
            cfg.segments_per_rollout.min(open.len()),
        );
        for k in picked.iter() {
            let s = open[k];
            self.publish_window(raw, s, len, flags, trainer)?;
            self.sent_windows.insert(s);
        }
        if !picked.is_empty() {
            let _ = self.notifier.notify();
        }
        Ok(picked.len())
    }

    /// Plays `n` labelling-only segments with `explorer` and publishes each, flagged
    /// [`wire::SEGMENT_EXPLORE`] (and [`wire::SEGMENT_CROSSES_RESET`] where an episode ended
    /// inside it). Returns how many.
    pub fn publish_explore(
        &mut self,
        trainer: &Trainer,
        explorer: &mut Explorer,
        n: usize,
    ) -> anyhow::Result<usize> {
        let len = trainer.config.agent.segment_len;
        for _ in 0..n {
            let seg = explorer.segment(trainer, len)?;
            let flags = wire::SEGMENT_EXPLORE
                | if seg.crosses_reset {
                    wire::SEGMENT_CROSSES_RESET
                } else {
                    0
                };
            self.publish_window(&explorer.raw, 0, len, flags, trainer)?;
        }
        if n > 0 {
            let _ = self.notifier.notify();
        }
        Ok(n)
    }

    /// Publishes steps `s..s + len` of `raw` as one segment with `flags` (a failed send is
    /// logged: a dead or stalled labeler never stops training; no shared memory to loan is an
    /// error).
    fn publish_window(
        &mut self,
        raw: &RawSteps,
        s: usize,
        len: usize,
        flags: u32,
        trainer: &Trainer,
    ) -> anyhow::Result<()> {
        let (_, act_dim, nq) = trainer.config.dims();
        let obs_dim = trainer.config.reward_obs_dim();
        let objective = trainer.config.objective();
        let range = s..s + len;
        let true_return: f64 = raw.true_rewards[range.clone()].iter().sum();
        let values = if objective.is_some() {
            &raw.objective[range.clone()]
        } else {
            &[][..]
        };
        let header = SegmentHeader {
            magic: MAGIC,
            version: WIRE_VERSION,
            segment_id: self.id_base | (self.next_id & 0xff_ffff),
            agent_step: raw.agent_step[s + len - 1],
            true_return,
            robot: wire::robot_id(trainer.config.env),
            len: len as u32,
            obs_dim: obs_dim as u32,
            act_dim: act_dim as u32,
            nq: nq as u32,
            flags,
            objective: objective.map_or(0, |o| o.id()),
            reserved: 0,
            objective_return: values.iter().sum(),
        };
        self.next_id += 1;
        let mut sample = self
            .segments
            .loan_slice_uninit(header.payload_len())
            .map_err(|e| services::send_err("segments", e))?;
        *sample.user_header_mut() = header;
        // Written in place into the loaned shared memory: observations (the ones the learned
        // reward reads, `agent.reward_obs` and `reward_displacement`), actions, true rewards, qpos,
        // the objective's values (the wire's payload order), no intermediate buffer.
        let obs = raw.reward_obs();
        let parts = (
            &obs[s * obs_dim..(s + len) * obs_dim],
            &raw.act[s * act_dim..(s + len) * act_dim],
            &raw.true_rewards[range],
            &raw.qpos[s * nq..(s + len) * nq],
        );
        let out = sample.payload_mut();
        let (o, rest) = out.split_at_mut(parts.0.len());
        let (a, rest) = rest.split_at_mut(parts.1.len());
        let (r, rest) = rest.split_at_mut(parts.2.len());
        let (q, v) = rest.split_at_mut(parts.3.len());
        o.write_copy_of_slice(parts.0);
        a.write_copy_of_slice(parts.1);
        for (dst, &x) in r.iter_mut().zip(parts.2) {
            dst.write(x as f32);
        }
        q.write_copy_of_slice(parts.3);
        for (dst, &x) in v.iter_mut().zip(values) {
            dst.write(x as f32);
        }
        // SAFETY: the five parts are `payload_len()` elements together (the header's
        // lengths; the objective's `len` only when the header names one), so every element
        // of the payload was written just above.
        let sample = unsafe { sample.assume_init() };
        match sample.send() {
            Ok(delivered) => {
                tracing::debug!(delivered, "segment sent");
                self.published += 1;
            }
            Err(e) => warn!("publishing a segment: {e:?}"),
        }
        Ok(())
    }
}

/// The starts of the windows of `len` steps in a rollout whose episode ends are `done` that may
/// still go out (not in `sent`), and the flags they carry: the windows inside one episode where
/// the rollout has any (a person may only see those), else every window, flagged
/// [`wire::SEGMENT_CROSSES_RESET`] (early on a falling Hopper lives ~20 steps; a window across a
/// reset is still a valid clip of scored steps for the reward model and the oracle, and the human
/// labeler never shows it).
fn open_windows(
    done: &[bool],
    len: usize,
    sent: &std::collections::HashSet<usize>,
) -> (Vec<usize>, u32) {
    let n = done.len();
    if len == 0 || n < len {
        return (Vec::new(), 0);
    }
    // done[t]: step t ended an episode -> no window may contain t and t + 1. next_end[s] is the
    // first t >= s that ended an episode, so the window at s lies inside one episode iff
    // next_end[s] >= s + len - 1 (an episode may end on its last step).
    let mut next_end = vec![usize::MAX; n + 1];
    for t in (0..n).rev() {
        next_end[t] = if done[t] { t } else { next_end[t + 1] };
    }
    let inside: Vec<usize> = (0..=n - len)
        .filter(|&s| next_end[s] >= s + len - 1)
        .collect();
    let (candidates, flags) = if inside.is_empty() {
        ((0..=n - len).collect(), wire::SEGMENT_CROSSES_RESET)
    } else {
        (inside, 0)
    };
    let open = candidates
        .into_iter()
        .filter(|s| !sent.contains(s))
        .collect();
    (open, flags)
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use super::*;

    #[test]
    fn windows_lie_inside_one_episode_where_the_rollout_has_any() {
        // Episodes: steps 0..=3 (ends at 3), 4..=9 (ends at 9), 10..=11 (running).
        let mut done = vec![false; 12];
        done[3] = true;
        done[9] = true;
        let (open, flags) = open_windows(&done, 3, &HashSet::new());
        assert_eq!(open, [0, 1, 4, 5, 6, 7]);
        assert_eq!(flags, 0);
        // No episode as long as a window: every window, flagged as crossing a reset.
        let (open, flags) = open_windows(&done, 7, &HashSet::new());
        assert_eq!(open, [0, 1, 2, 3, 4, 5]);
        assert_eq!(flags, wire::SEGMENT_CROSSES_RESET);
        assert_eq!(
            open_windows(&done, 13, &HashSet::new()).0,
            Vec::<usize>::new()
        );
    }

    #[test]
    fn a_window_goes_out_once_however_often_the_rollout_is_sampled() {
        let done = vec![false; 40];
        let mut sent = HashSet::new();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut rounds = 0;
        loop {
            let (open, _) = open_windows(&done, 10, &sent);
            if open.is_empty() {
                break;
            }
            for k in rand::seq::index::sample(&mut rng, open.len(), 4.min(open.len())).iter() {
                assert!(sent.insert(open[k]), "window {} went out twice", open[k]);
            }
            rounds += 1;
        }
        assert_eq!(sent.len(), 31, "every window of the rollout went out");
        assert_eq!(rounds, 8);
    }
}
