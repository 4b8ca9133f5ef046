#!/usr/bin/env python3
"""Per-group PDMS of `rewam eval` reports under two interaction groupings of the same scenes: the group each scene
has in its scenes.csv (the build that scored it) and the one in an `interaction_parts` CSV (another build of the
score), so that a change of the score can be checked against every grouped result without re-planning (PDMS per
scene does not depend on the groups). Markdown on stdout: per report and group, scenes and mean PDMS (x100) under
both, and the scenes that moved.

    scripts/regroup.py --parts PARTS.csv NAME=REPORT_DIR...
"""
import csv
import sys

GROUPS = ["None", "Weak", "Medium", "Strong", "Critical"]


def main(argv):
    parts, reports = None, []
    i = 0
    while i < len(argv):
        if argv[i] == "--parts":
            parts = argv[i + 1]
            i += 2
        else:
            reports.append(argv[i].split("=", 1))
            i += 1
    if not parts or not reports:
        print(__doc__, file=sys.stderr)
        return 2
    with open(parts) as fh:
        new = {r["id"]: r["group"] for r in csv.DictReader(fh)}
    print("| report | group | scenes before | PDMS before | scenes after | PDMS after |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, d in reports:
        with open(f"{d}/scenes.csv") as fh:
            rows = [r for r in csv.DictReader(fh) if r["valid"] in ("1", "true", "True")]
        moved = sum(1 for r in rows if r["interaction_group"] != new[r["scene_id"]])
        for g in ["all"] + GROUPS:
            b = [float(r["pdms"]) for r in rows if g == "all" or r["interaction_group"] == g]
            a = [float(r["pdms"]) for r in rows if g == "all" or new[r["scene_id"]] == g]
            mb = f"{100 * sum(b) / len(b):.2f}" if b else "-"
            ma = f"{100 * sum(a) / len(a):.2f}" if a else "-"
            print(f"| {name} | {g}{' (' + str(moved) + ' moved)' if g == 'all' else ''} | {len(b)} | {mb} | {len(a)} | {ma} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
