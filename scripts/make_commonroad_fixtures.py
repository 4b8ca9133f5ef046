#!/usr/bin/env python3
"""Writes small CommonRoad XML recordings for tests and the demo (data/commonroad-fixtures/).

These are NOT real recordings: the NGSIM sample the project is meant to bundle was not available on the machine
where this was written, so these files exercise the same reader paths (2020a and 2018b, lanelets with adjacency in
both driving directions, R2-1 speed-limit signs and 2018b <speedLimit>, an intersection, dynamic obstacles with one
state per 0.1 s step) with traffic simulated here by IDM car following. Deterministic: no randomness.

    python3 scripts/make_commonroad_fixtures.py data/commonroad-fixtures
"""
import math
import os
import sys

DT = 0.1


def idm_accel(v, v0, gap, dv, a_max=1.5, b=2.0, s0=2.0, T=1.5):
    s_star = s0 + max(0.0, v * T + v * dv / (2 * math.sqrt(a_max * b)))
    return a_max * (1 - (v / v0) ** 4 - (s_star / max(gap, 0.1)) ** 2)


class Path:
    """A polyline with arc length, for placing vehicles."""

    def __init__(self, pts):
        self.pts = pts
        self.s = [0.0]
        for a, b in zip(pts, pts[1:]):
            self.s.append(self.s[-1] + math.dist(a, b))

    def at(self, s):
        """Position at arc length s; heading from a 1 m chord around s, so it turns smoothly at vertices."""
        x, y, _ = self.point(s)
        xa, ya, _ = self.point(s - 0.5)
        xb, yb, _ = self.point(s + 0.5)
        return x, y, math.atan2(yb - ya, xb - xa)

    def point(self, s):
        s = max(0.0, min(s, self.s[-1]))
        for i in range(1, len(self.s)):
            if s <= self.s[i] or i == len(self.s) - 1:
                f = (s - self.s[i - 1]) / max(self.s[i] - self.s[i - 1], 1e-12)
                (x0, y0), (x1, y1) = self.pts[i - 1], self.pts[i]
                return x0 + f * (x1 - x0), y0 + f * (y1 - y0), math.atan2(y1 - y0, x1 - x0)


def fmt(v):
    return "%.4f" % v


def point_xml(x, y, ind):
    return f"{ind}<point>\n{ind}  <x>{fmt(x)}</x>\n{ind}  <y>{fmt(y)}</y>\n{ind}</point>\n"


def bound_xml(tag, pts, marking):
    out = f"    <{tag}>\n"
    for x, y in pts:
        out += point_xml(x, y, "      ")
    if marking:
        out += f"      <lineMarking>{marking}</lineMarking>\n"
    return out + f"    </{tag}>\n"


def lanelet_xml(lid, left, right, pred=(), succ=(), adj_left=None, adj_right=None, kind="highway", sign=None,
                speed=None, version="2020a"):
    out = f'  <lanelet id="{lid}">\n'
    out += bound_xml("leftBound", left, "dashed")
    out += bound_xml("rightBound", right, "dashed")
    for p in pred:
        out += f'    <predecessor ref="{p}"/>\n'
    for s in succ:
        out += f'    <successor ref="{s}"/>\n'
    if adj_left:
        out += f'    <adjacentLeft ref="{adj_left[0]}" drivingDir="{adj_left[1]}"/>\n'
    if adj_right:
        out += f'    <adjacentRight ref="{adj_right[0]}" drivingDir="{adj_right[1]}"/>\n'
    if version == "2018b":
        if speed is not None:
            out += f"    <speedLimit>\n      <exact>{fmt(speed)}</exact>\n    </speedLimit>\n"
    else:
        out += f"    <laneletType>{kind}</laneletType>\n"
        if sign is not None:
            out += f'    <trafficSignRef ref="{sign}"/>\n'
    return out + "  </lanelet>\n"


def state_xml(tag, step, x, y, h, v, a, with_accel=True):
    out = f"      <{tag}>\n" if tag == "state" else f"    <{tag}>\n"
    ind = "        " if tag == "state" else "      "
    out += f"{ind}<position>\n" + point_xml(x, y, ind + "  ") + f"{ind}</position>\n"
    out += f"{ind}<orientation>\n{ind}  <exact>{fmt(h)}</exact>\n{ind}</orientation>\n"
    out += f"{ind}<time>\n{ind}  <exact>{step}</exact>\n{ind}</time>\n"
    out += f"{ind}<velocity>\n{ind}  <exact>{fmt(v)}</exact>\n{ind}</velocity>\n"
    if with_accel:
        out += f"{ind}<acceleration>\n{ind}  <exact>{fmt(a)}</exact>\n{ind}</acceleration>\n"
    return out + (f"      </{tag}>\n" if tag == "state" else f"    </{tag}>\n")


