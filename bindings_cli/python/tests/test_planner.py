"""The planner from Python against `rewam plan`: the same model, scenes and seed give the same plans."""
import numpy as np

import rewam
from conftest import MODEL, SAMPLE, in_threads, read_plans, run_cli

BUDGET = 60.0  # per trajectory: no solve stops at its deadline, so the plans are deterministic
SCENES = 2


def test_plan_matches_the_cli(scenes, tmp_path):
    p = run_cli("plan", SAMPLE, "--model", MODEL, "--seed", 7, "--max-scenes", SCENES, "--time-budget", BUDGET,
                "-o", tmp_path / "plans.jsonl")
    assert p.returncode == 0, p.stderr
    cli = read_plans(tmp_path / "plans.jsonl")
    planner = rewam.Planner(str(MODEL), seed=7, refine_options=rewam.RefineOptions(time_budget_s=BUDGET))
    assert planner.options["solver"] == "ceres" and planner.options["levels"] >= 0
    # the default selection: the learned ranker when the model ships a companion selector, as in the CLI
    companion = MODEL.parent / (MODEL.stem + ".selector.json")
    assert planner.options["aggregation"] == ("learned" if companion.exists() else "worst")
    for s in scenes[:SCENES]:
        r = planner.plan(s)
        np.testing.assert_array_equal(r["plan"], cli[s.id])
        M = r["num_modes"]
        assert r["candidates"].shape == (M, 8, 3)
        np.testing.assert_array_equal(r["candidates"][r["chosen"]], r["plan"])
        assert r["modes"].shape[0] == M and r["modes"].shape[2:] == (8, 3)
        assert len(r["raw_levels"]) == r["levels"] + 1
        assert r["ids"][0] == "ego" and len(r["valid"]) == r["modes"].shape[1]
        assert len(r["scores"]) == M and len(r["refined"]) == M
        best = max(range(M), key=lambda m: r["scores"][m]["score"])
        assert r["scores"][r["chosen"]]["score"] == r["scores"][best]["score"]
        assert r["scores"][0]["features"]["worst_nc"] == r["scores"][0]["worst_nc"]
        assert set(r["scores"][0]["constant_velocity"]) >= {"nc", "ttc", "pdms"}
        t = r["timing"]
        assert t["total"]["wall_ms"] > 0 and len(t["level_ms"]) == r["levels"] + 1
        assert isinstance(r["reason"], str) and r["reason"]


def test_plans_from_two_threads_equal_sequential(scenes):
    planner = rewam.Planner(str(MODEL), seed=1, levels=1, modes=2,
                            refine_options=rewam.RefineOptions(time_budget_s=BUDGET))
    alone = [planner.plan(s)["plan"] for s in scenes[:2]]
    together = in_threads(lambda i: planner.plan(scenes[i])["plan"], 2)
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a, b)


def test_agent_radius_is_the_clis(scenes, tmp_path):
    # --agent-radius and agent_refine_radius are one option: the same plans for a radius that leaves agents out
    p = run_cli("plan", SAMPLE, "--model", MODEL, "--max-scenes", 1, "--time-budget", BUDGET, "--agent-radius", 0,
                "-o", tmp_path / "plans.jsonl")
    assert p.returncode == 0, p.stderr
    planner = rewam.Planner(str(MODEL), agent_refine_radius=0.0,
                            refine_options=rewam.RefineOptions(time_budget_s=BUDGET))
    assert planner.options["agent_refine_radius"] == 0.0
    r = planner.plan(scenes[0])
    np.testing.assert_array_equal(r["plan"], read_plans(tmp_path / "plans.jsonl")[scenes[0].id])
    assert rewam.Planner(str(MODEL)).options["agent_refine_radius"] == 5.0
    for bad in (-1.0, float("nan")):
        try:
            rewam.Planner(str(MODEL), agent_refine_radius=bad)
        except ValueError as e:
            assert "agent_refine_radius" in str(e)
        else:
            raise AssertionError(f"agent_refine_radius={bad} was accepted")
