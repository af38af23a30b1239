"""Reference values for `agent/src/optim.rs`'s Adam test, from Kingma & Ba (2015), Algorithm 1,
with PyTorch's placement of eps (torch.optim.Adam: p -= lr / (1 - b1^t) * m / (sqrt(v) /
sqrt(1 - b2^t) + eps), i.e. eps added to sqrt(v_hat)) and torch.nn.utils.clip_grad_norm_'s
clipping over all parameters (coef = max_norm / (norm + 1e-6), applied when below 1). float64.

Run: .deps/venv/bin/python tests/oracle/adam_reference.py   (prints the Rust table of the test)
"""
import numpy as np

LR = [0.03, 0.03, 0.02, 0.03, 0.01, 0.03]  # one lr per step (PPO anneals it)
B1, B2, EPS, MAX_NORM = 0.8, 0.95, 1e-3, 1.0
# Two parameters, clipped by their global norm. Gradients change sign across steps, one is 0 at
# a step (its moments only decay) and steps 1, 3 and 6 exceed MAX_NORM (clipped).
P0 = [np.array([0.5, -1.5, 2.0]), np.array([0.25, -0.75])]
G = [
    ([1.5, -0.25, 0.5], [0.125, 0.75]),
    ([-0.5, 0.125, -0.25], [0.0625, -0.5]),
    ([2.0, 0.5, -1.0], [-0.75, 0.25]),
    ([-0.25, -0.125, 0.0], [0.5, 0.0625]),
    ([0.75, 0.25, 0.375], [-0.25, -0.125]),
    ([-1.25, 1.0, 0.75], [1.0, -0.5]),
]

p = [x.copy() for x in P0]
m = [np.zeros_like(x) for x in P0]
v = [np.zeros_like(x) for x in P0]
rows = []
for t, (lr, gs) in enumerate(zip(LR, G), start=1):
    g = [np.array(x) for x in gs]
    norm = np.sqrt(sum((x * x).sum() for x in g))
    coef = min(MAX_NORM / (norm + 1e-6), 1.0)
    for i in range(2):
        gi = g[i] * coef
        m[i] = B1 * m[i] + (1 - B1) * gi
        v[i] = B2 * v[i] + (1 - B2) * gi * gi
        m_hat = m[i] / (1 - B1**t)
        v_hat = v[i] / (1 - B2**t)
        p[i] = p[i] - lr * m_hat / (np.sqrt(v_hat) + EPS)
    rows.append((norm, [x.copy() for x in p]))

for norm, ps in rows:
    a, b = ps
    print("(%r, [%s], [%s])," % (float(norm), ", ".join(repr(float(x)) for x in a), ", ".join(repr(float(x)) for x in b)))
