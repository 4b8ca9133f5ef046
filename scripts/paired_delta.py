#!/usr/bin/env python3
"""Per-scene paired difference of two `rewam eval` reports of the same scenes (for example raw and refined plans).

    scripts/paired_delta.py A/scenes.csv B/scenes.csv [--label "K=1"] [--resamples 2000] [--seed 1]

For all scenes and for every interaction group: scenes, B-better / B-worse scene counts, and the mean of
PDMS(B) - PDMS(A) x100 with a 95% percentile bootstrap interval over scenes (fixed seed, so the same files give the
same interval). A group whose interval contains 0 has no difference this split can tell from chance. Prints
Markdown table rows (the header with --header). Standard library only.
"""
import argparse
import csv
import random
import sys


def load(path):
    with open(path, newline="") as f:
        rows = {r["scene_id"]: r for r in csv.DictReader(f)}
    if not rows:
        sys.exit(f"paired_delta: {path}: no scenes")
    return rows


def interval(diffs, resamples, rng):
    n = len(diffs)
    means = sorted(sum(diffs[rng.randrange(n)] for _ in range(n)) / n for _ in range(resamples))
    return means[int(0.025 * (resamples - 1))], means[int(0.975 * (resamples - 1))]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--label", default="")
    ap.add_argument("--resamples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--header", action="store_true")
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    if set(a) != set(b):
        sys.exit(f"paired_delta: the reports hold different scenes ({len(set(a) ^ set(b))} differ)")
    bad = [s for s in a if a[s].get("valid") != "1" or b[s].get("valid") != "1"]
    if bad:
        sys.exit(f"paired_delta: {len(bad)} scenes are invalid in a report (first: {bad[0]})")
    groups = {"all": sorted(a)}
    for s in sorted(a):
        groups.setdefault(a[s]["interaction_group"], []).append(s)
    order = ["all", "None", "Weak", "Medium", "Strong", "Critical"]
    names = [g for g in order if g in groups] + sorted(g for g in groups if g not in order)
    if args.header:
        print("| K | group | scenes | better / worse | mean difference x100 | 95% interval |")
        print("| --- | --- | --- | --- | --- | --- |")
    rng = random.Random(args.seed)
    for g in names:
        diffs = [100.0 * (float(b[s]["pdms"]) - float(a[s]["pdms"])) for s in groups[g]]
        lo, hi = interval(diffs, args.resamples, rng)
        better = sum(d > 1e-7 for d in diffs)
        worse = sum(d < -1e-7 for d in diffs)
        mean = sum(diffs) / len(diffs)
        print(f"| {args.label} | {g} | {len(diffs)} | {better} / {worse} | {mean:+.2f} | [{lo:+.2f}, {hi:+.2f}] |")


if __name__ == "__main__":
    main()
