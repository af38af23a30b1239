"""Gymnasium 1.4.0 as the test oracle for shared::envs (run with .deps/venv/bin/python).

Reads one JSON request on stdin and writes one JSON answer on stdout. Modes:

Every mode takes an optional "kwargs": the constructor arguments for gym.make(env, **kwargs)
(a list becomes a tuple, the strings "inf" and "-inf" in it floats, as JSON has no infinity).

- trajectories: {"mode", "env", "episodes": [{"qpos", "qvel", "actions"}]}: for each episode,
  env.reset() then set_state(qpos, qvel), then step through the actions until terminated or
  truncated. Answers {"episodes": [{"obs0", "steps": [{"obs", "reward", "terms",
  "terminated", "truncated"}]}]}.
- resets: {"mode", "env", "n", "seed"}: qpos/qvel right after n resets (the first seeded).
- bench: {"mode", "env", "steps", "seed"}: env.step with action_space.sample(), resets on
  episode end; answers {"steps_per_sec"}.
"""

import json
import sys
import time

import gymnasium as gym
import numpy as np

TERM_KEYS = {"forward": "reward_forward", "ctrl": "reward_ctrl", "survive": "reward_survive", "contact": "reward_contact"}


def number(x):
    return float(x) if x in ("inf", "-inf") else x


def make(req):
    kwargs = {k: tuple(number(x) for x in v) if isinstance(v, list) else number(v) for k, v in req.get("kwargs", {}).items()}
    return gym.make(req["env"], **kwargs)


def trajectories(req):
    env = make(req)
    out = []
    for ep in req["episodes"]:
        env.reset(seed=0)
        env.unwrapped.set_state(np.array(ep["qpos"], dtype=np.float64), np.array(ep["qvel"], dtype=np.float64))
        obs0 = env.unwrapped._get_obs()
        steps = []
        for a in ep["actions"]:
            obs, reward, terminated, truncated, info = env.step(np.array(a, dtype=np.float64))
            steps.append(
                {
                    "obs": [float(x) for x in obs],
                    "reward": float(reward),
                    "terms": {k: float(info.get(v, 0.0)) for k, v in TERM_KEYS.items()},
                    "terminated": bool(terminated),
                    "truncated": bool(truncated),
                }
            )
            if terminated or truncated:
                break
        out.append({"obs0": [float(x) for x in obs0], "steps": steps})
    return {"episodes": out}


def resets(req):
    env = make(req)
    qpos, qvel = [], []
    for i in range(req["n"]):
        env.reset(seed=req["seed"] if i == 0 else None)
        qpos.append([float(x) for x in env.unwrapped.data.qpos])
        qvel.append([float(x) for x in env.unwrapped.data.qvel])
    return {"qpos": qpos, "qvel": qvel}


def bench(req):
    env = gym.make(req["env"])
    env.reset(seed=req["seed"])
    env.action_space.seed(req["seed"])
    n = req["steps"]
    start = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return {"steps_per_sec": n / (time.perf_counter() - start)}


def main():
    req = json.load(sys.stdin)
    mode = {"trajectories": trajectories, "resets": resets, "bench": bench}.get(req.get("mode"))
    if mode is None:
        sys.exit(f"unknown mode {req.get('mode')!r}: use trajectories, resets or bench")
    json.dump(mode(req), sys.stdout)


if __name__ == "__main__":
    main()
