"""The refiner from Python against `rewam refine`: the same plans give the same refined poses and the same report,
for several backends; sets, verification and threads."""
import csv
import numpy as np
import pytest

import rewam
from conftest import SAMPLE, in_threads, perturbed_plan, read_plans, run_cli, write_plans

# A generous budget so that no solve stops at its deadline: results are then deterministic (refiner.h RefineSet).
# nlopt-slsqp is left out of the exact comparison: on the loaded test machine two runs of it differed by up to 2 mm
# (a deadline inside its re-solves is the suspect, not confirmed).
BUDGET = 600.0


def csv_field(text):
    """A text as `rewam refine --report` writes it (commas, newlines and quotes become spaces)."""
    return text.replace(",", " ").replace("\n", " ").replace('"', " ")
SCENES = 3


@pytest.mark.parametrize("backend", ["ceres", "smooth", "ipopt"])
def test_refine_matches_the_cli(scenes, tmp_path, backend):
    chosen = scenes[:SCENES]
    plans = {s.id: perturbed_plan(s, seed=i) for i, s in enumerate(chosen)}
    write_plans(tmp_path / "plans.jsonl", plans)
    p = run_cli("refine", SAMPLE, "--plans", tmp_path / "plans.jsonl", "--solver", backend, "-o",
                tmp_path / "refined.jsonl", "--report", tmp_path / "report.csv", "--time-budget", BUDGET)
    assert p.returncode == 0, p.stderr
    refined = read_plans(tmp_path / "refined.jsonl")
    with open(tmp_path / "report.csv") as f:
        report = {row["scene_id"]: row for row in csv.DictReader(f)}
    for s in chosen:
        r = rewam.refine(plans[s.id], s, backend=backend, time_budget_s=BUDGET)
        np.testing.assert_array_equal(r["poses"], refined[s.id])
        row = report[s.id]
        assert r["source"] == row["source"]
        assert int(r["feasible"]) == int(row["feasible"])
        assert int(r["fallback"]) == int(row["fallback"])
        assert csv_field(r["before"]["summary"]) == row["before"]
        assert csv_field(r["after"]["summary"]) == row["after"]
        assert csv_field(r["reason"]) == row["reason"]
        assert r["backend"] == backend


def test_result_holds_arrays_and_the_report(scenes):
    s = scenes[0]
    r = rewam.refine(perturbed_plan(s, 1), s, backend="ceres")
    assert r["poses"].shape == (8, 3)
    assert r["dense"].shape == (41, 4) and r["dense"][0, 0] == 0.0
    assert r["states"].shape == (41, 5) and r["controls"].shape == (40, 2)
    assert r["source"] in {"refined", "enforced", "stopping", "input"}
    for key in ("before", "after"):
        v = r[key]
        assert set(v["checks"]) >= {"lon_accel", "lat_accel", "jerk", "yaw_rate", "drivable", "collision"}
        assert isinstance(v["feasible"], bool) and isinstance(v["summary"], str)
        # Feasible: every limit (dynamics and speed included), the drivable area and no collision.
        assert v["feasible"] == all(c["holds"] for c in v["checks"].values())
    assert r["feasible"] == r["after"]["feasible"]
    # The guard ran (a scene and 8 poses): it scored the input and the result.
    assert "score_before" in r and 0.0 <= r["score_after"]["pdms"] <= 1.0


def test_dense_input_without_a_scene():
    # 40 states at 0.1 s, constant 10 m/s with a sharp lateral wiggle the refiner must smooth.
    t = np.arange(1, 41) * 0.1
    x, y = 10.0 * t, 0.8 * np.sin(2.0 * np.pi * t)
    traj = np.stack([x, y, np.arctan2(np.gradient(y), np.gradient(x))], axis=1)
    with pytest.raises(ValueError, match="initial"):
        rewam.refine(traj)
    r = rewam.refine(traj, initial=rewam.InitialState(speed=10.0), backend="ceres")
    assert r["poses"].shape == (40, 3)
    assert r["feasible"] and not r["before"]["feasible"]
    assert r["guarded"] is False and "score_after" not in r
    assert not r["drivable_checked"]
    # Its verification agrees with verify() on the same 41 poses (the refiner's own model quantities aside).
    v = rewam.verify(r["dense"][:, 1:], initial=rewam.InitialState(speed=10.0))
    assert set(v) == set(r["after"])


def test_options_and_keywords():
    o = rewam.RefineOptions()
    assert o.backend == "ipopt" and o.margin == 0.9 and o.time_budget_s == 1.0
    assert o.weights["position"] == 1.0 and o.limits["lon_jerk"] == 4.13
    o2 = rewam.RefineOptions(backend="ceres", margin=0.8, weights={"jerk": 0.5})
    assert (o2.backend, o2.margin, o2.weights["jerk"]) == ("ceres", 0.8, 0.5)
    o2.limits = {"yaw_rate": 0.5}
    assert o2.limits["yaw_rate"] == 0.5
    assert o.swept_collision and not rewam.RefineOptions(swept_collision=False).swept_collision
    with pytest.raises(ValueError, match="speed"):
        rewam.RefineOptions(weights={"speed": 1.0})
    with pytest.raises(ValueError, match="bogus"):
        rewam.RefineOptions(backend="bogus")
    with pytest.raises(ValueError, match="formulation 'multiple'"):
        rewam.RefineOptions(formulation="multiple")
    with pytest.raises(TypeError, match="no_such_option"):
        rewam.refine(np.zeros((8, 3)), initial=rewam.InitialState(), no_such_option=1)


