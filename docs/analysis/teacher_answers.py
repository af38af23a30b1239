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

With `--rules` (issue 17), every scaled rule x predictor loss on the same clips, under the perfect
teacher and under 10 % mistakes (the same flipped labels for every rule): the rules recompute z
from the outbox's true returns in the order the labels were made (labeler/src/scaled.rs:
algorithm1, margin, bradley-terry with tau = TAU x spread, and the binary oracle), so any run with
clips will do, RLHP or RLHPS; the losses are the predictor's (soft, rounded, margin with
MARGIN_SCALE, robust with ROBUST_BOUND; rounding is tried on Algorithm 1 only, since it makes every
other rule's answer the binary one). Prints one row per teacher x rule x loss: held-out share of
decisive pairs ordered as the true returns, Pearson and Spearman, mean of SEEDS training seeds.

    OMP_NUM_THREADS=1 .deps/venv/bin/python docs/analysis/teacher_answers.py --rules RUN [EPOCHS=40] [--seeds 3]
"""
import sqlite3
import sys

import numpy as np

from reward_mlp import forward, load_pairs, train

RULES_MODE = '--rules' in sys.argv[1:]
args = [a for a in sys.argv[1:] if a != '--rules']
SEEDS = 3
if '--seeds' in args:
    k = args.index('--seeds')
    SEEDS = int(args[k + 1])
    del args[k:k + 2]
if len(args) < 1:
    sys.exit(__doc__)
run = args[0].rstrip("/")
epochs = int(args[1]) if len(args) > 1 else 40
XL, XR, Z, ids, _ = load_pairs(run)
outbox = sqlite3.connect(f'file:{run}/labeler-outbox.sqlite?mode=ro', uri=True)
returns = {lid: (lr, rr) for lid, lr, rr in
           outbox.execute('select label_id, left_return, right_return from made')}
made_at = {lid: t for lid, t in outbox.execute('select label_id, created_unix_ms from made')}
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


# The scaled rules' defaults (run/src/config.rs: labeler.scaled_tau, predictor.margin_scale,
# predictor.robust_bound).
TAU = 0.1
MARGIN_SCALE = 1.0
ROBUST_BOUND = 2.3


def is_tie(a, b):
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def rule_answers(rule, left, right):
    """z of every pair under `rule`, the pairs given in the order they were labelled: the history R
    grows by both returns of each pair before its z (labeler/src/scaled.rs); spread = R_max -
    R_min, the ceil(0.1 N)-th and ceil(0.9 N)-th of R."""
    import bisect
    hist, out = [], []
    for l, r in zip(left, right):
        bisect.insort(hist, l)
        bisect.insort(hist, r)
        n = len(hist)
        lo, hi = hist[(n + 9) // 10 - 1], hist[(9 * n + 9) // 10 - 1]
        if is_tie(l, r):
            out.append(0.5)
            continue
        sign = 1.0 if l > r else -1.0
        if rule == 'binary':
            out.append(0.5 + 0.5 * sign)
            continue
        spread = 0.5 * hi - 0.5 * lo
        if is_tie(lo, hi) or not spread > 0:
            out.append(0.5 + 0.5 * sign)
            continue
        if rule == 'algorithm1':
            w = l if l > r else r
            out.append(0.5 + sign * 0.5 * min(max((0.5 * w - 0.5 * lo) / spread, 0.0), 1.0))
        elif rule == 'margin':
            out.append(0.5 + sign * 0.5 * min((0.5 * abs(l - r)) / spread, 1.0))
        elif rule == 'bradley-terry':
            out.append(0.5 + sign * (1 / (1 + np.exp(-abs(l - r) / (TAU * 2 * spread))) - 0.5))
        else:
            raise ValueError(rule)
    return np.array(out)


if RULES_MODE:
    # The labelling order: when each label was made (ties by the database's order).
    order = sorted(range(len(ids)), key=lambda k: (made_at[ids[k]], k))
    rules = {}
    for rule in ['binary', 'algorithm1', 'margin', 'bradley-terry']:
        z = np.empty(len(ids))
        z[order] = rule_answers(rule, RL[order], RR[order])
        rules[rule] = z
    kind = outbox.execute('select kind, teacher from made limit 1').fetchone()
    if kind == ('scaled', 'perfect'):
        # The recomputed Algorithm 1 is the run's own answers (f32 on the wire).
        err = np.abs(rules['algorithm1'] - Z).max()
        print(f'algorithm1 recomputed against the run\'s own z: max |difference| {err:.2e}')
    # Rounding makes every rule's answer but Algorithm 1's the binary one (the sign of z - 0.5
    # is the sign of R_left - R_right), and a margin on binary answers is a constant: those
    # cells are left out.
    combos = [('binary', 'soft'), ('binary', 'robust'),
              ('algorithm1', 'soft'), ('algorithm1', 'rounded'), ('algorithm1', 'margin'),
              ('algorithm1', 'robust'),
              ('margin', 'soft'), ('margin', 'margin'), ('margin', 'robust'),
              ('bradley-terry', 'soft'), ('bradley-terry', 'margin'), ('bradley-terry', 'robust')]
    table = {}
    for seed in range(SEEDS):
        rng = np.random.default_rng(seed)
        perm = rng.permutation(len(Z))
        tr, te = perm[:int(0.8 * len(Z))], perm[int(0.8 * len(Z)):]
        true = np.concatenate([RL[te], RR[te]])
        decisive = RL[te] != RR[te]
        flip = np.random.default_rng(100 + seed).random(len(Z)) < 0.1
        for teacher in ['perfect', 'mistake']:
            for rule, loss in combos:
                z0 = rules[rule]
                z = np.where(flip, 1.0 - z0, z0) if teacher == 'mistake' else z0
                p = train(np.random.default_rng(200 + seed), XL, XR, z, tr, epochs, loss=loss,
                          margin_scale=MARGIN_SCALE, robust_bound=ROBUST_BOUND)
                hl = forward(p, XL[te])[0].sum(1)
                hr = forward(p, XR[te])[0].sum(1)
                hat = np.concatenate([hl, hr])
                pearson = np.corrcoef(hat, true)[0, 1]
                spearman = np.corrcoef(rank(hat), rank(true))[0, 1]
                ordered = ((hl > hr) == (RL[te] > RR[te]))[decisive].mean()
                table.setdefault((teacher, rule, loss), []).append((ordered, pearson, spearman))
                sys.stdout.flush()
    name = run.split('/')[-1]
    for (teacher, rule, loss), vals in table.items():
        acc, pe, sp = np.mean(vals, axis=0)
        print(f'{name}: {teacher:8s} {rule:14s} {loss:8s} ordered {acc:.3f} Pearson {pe:.3f} '
              f'Spearman {sp:.3f} mean |z - 0.5| {np.abs(rules[rule] - 0.5).mean():.3f}')
    sys.exit(0)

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
