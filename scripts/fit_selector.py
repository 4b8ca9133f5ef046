#!/usr/bin/python3
"""Fits the learned selection of `rewam plan --aggregation learned` (planner.h LinearSelector).

    scripts/fit_selector.py --train DETAILS ORACLE_DIR [--train ...] [--val DETAILS ORACLE_DIR]
                            [--lam L ...] [-o selector.json] [--fitted-on TEXT]

DETAILS: a `rewam plan --details` file (every candidate's selection features, computed by the planner itself);
ORACLE_DIR: scripts/oracle_modes.py's output for the same run (each candidate's PDMS in the logged world). The
ranker is linear in the standardised features, s_i = w . (f_i - mean) / scale; it is fitted by maximising the
expected logged-world PDMS of a softmax choice over each scene's candidates, sum_i softmax(s)_i PDMS_i, with an
L2 penalty lam |w|^2 (L-BFGS, scipy). With several --lam values the one with the highest --val PDMS (argmax
choice) is written; without --val, the first. Prints the PDMS of the argmax choice per interaction group on each
split next to the planner's own choice and the oracle. Fit on a training split and choose lam on a validation
split; the test split measures the result once.

Runs on the system interpreter (/usr/bin/python3: Debian's python3-numpy and python3-scipy, scripts/setup.sh).
"""
import argparse, csv, json, sys
import numpy as np
from scipy.optimize import minimize


def load(details, oracle_dir):
    names, X, ids, chosen = None, [], [], []
    for line in open(details):
        d = json.loads(line)
        if names is None:
            names = d.get("feature_names")
            if not names:
                sys.exit(f"fit_selector: {details}: no feature_names (a details file of an older rewam plan)")
        elif d["feature_names"] != names:
            sys.exit(f"fit_selector: {details}: feature_names change between scenes")
        X.append([c["features"] for c in d["scores"]])
        ids.append(d["scene_id"])
        chosen.append(d["chosen"])
    M = len(X[0])
    if any(len(x) != M for x in X):
        sys.exit(f"fit_selector: {details}: scenes with different numbers of candidates")
    logged, group = {}, {}
    for m in range(M):
        for r in csv.DictReader(open(f"{oracle_dir}/mode{m}.report/scenes.csv")):
            logged.setdefault(r["scene_id"], [None] * M)[m] = float(r["pdms"])
            group[r["scene_id"]] = r["interaction_group"]
    missing = [i for i in ids if i not in logged or None in logged[i]]
    if missing:
        sys.exit(f"fit_selector: {oracle_dir}: no logged-world PDMS for {len(missing)} scenes (first: {missing[0]})")
    Y = np.array([logged[i] for i in ids])
    return names, np.array(X, dtype=float), Y, [group[i] for i in ids], np.array(chosen)


def fit(X, Y, lam):
    n, M, F = X.shape
    flat = X.reshape(-1, F)
    mean = flat.mean(0)
    scale = flat.std(0)
    scale[scale < 1e-9] = 1.0  # a constant feature: its weight is then pushed to 0 by the penalty
    Z = (X - mean) / scale

    def objective(w):
        s = Z @ w
        s = s - s.max(1, keepdims=True)
        p = np.exp(s)
        p /= p.sum(1, keepdims=True)
        ev = (p * Y).sum(1)
        grad = np.einsum("nm,nmf->f", p * (Y - ev[:, None]), Z)
        return -ev.mean() + lam * (w @ w), -grad / n + 2 * lam * w

    r = minimize(objective, np.zeros(F), jac=True, method="L-BFGS-B")
    return mean, scale, r.x


def choose(X, mean, scale, w):
    s = ((X - mean) / scale) @ w
    # highest score; ties to the lower mode (the planner breaks ties by expected PDMS first: exact ties of a
    # continuous score are rare)
    return np.argmax(s, axis=1)


def summary(Y, groups, ch):
    sel = Y[np.arange(len(Y)), ch]
    out = {"all": 100 * sel.mean()}
    for g in sorted(set(groups)):
        idx = [i for i, x in enumerate(groups) if x == g]
        out[g] = 100 * sel[idx].mean()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--train", nargs=2, action="append", required=True, metavar=("DETAILS", "ORACLE_DIR"))
    ap.add_argument("--val", nargs=2, metavar=("DETAILS", "ORACLE_DIR"))
    ap.add_argument("--lam", type=float, nargs="+", default=[0.1])
    ap.add_argument("-o", "--output")
    ap.add_argument("--fitted-on", default="")
    a = ap.parse_args()

    parts = [load(*t) for t in a.train]
    names = parts[0][0]
    if any(p[0] != names for p in parts):
        sys.exit("fit_selector: the training files have different feature_names")
    X = np.concatenate([p[1] for p in parts])
    Y = np.concatenate([p[2] for p in parts])
    G = sum((p[3] for p in parts), [])
    base = np.concatenate([p[4] for p in parts])
    val = load(*a.val) if a.val else None
    if val and val[0] != names:
        sys.exit("fit_selector: the validation file has other feature_names")

    groups = ["all", "None", "Weak", "Medium", "Strong", "Critical"]
    print("| split | rule | " + " | ".join(groups) + " |")
    print("|---|---|" + "---|" * len(groups))

    def row(split, rule, s):
        print(f"| {split} | {rule} | " + " | ".join(f"{s[g]:.2f}" if g in s else "-" for g in groups) + " |")

    row("train", "planner's choice", summary(Y, G, base))
    row("train", "oracle", summary(Y, G, Y.argmax(1)))
    if val:
        row("val", "planner's choice", summary(val[2], val[3], val[4]))
        row("val", "oracle", summary(val[2], val[3], val[2].argmax(1)))
    best = None
    for lam in a.lam:
        mean, scale, w = fit(X, Y, lam)
        row("train", f"learned lam={lam:g}", summary(Y, G, choose(X, mean, scale, w)))
        key = 0.0
        if val:
            s = summary(val[2], val[3], choose(val[1], mean, scale, w))
            row("val", f"learned lam={lam:g}", s)
            key = s["all"]
        if best is None or (val and key > best[0]):
            best = (key, lam, mean, scale, w)
    _, lam, mean, scale, w = best
    print(f"\nchosen lam={lam:g}; weights (per standard deviation):")
    for n, v in sorted(zip(names, w), key=lambda x: -abs(x[1])):
        print(f"  {n:16s} {v:+.4f}")
    if a.output:
        doc = {"schema": "rewam.selector", "version": 1, "features": names, "mean": mean.tolist(),
               "scale": scale.tolist(), "weights": w.tolist(),
               "fitted_on": a.fitted_on or " + ".join(t[0] for t in a.train) + f" (lam {lam:g})"}
        with open(a.output, "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        print(f"wrote {a.output}")


if __name__ == "__main__":
    main()
