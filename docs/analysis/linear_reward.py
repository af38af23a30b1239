"""Does a linear reward model, fitted to a run's labels, rank policies no label showed as the true
reward does, where the MLP fitted to the same labels does not?

Refits the predictor's reward net (reward_mlp.py: 2 x 64, one member, the soft loss, 40 epochs on
a random 80 % of the run's pairs) twice on the labels of RUN: with LeakyReLU (the default) and
with the identity (`predictor.activation = "identity"`: a deep linear network, so r_hat is linear
in obs and act). Prints each fit's held-out accuracy on the other 20 %, then, for every POLICY run
(its final checkpoint, two deterministic Gymnasium episodes), the true return and each fit's mean
per-step r_hat, and each fit's Spearman correlation between the two over the policies.

    OMP_NUM_THREADS=1 .deps/venv/bin/python docs/analysis/linear_reward.py \
        runs/parity/swimmer__rlhp-1400__s5 \
        runs/parity/swimmer__rlhp-1400__s{4..8} runs/parity/swimmer__ppo__s{4..8}

Every run must be of one robot. Needs numpy, scipy and gymnasium (the project's venv).
"""
import sys
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

import reward_mlp
from cross_policy import GYM_IDS, episodes
from reward_mlp import forward, load_pairs, train


def fit(slope, xl, xr, z, tr, epochs):
    """The reward net with this negative slope, fitted on pairs tr; its parameters with the slope."""
    reward_mlp.leaky = lambda v: np.where(v >= 0, v, slope * v)
    reward_mlp.dleaky = lambda v: np.where(v >= 0, 1.0, slope)
    p = train(np.random.default_rng(1), xl, xr, z, tr, epochs)
    return p[:6] + [slope]


def main(argv):
    if len(argv) < 2:
        sys.exit("usage: linear_reward.py LABELLED_RUN POLICY_RUN...")
    run, policies = argv[0], argv[1:]
    robots = {Path(r).name.split("__")[0] for r in [run] + policies}
    if len(robots) != 1 or not robots <= GYM_IDS.keys():
        sys.exit(f"every run must be of one robot ({', '.join(GYM_IDS)}); got {sorted(robots)}")
    gym_id = GYM_IDS[robots.pop()]
    xl, xr, z, _, _ = load_pairs(run)
    idx = np.random.default_rng(0).permutation(len(z))
    tr, te = idx[: int(0.8 * len(z))], idx[int(0.8 * len(z)) :]
    fits = {"mlp": fit(0.01, xl, xr, z, tr, 40), "linear": fit(1.0, xl, xr, z, tr, 40)}
    for name, p in fits.items():
        d = forward(p, xl[te])[0].sum(1) - forward(p, xr[te])[0].sum(1)
        decisive = np.abs(z[te] - 0.5) > 1e-9
        acc = np.mean((d[decisive] > 0) == (z[te][decisive] > 0.5))
        print(f"{name}: held-out accuracy {acc:.3f}")
    rows = []
    for pol in policies:
        eps = episodes(pol, gym_id, 2)
        true = np.mean([r.sum() for _, _, r in eps])
        cells = {n: float(np.mean(np.concatenate([forward(p, np.concatenate([o, a], 1))[0]
                                                  for o, a, _ in eps])))
                 for n, p in fits.items()}
        rows.append((true, cells))
        print(Path(pol).name.ljust(28), f"{true:8.1f}",
              *[f"{n} {v:+.3f}" for n, v in cells.items()], flush=True)
    for n in fits:
        rho = spearmanr([t for t, _ in rows], [c[n] for _, c in rows]).correlation
        print(f"{n}: Spearman(true return, mean r_hat) over the policies {rho:.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
