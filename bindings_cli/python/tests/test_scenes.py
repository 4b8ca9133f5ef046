"""Scenes from Python: JSON Lines round trips, NumPy views, CommonRoad import against `rewam data import`."""
import numpy as np
import pytest

import rewam
from conftest import COMMONROAD, SAMPLE, run_cli


def test_read_write_round_trip_is_lossless(scenes, tmp_path):
    out = tmp_path / "copy.jsonl"
    rewam.write_scenes(str(out), scenes)
    again = rewam.read_scenes(str(out))
    assert [s.id for s in again] == [s.id for s in scenes]
    assert [s.to_json() for s in again] == [s.to_json() for s in scenes]
    one = rewam.Scene.from_json(scenes[3].to_json(pretty=True))
    assert one.to_json() == scenes[3].to_json()
    assert rewam.read_scene(str(SAMPLE), scenes[5].id).to_json() == scenes[5].to_json()


def test_arrays_have_the_documented_shapes(scenes):
    s = scenes[0]
    assert s.ego.history.shape == (4, 7) and s.ego.history.dtype == np.float64
    assert s.ego.history[-1, 0] == 0.0  # the last history frame is t = 0, the scene frame's origin
    np.testing.assert_array_equal(s.ego.current, s.ego.history[-1])
    np.testing.assert_allclose(s.ego.current[1:4], 0.0, atol=1e-9)
    assert s.ego.future.shape[1] == 7 and np.all(s.ego.future[:, 0] > 0)
    gt = s.ego.ground_truth
    assert gt.shape == (8, 3)
    # NAVSIM's poses are the logged future at 0.5 s steps.
    at_half = s.ego.future[np.isclose(s.ego.future[:, 0], 0.5), 1:4][0]
    np.testing.assert_allclose(gt[0], at_half, atol=1e-9)
    assert set(s.ego.vehicle) == {"length", "width", "rear_length", "wheel_base", "max_steering"}
    ids, states = s.agents_at(0.0)
    assert states.shape == (len(ids), 7)
    present = [a.id for a in s.agents if a.present_at_zero]
    assert ids == present
    for a in s.agents:
        assert a.history.shape[1] == 7 and a.type in {"vehicle", "pedestrian", "bicycle", "static_object"}
    lane = s.map.lanes[0]
    assert lane.centerline.shape[1] == 2 and lane.outline.shape[1] == 2
    assert all(area.polygon.shape[1] == 2 for area in s.map.areas)
    inside = s.map.in_drivable_area(np.array([[0.0, 0.0], [1e6, 1e6]]))
    assert inside.dtype == bool and inside[1] == np.False_
    assert s.validate() == []
    assert s.command in {"left", "straight", "right"}
    assert s.provenance["dataset"] == "synthetic"


def test_arrays_are_copies(scenes):
    s = scenes[0]
    h = s.ego.history
    h[:] = 123.0
    assert s.ego.history[0, 1] != 123.0


def test_commonroad_import_matches_the_cli(tmp_path):
    out = tmp_path / "cr.jsonl"
    p = run_cli("import", "commonroad", COMMONROAD, "-o", out, "--stride", 1.0)
    assert p.returncode == 0, p.stderr
    cli = rewam.read_scenes(str(out))
    py = rewam.import_commonroad(str(COMMONROAD), stride=1.0)
    assert len(py) == len(cli) > 0
    assert [s.to_json() for s in py] == [s.to_json() for s in cli]


def test_bad_files_raise_value_errors_naming_them(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"schema": "rewam.scene", "version": 1}\n')
    with pytest.raises(ValueError, match="bad.jsonl"):
        rewam.read_scenes(str(bad))
    with pytest.raises(rewam.Error, match="nowhere.jsonl"):
        rewam.read_scenes(str(tmp_path / "nowhere.jsonl"))
    xml = tmp_path / "broken.xml"
    xml.write_text("<commonRoad><lanelet")
    with pytest.raises(ValueError, match="broken.xml"):
        rewam.import_commonroad(str(xml))
    with pytest.raises(ValueError, match="stride"):
        rewam.import_commonroad(str(COMMONROAD), stride=-1.0)
