#!/usr/bin/env python3
"""What-if study of the interaction-intensity score (rewam/core/interaction.h) from the raw per-agent measures
that `interaction_parts --agents` writes (PET, aligned, TTC, DMIN), Markdown on stdout:

  1. "as built": the groups the C++ score gives (from the parts CSV of the same scenes, `interaction_parts`);
  2. "exact cut points": the same formula recomputed from the printed measures with a 1e-9 tolerance at the
     ramp ends and the cut points (a PET of exactly 2.0 s counts 0; a score equal to a cut point takes the lower
     group), i.e. without the floating-point residues the C++ score has there;
  3. "proposed": 2. with the aligned-PET part bent below KNEE: unchanged for PET >= KNEE (1.3 s, the 5th
     percentile of the aligned PETs of the synthetic splits, so the range the synthetic calibration saw), then
     linear to 0.5 at G and to 1 at 0.3 s. G is set on the CALIBRATION files only (NGSIM train + val): the
     largest multiple of 0.1 s such that at most 4.6% (the paper's navtest Critical share) of their scenes have
     an aligned PET below G, i.e. a following / merging gap alone makes a scene Critical only when it is rarer
     among real scenes than the paper's Critical share.

    scripts/interaction_recalibration.py --calibrate A.csv,B.csv NAME=AGENTS.csv:PARTS.csv...
"""
import csv
import math
import sys

INF = math.inf
EPS = 1e-9
BOUNDS = [0.0, 0.15, 0.30, 0.50]
GROUPS = ["None", "Weak", "Medium", "Strong", "Critical"]
PAPER = [54.5, 15.2, 15.2, 10.6, 4.6]
KNEE = 1.3


def ramp(x, lo, hi):
    if x >= hi - EPS:
        return 0.0
    if x <= lo + EPS:
        return 1.0
    return (hi - x) / (hi - lo)


def aligned_current(p):
    return ramp(p, 0.3, 2.0)


def aligned_proposed(g):
    pk = aligned_current(KNEE)

    def f(p):
        if p >= KNEE:
            return aligned_current(p)
        if p >= g - EPS:
            return pk + (0.5 - pk) * (KNEE - p) / (KNEE - g)
        if p > 0.3 + EPS:
            return 0.5 + 0.5 * (g - p) / (g - 0.3)
        return 1.0

    return f


def group_of(s):
    for i, b in enumerate(BOUNDS):
        if s <= b + EPS:
            return i
    return 4


def num(x):
    return INF if x == "inf" else float(x)


def load_agents(path):
    per = {}
    with open(path) as fh:
        for r in csv.DictReader(fh):
            per.setdefault(r["id"], []).append((num(r["pet"]), r["pet_aligned"] == "1", num(r["ttc"]), num(r["dmin"])))
    return per


def score(agents, aligned):
    best = 0.0
    for pet, al, ttc, dmin in agents:
        pp = (aligned(pet) if al else ramp(pet, 0.5, 3.0)) if math.isfinite(pet) else 0.0
        tp = ramp(ttc, 1.0, 5.0) if math.isfinite(ttc) else 0.0
        dp = ramp(dmin, 0.0, 2.0) if (math.isfinite(pet) or math.isfinite(ttc)) and math.isfinite(dmin) else 0.0
        best = max(best, 1.0 - (1.0 - pp) * (1.0 - tp) * (1.0 - dp))
    return best


def main(argv):
    calib, sets = [], []
    i = 0
    while i < len(argv):
        if argv[i] == "--calibrate":
            calib = argv[i + 1].split(",")
            i += 2
        else:
            name, files = argv[i].split("=", 1)
            agents, parts = files.split(":")
            sets.append((name, agents, parts))
            i += 1
    if not calib or not sets:
        print(__doc__, file=sys.stderr)
        return 2
    # G from the calibration files: per scene the smallest aligned PET (inf when none).
    mins = []
    for path in calib:
        for agents in load_agents(path).values():
            mins.append(min([p for p, al, _, _ in agents if al] or [INF]))
    g = None
    for k in range(3, 21):
        cand = 0.1 * k
        if sum(1 for m in mins if m < cand - EPS) / len(mins) <= 0.046:
            g = cand
    below = 100.0 * sum(1 for m in mins if m < g - EPS) / len(mins)
    print(f"G = {g:.1f} s, set on {', '.join(calib)} ({len(mins)} scenes; {below:.2f}% of them have an aligned PET "
          f"below G). Aligned part: ramp(PET; 0.3, 2.0) for PET >= {KNEE} s (unchanged), then linear through "
          f"({KNEE}, {aligned_current(KNEE):.4f}), ({g:.1f}, 0.5), (0.3, 1).")
    print()
    print("Per scene, the smallest aligned PET over its agents (the shortest following / merging gap), over all "
          "scenes (a scene without one counts in the denominator):")
    print()
    print("| scenes | n | with an aligned PET % | p05 s | p25 s | median s | under 0.5 s % | under 1.0 s % | "
          "under 1.15 s % | under 1.3 s % |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, agents_path, _ in sets:
        m = [min([p for p, al, _, _ in a if al] or [INF]) for a in load_agents(agents_path).values()]
        fin = sorted(x for x in m if math.isfinite(x))
        pct = lambda v: fin[min(len(fin) - 1, int(round(v * (len(fin) - 1))))] if fin else float("nan")
        under = lambda t: 100.0 * sum(1 for x in fin if x < t - EPS) / len(m)
        print(f"| {name} | {len(m)} | {100.0 * len(fin) / len(m):.1f} | {pct(0.05):.2f} | {pct(0.25):.2f} | "
              f"{pct(0.5):.2f} | {under(0.5):.1f} | {under(1.0):.1f} | {under(1.15):.1f} | {under(1.3):.1f} |")
    print()
    print("| scenes | n | score | None % | Weak % | Medium % | Strong % | Critical % | scenes changing group vs as built |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    print("| paper navtest | | | " + " | ".join(f"{x:.1f}" for x in PAPER) + " | |")
    proposed = aligned_proposed(g)
    for name, agents_path, parts_path in sets:
        with open(parts_path) as fh:
            built = {r["id"]: GROUPS.index(r["group"]) for r in csv.DictReader(fh)}
        agents = load_agents(agents_path)
        ids = list(built)
        variants = [("as built", lambda i: built[i]),
                    ("exact cut points", lambda i: group_of(score(agents.get(i, []), aligned_current))),
                    (f"proposed (G = {g:.1f} s)", lambda i: group_of(score(agents.get(i, []), proposed)))]
        for label, fn in variants:
            gs = [fn(i) for i in ids]
            sh = [100.0 * gs.count(k) / len(gs) for k in range(5)]
            changed = sum(1 for i, x in zip(ids, gs) if x != built[i])
            moves = {}
            for i, x in zip(ids, gs):
                if x != built[i]:
                    key = f"{GROUPS[built[i]]}->{GROUPS[x]}"
                    moves[key] = moves.get(key, 0) + 1
            mv = ", ".join(f"{k} {v}" for k, v in sorted(moves.items(), key=lambda kv: -kv[1]))
            print(f"| {name} | {len(ids)} | {label} | " + " | ".join(f"{x:.1f}" for x in sh) +
                  f" | {changed}{' (' + mv + ')' if mv else ''} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