def obstacle_xml(oid, length, width, states, version):
    """states: list of (step, x, y, h, v, a) for box centres."""
    if version == "2018b":
        out = f'  <obstacle id="{oid}">\n    <role>dynamic</role>\n    <type>car</type>\n'
        out += f"    <shape>\n      <rectangle>\n        <length>{fmt(length)}</length>\n"
        out += f"        <width>{fmt(width)}</width>\n      </rectangle>\n    </shape>\n    <trajectory>\n"
        for st in states:
            out += state_xml("state", *st, with_accel=False)
        return out + "    </trajectory>\n  </obstacle>\n"
    out = f'  <dynamicObstacle id="{oid}">\n    <type>car</type>\n'
    out += f"    <shape>\n      <rectangle>\n        <length>{fmt(length)}</length>\n"
    out += f"        <width>{fmt(width)}</width>\n      </rectangle>\n    </shape>\n"
    out += state_xml("initialState", *states[0])
    out += "    <trajectory>\n"
    for st in states[1:]:
        out += state_xml("state", *st)
    return out + "    </trajectory>\n  </dynamicObstacle>\n"


def header(benchmark, version, tags):
    out = '<?xml version="1.0" encoding="UTF-8"?>\n'
    out += (f'<commonRoad timeStepSize="0.1" commonRoadVersion="{version}" author="rewam fixtures" '
            f'affiliation="rewam" source="synthetic fixture (not a real recording)" benchmarkID="{benchmark}" '
            f'date="2026-12-13">\n')
    if version == "2020a":
        out += "  <location>\n    <geoNameId>-999</geoNameId>\n    <gpsLatitude>999</gpsLatitude>\n"
        out += "    <gpsLongitude>999</gpsLongitude>\n  </location>\n"
        out += "  <scenarioTags>\n" + "".join(f"    <{t}/>\n" for t in tags) + "  </scenarioTags>\n"
    return out


