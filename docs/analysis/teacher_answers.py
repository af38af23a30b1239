"""Do a teacher's errors hurt the reward model itself? An offline test on a perfect RLHPS run's labels.

Takes a finished run labelled by the perfect `scaled` teacher and retrains the predictor's reward
MLP (reward_mlp.py, one member) on the same 80 % of its pairs with the answers changed as the
teachers would change them (seeded), so every variant sees the same clips and only the answers
differ: the perfect z; `noisy-slider` (z + N(0, 0.1), clamped to [0, 1], rounded to 0.1, as
labeler/src/teacher.rs); the noise alone; the rounding alone; the binary answer the `oracle` would
give on the same pairs (1, 0, or 0.5 on a tie); and `mistake` (10 % of the answers flipped, z
becomes 1 - z) on the scaled and on the binary answers. On the held-out
20 % it reports how well the clip sums of r_hat follow the clips' true returns (from the labeler's
outbox): Pearson and Spearman correlation, and the share of decisive pairs ordered as the true
returns order them. Averages over three training seeds.

    OMP_NUM_THREADS=1 .deps/venv/bin/python docs/analysis/teacher_answers.py runs/paper/halfcheetah__rlhps-1400__s1 [EPOCHS=40]
"""
import sqlite3
import sys

import numpy as np

from reward_mlp import forward, load_pairs, train

if len(sys.argv) < 2:
    sys.exit(__doc__)
run = sys.argv[1].rstrip("/")
epochs = int(sys.argv[2]) if len(sys.argv) > 2 else 40
XL, XR, Z, ids, _ = load_pairs(run)
outbox = sqlite3.connect(f'file:{run}/labeler-outbox.sqlite?mode=ro', uri=True)
returns = {lid: (lr, rr) for lid, lr, rr in
           outbox.execute('select label_id, left_return, right_return from made')}
missing = [i for i in ids if i not in returns]
if missing:
    sys.exit(f'{len(missing)} labels of {run}/preferences.sqlite are not in its outbox: '
             'give a run folder whose labeler-outbox.sqlite is intact')
RL = np.array([returns[i][0] for i in ids])
RR = np.array([returns[i][1] for i in ids])


def rank(x):
    r = np.empty(len(x))
    r[np.argsort(x)] = np.arange(len(x))
    return r


def answers(kind, rng):
    if kind == 'perfect z':
        return Z
    binary = np.where(RL > RR, 1.0, np.where(RL < RR, 0.0, 0.5))
    if kind == 'binary (oracle)':
        return binary
    if kind.startswith('mistake'):
        z = binary if 'binary' in kind else Z
        return np.where(rng.random(len(z)) < 0.1, 1.0 - z, z)
    z = Z
    if kind in ('noisy-slider', 'noise only'):
        z = np.clip(z + rng.normal(0.0, 0.1, len(z)), 0.0, 1.0)
    if kind in ('noisy-slider', 'rounding only'):
        z = np.round(z * 10) / 10
    return z


kinds = ['perfect z', 'noisy-slider', 'noise only', 'rounding only', 'mistake, z',
         'binary (oracle)', 'mistake, binary']
rows = {k: [] for k in kinds}
for seed in range(3):
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(Z))
    tr, te = perm[:int(0.8 * len(Z))], perm[int(0.8 * len(Z)):]
    true = np.concatenate([RL[te], RR[te]])
    decisive = RL[te] != RR[te]
    for kind in kinds:
        z = answers(kind, np.random.default_rng(100 + seed))
        p = train(np.random.default_rng(200 + seed), XL, XR, z, tr, epochs)
        hl = forward(p, XL[te])[0].sum(1)
        hr = forward(p, XR[te])[0].sum(1)
        hat = np.concatenate([hl, hr])
        pearson = np.corrcoef(hat, true)[0, 1]
        spearman = np.corrcoef(rank(hat), rank(true))[0, 1]
        ordered = ((hl > hr) == (RL[te] > RR[te]))[decisive].mean()
        rows[kind].append((pearson, spearman, ordered, np.abs(z[tr] - 0.5).mean()))
name = run.split('/')[-1]
for kind in kinds:
    pe, sp, acc, ext = np.mean(rows[kind], axis=0)
    print(f'{name}: {kind:16s} mean |z - 0.5| {ext:.3f}; held-out clips: Pearson {pe:.3f}, '
          f'Spearman {sp:.3f}, pairs ordered as the true returns {acc:.3f}')
