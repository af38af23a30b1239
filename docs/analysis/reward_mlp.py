"""The predictor's reward MLP in numpy, for offline analyses of a finished run's labels.

2 x 64 hidden units, LeakyReLU 0.01, the soft Bradley-Terry loss on z (or another of the predictor's
losses, `train(loss=...)`), Adam 3e-4 (`train(lr=...)`), batches of 64,
one member: the predictor's defaults (shared/src/reward_net/), without its ensemble and its
validation split. Used by reward_input_ablation.py, teacher_answers.py and reward_terms.py
(which evaluates a run's saved ensemble, read by `load_ensemble`, with `forward`).
"""
import json
import sqlite3
import struct

import numpy as np


def load_pairs(run):
    """Every labelled pair of a run, in the order the predictor stored them.

    Returns (XL, XR, Z, label_ids, obs_dim): XL and XR are (pairs, steps, obs_dim + act_dim).
    """
    db = sqlite3.connect(f'file:{run}/preferences.sqlite?mode=ro', uri=True)
    left, right, z, ids = [], [], [], []
    od = None
    for label_id, length, od, ad, lo, la, ro, ra, zz in db.execute(
            'select label_id,len,obs_dim,act_dim,left_obs,left_act,right_obs,right_act,z '
            'from preferences order by seq'):
        left.append(np.concatenate([np.frombuffer(lo, '<f4').reshape(length, od),
                                    np.frombuffer(la, '<f4').reshape(length, ad)], 1))
        right.append(np.concatenate([np.frombuffer(ro, '<f4').reshape(length, od),
                                     np.frombuffer(ra, '<f4').reshape(length, ad)], 1))
        z.append(zz)
        ids.append(label_id)
    return (np.array(left, dtype=np.float64), np.array(right, dtype=np.float64), np.array(z),
            np.array(ids), od)


TENSORS = ("fc1.weight", "fc1.bias", "fc2.weight", "fc2.bias", "out.weight", "out.bias")


def load_ensemble(path):
    """A saved reward ensemble (reward_ensemble.safetensors): its spec (a dict) and, per member,
    the six parameters of `forward` as float32 arrays, and a seventh entry, the activation's
    negative slope, where the spec says `activation = "identity"` (a linear reward model: 1.0);
    where it says `action_squares`, an eighth, the action count whose squares `forward` appends
    to its (obs, act) rows (the slope then 0.01 or 1.0).

    Reads both formats the predictor has written: one tensor per member and layer, named
    `member.<m>.fc1.weight` ... `member.<m>.out.bias`, and the older single `flat` tensor (every
    member's fc1.weight, fc1.bias, fc2.weight, fc2.bias, out.weight, out.bias in turn, row-major).
    """
    b = open(path, "rb").read()
    n = struct.unpack("<Q", b[:8])[0]
    header = json.loads(b[8 : 8 + n])
    data = b[8 + n :]
    spec = json.loads(header["__metadata__"]["spec"])
    squares = spec["act_dim"] if spec.get("action_squares", False) else 0
    i, h, m = spec["obs_dim"] + spec["act_dim"] + squares, spec["hidden"], spec["members"]
    shapes = ((h, i), (h,), (h, h), (h,), (1, h), (1,))

    def tensor(name, shape):
        t = header[name]
        if t["dtype"] != "F32" or tuple(t["shape"]) != shape:
            raise ValueError(f"{path}: {name} is {t['dtype']} {t['shape']}, expected F32 {list(shape)}")
        start, end = t["data_offsets"]
        return np.frombuffer(data[start:end], dtype="<f4").reshape(shape)

    if "flat" in header:
        flat = tensor("flat", (m * sum(int(np.prod(s)) for s in shapes),))
        members, o = [], 0
        for _ in range(m):
            parts = []
            for shape in shapes:
                size = int(np.prod(shape))
                parts.append(flat[o : o + size].reshape(shape))
                o += size
            members.append(parts)
    else:
        members = [[tensor(f"member.{k}.{name}", shape) for name, shape in zip(TENSORS, shapes)]
                   for k in range(m)]
    slope = 1.0 if spec.get("activation", "leaky-relu") == "identity" else 0.01
    if squares:
        members = [parts + [slope, squares] for parts in members]
    elif slope == 1.0:
        members = [parts + [1.0] for parts in members]
    return spec, members


def leaky(x):
    return np.where(x > 0, x, 0.01 * x)


def dleaky(x):
    return np.where(x > 0, 1.0, 0.01)


def init(rng, i, h=64):
    def u(fan_in, shape):
        return rng.uniform(-1 / np.sqrt(fan_in), 1 / np.sqrt(fan_in), shape)
    return [u(i, (h, i)), u(i, (h,)), u(h, (h, h)), u(h, (h,)), u(h, (1, h)), u(h, (1,))]


