"""The policy's entropy and the learned reward's on-policy correlation over training, from summaries.

Reads committed run summaries (`results/<grid>/<run>.json`, their `training` series: the agent's
`losses/entropy` and `reward/true_corr`, 20 points each) and prints, per run, both at the points
nearest 10 %, 30 %, 50 % and 100 % of the step budget, and the final return: where a learned
reward's policy settles (its entropy falls) before its reward model follows the true reward.

    python3 docs/analysis/policy_entropy.py results/paper/swimmer__ppo__s4.json results/lever-entropy/swimmer__*.json

Summaries from before the series were recorded are skipped with a note (re-summarise their run
folders with `rlhps-experiment summarize RUN...` where the folders still exist).
"""

import json
import sys

FRACTIONS = (0.1, 0.3, 0.5, 1.0)


def at(series, step):
    """The series' value at the bin nearest `step` (None without the series)."""
    if not series or not series["steps"]:
        return None
    i = min(range(len(series["steps"])), key=lambda k: abs(series["steps"][k] - step))
    return series["values"][i]


def fmt(x):
    return "-" if x is None else f"{x:6.2f}"


def main(paths):
    head = " | ".join(f"{int(f * 100):3d} %: entropy / corr" for f in FRACTIONS)
    print(f"{'run':48s} | {head} | final return")
    for p in paths:
        with open(p) as f:
            s = json.load(f)
        t = s.get("training")
        name = f"{s['grid']}/{s['name']}"
        if t is None:
            print(f"{name:48s} | (no training series: summarised before they were recorded)")
            continue
        cells = []
        for frac in FRACTIONS:
            step = frac * s["total_timesteps"]
            cells.append(
                f"{fmt(at(t.get('entropy'), step))} / {fmt(at(t.get('reward_true_corr'), step))}"
            )
        print(f"{name:48s} | " + " | ".join(cells) + f" | {s['final_return']:.1f}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
