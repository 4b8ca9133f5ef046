#!/usr/bin/env python3
"""Writes the CommonRoad seed corpus of the fuzzer (tests/fuzz/corpus/commonroad/) from the recordings in data/.

Each seed keeps a recording's header, the lanelets within RADIUS metres of the first kept vehicle's start (with
references to dropped lanelets removed), traffic signs and intersections as they are (2020a), and the first
VEHICLES vehicles recorded from the start for STEPS steps, cut there, without indentation: small files that still cut scenes.
"""
import math
import pathlib
import xml.etree.ElementTree as ET

ROOT = pathlib.Path(__file__).resolve().parents[2]
OUT = ROOT / "tests/fuzz/corpus/commonroad"
SOURCES = [("data/ngsim-sample/USA_US101-16_1_T-1.xml", "us101-2020a.xml", 2, 60, 60.0),
           ("data/ngsim-sample/USA_Lanker-1_1_T-1.2018b.xml", "lanker-2018b.xml", 2, 40, 15.0),
           ("data/commonroad-fixtures/ZAM_Fixture-3_1_T-1.xml", "fixture3-2018b.xml", 2, 60, 60.0)]


def strip(e):
    e.text = e.text.strip() if e.text and e.text.strip() else None
    e.tail = None
    for c in e:
        strip(c)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for src, name, vehicles, steps, radius in SOURCES:
        root = ET.parse(ROOT / src).getroot()
        dynamic = [c for c in root if c.tag == "dynamicObstacle" or
                   (c.tag == "obstacle" and c.findtext("role") == "dynamic")]
        # Vehicles recorded from the start for at least STEPS steps (so the seed cuts scenes).
        def span(o):
            steps_of = [int(float(t.findtext("exact"))) for t in o.iter("time")]
            return min(steps_of), max(steps_of)
        obstacles = [o for o in dynamic if span(o)[0] <= 1 and span(o)[1] >= steps][:vehicles]
        start = obstacles[0].find("initialState/position/point")
        if start is None:  # no initialState: the first trajectory state
            start = obstacles[0].find("trajectory/state/position/point")
        x0, y0 = float(start.findtext("x")), float(start.findtext("y"))
        keep = set()
        for lane in root.findall("lanelet"):
            pts = lane.findall("leftBound/point") + lane.findall("rightBound/point")
            if any(math.hypot(float(p.findtext("x")) - x0, float(p.findtext("y")) - y0) < radius for p in pts):
                keep.add(lane.get("id"))
        for c in list(root):
            if c.tag == "lanelet" and c.get("id") not in keep:
                root.remove(c)
            elif c.tag in ("dynamicObstacle", "obstacle") and c not in obstacles:
                root.remove(c)
            elif c.tag in ("planningProblem", "intersection"):
                root.remove(c)
        for lane in root.findall("lanelet"):
            left, right = lane.find("leftBound"), lane.find("rightBound")
            lp, rp = left.findall("point"), right.findall("point")
            if len(lp) == len(rp):  # keep the points near the start (at least 2 per bound)
                near = [i for i, p in enumerate(lp)
                        if math.hypot(float(p.findtext("x")) - x0, float(p.findtext("y")) - y0) < radius]
                if len(near) >= 2:
                    lo, hi = near[0], near[-1]
                    for i, (a, b) in enumerate(zip(lp, rp)):
                        if i < lo or i > hi:
                            left.remove(a)
                            right.remove(b)
            for ref in list(lane):
                if ref.get("ref") is not None and ref.tag != "trafficSignRef" and ref.get("ref") not in keep:
                    lane.remove(ref)
        for ob in obstacles:
            traj = ob.find("trajectory")
            for state in list(traj):
                if int(state.findtext("time/exact")) > steps:
                    traj.remove(state)
        strip(root)
        (OUT / name).write_bytes(ET.tostring(root, encoding="utf-8"))
        print(name, (OUT / name).stat().st_size, "bytes,", len(keep), "lanelets")


if __name__ == "__main__":
    main()