def forward(p, x):
    """r_hat of every step of x (..., dims), and what backward needs. A seventh entry of p is the
    activation's negative slope (`load_ensemble`: 1.0 for a linear model); without it LeakyReLU.
    An eighth is the action count k of a net that reads the actions' squares: each row of x is
    (obs, act) and the squares of its last k columns are appended before the first layer."""
    act = leaky if len(p) < 7 else (lambda v: np.where(v > 0, v, p[6] * v))
    if len(p) >= 8 and p[7]:
        x = np.concatenate([x, x[..., -p[7]:] ** 2], -1)
    a1 = x @ p[0].T + p[1]
    h1 = act(a1)
    a2 = h1 @ p[2].T + p[3]
    h2 = act(a2)
    r = (h2 @ p[4].T + p[5])[..., 0]
    return r, (x, a1, h1, a2, h2)


def backward(p, cache, g):
    """Parameter gradients from g = dLoss/dr, shaped like r."""
    x, a1, h1, a2, h2 = cache
    g = g[..., None]
    gw3 = (g * h2).reshape(-1, h2.shape[-1]).sum(0)[None]
    gb3 = g.sum(axis=tuple(range(g.ndim - 1)))
    ga2 = (g @ p[4]) * dleaky(a2)
    gw2 = ga2.reshape(-1, ga2.shape[-1]).T @ h1.reshape(-1, h1.shape[-1])
    gb2 = ga2.reshape(-1, ga2.shape[-1]).sum(0)
    ga1 = (ga2 @ p[2]) * dleaky(a1)
    gw1 = ga1.reshape(-1, ga1.shape[-1]).T @ x.reshape(-1, x.shape[-1])
    gb1 = ga1.reshape(-1, ga1.shape[-1]).sum(0)
    return [gw1, gb1, gw2, gb2, gw3, gb3]


def sigmoid(x):
    with np.errstate(over='ignore'):
        return 1 / (1 + np.exp(-x))


def kl(t, p):
    """KL((t, 1 - t) || (p, 1 - p)), 0 log 0 = 0."""
    p = np.clip(p, 1e-12, 1 - 1e-12)
    with np.errstate(divide='ignore', invalid='ignore'):
        a = np.where(t > 0, t * np.log(t / p), 0.0)
        b = np.where(t < 1, (1 - t) * np.log((1 - t) / (1 - p)), 0.0)
    return a + b


def loss_grad(loss, z, d, weight=None, margin_scale=1.0):
    """dLoss/dd of each pair's loss (d = R_left - R_right), divided by the batch's count, for the
    predictor's losses (shared/src/reward_net/loss.rs): soft, rounded, margin (-log sigmoid(s d -
    margin_scale 2|z - 0.5|) on the winning side s, soft on ties), robust (soft, weighted 0/1)."""
    if loss == 'soft':
        return (sigmoid(d) - z) / len(z)
    if loss == 'rounded':
        return (sigmoid(d) - (z >= 0.5)) / len(z)
    if loss == 'margin':
        s = np.sign(z - 0.5)
        m = margin_scale * 2 * np.abs(z - 0.5)
        g = np.where(s == 0, sigmoid(d) - 0.5, -s * sigmoid(m - s * d))
        return g / len(z)
    if loss == 'robust':
        return weight * (sigmoid(d) - z) / max(weight.sum(), 1.0)
    raise ValueError(loss)


def train(rng, xl, xr, z, train_idx, epochs, loss='soft', margin_scale=1.0, robust_bound=2.3, lr=3e-4):
    """Fits the MLP on the pairs train_idx of (xl, xr, z) with `loss` (default: the soft
    cross-entropy); returns its parameters. `robust` keeps, each epoch, the pairs whose KL(z ||
    sigmoid(d)) under the parameters at the epoch's start is at most robust_bound."""
    steps = xl.shape[1]
    p = init(rng, xl.shape[-1])
    m = [np.zeros_like(q) for q in p]
    v = [np.zeros_like(q) for q in p]
    t = 0
    trust = np.ones(len(z))
    for _ in range(epochs):
        if loss == 'robust':
            d_all = forward(p, xl[train_idx])[0].sum(1) - forward(p, xr[train_idx])[0].sum(1)
            trust = np.zeros(len(z))
            trust[train_idx] = (kl(z[train_idx], sigmoid(d_all)) <= robust_bound).astype(float)
        idx = rng.permutation(train_idx)
        for b in range(0, len(idx), 64):
            bi = idx[b:b + 64]
            if loss == 'robust' and trust[bi].sum() == 0:
                continue
            rl, cl = forward(p, xl[bi])
            rr, cr = forward(p, xr[bi])
            d = rl.sum(1) - rr.sum(1)
            gd = loss_grad(loss, z[bi], d, trust[bi], margin_scale)
            gl = backward(p, cl, np.repeat(gd[:, None], steps, 1))
            gr = backward(p, cr, np.repeat(-gd[:, None], steps, 1))
            t += 1
            for k in range(6):
                g = gl[k] + gr[k]
                m[k] = 0.9 * m[k] + 0.1 * g
                v[k] = 0.999 * v[k] + 0.001 * g * g
                p[k] -= lr * (m[k] / (1 - 0.9 ** t)) / (np.sqrt(v[k] / (1 - 0.999 ** t)) + 1e-8)
    return p
