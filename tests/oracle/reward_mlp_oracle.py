"""docs/analysis/reward_mlp.py as the analyses use it, checked against the Rust ensemble: one JSON
request on stdin, {"run": RUN_DIR, "weights": SAFETENSORS}; reads the run's labelled pairs with
`load_pairs` and the ensemble with `load_ensemble`, and answers with `forward`'s per-step reward
of every member on both clips of every pair: {"label_ids": [...], "left": [pair][member][step],
"right": ..., "spec": {...}}."""
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "analysis"))
import reward_mlp  # noqa: E402

req = json.load(sys.stdin)
xl, xr, _z, ids, _od = reward_mlp.load_pairs(req["run"])
spec, members = reward_mlp.load_ensemble(req["weights"])


def rewards(x):
    # [member][pair][step] -> [pair][member][step]
    per_member = [reward_mlp.forward(p, x)[0] for p in members]
    return [[per_member[m][i].tolist() for m in range(len(members))] for i in range(x.shape[0])]


json.dump(
    {"label_ids": [int(i) for i in ids], "left": rewards(xl), "right": rewards(xr), "spec": spec},
    sys.stdout,
)
