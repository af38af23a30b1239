"""How close to the true reward's direction can a linear reward get from a run's labels, and how
close does the predictor's way of fitting it get?

For RUN (a run folder with preferences.sqlite, its clips as the learned reward read them), on the
first k labels in the order the predictor stored them:

- `logistic`: Bradley-Terry on the clips' summed inputs, fitted to convergence (Newton, L2 1e-3 on
  standardised differences): what the labels themselves say;
- `net`: the predictor's member as `reward_mlp.py` replicates it, with the identity activation
  (`predictor.activation = "identity"`: a product of three layers, 64 wide), the soft loss, Adam,
  trained from its random start for a number of epochs, on raw or standardised inputs
  (`predictor.normalize_inputs`) at a step size: what a round of the predictor gets.

Prints each fit's cosine with the unit vector on input column COL (default 3: on Swimmer the root's
x velocity, qvel[0] of the observation, or with `agent.reward_obs = "step"` the step's mean x
velocity) and the fitted weights over the observation columns, scaled to the largest.

    .deps/venv/bin/python docs/analysis/linear_fit_by_labels.py RUN [COL]

With `--first-round K`: how well the predictor's linear member, fitted on the first K labels
(a first round on the schedule's up-front labels) for a number of epochs, orders the run's
labels from index 700 on (the decisive ones): how far a first round of 4 epochs (a round of the
default) or of `pretrain_epochs` gets, against logistic regression on all the labels.

    .deps/venv/bin/python docs/analysis/linear_fit_by_labels.py RUN --first-round 175

Needs numpy (the project's venv).
"""
import sys

import numpy as np

import reward_mlp
from reward_mlp import load_pairs, train

reward_mlp.leaky = lambda v: v
reward_mlp.dleaky = lambda v: np.ones_like(v)


def logistic(d, y, l2=1e-3):
    """Bradley-Terry weights of the summed-input differences d for answers y (Newton)."""
    sd = d.std(0) + 1e-12
    x = d / sd
    w = np.zeros(x.shape[1])
    for _ in range(100):
        p = 1 / (1 + np.exp(-x @ w))
        g = x.T @ (p - y) / len(y) + l2 * w
        h = (x.T * (p * (1 - p))) @ x / len(y) + l2 * np.eye(len(w))
        w -= np.linalg.solve(h, g)
    return w / sd


def net(xl, xr, z, k, epochs, lr, standardise, seed=1):
    """The predictor's linear member trained on the first k pairs; its effective weights."""
    if standardise:
        rows = np.concatenate([xl[:k], xr[:k]]).reshape(-1, xl.shape[-1])
        mu, sd = rows.mean(0), rows.std(0) + 1e-6
        xl, xr = (xl - mu) / sd, (xr - mu) / sd
    else:
        sd = np.ones(xl.shape[-1])
    p = train(np.random.default_rng(seed), xl, xr, z, np.arange(k), epochs, lr=lr)
    w1, _, w2, _, w3, _ = p[:6]
    return (w3 @ w2 @ w1).ravel() / sd


def show(name, w, col, od):
    cos = w[col] / np.linalg.norm(w)
    scaled = " ".join(f"{x:+.2f}" for x in (w / np.abs(w).max())[:od])
    print(f"  {name:34s} cos {cos:.3f}  weights {scaled}")


def first_round(run, k, held_from=700):
    """Held-out ordering accuracy of the linear member after a first round on k labels."""
    xl, xr, z, _, _ = load_pairs(run)
    d = xl.sum(1) - xr.sum(1)
    decisive = np.arange(len(z)) >= held_from
    decisive &= z != 0.5

    def acc(w):
        return np.mean((d[decisive] @ w > 0) == (z[decisive] > 0.5))

    print(f"{run}: {len(z)} pairs; ordering of labels {held_from}-{len(z)} ({decisive.sum()} decisive)")
    print(f"  logistic on all {len(z)} labels: {acc(logistic(d, z)):.3f}")
    print(f"  logistic on the first {k}:      {acc(logistic(d[:k], z[:k])):.3f}")
    for epochs, lr in [(4, 3e-4), (20, 3e-4), (200, 3e-4), (4, 3e-3), (20, 3e-3)]:
        print(f"  net, {epochs} epochs, Adam {lr:g}: {acc(net(xl, xr, z, k, epochs, lr, False)):.3f}")


def main(argv):
    if len(argv) == 3 and argv[1] == "--first-round":
        return first_round(argv[0], int(argv[2]))
    if not argv:
        sys.exit("usage: linear_fit_by_labels.py RUN [COL] | RUN --first-round K")
    run, col = argv[0], int(argv[1]) if len(argv) > 1 else 3
    xl, xr, z, _, od = load_pairs(run)
    d = xl.sum(1) - xr.sum(1)
    print(f"{run}: {len(z)} pairs, {od} observation columns, column {col}")
    for k in [100, 350, 1400]:
        if k > len(z):
            continue
        print(f"first {k} labels")
        show("logistic", logistic(d[:k], z[:k]), col, od)
        for epochs, lr, std in [(4, 3e-4, False), (100, 3e-4, False), (4, 3e-3, True),
                                (20, 3e-3, True), (100, 3e-3, True)]:
            name = f"net, {epochs} epochs, Adam {lr:g}{', std' if std else ''}"
            show(name, net(xl, xr, z, k, epochs, lr, std), col, od)


if __name__ == "__main__":
    main(sys.argv[1:])
