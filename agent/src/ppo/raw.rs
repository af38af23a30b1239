//! The last rollout's raw per-step data, kept for the segments and the learned reward.

use rlhps_shared::config::RewardObs;

/// The last rollout's raw per-step data: what segments are cut from.
#[derive(Default)]
pub struct RawSteps {
    /// Raw (unnormalised) observation at step t, `[T, obs_dim]`.
    pub obs: Vec<f32>,
    /// Raw observation step t led to, `[T, obs_dim]`: `obs[t + 1]` inside an episode, the
    /// episode's final observation (before the reset) where step t ended it.
    pub next_obs: Vec<f32>,
    /// The rows the learned reward reads when they are neither `obs` nor `next_obs` as recorded,
    /// filled by [`RawSteps::finish`]: the step's midpoint `(obs[t] + next_obs[t]) / 2` with
    /// `reward_obs = "mean"`, the step as a whole with `"step"` (`RewardObs::Step`), and with
    /// `reward_displacement` each row followed by the step's displacement
    /// `(next_qpos[t] - qpos[t]) / dt`, `[T, reward_obs_dim]`; empty otherwise.
    pub reward_rows: Vec<f32>,
    /// Action applied (clipped to the box) at step t, `[T, act_dim]`.
    pub act: Vec<f32>,
    /// qpos before step t, `[T, nq]`.
    pub qpos: Vec<f32>,
    /// qpos after step t (before an episode's reset), `[T, nq]`.
    pub next_qpos: Vec<f32>,
    /// True reward of step t.
    pub true_rewards: Vec<f64>,
    /// The objective's value of step t (`rlhps_run::objective`; empty without an objective).
    pub objective: Vec<f64>,
    /// Step t ended its episode by termination.
    pub terminated: Vec<bool>,
    /// Step t ended its episode (termination or truncation).
    pub done: Vec<bool>,
    /// Global step counter after step t.
    pub agent_step: Vec<u64>,
    /// What [`RawSteps::finish`] was told the learned reward reads.
    reads: RewardObs,
}

/// What the learned reward reads of each step (`[agent] reward_obs`, `reward_displacement`) and
/// the robot's sizes the rows are built with.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RewardRows {
    /// `agent.reward_obs`.
    pub obs: RewardObs,
    /// `agent.reward_displacement`.
    pub displacement: bool,
    /// Seconds per environment step.
    pub dt: f64,
    /// How many of qpos's first entries the observation leaves out.
    pub skip_qpos: usize,
    /// qvel's length.
    pub nv: usize,
}

impl RewardRows {
    /// The rows `agent` asks for, on `env`'s robot.
    pub(crate) fn of(
        agent: &rlhps_shared::config::AgentConfig,
        env: &rlhps_shared::envs::Env,
    ) -> Self {
        RewardRows {
            obs: agent.reward_obs,
            displacement: agent.reward_displacement,
            dt: env.dt(),
            skip_qpos: env.obs_skip_qpos(),
            nv: env.qvel().len(),
        }
    }
}

impl RawSteps {
    pub(crate) fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.reward_rows.clear();
        self.act.clear();
        self.qpos.clear();
        self.next_qpos.clear();
        self.true_rewards.clear();
        self.objective.clear();
        self.terminated.clear();
        self.done.clear();
        self.agent_step.clear();
    }

    /// Records the state a step starts from: its raw observation and qpos.
    pub(crate) fn push_state(&mut self, obs_raw: &[f64], qpos: &[f64]) {
        self.obs.extend(obs_raw.iter().map(|&x| x as f32));
        self.qpos.extend(qpos.iter().map(|&x| x as f32));
    }

    /// Records the state the step just taken led to, its observation and qpos (call right after
    /// `env.step`, before any reset).
    pub(crate) fn push_next(&mut self, obs_raw: &[f64], qpos: &[f64]) {
        self.next_obs.extend(obs_raw.iter().map(|&x| x as f32));
        self.next_qpos.extend(qpos.iter().map(|&x| x as f32));
    }

    /// Ends a rollout's recording: the rows the learned reward reads, once, when they are not
    /// `obs` or `next_obs` as recorded (`reads` is `Mean` or `Step`, or `reads.displacement`).
    pub(crate) fn finish(&mut self, reads: &RewardRows) {
        self.reads = reads.obs;
        self.reward_rows.clear();
        let n = self.done.len();
        if n == 0
            || (reads.obs != RewardObs::Mean && reads.obs != RewardObs::Step && !reads.displacement)
        {
            return;
        }
        let (d, nq) = (self.obs.len() / n, self.qpos.len() / n);
        let inv_dt = (1.0 / reads.dt) as f32;
        let mid = |a: &[f32], b: &[f32], out: &mut Vec<f32>| {
            out.extend(a.iter().zip(b).map(|(&x, &y)| 0.5 * (x + y)));
        };
        let rate = |a: &[f32], b: &[f32], out: &mut Vec<f32>| {
            out.extend(a.iter().zip(b).map(|(&x, &y)| (y - x) * inv_dt));
        };
        for t in 0..n {
            let (o, o2) = (&self.obs[t * d..][..d], &self.next_obs[t * d..][..d]);
            let (q, q2) = (&self.qpos[t * nq..][..nq], &self.next_qpos[t * nq..][..nq]);
            let out = &mut self.reward_rows;
            match reads.obs {
                RewardObs::Before => out.extend_from_slice(o),
                RewardObs::After => out.extend_from_slice(o2),
                RewardObs::Mean => mid(o, o2, out),
                RewardObs::Step => {
                    // The observed positions, qpos[skip..], at the midpoint; every position's
                    // mean velocity over the step in place of qvel; the rest (Ant's contact
                    // forces) at the midpoint.
                    let skip = reads.skip_qpos;
                    mid(&q[skip..], &q2[skip..], out);
                    rate(q, q2, out);
                    let rest = nq - skip + reads.nv;
                    mid(&o[rest..], &o2[rest..], out);
                }
            }
            if reads.displacement {
                rate(q, q2, out);
            }
        }
    }

    /// The rows the learned reward reads for every step, `[T, reward_obs_dim]`
    /// (`RunConfig::reward_obs_dim`), as the last [`RawSteps::finish`] set them.
    pub fn reward_obs(&self) -> &[f32] {
        if !self.reward_rows.is_empty() || matches!(self.reads, RewardObs::Mean | RewardObs::Step) {
            return &self.reward_rows;
        }
        match self.reads {
            RewardObs::After => &self.next_obs,
            _ => &self.obs,
        }
    }
}
