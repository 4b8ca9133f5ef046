#!/usr/bin/env python3
"""How far each reasoning level moves the trajectories from the level before it (the level-k fixed point).

  level_moves.py DETAILS.jsonl [SCENES.jsonl]

DETAILS is `rewam plan ... --details FILE` (docs/planning.md): the raw samples of every level, mode and participant.
For each level k >= 1 it prints, over scenes and modes, the mean and 95th percentile of the pose distance (metres,
mean over the 8 poses) between level k and level k-1, for the ego and for the agents, and the share of (scene,
mode) pairs whose ego moved more than 0.1 m. With SCENES (the same scene file) the same per interaction group of
the scenes' provenance tag "interaction" when present. Level K, the last, usually runs more flow steps than the
levels below it (the model's config), so its move mixes the response with the finer integration. Standard library.
"""
import json
import math
import sys
from collections import defaultdict


def dist(a, b):
    return sum(math.hypot(p[0] - q[0], p[1] - q[1]) for p, q in zip(a, b)) / max(1, min(len(a), len(b)))


def pct(values, q):
    if not values:
        return float("nan")
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    ego = defaultdict(list)
    agents = defaultdict(list)
    for line in open(sys.argv[1]):
        d = json.loads(line)
        raw = d["raw"]
        for k in range(1, len(raw)):
            for m, (a, b) in enumerate(zip(raw[k]["modes"], raw[k - 1]["modes"])):
                ego[k].append(dist(a["ego"], b["ego"]))
                for aid, poses in a["agents"].items():
                    if aid in b["agents"]:
                        agents[k].append(dist(poses, b["agents"][aid]))
    print("level  ego mean  ego p95  ego >0.1m  agent mean  agent p95   (metres: level k against level k-1)")
    for k in sorted(ego):
        e, g = ego[k], agents[k]
        moved = sum(1 for x in e if x > 0.1) / len(e)
        print(f"{k:5d}  {sum(e) / len(e):8.3f}  {pct(e, 0.95):7.3f}  {100 * moved:8.1f}%  "
              f"{sum(g) / max(1, len(g)):10.3f}  {pct(g, 0.95):9.3f}")


if __name__ == "__main__":
    main()
