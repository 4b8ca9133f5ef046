#!/usr/bin/env python3
"""Groups and splits real CommonRoad recordings by recording (used by scripts/make_ngsim_splits.sh).

  ngsim_groups.py groups DIR            one line per recording: file, location, group
  ngsim_groups.py assign COUNTS SEED    COUNTS: lines "file location group scenes"; prints "file split"
  ngsim_groups.py dedup IN OUT          copies scene lines, leaving out every scene whose ego and agents equal
                                        an earlier scene's (prints the counts)

Location: the recording's map family from its benchmark file name (USA_Lanker-*: Lankershim, USA_Peach-*:
Peachtree, USA_US101-*: US-101). Group: recordings that share recorded traffic (the same box-centre positions,
rounded to 0.1 m, make up over 5% of the smaller one's states) are one group, so near-copies of one snapshot
(the collection repeats a recording under benchmark ids that differ in the planning problem) never fall into two
splits. Assignment: per location, the groups that give scenes in a seeded random order, the first 15% (at least
one) to test, the next 15% (at least one) to val, the rest to train, where a location has at least three such
groups (else all to train); groups without scenes go to train. Dealing groups, not scenes, keeps several
recordings in every test split. Dedup: the recordings of one group repeat the same traffic, so a split file that
holds two of them holds the same scenes twice (the same ego and agents; the maps may differ in ids or extent);
make_ngsim_splits.sh keeps the first, so no scene weighs twice in a split's mean. Standard library only.
"""
import glob
import hashlib
import json
import os
import random
import sys
import xml.etree.ElementTree as ET

TARGETS = (("train", 0.70), ("val", 0.15), ("test", 0.15))


def location_of(name):
    for prefix, loc in (("USA_Lanker", "Lankershim"), ("USA_Peach", "Peachtree"), ("USA_US101", "US-101")):
        if name.startswith(prefix):
            return loc
    return name.split("_")[1].split("-")[0] if "_" in name else "other"


def positions(path):
    pts = set()
    root = ET.parse(path).getroot()
    for state in root.iter():
        if state.tag not in ("state", "initialState"):
            continue
        p = state.find("position/point")
        if p is None:
            continue
        pts.add((round(float(p.find("x").text), 1), round(float(p.find("y").text), 1)))
    return pts


def groups(folder):
    files = sorted(os.path.basename(f) for f in glob.glob(os.path.join(folder, "*.xml")))
    pos = {f: positions(os.path.join(folder, f)) for f in files}
    parent = {f: f for f in files}

    def find(f):
        while parent[f] != f:
            parent[f] = parent[parent[f]]
            f = parent[f]
        return f

    for i, a in enumerate(files):
        for b in files[i + 1:]:
            A, B = pos[a], pos[b]
            if A and B and len(A & B) > 0.05 * min(len(A), len(B)):
                parent[find(b)] = find(a)
    # 2018b copies of a 2020a recording carry the same traffic under the same benchmark id.
    base = {}
    for f in files:
        key = f.split(".")[0]
        if key in base:
            parent[find(f)] = find(base[key])
        else:
            base[key] = f
    for f in files:
        print(f, location_of(f), find(f).split(".")[0])


def assign(counts_file, seed):
    rows = [line.split() for line in open(counts_file) if line.strip()]
    by_loc = {}
    for f, loc, grp, n in rows:
        by_loc.setdefault(loc, {}).setdefault(grp, []).append((f, int(n)))
    rng = random.Random(seed)
    out = {}
    for loc in sorted(by_loc):
        grps = sorted(by_loc[loc])
        size = {g: sum(n for _, n in by_loc[loc][g]) for g in grps}
        with_scenes = [g for g in grps if size[g] > 0]
        rng.shuffle(with_scenes)
        n = len(with_scenes)
        n_test = max(1, round(TARGETS[2][1] * n)) if n >= 3 else 0
        n_val = max(1, round(TARGETS[1][1] * n)) if n >= 3 else 0
        split_of = {}
        for i, g in enumerate(with_scenes):
            split_of[g] = "test" if i < n_test else "val" if i < n_test + n_val else "train"
        for g in grps:
            for f, _ in by_loc[loc][g]:
                out[f] = split_of.get(g, "train")
    for f, loc, grp, n in rows:
        print(f, out[f])


def dedup(src, dst):
    seen = set()
    kept = total = 0
    with open(src) as f, open(dst, "w") as out:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            total += 1
            try:
                scene = json.loads(line)
                key = json.dumps([scene["ego"], scene["agents"]], sort_keys=True, separators=(",", ":"))
            except (ValueError, KeyError, TypeError) as e:
                sys.exit(f"ngsim_groups dedup: {src}:{n}: not a scene with 'ego' and 'agents' ({e})")
            digest = hashlib.sha256(key.encode()).digest()
            if digest in seen:
                continue
            seen.add(digest)
            kept += 1
            out.write(line if line.endswith("\n") else line + "\n")
    print(f"{os.path.basename(dst)}: kept {kept} of {total} scenes ({total - kept} repeat an earlier scene's ego "
          "and agents)")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "groups":
        groups(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "assign":
        assign(sys.argv[2], int(sys.argv[3]))
    elif len(sys.argv) == 4 and sys.argv[1] == "dedup":
        dedup(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
