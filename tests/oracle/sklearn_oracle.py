"""scikit-learn as the reference for the estimator's regressions (the paper's code used
LinearRegression and SVR(kernel="rbf") with their defaults). One JSON request on stdin:
{"x_train": [[...]], "y_train": [...], "x_test": [[...]], "svr": {"C": 1.0, "epsilon": 0.1, "tol": 1e-3}}
answer on stdout: {"linear": [...], "svr": [...], "gamma": g, "version": "..."}."""
import json
import sys

import numpy as np
import sklearn
from sklearn.linear_model import LinearRegression
from sklearn.svm import SVR

req = json.load(sys.stdin)
x, y, xt = (np.asarray(req[k], dtype=np.float64) for k in ("x_train", "y_train", "x_test"))
svr_args = req.get("svr", {})
lin = LinearRegression().fit(x, y)
svr = SVR(kernel="rbf", **svr_args).fit(x, y)
json.dump(
    {
        "linear": lin.predict(xt).tolist(),
        "svr": svr.predict(xt).tolist(),
        "gamma": float(svr._gamma),
        "version": sklearn.__version__,
    },
    sys.stdout,
)
