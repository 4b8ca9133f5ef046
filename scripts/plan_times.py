#!/usr/bin/env python3
"""Plan time per scene from `rewam plan --details` files: median and p95 (NumPy's default linear percentile) of
the wall and CPU milliseconds of the whole Plan call and of each stage (timing_ms in docs/planning.md), one
Markdown row per file and stage.

    scripts/plan_times.py [--label NAME=FILE]... DETAILS.jsonl...
"""
import json
import sys


def percentile(values, q):
    v = sorted(values)
    if not v:
        return float("nan")
    pos = (len(v) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (v[hi] - v[lo]) * (pos - lo)


def main(argv):
    files = [a for a in argv if not a.startswith("--")]
    if not files:
        print(__doc__, file=sys.stderr)
        return 2
    print("| run | scenes | stage | wall median | wall p95 | CPU median | CPU p95 |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for f in files:
        rows = [json.loads(line) for line in open(f) if line.strip()]
        name = f.rsplit("/", 1)[-1].replace(".details.jsonl", "")
        for stage in ("total", "model", "refine", "select"):
            wall = [r["timing_ms"][stage]["wall"] for r in rows]
            cpu = [r["timing_ms"][stage]["cpu"] for r in rows]
            print(f"| {name} | {len(rows)} | {stage} | {percentile(wall, 50):.1f} | {percentile(wall, 95):.1f} | "
                  f"{percentile(cpu, 50):.1f} | {percentile(cpu, 95):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
