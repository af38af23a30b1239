"""Does a learned reward that is right early go with a good final return? For every committed
summary matching the pattern (default: Swimmer's RLHP-1400 runs with the linear reward model), the
on-policy correlation of the learned reward with the true one (`training.reward_true_corr`) at the
logged step nearest `at`, against the run's final return; prints each run, the Spearman
correlation between the two, and how many runs at or above / below `corr` ended at `good` or more.

    .deps/venv/bin/python docs/analysis/early_reward.py \\
        [--pattern 'results/*/swimmer__rlhp-1400__s*.json'] [--require 'activation = "identity"'] \\
        [--at 125000] [--corr 0.9] [--good 80]
"""

import argparse
import glob
import json

from scipy.stats import spearmanr


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pattern", default="results/*/swimmer__rlhp-1400__s*.json")
    ap.add_argument("--require", default='activation = "identity"',
                    help="text the run's config must contain ('' for any)")
    ap.add_argument("--at", type=int, default=125_000)
    ap.add_argument("--corr", type=float, default=0.9)
    ap.add_argument("--good", type=float, default=80.0)
    a = ap.parse_args()
    rows = []
    for f in sorted(glob.glob(a.pattern)):
        d = json.load(open(f))
        if a.require not in d.get("config", ""):
            continue
        c = d.get("training", {}).get("reward_true_corr")
        if not c or not c["steps"]:
            continue
        i = min(range(len(c["steps"])), key=lambda j: abs(c["steps"][j] - a.at))
        rows.append((d["grid"], d["seed"], d["final_return"], c["values"][i]))
    for grid, seed, ret, corr in rows:
        print(f"{grid:<36} s{seed:<3} final {ret:7.1f}  corr at {a.at} steps {corr:.3f}")
    if len(rows) < 3:
        print("fewer than three runs: nothing to correlate")
        return
    rho = spearmanr([r[3] for r in rows], [r[2] for r in rows])
    hi = [r[2] for r in rows if r[3] >= a.corr]
    lo = [r[2] for r in rows if r[3] < a.corr]
    print(f"{len(rows)} runs; Spearman(corr, final) {rho.statistic:.2f} (p {rho.pvalue:.2f})")
    print(f"corr >= {a.corr}: {sum(v >= a.good for v in hi)} of {len(hi)} ended at {a.good} or more; "
          f"below: {sum(v >= a.good for v in lo)} of {len(lo)}")


if __name__ == "__main__":
    main()
