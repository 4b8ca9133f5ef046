#!/usr/bin/python3
"""Writes tests/data/savgol_golden.json: golden outputs of scipy.signal.savgol_filter(mode="interp").

Run with Debian's python3-scipy (/usr/bin/python3; a pyenv python may lack scipy):
    /usr/bin/python3 scripts/make_savgol_golden.py
The cases are the filters NAVSIM's v1.1 comfort metric executes on 41 samples at dt = 0.1 (pdms.md section 4):
SG(41, 2), SG(8, 2), SG(41, 2, deriv 1), SG(5, 2, deriv 1), SG(5, 3, deriv 2), plus v2's SG(15, 2, deriv 1),
SG(5, 2, deriv 2) and a short even-window case. Inputs are fixed pseudo-random signals (seeded) plus a smooth trend.
"""
import json
import os

import numpy as np
import scipy
from scipy.signal import savgol_filter

CASES = [
    # window, polyorder, deriv, delta, n
    (41, 2, 0, 0.1, 41),
    (8, 2, 0, 0.1, 41),
    (41, 2, 1, 0.1, 41),
    (5, 2, 1, 0.1, 41),
    (5, 3, 2, 0.1, 41),
    (15, 2, 1, 0.1, 41),
    (5, 2, 2, 0.1, 41),
    (8, 2, 0, 1.0, 9),
    (8, 2, 1, 0.1, 20),
]


def main():
    rng = np.random.default_rng(20261213)
    out = {"scipy": scipy.__version__, "numpy": np.__version__, "cases": []}
    for window, poly, deriv, delta, n in CASES:
        t = np.arange(n) * 0.1
        x = 0.7 * t**2 - 1.3 * t + np.sin(3.0 * t) + rng.normal(0.0, 0.5, n)
        y = savgol_filter(x, window_length=window, polyorder=poly, deriv=deriv, delta=delta, mode="interp")
        out["cases"].append({"window": window, "poly_order": poly, "deriv": deriv, "delta": delta,
                             "x": [float(v) for v in x], "y": [float(v) for v in y]})
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "savgol_golden.json")
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print("wrote", os.path.normpath(path), len(out["cases"]), "cases")


if __name__ == "__main__":
    main()
