#!/usr/bin/env python3
"""Summarises `interaction_parts` CSV (build/benchmarks/interaction_parts SCENES... > parts.csv): per scene file,
the interaction groups' shares; per group, what drives the score (the strongest agent's parts, where it is, how
fast the ego goes); and the group shares with one part of the score removed. Markdown on stdout.

    scripts/interaction_report.py parts.csv [--bounds 0,0.15,0.30,0.50] [--label FILE=NAME]...

--bounds: the group upper bounds to apply to the scores (default: rewam's kGroupUpperBounds), so that candidate
cut points can be compared on the same scores.
"""
import csv
import math
import sys

GROUPS = ["None", "Weak", "Medium", "Strong", "Critical"]
PAPER = [54.5, 15.2, 15.2, 10.6, 4.6]


def group_of(score, bounds):
    for g, b in enumerate(bounds):
        if score <= b:
            return g
    return 4


def fnum(x):
    if x == "" or x is None:
        return float("nan")
    if x == "inf":
        return math.inf
    return float(x)


def median(v):
    v = sorted(x for x in v if not math.isnan(x))
    if not v:
        return float("nan")
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def shares(groups):
    n = len(groups)
    return [100.0 * sum(1 for g in groups if g == k) / n if n else 0.0 for k in range(5)]


def share_row(name, n, s):
    return f"| {name} | {n} | " + " | ".join(f"{x:.1f}" for x in s) + " |"


def main(argv):
    bounds = [0.0, 0.15, 0.30, 0.50]
    labels = {}
    files = []
    i = 0
    while i < len(argv):
        if argv[i] == "--bounds":
            bounds = [float(x) for x in argv[i + 1].split(",")]
            i += 2
        elif argv[i] == "--label":
            k, v = argv[i + 1].split("=", 1)
            labels[k] = v
            i += 2
        else:
            files.append(argv[i])
            i += 1
    if not files:
        print(__doc__, file=sys.stderr)
        return 2
    rows = []
    for f in files:
        with open(f) as fh:
            rows += list(csv.DictReader(fh))
    by_file = {}
    for r in rows:
        by_file.setdefault(r["file"], []).append(r)
    name = lambda f: labels.get(f, f)

    print(f"Group upper bounds applied: {', '.join(f'{b:g}' for b in bounds)} (None, Weak, Medium, Strong).")
    print()
    print("| scenes | n | None % | Weak % | Medium % | Strong % | Critical % |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    print(share_row("paper navtest", "", PAPER))
    for f, rs in by_file.items():
        print(share_row(name(f), len(rs), shares([group_of(fnum(r["score"]), bounds) for r in rs])))
    print()
    print("Group shares with one part of the score removed for every agent (the score recomputed without it):")
    print()
    print("| scenes | without | None % | Weak % | Medium % | Strong % | Critical % |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for f, rs in by_file.items():
        for part in ("pet", "ttc", "dist"):
            s = shares([group_of(fnum(r["score_no_" + part]), bounds) for r in rs])
            print(f"| {name(f)} | {part} | " + " | ".join(f"{x:.1f}" for x in s) + " |")
    print()
    print("Per group, the strongest agent (the one that sets the score): medians of the ego's speed at t = 0, "
          "the agent's speed, its three parts, DMIN; shares (%) of scenes where it is ahead in the ego's lane at "
          "t = 0 (x > 0, |y| < 2 m), PET is finite and aligned (following / merging), TTC <= 5 s, DMIN <= 1 m, "
          "and the ego slower than 2 m/s:")
    print()
    print("| scenes | group | n | ego v | agent v | pet_part | ttc_part | dist_part | DMIN m | ahead in lane % | "
          "aligned PET % | TTC <= 5 s % | DMIN <= 1 m % | ego < 2 m/s % |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for f, rs in by_file.items():
        for g in range(5):
            sel = [r for r in rs if group_of(fnum(r["score"]), bounds) == g]
            if not sel:
                continue
            pct = lambda pred: 100.0 * sum(1 for r in sel if pred(r)) / len(sel)
            ahead = pct(lambda r: r["agent_x"] != "" and fnum(r["agent_x"]) > 0 and abs(fnum(r["agent_y"])) < 2.0)
            aligned = pct(lambda r: math.isfinite(fnum(r["pet"])) and r["pet_aligned"] == "1")
            ttc5 = pct(lambda r: fnum(r["ttc"]) <= 5.0)
            near = pct(lambda r: fnum(r["dmin"]) <= 1.0)
            slow = pct(lambda r: fnum(r["ego_speed"]) < 2.0)
            med = lambda k: median([fnum(r[k]) for r in sel])
            print(f"| {name(f)} | {GROUPS[g]} | {len(sel)} | {med('ego_speed'):.2f} | {med('agent_speed'):.2f} | "
                  f"{med('pet_part'):.2f} | {med('ttc_part'):.2f} | {med('dist_part'):.2f} | {med('dmin'):.2f} | "
                  f"{ahead:.0f} | {aligned:.0f} | {ttc5:.0f} | {near:.0f} | {slow:.0f} |")
    print()
    print("Critical scenes by what sets the score (the strongest agent's largest part; for an aligned PET, where the "
          "agent is at t = 0 relative to the ego: ahead / behind (x > 0 / x < 0), in the ego's lane (|y| < 2 m) or "
          "not), and the median PET of those set by an aligned PET:")
    print()
    kinds = ["aligned PET, ahead in lane", "aligned PET, behind in lane", "aligned PET, other lane",
             "aligned PET, absent at t = 0", "crossing PET", "TTC", "DMIN"]
    print("| scenes | Critical | " + " | ".join(kinds) + " | median aligned PET s |")
    print("| --- | --- | " + " | ".join("---" for _ in kinds) + " | --- |")
    for f, rs in by_file.items():
        sel = [r for r in rs if group_of(fnum(r["score"]), bounds) == 4]
        counts = {k: 0 for k in kinds}
        pets = []
        for r in sel:
            parts = {"pet": fnum(r["pet_part"]), "ttc": fnum(r["ttc_part"]), "dist": fnum(r["dist_part"])}
            top = max(parts, key=lambda k: parts[k])
            if top == "pet" and r["pet_aligned"] == "1":
                pets.append(fnum(r["pet"]))
                if r["agent_x"] == "":
                    counts["aligned PET, absent at t = 0"] += 1
                elif abs(fnum(r["agent_y"])) >= 2.0:
                    counts["aligned PET, other lane"] += 1
                elif fnum(r["agent_x"]) > 0:
                    counts["aligned PET, ahead in lane"] += 1
                else:
                    counts["aligned PET, behind in lane"] += 1
            elif top == "pet":
                counts["crossing PET"] += 1
            else:
                counts["TTC" if top == "ttc" else "DMIN"] += 1
        print(f"| {name(f)} | {len(sel)} | " + " | ".join(str(counts[k]) for k in kinds) +
              f" | {median(pets):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
