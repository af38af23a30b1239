"""Does a run's learned reward rank policies it never saw labelled as the true reward does?

Loads the final reward ensemble of each run given before `--` (reward_ensemble.safetensors) and
the final policy of each run given after it (checkpoint.safetensors: the observation
normaliser and the actor's 64-64 tanh MLP; its mean action, clipped to [-1, 1] for the
environment), plays a few deterministic episodes of each policy in Gymnasium v5 (the oracle the
environments are tested against), and prints each policy's true return beside the mean per-step
r_hat every ensemble gives its steps. An ensemble that gives its own policy more than a policy
with a far higher true return has learned a reward that is wrong off its labelled clips (the
policy could not have found the better gait by following it); one that gives the better policy
more is right there, and its policy failed to find what it pays for.

    .deps/venv/bin/python docs/analysis/cross_policy.py runs/parity/swimmer__rlhp-1400__s4 ... \
        -- runs/parity/swimmer__ppo__s4 ... runs/parity/swimmer__rlhp-1400__s4 ...

Every run must be of one robot. Mean per-step r_hat ignores episode length, so on robots that
terminate (Hopper, Walker2d, Ant) read it beside the episodes' lengths, which are printed too.
Needs numpy and gymnasium (the project's venv has both, `deploy/rlhps setup`).
"""

import json
import struct
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

from reward_mlp import forward, load_ensemble

GYM_IDS = {"hopper": "Hopper-v5", "walker2d": "Walker2d-v5", "halfcheetah": "HalfCheetah-v5",
           "swimmer": "Swimmer-v5", "ant": "Ant-v5"}


def load_checkpoint(path):
    """Every tensor of an agent checkpoint, as float64 arrays by name."""
    b = Path(path).read_bytes()
    n = struct.unpack("<Q", b[:8])[0]
    header = json.loads(b[8 : 8 + n])
    data = b[8 + n :]
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        start, end = t["data_offsets"]
        dtype = {"F32": "<f4", "F64": "<f8"}[t["dtype"]]
        out[name] = np.frombuffer(data[start:end], dtype).reshape(t["shape"]).astype(np.float64)
    return out


def mean_action(run):
    """The run's final policy: observation -> mean action (the agent's normalisation and clip)."""
    c = load_checkpoint(f"{run}/checkpoint.safetensors")

    def act(obs):
        x = np.clip((obs - c["obs_norm.mean"]) / np.sqrt(c["obs_norm.var"] + 1e-8), -10, 10)
        h = np.tanh(c["actor.fc1.weight"] @ x + c["actor.fc1.bias"])
        h = np.tanh(c["actor.fc2.weight"] @ h + c["actor.fc2.bias"])
        return c["actor.out.weight"] @ h + c["actor.out.bias"]

    return act


def episodes(run, gym_id, n):
    """n deterministic episodes of the run's policy: (observations, actions, true rewards)."""
    env = gym.make(gym_id)
    act = mean_action(run)
    out = []
    for ep in range(n):
        obs, _ = env.reset(seed=100 + ep)
        o, a, r = [], [], []
        while True:
            action = act(obs)
            o.append(obs)
            a.append(action)
            obs, reward, terminated, truncated, _ = env.step(np.clip(action, -1, 1))
            r.append(reward)
            if terminated or truncated:
                break
        out.append((np.array(o), np.array(a), np.array(r)))
    return out


def mean_r_hat(ensemble, obs, act):
    """The ensemble mean's r_hat, averaged over the steps."""
    _, members = ensemble
    x = np.concatenate([obs, act], 1)
    return float(np.mean(sum(forward(p, x)[0] for p in members) / len(members)))


def main(argv):
    if "--" not in argv:
        sys.exit("usage: cross_policy.py ENSEMBLE_RUN... -- POLICY_RUN...")
    k = argv.index("--")
    ensemble_runs, policy_runs = argv[:k], argv[k + 1 :]
    robots = {Path(r).name.split("__")[0] for r in ensemble_runs + policy_runs}
    if len(robots) != 1 or not robots <= GYM_IDS.keys():
        sys.exit(f"every run must be of one robot ({', '.join(GYM_IDS)}); got {sorted(robots)}")
    gym_id = GYM_IDS[robots.pop()]
    ensembles = {r: load_ensemble(f"{r}/reward_ensemble.safetensors") for r in ensemble_runs}
    print("policy".ljust(28), "true return", "steps", *[Path(e).name.ljust(24) for e in ensemble_runs])
    for p in policy_runs:
        eps = episodes(p, gym_id, 3)
        true = np.mean([r.sum() for _, _, r in eps])
        steps = np.mean([len(r) for _, _, r in eps])
        cells = [f"{np.mean([mean_r_hat(ensembles[e], o, a) for o, a, _ in eps]):+.4f}".ljust(24)
                 for e in ensemble_runs]
        print(Path(p).name.ljust(28), f"{true:11.1f}", f"{steps:5.0f}", *cells)


if __name__ == "__main__":
    main(sys.argv[1:])
