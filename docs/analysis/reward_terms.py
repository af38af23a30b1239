"""What a run's learned reward weighs: its clip sums fitted on the true reward's terms.

Reads a finished run folder (preferences.sqlite: every labelled clip's observations and actions;
reward_ensemble.safetensors: the last published ensemble), evaluates the ensemble mean on every
step of every labelled clip, and fits the clip sums of r_hat by least squares on the clip sums of
Gymnasium v5's reward terms, recomputed from the observations (x-velocity from qvel, the control
cost from the clipped actions, Ant's contact cost from cfrc_ext). In the true reward every term
weighs 1 relative to the forward term (costs enter with -1), so a fitted cost weight well above
-1 means the learned reward undercharges that cost. It also sets every action to zero and reports
how much r_hat rises, in units of its per-step standard deviation, beside how much the true reward
rises (the control cost saved, in units of the true reward's per-step standard deviation): the
step-level incentive PPO sees to act gently.

    .deps/venv/bin/python docs/analysis/reward_terms.py runs/paper/ant__rlhp-1400__s1 [...]

Needs numpy (the project's venv has it, `deploy/rlhps setup`).
"""

import sys
from pathlib import Path

import numpy as np

from reward_mlp import forward, load_ensemble, load_pairs

# Gymnasium v5 defaults: (index of the x-velocity in the observation, control-cost weight,
# contact-cost weight, index where cfrc_ext begins or None).
ROBOTS = {
    "hopper": (5, 1e-3, 0.0, None),
    "walker2d": (8, 1e-3, 0.0, None),
    "halfcheetah": (8, 0.1, 0.0, None),
    "swimmer": (3, 1e-4, 0.0, None),
    "ant": (13, 0.5, 5e-4, 27),
}


def ensemble(path):
    _, members = load_ensemble(path)
    m = len(members)

    def r_hat(x):
        return sum(forward(p, x)[0] for p in members) / m

    return r_hat


def clips(run):
    """Every labelled clip (left, right of each pair in turn): observations and actions, float32."""
    xl, xr, _, _, od = load_pairs(run)
    x = np.stack([xl, xr], 1).reshape(-1, *xl.shape[1:]).astype(np.float32)
    return x[..., :od], x[..., od:]


def analyse(run):
    run = Path(run)
    robot = run.name.split("__")[0]
    for f in ("preferences.sqlite", "reward_ensemble.safetensors"):
        if not (run / f).is_file():
            sys.exit(f"{run} has no {f}: give the folder of a finished run with a learned reward (not PPO)")
    if robot not in ROBOTS:
        sys.exit(f"{run.name}: the folder name must begin with a robot ({', '.join(ROBOTS)})")
    vel_i, ctrl_w, contact_w, cfrc_i = ROBOTS[robot]
    obs, act = clips(run)
    n, length, _ = obs.shape
    r_hat = ensemble(run / "reward_ensemble.safetensors")
    steps = np.concatenate([obs, act], 2).reshape(n * length, -1)
    per_step = r_hat(steps)
    still = steps.copy()
    still[:, obs.shape[2] :] = 0.0
    rise_hat = (r_hat(still) - per_step).mean() / per_step.std()
    r = per_step.reshape(n, length)[:, :-1].sum(1)
    # The term of step t is read after its action: velocity and contacts from obs[t + 1].
    terms = {
        "x-velocity": obs[:, 1:, vel_i].sum(1),
        "-ctrl cost": -ctrl_w * (np.clip(act[:, :-1], -1, 1) ** 2).sum((1, 2)),
    }
    if cfrc_i is not None:
        terms["-contact cost"] = -contact_w * (np.clip(obs[:, 1:, cfrc_i:], -1, 1) ** 2).sum((1, 2))
    true = sum(terms.values())
    x = np.stack(list(terms.values()) + [np.ones(n)], 1)
    coef, *_ = np.linalg.lstsq(x, r, rcond=None)
    fit = ", ".join(f"{k} {c / coef[0]:+.2f}" for k, c in zip(terms, coef))
    spread = ", ".join(f"{k} {v.std():.2f}" for k, v in terms.items())
    mean_ctrl = -terms["-ctrl cost"].mean() / (length - 1)
    true_step = obs[:, 1:, vel_i] - ctrl_w * (np.clip(act[:, :-1], -1, 1) ** 2).sum(2)
    if cfrc_i is not None:
        true_step = true_step - contact_w * (np.clip(obs[:, 1:, cfrc_i:], -1, 1) ** 2).sum(2)
    rise_true = mean_ctrl / true_step.std()
    print(
        f"{run.name}: {n} clips; corr(R_hat, true R) {np.corrcoef(r, true)[0, 1]:.3f}; "
        f"weights relative to x-velocity (true: all +1): {fit}; "
        f"spread of the terms across clips (std): {spread}; control cost per step {mean_ctrl:.3f}; "
        f"zero actions raise r_hat by {rise_hat:+.3f} sd, the true reward by {rise_true:+.3f} sd"
    )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for folder in sys.argv[1:]:
        analyse(folder)
