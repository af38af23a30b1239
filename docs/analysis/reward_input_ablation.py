"""Offline ablation of the reward model's input on a run's own labels.

Trains the predictor's reward MLP (reward_mlp.py: 2 x 64, LeakyReLU 0.01, soft Bradley-Terry loss
on z, Adam 3e-4, batches of 64, one member) in numpy on 80 % of a finished run's labelled pairs, with the full
input, with standardised inputs, and (Ant) without the 78 contact-force dimensions, and reports
the held-out accuracy and how much r_hat rises when every action is set to zero (in units of
r_hat's per-step standard deviation; docs/analysis/reward_terms.py gives the true reward's).

    OMP_NUM_THREADS=1 .deps/venv/bin/python docs/analysis/reward_input_ablation.py runs/paper/ant__rlhp-1400__s1 [EPOCHS=100]

About 2 minutes per variant at 100 epochs on one core (dev-2c). Seeded: the same run gives the same figures.
"""
import sys

import numpy as np

from reward_mlp import forward, load_pairs, train

if len(sys.argv) < 2:
    sys.exit(__doc__)
run = sys.argv[1].rstrip("/")
epochs = int(sys.argv[2]) if len(sys.argv) > 2 else 100
XL, XR, Z, _, OD = load_pairs(run)
P, T, D = XL.shape
rng = np.random.default_rng(0)
perm = rng.permutation(P)
ntr = int(0.8 * P)
tr, te = perm[:ntr], perm[ntr:]


def variant(cols, standardise):
    xl, xr = XL[..., cols], XR[..., cols]
    if standardise:
        flat = np.concatenate([xl[tr], xr[tr]]).reshape(-1, len(cols))
        m, s = flat.mean(0), flat.std(0) + 1e-6
    else:
        m, s = 0.0, 1.0
    xl, xr = (xl - m) / s, (xr - m) / s
    p = train(rng, xl, xr, Z, tr, epochs)
    rl = forward(p, xl[te])[0].sum(1)
    rr = forward(p, xr[te])[0].sum(1)
    dec = Z[te] != 0.5
    acc = ((rl > rr) == (Z[te] > 0.5))[dec].mean()
    steps = np.concatenate([XL[te], XR[te]]).reshape(-1, D)
    still = steps.copy()
    still[:, OD:] = 0
    r0 = forward(p, (steps[:, cols] - m) / s)[0]
    r1 = forward(p, (still[:, cols] - m) / s)[0]
    return acc, (r1 - r0).mean() / r0.std()


full = list(range(D))
variants = [('full input', full, False), ('full input, standardised', full, True)]
if OD == 105:
    nocf = list(range(27)) + list(range(OD, D))
    variants += [('no contact forces', nocf, False), ('no contact forces, standardised', nocf, True)]
for name, cols, st in variants:
    acc, rise = variant(cols, st)
    print(f'{run.split("/")[-1]}: {name:34s} held-out accuracy {acc:.3f}; zero actions raise r_hat by {rise:+.3f} sd')
