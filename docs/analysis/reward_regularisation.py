"""Offline filter for the reward model's regularisation on a run's own labels (issue 16).

Trains the predictor's reward MLP (reward_mlp.py, one member, Adam 3e-4, batches of 64) on the
first 80 % of a finished run's labelled pairs in the order they were labelled and tests on the
last 20 % (clips of a later policy: the shift the agent's reward meets), with decoupled weight
decay (AdamW: p -= lr wd p each step) at several strengths, and reports the train loss, the
held-out loss and the held-out accuracy on decisive pairs after each block of epochs.

    OMP_NUM_THREADS=1 .deps/venv/bin/python docs/analysis/reward_regularisation.py RUN [EPOCHS=60] [WD,...]

Seeded: the same run gives the same figures.
"""
import sys

import numpy as np

import reward_mlp as rm

if len(sys.argv) < 2:
    sys.exit(__doc__)
run = sys.argv[1].rstrip("/")
epochs = int(sys.argv[2]) if len(sys.argv) > 2 else 60
wds = [float(w) for w in sys.argv[3].split(",")] if len(sys.argv) > 3 else [0.0, 0.1, 1.0, 10.0]
XL, XR, Z, _, _ = rm.load_pairs(run)
P = len(Z)
ntr = int(0.8 * P)
tr, te = np.arange(ntr), np.arange(ntr, P)


def evaluate(p, idx):
    d = rm.forward(p, XL[idx])[0].sum(1) - rm.forward(p, XR[idx])[0].sum(1)
    q = np.clip(rm.sigmoid(d), 1e-7, 1 - 1e-7)
    loss = -(Z[idx] * np.log(q) + (1 - Z[idx]) * np.log(1 - q)).mean()
    dec = Z[idx] != 0.5
    acc = ((d > 0) == (Z[idx] > 0.5))[dec].mean()
    return loss, acc


for wd in wds:
    rng = np.random.default_rng(0)
    p = rm.init(rng, XL.shape[-1])
    m = [np.zeros_like(q) for q in p]
    v = [np.zeros_like(q) for q in p]
    t = 0
    steps = XL.shape[1]
    row = []
    for ep in range(1, epochs + 1):
        idx = rng.permutation(tr)
        for b in range(0, len(idx), 64):
            bi = idx[b:b + 64]
            rl, cl = rm.forward(p, XL[bi])
            rr, cr = rm.forward(p, XR[bi])
            gd = rm.loss_grad('soft', Z[bi], rl.sum(1) - rr.sum(1))
            gl = rm.backward(p, cl, np.repeat(gd[:, None], steps, 1))
            gr = rm.backward(p, cr, np.repeat(-gd[:, None], steps, 1))
            t += 1
            for k in range(6):
                g = gl[k] + gr[k]
                m[k] = 0.9 * m[k] + 0.1 * g
                v[k] = 0.999 * v[k] + 0.001 * g * g
                p[k] -= 3e-4 * (m[k] / (1 - 0.9 ** t)) / (np.sqrt(v[k] / (1 - 0.999 ** t)) + 1e-8)
                p[k] -= 3e-4 * wd * p[k]
        if ep in (5, 10, 20, 40, 60, 100, 200) or ep == epochs:
            trl, _ = evaluate(p, tr)
            tel, tea = evaluate(p, te)
            row.append(f"ep {ep}: train {trl:.3f} test {tel:.3f} acc {tea:.3f}")
    print(f"{run} wd {wd}: " + " | ".join(row), flush=True)
