#!/usr/bin/python3
"""Benchmark of the rewam Python module (a program that reports; not a test).

    PYTHONPATH=build/python nice -n 10 benchmarks/python_bench.py [--n 60] [--n-fd 15] [--overhead 200]
        [--gil 16] [--out benchmarks/results/python-DATE-COMMIT.md]

Three measurements, in one process, on one run's numbers:
  1. Call overhead per refine: the Python wall time of rewam.refine minus the wall time of its C++ work, measured
     inside the call with the GIL released (the result's call_seconds: drivable field, refinement, guard). On the
     SciPy peer's inputs (no scene) and on the synthetic sample (a scene: context and metric guard), per backend.
  2. GIL release: the same trajectories refined by one thread, then split over two threads (wall and CPU time).
  3. Side by side with the SciPy SLSQP refiner (/work/shared/peers/scipy_refiner.py, imported in this process) on
     its own synthetic inputs: 8 noisy poses and the initial speed. Per trajectory: wall and CPU time, feasible
     (each refiner's own verdict, and rewam.verify on both by finite differences of the 41 poses at 0.1 s: one
     checker for both), distance to the noisy reference and to the clean one (mean over the 8 poses, m). The speed
     ratios are the SLSQP median time over the backend's median time, by wall and by CPU time.
The problems differ: the peer has no drivable area or obstacles (neither does rewam here: no scene), Euler
integration, its own cost weights and a steering-rate bound of 0.5 rad/s; rewam uses RK4, its RefineOptions
defaults (margin 0.9, steering rate 0.7 rad/s) and also bounds NAVSIM's jerk and the SG(41, 2) accel fit.
"""
import argparse
import datetime
import os
import platform
import subprocess
import sys
import threading
import time
from pathlib import Path

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np  # noqa: E402

import rewam  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PEERS = Path(os.environ.get("REWAM_PEERS", "/work/shared/peers"))


def pct(values, q):
    return float(np.percentile(np.asarray(values, float), q)) if len(values) else float("nan")


def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def cpu_model():
    with open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return "unknown"


def timed(fn):
    """(result, wall s, CPU s of the process: every thread, so a solver's own threads count too)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


# ---- 1. call overhead ----------------------------------------------------------------------------------------------
def overhead(cases, backend, repeats):
    """cases: [(trajectory, kwargs)]; median and p95 of (Python wall - C++ wall) per call, in microseconds."""
    diffs, walls = [], []
    for _ in range(repeats):
        for traj, kw in cases:
            r, wall, _ = timed(lambda: rewam.refine(traj, backend=backend, **kw))
            diffs.append(wall - r["call_seconds"])
            walls.append(wall)
    return {"n": len(diffs), "over_med_us": 1e6 * pct(diffs, 50), "over_p95_us": 1e6 * pct(diffs, 95),
            "wall_med_ms": 1e3 * pct(walls, 50), "share_med": pct(np.array(diffs) / np.array(walls), 50)}


# ---- 2. GIL ------------------------------------------------------------------------------------------------------
def gil(cases, backend):
    def run(items):
        for traj, kw in items:
            rewam.refine(traj, backend=backend, **kw)

    c0, t0 = time.process_time(), time.perf_counter()
    run(cases)
    one = (time.perf_counter() - t0, time.process_time() - c0)
    halves = [cases[0::2], cases[1::2]]
    threads = [threading.Thread(target=run, args=(h,)) for h in halves]
    c0, t0 = time.process_time(), time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    two = (time.perf_counter() - t0, time.process_time() - c0)
    return {"n": len(cases), "one_wall": one[0], "one_cpu": one[1], "two_wall": two[0], "two_cpu": two[1],
            "speedup": one[0] / two[0]}


# ---- 3. SciPy peer -----------------------------------------------------------------------------------------------
def euler_poses(u, v0, peer):
    """The peer's 41 states (x, y, heading) at 0.1 s from its controls (its own roll-out)."""
    x, y, h, *_ = peer.rollout(np.asarray(u, float), v0)
    return np.stack([x, y, h], axis=1)


