"""rliable 1.2.0 as the reference for the report's statistics (experiment/src/stats.rs). One JSON
request on stdin: {"x": [[...]], "y": [[...]], "base": [[...]], "reps": R, "poi_reps": P,
"seed": S}, each a matrix of scores, runs x tasks (rliable's layout). Answer on stdout, each
{"value", "lo", "hi"} (point estimate and 95 % percentile stratified-bootstrap CI,
library.get_interval_estimates with R resamples, P for "poi", np.random seeded S, S + 1, S + 2):

- "iqm": metrics.aggregate_iqm of x;
- "normalised_iqm": aggregate_iqm of x divided, task by task, by the IQM
  (scipy.stats.trim_mean(., 0.25)) of that task's base scores, as the report normalises;
- "poi": metrics.probability_of_improvement(x, y), resampling x and y independently per task;
and "version"."""
import importlib.metadata
import json
import sys
import warnings

import numpy as np
import scipy.stats
from rliable import library, metrics

req = json.load(sys.stdin)
x, y, base = (np.asarray(req[k], dtype=np.float64) for k in ("x", "y", "base"))
reps, poi_reps, seed = int(req["reps"]), int(req["poi_reps"]), int(req["seed"])
# arch warns that random_state is deprecated; rliable 1.2.0 passes it.
warnings.simplefilter("ignore", FutureWarning)


def estimate(scores, func, seed, reps=reps):
    # rliable 1.2.0's bootstraps draw their indices from the global np.random (update_indices),
    # not from random_state: seed it, or the same request gives other intervals.
    np.random.seed(seed)
    point, interval = library.get_interval_estimates(
        {"k": scores}, func, reps=reps, random_state=np.random.RandomState(seed)
    )
    return {"value": float(np.ravel(point["k"])[0]), "lo": float(interval["k"][0][0]), "hi": float(interval["k"][1][0])}


iqm = lambda s: np.array([metrics.aggregate_iqm(s)])
norm = x / scipy.stats.trim_mean(base, 0.25, axis=0)
json.dump(
    {
        "iqm": estimate(x, iqm, seed),
        "normalised_iqm": estimate(norm, iqm, seed + 1),
        "poi": estimate(
            [x, y], lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), seed + 2, poi_reps
        ),
        "version": importlib.metadata.version("rliable"),
    },
    sys.stdout,
)
