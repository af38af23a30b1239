"""Offline ablation of the reward model's input on a run's own labels.

Trains the predictor's reward MLP (2 x 64, LeakyReLU 0.01, soft Bradley-Terry loss on z, Adam
3e-4, batches of 64, one member) in numpy on 80 % of a finished run's labelled pairs, with the full
input, with standardised inputs, and (Ant) without the 78 contact-force dimensions, and reports
the held-out accuracy and how much r_hat rises when every action is set to zero (in units of
r_hat's per-step standard deviation; docs/analysis/reward_terms.py gives the true reward's).

    OMP_NUM_THREADS=1 .deps/venv/bin/python docs/analysis/reward_input_ablation.py runs/paper/ant__rlhp-1400__s1 [EPOCHS=100]

About 2 minutes per variant at 100 epochs on one core (dev-2c). Seeded: the same run gives the same figures.
"""
import sqlite3
import sys

import numpy as np

if len(sys.argv) < 2:
    sys.exit(__doc__)
run = sys.argv[1].rstrip("/")
epochs = int(sys.argv[2]) if len(sys.argv) > 2 else 100
db = sqlite3.connect(f'file:{run}/preferences.sqlite?mode=ro', uri=True)
L_, R_, Z = [], [], []
for length, od, ad, lo, la, ro, ra, z in db.execute('select len,obs_dim,act_dim,left_obs,left_act,right_obs,right_act,z from preferences order by seq'):
    L_.append(np.concatenate([np.frombuffer(lo,'<f4').reshape(length,od), np.frombuffer(la,'<f4').reshape(length,ad)],1))
    R_.append(np.concatenate([np.frombuffer(ro,'<f4').reshape(length,od), np.frombuffer(ra,'<f4').reshape(length,ad)],1))
    Z.append(z)
XL, XR, Z = np.array(L_, dtype=np.float64), np.array(R_, dtype=np.float64), np.array(Z)
P, T, D = XL.shape; OD = od
rng = np.random.default_rng(0); perm = rng.permutation(P); ntr = int(0.8*P); tr, te = perm[:ntr], perm[ntr:]
lk = lambda x: np.where(x > 0, x, 0.01*x)
dlk = lambda x: np.where(x > 0, 1.0, 0.01)
def init(i, h=64):
    u = lambda fi, shape: rng.uniform(-1/np.sqrt(fi), 1/np.sqrt(fi), shape)
    return [u(i,(h,i)), u(i,(h,)), u(h,(h,h)), u(h,(h,)), u(h,(1,h)), u(h,(1,))]
def fwd(p, x):
    a1 = x@p[0].T+p[1]; h1 = lk(a1); a2 = h1@p[2].T+p[3]; h2 = lk(a2); r = (h2@p[4].T+p[5])[...,0]
    return r, (x,a1,h1,a2,h2)
def bwd(p, cache, g):  # g: dL/dr, same shape as r
    x,a1,h1,a2,h2 = cache; g = g[...,None]
    gw3 = (g*h2).reshape(-1,h2.shape[-1]).sum(0)[None]; gb3 = g.sum(axis=tuple(range(g.ndim-1)))
    gh2 = g@p[4]; ga2 = gh2*dlk(a2)
    gw2 = ga2.reshape(-1,ga2.shape[-1]).T@h1.reshape(-1,h1.shape[-1]); gb2 = ga2.reshape(-1,ga2.shape[-1]).sum(0)
    gh1 = ga2@p[2]; ga1 = gh1*dlk(a1)
    gw1 = ga1.reshape(-1,ga1.shape[-1]).T@x.reshape(-1,x.shape[-1]); gb1 = ga1.reshape(-1,ga1.shape[-1]).sum(0)
    return [gw1,gb1,gw2,gb2,gw3,gb3]
def train(cols, standardise):
    xl, xr = XL[...,cols], XR[...,cols]
    if standardise:
        flat = np.concatenate([xl[tr], xr[tr]]).reshape(-1, len(cols)); m, s = flat.mean(0), flat.std(0)+1e-6
    else:
        m, s = 0.0, 1.0
    xl, xr = (xl-m)/s, (xr-m)/s
    p = init(len(cols)); mo = [np.zeros_like(q) for q in p]; ve = [np.zeros_like(q) for q in p]; t = 0
    for ep in range(epochs):
        idx = rng.permutation(tr)
        for b in range(0, len(idx), 64):
            bi = idx[b:b+64]; rl, cl = fwd(p, xl[bi]); rr, cr = fwd(p, xr[bi])
            d = rl.sum(1)-rr.sum(1); q = 1/(1+np.exp(-d)); gd = (q - Z[bi])/len(bi)
            gl = bwd(p, cl, np.repeat(gd[:,None], T, 1)); gr = bwd(p, cr, np.repeat(-gd[:,None], T, 1))
            t += 1
            for k in range(6):
                g = gl[k]+gr[k]; mo[k] = 0.9*mo[k]+0.1*g; ve[k] = 0.999*ve[k]+0.001*g*g
                p[k] -= 3e-4*(mo[k]/(1-0.9**t))/(np.sqrt(ve[k]/(1-0.999**t))+1e-8)
    rl = fwd(p, xl[te])[0].sum(1); rr = fwd(p, xr[te])[0].sum(1)
    dec = Z[te] != 0.5
    acc = ((rl > rr) == (Z[te] > 0.5))[dec].mean()
    steps = np.concatenate([XL[te], XR[te]]).reshape(-1, D)
    still = steps.copy(); still[:, OD:] = 0
    r0 = fwd(p, (steps[:, cols]-m)/s)[0]; r1 = fwd(p, (still[:, cols]-m)/s)[0]
    return acc, (r1-r0).mean()/r0.std()
full = list(range(D))
variants = [('full input', full, False), ('full input, standardised', full, True)]
if OD == 105:
    nocf = list(range(27)) + list(range(OD, D))
    variants += [('no contact forces', nocf, False), ('no contact forces, standardised', nocf, True)]
for name, cols, st in variants:
    acc, rise = train(cols, st)
    print(f'{run.split("/")[-1]}: {name:34s} held-out accuracy {acc:.3f}; zero actions raise r_hat by {rise:+.3f} sd')