# ------------------------------------------------------------------------------------------------------------------
def freeway(version, benchmark, n_vehicles, seconds, curve=0.0008):
    """Three lanes eastward, 3 segments of 200 m, gently curving; IDM traffic with one lane change."""
    lane_w, seg_len, pts_per_seg = 3.6, 200.0, 11

    def ref(s):  # reference line (left edge of lane 0), curving left with curvature `curve`
        if curve == 0:
            return s, 0.0, 0.0
        r = 1 / curve
        return r * math.sin(s / r), r * (1 - math.cos(s / r)), s / r

    def offset_line(s0, s1, d):
        out = []
        for i in range(pts_per_seg):
            s = s0 + (s1 - s0) * i / (pts_per_seg - 1)
            x, y, h = ref(s)
            out.append((x - d * math.sin(h), y + d * math.cos(h)))
        return out

    xml = header(benchmark, version, ["Highway", "MultiLane"])
    n_lanes = 3
    lid = lambda lane, seg: 100 + 10 * seg + lane
    for seg in range(3):
        for lane in range(n_lanes):
            left = offset_line(seg * seg_len, (seg + 1) * seg_len, -lane * lane_w)
            right = offset_line(seg * seg_len, (seg + 1) * seg_len, -(lane + 1) * lane_w)
            xml += lanelet_xml(lid(lane, seg), left, right,
                               pred=[lid(lane, seg - 1)] if seg > 0 else [],
                               succ=[lid(lane, seg + 1)] if seg < 2 else [],
                               adj_left=(lid(lane - 1, seg), "same") if lane > 0 else None,
                               adj_right=(lid(lane + 1, seg), "same") if lane < n_lanes - 1 else None,
                               sign=900, speed=29.06, version=version)
    if version == "2020a":
        x, y, _ = ref(5.0)
        xml += ('  <trafficSign id="900">\n    <trafficSignElement>\n      <trafficSignID>R2-1</trafficSignID>\n'
                '      <additionalValue>29.06</additionalValue>\n    </trafficSignElement>\n'
                f'    <position>\n{point_xml(x, y + 2, "      ")}    </position>\n  </trafficSign>\n')

    # Vehicles: lane, initial s, desired speed; deterministic spread.
    vehicles = []
    for i in range(n_vehicles):
        lane = i % n_lanes
        s = 20.0 + 45.0 * (i // n_lanes) + 12.0 * lane
        v0 = [24.0, 21.0, 17.0][lane] + ((i * 7) % 5) * 0.6
        length = 4.3 + ((i * 3) % 4) * 0.35 if i % 7 else 12.0  # every 7th is a truck
        vehicles.append(dict(id=1000 + i, lane=lane, s=s, v=v0 * 0.8, v0=v0, L=length, W=1.8 if i % 7 else 2.5,
                             states=[], a=0.0, lc=None))
    if n_vehicles > 10:
        vehicles[4]["lc"] = (60, -1)  # at step 60, vehicle 4 changes one lane to the left over 4 s (a free gap)
    steps = int(seconds / DT)
    for k in range(steps + 1):
        for v in vehicles:
            lat_lane = v["lane"]
            d = -(lat_lane + 0.5) * lane_w
            if v["lc"] and k >= v["lc"][0]:
                f = min(1.0, (k - v["lc"][0]) / 40.0)
                blend = 0.5 - 0.5 * math.cos(math.pi * f)
                d += -v["lc"][1] * lane_w * blend
                if f >= 1.0:
                    v["lane"] += v["lc"][1]
                    v["lc"] = None
                    d = -(v["lane"] + 0.5) * lane_w
            x, y, h = ref(v["s"])
            ds = 0.0
            if v["lc"] and k >= v["lc"][0]:
                f = (k - v["lc"][0]) / 40.0
                ds = -v["lc"][1] * lane_w * 0.5 * math.pi * math.sin(math.pi * f) / 4.0 / max(v["v"], 1.0)
            heading = h + math.atan(-ds) if ds else h
            px, py = x - d * math.sin(h), y + d * math.cos(h)
            if v["s"] < 3 * seg_len - 8:
                v["states"].append((k, px, py, heading, v["v"], v["a"]))
        for v in vehicles:  # IDM update per lane
            leaders = [o for o in vehicles if o is not v and o["lane"] == v["lane"] and o["s"] > v["s"]]
            if leaders:
                lead = min(leaders, key=lambda o: o["s"])
                gap = lead["s"] - v["s"] - 0.5 * (lead["L"] + v["L"])
                a = idm_accel(v["v"], v["v0"], gap, v["v"] - lead["v"])
            else:
                a = idm_accel(v["v"], v["v0"], 1e3, 0.0)
            v["a"] = max(-4.0, min(2.0, a))
        for v in vehicles:
            v["v"] = max(0.0, v["v"] + v["a"] * DT)
            v["s"] += v["v"] * DT
    for v in vehicles:
        if len(v["states"]) > 1:
            xml += obstacle_xml(v["id"], v["L"], v["W"], v["states"], version)
    if version == "2020a":
        xml += ('  <planningProblem id="9000">\n    <initialState>\n      <position>\n'
                f'{point_xml(10.0, -5.4, "        ")}      </position>\n'
                '      <orientation>\n        <exact>0.0</exact>\n      </orientation>\n'
                '      <time>\n        <exact>0</exact>\n      </time>\n'
                '      <velocity>\n        <exact>20.0</exact>\n      </velocity>\n'
                '      <yawRate>\n        <exact>0.0</exact>\n      </yawRate>\n'
                '      <slipAngle>\n        <exact>0.0</exact>\n      </slipAngle>\n    </initialState>\n'
                '  </planningProblem>\n')
    return xml + "</commonRoad>\n"


def intersection(benchmark):
    """An east-west street (one lane each way, opposite adjacency) crossing a north-south street; one vehicle turns
    left from the west approach to the north exit, others go straight, staggered in time."""
    w, L = 3.5, 80.0  # lane width, approach length
    xml = header(benchmark, "2020a", ["Urban", "Intersection"])
    def seg(x0, y0, x1, y1, n=9):
        return [(x0 + (x1 - x0) * i / (n - 1), y0 + (y1 - y0) * i / (n - 1)) for i in range(n)]
    # East-bound lanes (y in [-w, 0]) and west-bound (y in [0, w]); approaches outside |x| > w.
    xml += lanelet_xml(1, seg(-L, 0, -w, 0), seg(-L, -w, -w, -w), succ=[5, 6], adj_left=(2, "opposite"),
                       kind="urban", sign=901)
    xml += lanelet_xml(2, seg(-w, w, -L, w), seg(-w, 0, -L, 0), pred=[7], adj_left=(1, "opposite"), kind="urban",
                       sign=901)
    xml += lanelet_xml(3, seg(w, 0, L, 0), seg(w, -w, L, -w), pred=[5], adj_left=(4, "opposite"), kind="urban",
                       sign=901)
    xml += lanelet_xml(4, seg(L, w, w, w), seg(L, 0, w, 0), succ=[7], adj_left=(3, "opposite"), kind="urban",
                       sign=901)
    # North exit (x in [0, w] going north is... north-bound lane x in [0, w])
    xml += lanelet_xml(8, seg(0, w, 0, L), seg(w, w, w, L), pred=[6], adj_left=(9, "opposite"), kind="urban",
                       sign=901)
    xml += lanelet_xml(9, seg(0, L, 0, w), seg(-w, L, -w, w), adj_left=(8, "opposite"), kind="urban", sign=901)
    # Intersection lanelets: straight east (5), straight west (7), left turn west->north (6).
    xml += lanelet_xml(5, seg(-w, 0, w, 0, 5), seg(-w, -w, w, -w, 5), pred=[1], succ=[3], kind="intersection")
    xml += lanelet_xml(7, seg(w, w, -w, w, 5), seg(w, 0, -w, 0, 5), pred=[4], succ=[2], kind="intersection")
    # Left turn: quarter circles about (-w, w): left bound radius w... use centre (-w, w), radii w (left) and 2w.
    c = (-w, w)
    arc = lambda r: [(c[0] + r * math.sin(t * math.pi / 2 / 8), c[1] - r * math.cos(t * math.pi / 2 / 8))
                     for t in range(9)]
    xml += lanelet_xml(6, arc(w), arc(2 * w), pred=[1], succ=[8], kind="intersection")
    xml += ('  <trafficSign id="901">\n    <trafficSignElement>\n      <trafficSignID>R2-1</trafficSignID>\n'
            '      <additionalValue>15.65</additionalValue>\n    </trafficSignElement>\n'
            f'    <position>\n{point_xml(-L, -w - 1, "      ")}    </position>\n  </trafficSign>\n')
    xml += ('  <intersection id="950">\n    <incoming id="951">\n      <incomingLanelet ref="1"/>\n'
            '      <successorsStraight ref="5"/>\n      <successorsLeft ref="6"/>\n    </incoming>\n'
            '    <incoming id="952">\n      <incomingLanelet ref="4"/>\n      <successorsStraight ref="7"/>\n'
            '      <isLeftOf ref="951"/>\n    </incoming>\n  </intersection>\n')
    # Paths (box centres on lane centrelines).
    east = Path(seg(-L, -w / 2, L, -w / 2, 33))
    west = Path(seg(L, w / 2, -L, w / 2, 33))
    dense_arc = [(c[0] + 1.5 * w * math.sin(t * math.pi / 2 / 32), c[1] - 1.5 * w * math.cos(t * math.pi / 2 / 32))
                 for t in range(33)]
    turn_pts = seg(-L, -w / 2, -w, -w / 2, 20)[:-1] + dense_arc + seg(w / 2, w, w / 2, L, 20)[1:]
    turn = Path(turn_pts)
    plans = [  # (id, path, start step, speed m/s, length)
        (2001, east, 0, 11.0, 4.6), (2002, east, 25, 10.0, 4.4), (2003, west, 0, 12.0, 4.8),
        (2004, turn, 45, 7.0, 4.5), (2005, west, 175, 11.5, 4.7), (2006, east, 160, 10.5, 4.5),
    ]
    for oid, path, start, speed, length in plans:
        states, s, v = [], 0.0, speed
        k = start
        while s < path.s[-1] - 3 and k <= 300:
            # Slow down on the turn: target 5 m/s inside the curved part.
            in_turn = path is turn and 60 < s < 95
            target = 4.0 if in_turn else speed
            a = max(-2.5, min(1.5, (target - v) / 1.0))
            x, y, h = path.at(s)
            states.append((k, x, y, h, v, a))
            v = max(0.0, v + a * DT)
            s += v * DT
            k += 1
        xml += obstacle_xml(oid, length, 1.85, states, "2020a")
    return xml + "</commonRoad>\n"


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "data/commonroad-fixtures"
    os.makedirs(out, exist_ok=True)
    files = {
        "ZAM_Fixture-1_1_T-1.xml": freeway("2020a", "ZAM_Fixture-1_1_T-1", 15, 20.0),
        "ZAM_Fixture-2_1_T-1.xml": intersection("ZAM_Fixture-2_1_T-1"),
        "ZAM_Fixture-3_1_T-1.xml": freeway("2018b", "ZAM_Fixture-3_1_T-1", 9, 15.0, curve=0.0),
    }
    for name, text in files.items():
        with open(os.path.join(out, name), "w") as f:
            f.write(text)
        print(f"{name}: {len(text) // 1024} KiB")


if __name__ == "__main__":
    main()
