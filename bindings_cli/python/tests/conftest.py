"""Shared fixtures of the rewam Python tests (run by ctest: PYTHONPATH holds the build tree's module, REWAM_CLI the
`rewam` program, REWAM_SOURCE_DIR the checkout)."""
import json
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

import rewam

SOURCE_DIR = Path(os.environ.get("REWAM_SOURCE_DIR", Path(__file__).resolve().parents[3]))
SAMPLE = SOURCE_DIR / "data" / "synthetic" / "sample.jsonl"
COMMONROAD = SOURCE_DIR / "data" / "commonroad-fixtures" / "ZAM_Fixture-3_1_T-1.xml"
MODEL = SOURCE_DIR / "models" / "rewam-small.pt"


def cli_path():
    path = os.environ.get("REWAM_CLI")
    if not path:
        pytest.skip("REWAM_CLI is not set (ctest sets it to the built `rewam`)")
    return path


def run_cli(*args):
    """Runs `rewam ARGS`; returns the completed process (check=False: tests look at the exit code)."""
    return subprocess.run([cli_path(), *map(str, args)], capture_output=True, text=True, timeout=600)


def perturbed_plan(scene, seed, scale=0.4):
    """The scene's logged future as 8 NAVSIM poses plus reproducible noise: what a learned planner might output."""
    rng = np.random.default_rng(seed)
    plan = scene.ego.ground_truth.copy()
    plan[:, :2] += rng.normal(0.0, scale, size=(8, 2))
    plan[:, 2] += rng.normal(0.0, 0.03, size=8)
    return plan


def write_plans(path, plans):
    """A plans file (docs/plans-format.md) from {scene_id: (8, 3) array}; floats as Python's repr (round trip)."""
    with open(path, "w") as f:
        for scene_id, poses in plans.items():
            f.write(json.dumps({"schema": "rewam.plans", "version": 1, "scene_id": scene_id, "planner": "pytest",
                                "poses": np.asarray(poses).tolist()}) + "\n")


def read_plans(path):
    out = {}
    with open(path) as f:
        for line in f:
            record = json.loads(line)
            out[record["scene_id"]] = np.array(record["poses"], dtype=float)
    return out


def in_threads(fn, count):
    """[fn(0), ..., fn(count - 1)], each call on its own thread, all started before any is joined."""
    out = [None] * count

    def work(i):
        out[i] = fn(i)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(count)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return out


@pytest.fixture(scope="session")
def scenes():
    return rewam.read_scenes(str(SAMPLE))
