"""How much of each robot's true per-step reward a linear function of the step's observation
(o_t, o_{t+1} or their mean, `[agent] reward_obs`) and action explains: held-out R^2 of a
least-squares fit on 30,000 Gymnasium v5 steps per robot from random policies (Gaussian actions of
a random scale, or a sinusoidal stroke per joint plus noise, clipped to the box), a quarter held out.
Which input a linear reward model needs to be able to represent the true reward at all.

    .deps/venv/bin/python docs/analysis/reward_obs_fit.py
"""
import numpy as np, gymnasium as gym
rng = np.random.default_rng(0)
for robot in ["Hopper", "Walker2d", "HalfCheetah", "Swimmer", "Ant"]:
    env = gym.make(f"{robot}-v5")
    O = []; A = []; R = []; O2 = []
    k = env.action_space.shape[0]
    while len(R) < 30000:
        o, _ = env.reset(seed=int(rng.integers(1 << 30)))
        kind = rng.integers(2); ph = rng.uniform(0, 6.28, k); f = rng.uniform(0.05, 0.4); sd = rng.uniform(0.2, 1.0)
        for t in range(1000):
            a = rng.normal(0, sd, k) if kind == 0 else np.sin(f * t + ph) + rng.normal(0, 0.3, k)
            a = np.clip(a, -1, 1)
            o2, r, term, trunc, _ = env.step(a)
            O.append(o); A.append(a); R.append(r); O2.append(o2)
            o = o2
            if term or trunc:
                break
    O, A, R, O2 = map(np.array, (O, A, R, O2))
    n = len(R); idx = rng.permutation(n); tr = idx[: n * 3 // 4]; te = idx[n * 3 // 4:]
    out = []
    for name, X in [("o_t,a", np.hstack([O, A])), ("o_t+1,a", np.hstack([O2, A])),
                    ("mean,a", np.hstack([(O + O2) / 2, A])), ("mean,a^2", np.hstack([(O + O2) / 2, A, A**2])),
                    ("o_t,o_t+1,a,a^2", np.hstack([O, O2, A, A**2]))]:
        X1 = np.hstack([X, np.ones((n, 1))])
        w, *_ = np.linalg.lstsq(X1[tr], R[tr], rcond=None)
        p = X1[te] @ w
        out.append(f"{name} {1 - np.var(R[te] - p) / np.var(R[te]):.4f}")
    print(f"{robot:12s} n={n} std={R.std():.3f} | " + " | ".join(out), flush=True)
