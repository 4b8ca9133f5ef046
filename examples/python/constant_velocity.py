#!/usr/bin/python3
"""A planner written in NumPy (constant velocity), its plans refined by rewam and scored with the PDM Score before
and after, and a picture of the raw and the refined trajectory on one scene.

    PYTHONPATH=build/python examples/python/constant_velocity.py [--scenes data/synthetic/sample.jsonl]
        [--backend ceres] [--noise 0.3] [--yaw-rate] [--out constant_velocity.png] [--limit 0]

The plan holds the ego's current speed and heading (--yaw-rate: and its yaw rate); --noise adds Gaussian noise of
that many metres to each position (and a tenth of it in radians to each heading), as a sampled plan would have.

Prints one line per scene (PDMS raw -> refined, the refiner's verdict) and the means; draws the scene whose PDMS the
refinement changed most (or the first) into --out with matplotlib's Agg backend.
"""
import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import rewam  # noqa: E402

HERE = Path(__file__).resolve().parent


def constant_velocity_plan(scene, rng, noise=0.0, yaw_rate=False):
    """8 NAVSIM poses (t = 0.5 .. 4 s, ego rear-axle frame at t = 0): the ego's current speed (and yaw rate) held,
    plus noise."""
    v = scene.ego.speed
    omega = scene.ego.yaw_rate if yaw_rate and not np.isnan(scene.ego.yaw_rate) else 0.0
    t = 0.5 * np.arange(1, 9)
    heading = omega * t
    if abs(omega) < 1e-6:
        x, y = v * t, np.zeros_like(t)
    else:
        x, y = v / omega * np.sin(heading), v / omega * (1.0 - np.cos(heading))
    plan = np.stack([x, y, heading], axis=1)
    plan[:, :2] += rng.normal(0.0, noise, size=(8, 2))
    plan[:, 2] += rng.normal(0.0, 0.1 * noise, size=8)
    return plan


def draw(scene, raw, refined, scores, path):
    fig, ax = plt.subplots(figsize=(10, 5))
    for area in scene.map.areas:
        if area.drivable:
            ax.fill(*area.polygon.T, color="0.88", zorder=0)
    for lane in scene.map.lanes:
        ax.plot(*lane.centerline.T, color="0.6", lw=0.8, ls="--", zorder=1)
    ids, agents = scene.agents_at(0.0)
    for x, y, h, _, _, length, width in agents:
        c, s = np.cos(h), np.sin(h)
        corners = np.array([[length / 2, width / 2], [-length / 2, width / 2], [-length / 2, -width / 2],
                            [length / 2, -width / 2]])
        box = corners @ np.array([[c, s], [-s, c]]) + [x, y]
        ax.fill(*box.T, color="tab:orange", alpha=0.6, zorder=2)
    for a in scene.agents:
        if len(a.future):
            ax.plot(a.future[:, 1], a.future[:, 2], color="tab:orange", lw=0.8, alpha=0.7, zorder=2)
    ax.plot(*np.vstack([[0, 0], raw[:, :2]]).T, "o:", color="tab:red", ms=4, label="constant velocity (raw)", zorder=3)
    ax.plot(refined["dense"][:, 1], refined["dense"][:, 2], "-", color="tab:blue", lw=2,
            label="refined (%s, %s)" % (refined["backend"], "feasible" if refined["feasible"] else "not feasible"),
            zorder=4)
    ax.plot(*refined["poses"][:, :2].T, "s", color="tab:blue", ms=4, zorder=4)
    if scene.ego.ground_truth is not None:
        ax.plot(*np.vstack([[0, 0], scene.ego.ground_truth[:, :2]]).T, "--", color="k", lw=1, label="human", zorder=3)
    ax.set_aspect("equal")
    pts = np.vstack([raw[:, :2], refined["dense"][:, 1:3], [[0, 0]]])
    lo, hi = pts.min(axis=0) - 15, pts.max(axis=0) + 15
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_title("%s: PDMS %.3f raw -> %.3f refined" % (scene.id, scores[0], scores[1]))
    ax.set_xlabel("x (m, ego frame at t = 0)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", default=str(HERE.parents[1] / "data" / "synthetic" / "sample.jsonl"))
    ap.add_argument("--backend", default="ceres", choices=rewam.backends())
    ap.add_argument("--noise", type=float, default=0.3, help="m of noise on each position (0: none)")
    ap.add_argument("--yaw-rate", action="store_true", help="also hold the current yaw rate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="constant_velocity.png")
    ap.add_argument("--limit", type=int, default=0, help="first N scenes (0: all)")
    args = ap.parse_args()

    scenes = rewam.read_scenes(args.scenes)
    if args.limit > 0:
        scenes = scenes[:args.limit]
    rng = np.random.default_rng(args.seed)
    rows = []
    for scene in scenes:
        raw = constant_velocity_plan(scene, rng, args.noise, args.yaw_rate)
        evaluator = rewam.PdmsEvaluator(scene)  # built once per scene, scores both plans
        refined = rewam.refine(raw, scene, backend=args.backend)
        before, after = evaluator.score(raw), evaluator.score(refined["poses"])
        rows.append((scene, raw, refined, before["pdms"], after["pdms"]))
        why = "; ".join("%s: %s" % kv for kv in after["reasons"].items()) or "-"
        print("%-32s PDMS %.3f -> %.3f  %-8s %-12s  after: %s" % (
            scene.id, before["pdms"], after["pdms"], refined["source"],
            "feasible" if refined["feasible"] else "NOT feasible", why))
    raw_feasible = np.mean([r[2]["before"]["feasible"] for r in rows])
    raw_mean = np.mean([r[3] for r in rows])
    refined_mean = np.mean([r[4] for r in rows])
    feasible = np.mean([r[2]["feasible"] for r in rows])
    print("%d scenes: mean PDMS %.4f raw -> %.4f refined (%s); feasible %.0f%% raw -> %.0f%% refined" % (
        len(rows), raw_mean, refined_mean, args.backend, 100 * raw_feasible, 100 * feasible))
    scene, raw, refined, b, a = max(rows, key=lambda r: abs(r[4] - r[3]))
    draw(scene, raw, refined, (b, a), args.out)
    print("picture: %s (%s)" % (args.out, scene.id))


if __name__ == "__main__":
    main()
