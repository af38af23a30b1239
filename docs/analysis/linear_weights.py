"""Where a linear learned reward points: the effective weights of each saved ensemble.

For every RUN (a run folder with `predictor.activation = "identity"`: reward_ensemble.safetensors,
and preferences.sqlite for the inputs' spread), the product of each member's three layers is one
weight per input (obs, then act); the members' mean, each weight times its input's standard
deviation over the run's labelled clips (so the weights are comparable), is printed with its
cosine to the forward velocity alone (the true reward of Swimmer, HalfCheetah: the input
`--forward` names, default 3, Swimmer's qvel[0]; the control cost is ignored), the raw cosine
beside it, and the share of the scaled weight's norm off that input.

    .deps/venv/bin/python docs/analysis/linear_weights.py runs/lever-swimmer-pretrain/swimmer__rlhp-1400__s{1..8}

A run without preferences.sqlite is printed with the raw cosine only. Needs numpy.
"""
import sys
from pathlib import Path

import numpy as np

from reward_mlp import load_ensemble, load_pairs


def effective(path):
    """The members' effective linear weights (members, inputs) of a linear ensemble."""
    spec, members = load_ensemble(path)
    if spec.get("activation") != "identity":
        raise SystemExit(f"{path}: not a linear reward model (activation {spec.get('activation')})")
    return np.array([(m[4] @ m[2] @ m[0])[0] for m in members], dtype=np.float64)


def main(argv):
    forward = 3
    if argv and argv[0].startswith("--forward="):
        forward = int(argv.pop(0).split("=", 1)[1])
    print("run | cos raw | cos std-scaled | share off the forward velocity | scaled weights")
    for run in argv:
        run = Path(run)
        w = effective(run / "reward_ensemble.safetensors")
        w = w / np.linalg.norm(w, axis=1, keepdims=True)
        raw = w.mean(0)
        cos_raw = raw[forward] / np.linalg.norm(raw)
        if (run / "preferences.sqlite").is_file():
            xl, xr, _, _, _ = load_pairs(run)
            x = np.concatenate([xl, xr]).reshape(-1, xl.shape[-1])
            scaled = (w * x.std(0)).mean(0)
            cos = scaled[forward] / np.linalg.norm(scaled)
            off = np.sqrt(max(0.0, 1 - cos**2))
            row = " ".join(f"{v:+.2f}" for v in scaled / np.abs(scaled).max())
            print(f"{run.name} {run.parent.name} | {cos_raw:.3f} | {cos:.3f} | {off:.2f} | {row}")
        else:
            print(f"{run.name} {run.parent.name} | {cos_raw:.3f} | - | - | -")


if __name__ == "__main__":
    main(sys.argv[1:])
