"""The PDM Score from Python against `rewam eval --plans`: the same plans give the same sub-scores (the CLI writes
6 significant digits, so the comparison is of the formatted values)."""
import csv

import numpy as np
import pytest

import rewam
from conftest import SAMPLE, perturbed_plan, run_cli, write_plans

SUB_SCORES = ["nc", "dac", "ddc", "ttc", "ep", "comfort", "progress_m", "pdms"]


def g6(value):
    return "%.6g" % value


@pytest.mark.parametrize("extended", [False, True])
def test_score_matches_the_cli(scenes, tmp_path, extended):
    # Plans with noise growing over the scenes: some score 1, some lose comfort, progress or collide.
    plans = {s.id: perturbed_plan(s, seed=i, scale=0.1 + 0.15 * i) for i, s in enumerate(scenes)}
    write_plans(tmp_path / "plans.jsonl", plans)
    args = ["eval", SAMPLE, "--plans", tmp_path / "plans.jsonl", "-o", tmp_path / "report"]
    p = run_cli(*args, *(["--extended"] if extended else []))
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "report" / "scenes.csv") as f:
        rows = {row["scene_id"]: row for row in csv.DictReader(f)}
    assert len(rows) == len(scenes)
    zeros = 0
    for s in scenes:
        score = rewam.score(s, plans[s.id], extended=extended)
        row = rows[s.id]
        for key in SUB_SCORES:
            assert g6(score[key]) == row[key], (s.id, key)
        assert score["collision_step"] == int(row["collision_step"])
        assert score["ttc_step"] == int(row["ttc_step"])
        for check, detail in score["comfort_detail"].items():
            if check != "comfortable":
                assert int(detail["pass"]) == int(row["c_" + check]), (s.id, check)
        if extended:
            for key in ["ddc_v2", "tlc", "ttc_v2", "ep_v2", "lk", "hc", "epdms"]:
                assert g6(score[key]) == row[key], (s.id, key)
        # Every sub-score below 1 has its reason, and only those.
        below = {k for k in ["nc", "dac", "ddc", "ttc", "ep", "comfort"] if score[k] < 1.0}
        assert below <= set(score["reasons"]), (s.id, score["reasons"])
        zeros += score["pdms"] == 0.0
        if score["pdms"] == 0.0:
            assert "nc" in score["reasons"] or "dac" in score["reasons"] or "pdms" in score["reasons"]
    assert zeros >= 1, "the noisy plans were meant to include a zero-PDMS plan"


def test_batch_equals_one_by_one(scenes):
    s = scenes[2]
    plans = np.stack([perturbed_plan(s, seed=k, scale=0.2 * k) for k in range(5)])
    ev = rewam.PdmsEvaluator(s)
    one = [ev.score(p) for p in plans]
    for threads in (1, 3):
        batch = ev.score_batch(plans, threads=threads)
        assert [b["pdms"] for b in batch] == [o["pdms"] for o in one]
        assert [b["comfort"] for b in batch] == [o["comfort"] for o in one]
    assert [b["pdms"] for b in rewam.score(s, plans)] == [o["pdms"] for o in one]
    assert ev.pdm_closed.shape == (41, 3) and ev.centerline.shape[1] == 2


def test_reasons_for_collisions_and_off_road(scenes):
    # Plans that put the ego onto another agent's logged positions: the LQR-tracked ego cuts across lanes and runs
    # into agents, so some lose NC and some DAC; each zero names its cause.
    times = 0.5 * np.arange(1, 9)
    collisions = off_road = 0
    for s in scenes[:8]:
        ev = rewam.PdmsEvaluator(s)
        for agent in s.agents:
            if not agent.present_at_zero or len(agent.future) < 40:
                continue
            plan = np.stack([np.interp(times, agent.future[:, 0], agent.future[:, c]) for c in (1, 2, 3)], axis=1)
            score = ev.score(plan)
            if score["nc"] < 1.0:
                collisions += 1
                assert score["collision_step"] >= 0
                assert "at-fault collision" in score["reasons"]["nc"]
                assert "step %d " % score["collision_step"] in score["reasons"]["nc"]
            if score["dac"] == 0.0:
                off_road += 1
                assert "drivable area" in score["reasons"]["dac"]
                assert score["pdms"] == 0.0
    assert collisions >= 1 and off_road >= 1
