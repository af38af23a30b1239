"""P(X > Y) from committed summaries, the report's probability of improvement: per robot the share
of (x, y) run pairs where x's final return is higher (ties count a half), averaged over robots;
95 % interval from 5,000 bootstrap resamples, each side's seeds resampled within each robot. Only
the seeds both sides ran count.

    .deps/venv/bin/python docs/analysis/prob_improvement.py \\
        hopper='results/scaled-bt-soft/hopper__rlhps-1400__s*.json','results/parity/hopper__rlhp-1400__s*.json' ...
"""
import glob
import json
import re
import sys

import numpy as np


def by_seed(pattern):
    out = {}
    for f in glob.glob(pattern):
        out[int(re.search(r"__s(\d+)\.json$", f).group(1))] = json.load(open(f))["final_return"]
    return out


def prob(x, y):
    return float(np.mean((x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])))


def main(args):
    rng = np.random.default_rng(0)
    sides = {}
    for a in args:
        robot, globs = a.split("=", 1)
        gx, gy = globs.split(",")
        x, y = by_seed(gx), by_seed(gy)
        seeds = sorted(set(x) & set(y))
        sides[robot] = (np.array([x[s] for s in seeds]), np.array([y[s] for s in seeds]))
        print(f"{robot}: seeds {seeds}; X {[round(x[s], 1) for s in seeds]}; "
              f"Y {[round(y[s], 1) for s in seeds]}; P {prob(*sides[robot]):.2f}")
    point = np.mean([prob(x, y) for x, y in sides.values()])
    boot = []
    for _ in range(5000):
        boot.append(np.mean([prob(rng.choice(x, len(x)), rng.choice(y, len(y)))
                             for x, y in sides.values()]))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    print(f"pooled over {len(sides)} robots: P(X > Y) = {point:.2f} [{lo:.2f}, {hi:.2f}]")


if __name__ == "__main__":
    main(sys.argv[1:])
