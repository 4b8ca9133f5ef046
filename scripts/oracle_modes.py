#!/usr/bin/env python3
"""Selection ceilings of a `rewam plan` run: every candidate scored in the logged world.

    scripts/oracle_modes.py SCENES.jsonl DETAILS.jsonl OUT_DIR [--rewam BUILD/bindings_cli/rewam]

Writes one plans file per mode index (mode m's candidate as the plan), scores each with `rewam eval`, and prints,
per interaction group: the PDMS of the planner's own choice (the details' `plan`), of each fixed mode, of the
best candidate per scene in the logged world (the oracle selection: the ceiling the selection could reach with
these candidates), and of the candidate nearest the human log (the imitation choice, by mean position error).
"""
import argparse, csv, json, os, subprocess, sys
from collections import defaultdict

ap = argparse.ArgumentParser()
ap.add_argument("scenes"); ap.add_argument("details"); ap.add_argument("out")
ap.add_argument("--rewam", default=os.environ.get("REWAM", "build/bindings_cli/rewam"))
a = ap.parse_args()
os.makedirs(a.out, exist_ok=True)

human = {}
for line in open(a.scenes):
    s = json.loads(line)
    fut = s["ego"].get("future") or []
    human[s["id"]] = [(p[1], p[2]) if len(p) > 3 else (p[0], p[1]) for p in fut]

rows = [json.loads(l) for l in open(a.details)]
M = max(len(r["candidates"]) for r in rows)

def plans_line(sid, poses, name):
    return json.dumps({"schema": "rewam.plans", "version": 1, "scene_id": sid, "planner": name, "poses": poses})

def score(name, lines):
    p = os.path.join(a.out, name + ".plans.jsonl")
    with open(p, "w") as f:
        f.write("\n".join(lines) + "\n")
    rep = os.path.join(a.out, name + ".report")
    subprocess.run([a.rewam, "eval", a.scenes, "--plans", p, "-o", rep], check=True, stdout=subprocess.DEVNULL)
    out = {}
    with open(os.path.join(rep, "scenes.csv")) as f:
        for r in csv.DictReader(f):
            out[r["scene_id"]] = r
    return out

per = {"chosen": score("chosen", [plans_line(r["scene_id"], r["plan"], "chosen") for r in rows])}
for m in range(M):
    per[f"mode{m}"] = score(f"mode{m}", [plans_line(r["scene_id"], r["candidates"][min(m, len(r["candidates"]) - 1)],
                                                    f"mode{m}") for r in rows])

def ade(sid, poses):
    h = human.get(sid) or []
    # the human future is sampled at 0.1 s in scenes; the plans at 0.5 s: take every 5th point when dense
    if len(h) >= 40: h = [h[4 + 5 * i] for i in range(8)]
    if len(h) < 8: return float("inf")
    return sum(((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2) ** 0.5 for p, q in zip(poses, h)) / 8

key = "pdms"
groups = defaultdict(lambda: defaultdict(list))
for r in rows:
    sid = r["scene_id"]
    g = per["chosen"][sid].get("interaction_group") or "all"
    vals = {n: float(per[n][sid][key]) for n in per if per[n][sid].get(key) not in (None, "", "nan")}
    cands = [float(per[f"mode{m}"][sid][key]) for m in range(len(r["candidates"]))]
    near = min(range(len(r["candidates"])), key=lambda m: ade(sid, r["candidates"][m]))
    entry = {"chosen": vals.get("chosen", 0.0), "oracle": max(cands), "nearest_human": cands[near],
             "mode0": cands[0], "mean_mode": sum(cands) / len(cands)}
    for gg in ("all", g):
        for k, v in entry.items():
            groups[gg][k].append(v)

print("| group | scenes | chosen | mode 0 | mean over modes | nearest human | oracle (best in logged world) |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for g in sorted(groups, key=lambda x: (x != "all", x)):
    d = groups[g]; n = len(d["chosen"])
    f = lambda k: f"{100 * sum(d[k]) / n:.2f}"
    print(f"| {g} | {n} | {f('chosen')} | {f('mode0')} | {f('mean_mode')} | {f('nearest_human')} | {f('oracle')} |")
