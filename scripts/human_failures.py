#!/usr/bin/env python3
"""Why the logged human drive fails DAC or NC on real scenes: one class per failing scene, with counts.

  human_failures.py SCENES.jsonl EVAL_DIR      EVAL_DIR from `rewam eval SCENES.jsonl --planner human -o EVAL_DIR`

For each scene with DAC < 1 it replays the *recorded* ego future (10 Hz, 0.1..4.0 s, the recorded box: length,
width, rear-axle rule of the importer) against the scene's drivable areas and lanes, and classes the scene by the
recorded box corner that is furthest outside:
  tracker      no recorded corner leaves the drivable area: only the LQR-tracked replay of the 8 poses does
  lane-gap     the corner is inside some lane polygon but outside every drivable area (a hole in the areas)
  edge<=0.3m   the recorded box pokes at most 0.3 m over the outer edge of the mapped road
  edge>0.3m    it pokes further (the track runs over the mapped edge: map / track registration, driveways)
and each NC < 1 scene by the eval's collision step: at t=0 (the recorded boxes already overlap) or later. Also
prints the signed lateral offset of every scene's ego box centre from its nearest lane centreline per recording
(median), which shows a per-recording registration offset between the tracks and the map. Standard library only.
"""
import collections
import csv
import json
import math
import os
import sys


def inside(pt, ring):
    x, y = pt
    c = False
    for i in range(len(ring)):
        x1, y1 = ring[i]
        x2, y2 = ring[(i + 1) % len(ring)]
        if (y1 > y) != (y2 > y) and x1 + (y - y1) * (x2 - x1) / (y2 - y1) > x:
            c = not c
    return c


def seg_dist(p, a, b):
    dx, dy = b[0] - a[0], b[1] - a[1]
    n = dx * dx + dy * dy
    t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / n))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def ring_dist(p, ring):
    return min(seg_dist(p, ring[i], ring[(i + 1) % len(ring)]) for i in range(len(ring)))


def corners(x, y, h, v):
    off = v["length"] / 2 - v["rear_length"]
    cx, cy = x + off * math.cos(h), y + off * math.sin(h)
    hl, hw = v["length"] / 2, v["width"] / 2
    c, s = math.cos(h), math.sin(h)
    return [(cx + a * c - b * s, cy + a * s + b * c) for a, b in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]


def lateral_offset(scene):
    v = scene["ego"]["vehicle"]
    p = (v["length"] / 2 - v["rear_length"], 0.0)
    best = (1e18, 0.0)
    for lane in scene["map"]["lanes"]:
        pts = lane["centerline"]
        for a, b in zip(pts, pts[1:]):
            d = seg_dist(p, a, b)
            if d < best[0]:
                n = math.hypot(b[0] - a[0], b[1] - a[1])
                cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
                best = (d, cross / n if n else 0.0)
    return best[1]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    rows = {r["scene_id"]: r for r in csv.DictReader(open(os.path.join(sys.argv[2], "scenes.csv")))}
    dac_class, nc_class = collections.Counter(), collections.Counter()
    examples = collections.defaultdict(list)
    offsets = collections.defaultdict(list)
    total = 0
    for line in open(sys.argv[1]):
        s = json.loads(line)
        r = rows.get(s["id"])
        if r is None or r["valid"] != "1":
            continue
        total += 1
        offsets[s["provenance"]["source"]].append(lateral_offset(s))
        if float(r["nc"]) < 1:
            cls = "overlap at t=0" if r["collision_step"] == "0" else "collision later"
            nc_class[cls] += 1
            examples["NC " + cls].append(s["id"])
        if float(r["dac"]) >= 1:
            continue
        v = s["ego"]["vehicle"]
        areas = [[tuple(p) for p in a["polygon"]] for a in s["map"]["areas"] if a["type"] != "walkway"]
        lanes = [[tuple(p) for p in l["left_boundary"]] + [tuple(p) for p in l["right_boundary"]][::-1]
                 for l in s["map"]["lanes"]]
        worst = None
        for st in s["ego"]["future"]:
            if st[0] > 4.0 + 1e-9:
                break
            for c in corners(st[1], st[2], st[3], v):
                if any(inside(c, a) for a in areas):
                    continue
                d = min(ring_dist(c, a) for a in areas)
                in_lane = any(inside(c, l) for l in lanes)
                if worst is None or d > worst[0]:
                    worst = (d, in_lane)
        if worst is None:
            cls = "tracker"
        elif worst[1]:
            cls = "lane-gap"
        else:
            cls = "edge<=0.3m" if worst[0] <= 0.3 else "edge>0.3m"
        dac_class[cls] += 1
        examples["DAC " + cls].append(s["id"])
    print(f"scenes: {total}")
    print("DAC < 1:", sum(dac_class.values()), dict(dac_class))
    print("NC < 1:", sum(nc_class.values()), dict(nc_class))
    for k, ids in sorted(examples.items()):
        print(f"  {k}: {', '.join(ids[:4])}{' ...' if len(ids) > 4 else ''}")
    print("ego box centre's lateral offset from the nearest lane centreline (m, + = left), median per recording:")
    for src, vals in sorted(offsets.items()):
        vals.sort()
        print(f"  {src:28s} n={len(vals):4d} median {vals[len(vals) // 2]:+.2f}")


if __name__ == "__main__":
    main()