def test_other_grid_options(scenes):
    o = rewam.RefineOptions()
    assert (o.steps, o.step) == (40, 0.1)  # NAVSIM's grid by default
    o2 = rewam.RefineOptions(steps=80, step=0.05, backend="ceres")
    assert (o2.steps, o2.step) == (80, 0.05)
    o2.steps = 20
    assert o2.steps == 20
    for bad, field in (({"steps": 3}, "steps"), ({"step": 0.0}, "step"), ({"step": float("nan")}, "step"),
                       ({"shooting_knot_interval": 0.25}, "shooting_knot_interval")):
        with pytest.raises(ValueError, match=field):
            rewam.RefineOptions(**bad)
    # 8 s at 0.1 s on a NAVSIM plan: 81 states, the plan's 8 poses back, the PDMS guard still scores them.
    s = scenes[0]
    r = rewam.refine(perturbed_plan(s, 1), s, backend="ceres", steps=80, time_budget_s=BUDGET)
    assert r["poses"].shape == (8, 3)
    assert r["states"].shape == (81, 5) and r["controls"].shape == (80, 2)
    assert r["dense"].shape == (81, 4) and abs(r["dense"][-1, 0] - 8.0) < 1e-9
    assert not r["after"]["metric_computed"]
    assert "score_after" in r
    # 2 s at 0.05 s without a scene: rows at the options' step by default.
    t = np.arange(1, 41) * 0.05
    traj = np.stack([10.0 * t, 0.2 * np.sin(np.pi * t), np.zeros(40)], axis=1)
    r = rewam.refine(traj, initial=rewam.InitialState(speed=10.0), backend="ipopt", steps=40, step=0.05)
    assert r["poses"].shape == (40, 3) and r["controls"].shape == (40, 2)
    assert abs(r["dense"][-1, 0] - 2.0) < 1e-9
    assert r["feasible"], r["after"]["summary"]
    v = rewam.verify(r["dense"][:, 1:], initial=rewam.InitialState(speed=10.0), steps=40, step=0.05)
    assert not v["metric_computed"]
    with pytest.raises(ValueError, match="guard"):
        rewam.refine(perturbed_plan(s, 1), s, backend="ceres", steps=20, guard=True)


def test_formulation_option():
    assert rewam.RefineOptions().formulation == "auto"
    t = np.arange(1, 9) * 0.5
    traj = np.stack([10.0 * t, 0.2 * np.sin(0.5 * np.pi * t), np.zeros(8)], axis=1)
    for backend, formulation, solved in (("ipopt", "auto", "collocation"), ("ceres", "auto", "shooting"),
                                         ("ipopt", "shooting", "shooting"), ("ceres", "collocation", "collocation")):
        r = rewam.refine(traj, initial=rewam.InitialState(speed=10.0), backend=backend, formulation=formulation)
        assert r["formulation"] == solved, (backend, formulation)
        assert r["feasible"], (backend, formulation, r["after"]["summary"])


def test_refine_set_modes_by_participants(scenes):
    s = next(sc for sc in scenes if sum(a.present_at_zero for a in sc.agents) >= 1)
    ids, _ = s.agents_at(0.0)
    agent = next(a for a in s.agents if a.id == ids[0])
    # The agent's logged future at 0.5 .. 4.0 s as its "prediction" (box centre).
    times = 0.5 * np.arange(1, 9)
    agent_poses = np.stack([np.interp(times, agent.future[:, 0], agent.future[:, c]) for c in (1, 2, 3)], axis=1)
    modes = np.stack([np.stack([perturbed_plan(s, m), agent_poses]) for m in range(2)])  # (2, 2, 8, 3)
    out = rewam.refine_set(modes, s, ids=[ids[0]], backend="ceres", threads=2)
    assert out["poses"].shape == (2, 2, 8, 3)
    assert len(out["modes"]) == 2 and out["modes"][0]["agents"][0]["id"] == ids[0]
    np.testing.assert_array_equal(out["poses"][1, 0], out["modes"][1]["ego"]["poses"])
    with pytest.raises(ValueError, match="ids"):
        rewam.refine_set(modes, s, ids=[], backend="ceres")
    with pytest.raises(ValueError, match="not in scene"):
        rewam.refine_set(modes, s, ids=["nobody"], backend="ceres")


def test_threads_refine_concurrently_with_the_same_results(scenes):
    plans = [(s, perturbed_plan(s, i)) for i, s in enumerate(scenes[:4])]
    alone = [rewam.refine(p, s, backend="ceres", time_budget_s=BUDGET)["poses"] for s, p in plans]
    together = in_threads(lambda i: rewam.refine(plans[i][1], plans[i][0], backend="ceres",
                                                 time_budget_s=BUDGET)["poses"], len(plans))
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a, b)