def peer_side_by_side(peer, n, n_fd, backends, budget):
    inputs = [peer.make_reference(seed) for seed in range(n)]
    rows = {}
    # Warm-up (not measured): the first call of each path.
    warm = peer.make_reference(10_000)
    peer.VARIANTS["slsqp_jac"](peer.Problem(warm["ref"], warm["v0"]))
    for b in backends:
        rewam.refine(warm["ref"], initial=rewam.InitialState(speed=warm["v0"]), backend=b)

    def record(name, wall, cpu, own_feasible, dense, poses8, inp):
        v = rewam.verify(dense, initial=rewam.InitialState(speed=inp["v0"]), metric_poses=poses8)
        rows.setdefault(name, []).append({
            "wall": wall, "cpu": cpu, "own": bool(own_feasible), "common": bool(v["feasible"]),
            "limits": bool(v["limits_hold"]),
            "ade_ref": float(np.mean(np.hypot(*(poses8[:, :2] - inp["ref"][:, :2]).T))),
            "ade_clean": float(np.mean(np.hypot(*(poses8[:, :2] - inp["clean"][:, :2]).T)))})

    for i, inp in enumerate(inputs):
        for variant in (["slsqp_jac", "slsqp_fd"] if i < n_fd else ["slsqp_jac"]):
            prob = peer.Problem(inp["ref"], inp["v0"])
            (res, _), wall, cpu = timed(lambda: peer.VARIANTS[variant](prob))
            chk = peer.independent_check(np.asarray(res.x, float), inp["v0"], inp["ref"])
            dense = euler_poses(res.x, inp["v0"], peer)
            record("scipy " + variant, wall, cpu, res.success and not chk["hard_limit_broken"], dense,
                   dense[5::5], inp)
        for b in backends:
            r, wall, cpu = timed(lambda: rewam.refine(inp["ref"], initial=rewam.InitialState(speed=inp["v0"]),
                                                      backend=b, time_budget_s=budget))
            record("rewam " + b, wall, cpu, r["feasible"], r["dense"][:, 1:], r["poses"], inp)
        if (i + 1) % 2 == 0:
            print("  peer: %d / %d trajectories" % (i + 1, n), file=sys.stderr, flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=60, help="peer trajectories (rewam backends and slsqp_jac)")
    ap.add_argument("--n-fd", type=int, default=15, help="of which slsqp_fd also runs (slow)")
    ap.add_argument("--overhead", type=int, default=100, help="calls per overhead measurement")
    ap.add_argument("--gil", type=int, default=16, help="trajectories of the GIL measurement")
    ap.add_argument("--backends", default=",".join(rewam.backends()))
    ap.add_argument("--time-budget", type=float, default=30.0,
                    help="rewam's time budget per trajectory in the side by side (SLSQP has none; 1 s is the default)")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    backends = [b for b in args.backends.split(",") if b]
    sys.path.insert(0, str(PEERS))
    import scipy  # noqa: F401
    import scipy_refiner as peer

    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    started = datetime.datetime.utcnow().strftime("%Y-%m-%d %H:%M UTC")
    load_start = loadavg()
    t_start, c_start = time.perf_counter(), time.process_time()

    scenes = rewam.read_scenes(str(ROOT / "data" / "synthetic" / "sample.jsonl"))
    rng = np.random.default_rng(0)
    scene_cases = []
    for s in scenes:
        plan = s.ego.ground_truth.copy()
        plan[:, :2] += rng.normal(0.0, 0.3, (8, 2))
        scene_cases.append((plan, {"scene": s}))
    peer_cases = [(inp["ref"], {"initial": rewam.InitialState(speed=inp["v0"])})
                  for inp in (peer.make_reference(1000 + i) for i in range(12))]

    print("1. overhead", file=sys.stderr, flush=True)
    over = {}
    for b in ["smooth", "ceres"]:
        over[(b, "no scene")] = overhead(peer_cases, b, max(1, args.overhead // len(peer_cases)))
        over[(b, "scene")] = overhead(scene_cases, b, max(1, args.overhead // len(scene_cases)))
    print("2. GIL", file=sys.stderr, flush=True)
    gil_rows = {b: gil((scene_cases * 4)[:args.gil], b) for b in ["ceres", "ipopt"] if b in backends}
    print("3. SciPy peer", file=sys.stderr, flush=True)
    side = peer_side_by_side(peer, args.n, args.n_fd, backends, args.time_budget)
    load_end = loadavg()
    total_wall, total_cpu = time.perf_counter() - t_start, time.process_time() - c_start

    lines = ["# Python module benchmark (%s, commit %s)" % (started[:10], commit), "",
             "Machine: 2-core AMD EPYC KVM VM, Zen 3, AVX2 (`%s`), shared with other jobs: load average %s at the "
             "start, %s at the end (1, 5, 15 min). Python %s (%s), NumPy %s, rewam %s. Wall %.0f s, CPU %.0f s "
             "for the whole run. BLAS single-threaded; run with `nice -n 10`." % (
                 cpu_model(), load_start, load_end, platform.python_version(), sys.executable, np.__version__,
                 rewam.__version__, total_wall, total_cpu), "",
             "Command:", "", "    PYTHONPATH=build/python nice -n 10 /usr/bin/python3 benchmarks/python_bench.py " +
             " ".join(sys.argv[1:]), "",
             "## 1. Python call overhead per refine", "",
             "Python wall time of one `rewam.refine` call minus the wall time of its C++ work measured inside the "
             "call (`call_seconds`: drivable field, refinement, metric guard; GIL released). It is what the "
             "binding costs: argument parsing, array checks and conversion, building the result dict (41 x 5 "
             "states, 40 x 2 controls, two verification reports, and the two PDM sub-score dicts with a scene). "
             "No scene: the SciPy peer's 12 inputs; scene: the 24 synthetic sample scenes with noisy plans.", "",
             "| backend | input | calls | overhead median (us) | p95 (us) | call wall median (ms) | overhead share |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for (b, what), o in over.items():
        lines.append("| %s | %s | %d | %.0f | %.0f | %.2f | %.1f%% |" % (
            b, what, o["n"], o["over_med_us"], o["over_p95_us"], o["wall_med_ms"], 100 * o["share_med"]))
    lines += ["", "## 2. GIL released: two Python threads against one", "",
              "The same plans (synthetic sample scenes) refined by one thread, then split over two threads "
              "(`threading.Thread`, each calling `rewam.refine`). CPU is the process's CPU time (all threads). "
              "A speed-up near 2 needs two idle cores; the load average above says how many were free.", "",
              "| backend | trajectories | one thread wall (s) | CPU (s) | two threads wall (s) | CPU (s) | speed-up |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for b, g in gil_rows.items():
        lines.append("| %s | %d | %.2f | %.2f | %.2f | %.2f | %.2f |" % (
            b, g["n"], g["one_wall"], g["one_cpu"], g["two_wall"], g["two_cpu"], g["speedup"]))
    base = pct([r["wall"] for r in side["scipy slsqp_jac"]], 50)
    base_cpu = pct([r["cpu"] for r in side["scipy slsqp_jac"]], 50)
    lines += ["", "## 3. Side by side with the SciPy SLSQP refiner", "",
              "`scipy_refiner.py`'s inputs (seeds 0..%d: straight, turn, brake, lane change with noise of 0.3 m and "
              "0.05 rad), imported and run in this process; slsqp_fd on the first %d seeds only. Own feasible: "
              "each refiner's verdict (SciPy: `res.success` and no un-margined limit broken by its independent "
              "check; rewam: `feasible`). Common check: `rewam.verify` on both outputs' 41 poses at 0.1 s by finite "
              "differences (NAVSIM's limits and comfort; no map, no agents). ADE: mean distance at the 8 "
              "timestamps to the noisy reference and to the clean one. Ratios: SLSQP (exact Jacobian) median time "
              "over the row's, by wall and by CPU time (CPU: the process's, less exposed to the shared machine's "
              "load). rewam runs with time_budget_s = %g (SLSQP has no deadline), its other options the "
              "defaults." % (args.n - 1, args.n_fd, args.time_budget), "",
              "| refiner | n | wall median (ms) | p95 (ms) | CPU median (ms) | own feasible | common check feasible | "
              "limits hold | ADE noisy ref (m) | ADE clean ref (m) | speed ratio (wall) | speed ratio (CPU) |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, rs in side.items():
        wall = [r["wall"] for r in rs]
        cpu_med = pct([r["cpu"] for r in rs], 50)
        lines.append("| %s | %d | %.2f | %.2f | %.2f | %.0f%% | %.0f%% | %.0f%% | %.3f | %.3f | %.1fx | %.1fx |" % (
            name, len(rs), 1e3 * pct(wall, 50), 1e3 * pct(wall, 95), 1e3 * pct([r["cpu"] for r in rs], 50),
            100 * np.mean([r["own"] for r in rs]), 100 * np.mean([r["common"] for r in rs]),
            100 * np.mean([r["limits"] for r in rs]), np.median([r["ade_ref"] for r in rs]),
            np.median([r["ade_clean"] for r in rs]), base / pct(wall, 50), base_cpu / max(cpu_med, 1e-9)))
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)
        print("wrote", args.out, file=sys.stderr)


if __name__ == "__main__":
    main()
