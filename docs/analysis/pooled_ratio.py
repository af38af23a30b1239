"""Issue 16's pooled ratio to PPO from committed summaries: per robot, each run's final return over
the IQM of PPO's under the same settings (results/parity/<robot>__ppo__s*.json where the parity
grid ran PPO on the robot, otherwise results/paper/'s: the same settings there), the IQM of those
ratios per robot and pooled over robots, with 95 % bootstrap intervals (5,000 resamples, seeds
resampled within each robot).

    .deps/venv/bin/python docs/analysis/pooled_ratio.py \\
        hopper='results/parity/hopper__rlhp-1400__s*.json' ant='results/lever-action-squares/ant__rlhp-1400__s*.json' ...
"""
import glob
import json
import sys

import numpy as np
from scipy.stats import trim_mean


def iqm(v):
    return trim_mean(v, 0.25)


def returns(pattern):
    return np.array([json.load(open(f))["final_return"] for f in sorted(glob.glob(pattern))])


def ppo_iqm(robot, root="results"):
    for grid in ("parity", "paper"):
        r = returns(f"{root}/{grid}/{robot}__ppo__s*.json")
        if len(r):
            return iqm(r), grid
    raise SystemExit(f"no PPO summaries for {robot}")


def main(args):
    rng = np.random.default_rng(0)
    ratios = {}
    for arg in args:
        robot, pattern = arg.split("=", 1)
        runs = returns(pattern)
        if not len(runs):
            raise SystemExit(f"{robot}: no summaries match {pattern}")
        ppo, grid = ppo_iqm(robot)
        ratios[robot] = runs / ppo
        boot = [iqm(rng.choice(ratios[robot], len(runs))) for _ in range(5000)]
        print(f"{robot:12s} {len(runs)} runs {np.round(runs).astype(int).tolist()}  PPO IQM {ppo:.0f} "
              f"({grid})  ratio {iqm(ratios[robot]):.2f} [{np.percentile(boot, 2.5):.2f}, "
              f"{np.percentile(boot, 97.5):.2f}]")
    pooled = np.concatenate(list(ratios.values()))
    boot = [iqm(np.concatenate([rng.choice(v, len(v)) for v in ratios.values()])) for _ in range(5000)]
    print(f"pooled       {len(pooled)} runs  IQM of ratios {iqm(pooled):.2f} "
          f"[{np.percentile(boot, 2.5):.2f}, {np.percentile(boot, 97.5):.2f}]")


if __name__ == "__main__":
    main(sys.argv[1:])
