"""Bad input from Python: rewam.Error (a ValueError) with the library's message; NaN and wrong shapes refused with a
message naming the argument, the shape expected and the offending row."""
import numpy as np
import pytest

import rewam
from conftest import MODEL, SAMPLE, perturbed_plan, run_cli, write_plans


def test_error_is_a_value_error():
    assert issubclass(rewam.Error, ValueError)


@pytest.mark.parametrize("shape", [(8, 2), (8,), (2, 8, 3), (0, 3)])
def test_wrong_shapes_are_refused(scenes, shape):
    with pytest.raises(ValueError, match=r"trajectory: expected a \(N, 3\) float64 array.*got shape"):
        rewam.refine(np.zeros(shape), scenes[0])


def test_wrong_plan_shape_for_the_score(scenes):
    with pytest.raises(ValueError, match=r"plan: expected a \(8, 3\) float64 array.*got shape \(7, 3\)"):
        rewam.score(scenes[0], np.zeros((7, 3)))
    with pytest.raises(ValueError, match=r"plans: expected a \(B, 8, 3\)"):
        rewam.PdmsEvaluator(scenes[0]).score_batch(np.zeros((2, 7, 3)))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused(scenes, bad):
    plan = perturbed_plan(scenes[0], 0)
    plan[3, 1] = bad
    with pytest.raises(ValueError, match=r"trajectory: row 3, column 1 is .* \(every value must be finite\)"):
        rewam.refine(plan, scenes[0])
    with pytest.raises(ValueError, match=r"plan: row 3, column 1"):
        rewam.score(scenes[0], plan)
    modes = np.zeros((1, 1, 8, 3))
    modes[0, 0] = plan
    with pytest.raises(ValueError, match=r"poses: mode 0, participant 0, row 3, column 1 is not finite"):
        rewam.refine_set(modes, scenes[0])
    with pytest.raises(ValueError, match="margin"):
        rewam.refine(perturbed_plan(scenes[0], 0), scenes[0], margin=float("nan"))


def test_non_numeric_input_is_refused(scenes):
    with pytest.raises(ValueError, match="trajectory: expected"):
        rewam.refine([["a", "b", "c"]] * 8, scenes[0])
    with pytest.raises(ValueError, match="trajectory: expected .* got None"):
        rewam.refine(None, scenes[0])
    # Lists of numbers are fine: NumPy converts them.
    r = rewam.refine(perturbed_plan(scenes[0], 0).tolist(), scenes[0], backend="smooth")
    assert r["poses"].shape == (8, 3)


def test_unknown_backend_has_the_cli_message(scenes, tmp_path):
    with pytest.raises(rewam.Error) as py:
        rewam.refine(perturbed_plan(scenes[0], 0), scenes[0], backend="bogus")
    write_plans(tmp_path / "plans.jsonl", {scenes[0].id: perturbed_plan(scenes[0], 0)})
    p = run_cli("refine", SAMPLE, "--plans", tmp_path / "plans.jsonl", "--solver", "bogus", "-o", tmp_path / "o.jsonl")
    assert p.returncode != 0
    assert str(py.value) in p.stderr


def test_bad_vehicle_and_options(scenes):
    plan = perturbed_plan(scenes[0], 0)
    with pytest.raises(ValueError, match="vehicle"):
        rewam.refine(plan, scenes[0], vehicle={"length": -1.0})
    with pytest.raises(ValueError, match="vehicle: unknown field 'mass'"):
        rewam.refine(plan, scenes[0], vehicle={"mass": 1.0})
    with pytest.raises(ValueError, match="limits: unknown limit"):
        rewam.RefineOptions(limits={"speed": 3.0})
    with pytest.raises(ValueError, match="dt"):
        rewam.refine(plan, scenes[0], dt=-0.5)
    with pytest.raises(ValueError, match="guard"):
        rewam.refine(plan, scenes[0], dt=0.1, guard=True)
    with pytest.raises(ValueError, match="lqr_jerk|jerk"):
        rewam.PdmsEvaluator(scenes[0], lqr_jerk="sometimes")


def test_planner_errors():
    with pytest.raises(ValueError, match="levels"):
        rewam.Planner(str(MODEL), levels=99)
    with pytest.raises(ValueError, match="bogus"):
        rewam.Planner(str(MODEL), solver="bogus")
    with pytest.raises(ValueError, match="missing.pt"):
        rewam.Planner("missing.pt")
