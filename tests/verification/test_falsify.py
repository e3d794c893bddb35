"""Forward invariance by falsification: the certified filter holds, the non-robust one is broken."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings

from resdob.core import InvalidInputError
from resdob.verification import FalsificationCase, load_case, replay, save_case, search, simulate
from resdob.verification.strategies import DeclaredClass, adversarial_case, cases

STEPS = 60
# the hypothesis profile (tests/conftest.py: dev / ci / nightly) sets the budget; a
# closed-loop case costs ~0.1 s, so each robot gets half the profile's examples
EXAMPLES = max(10, settings().max_examples // 2)


def _case(**kw) -> FalsificationCase:
    base = {
        "robot": "car",
        "x0": (-0.56, 0.0, 0.0, 0.3, 0.0, 0.0),
        "circles": ((0.0, 0.0, 0.3),),
        "walls": (),
        "wind": (2.5, 0.0, 0.0),
        "actions": ((1.0, 1.0),),
        "steps": 100,
        "mode": "nominal",
    }
    base.update(kw)
    return FalsificationCase(**base)


@pytest.mark.parametrize("robot", ["point", "car", "f110"])
def test_certified_filter_never_leaves_the_safe_set(robot: str, cases_dir: Path) -> None:
    cls = DeclaredClass.for_robot(robot)

    @settings(max_examples=EXAMPLES)
    @given(case=cases(robot, "robust", cls, steps=STEPS))
    @example(case=adversarial_case(robot, "robust", cls, steps=STEPS))
    def check(case: FalsificationCase) -> None:
        out = simulate(case)
        if out.exited:
            path = save_case(case, out, cases_dir)
            pytest.fail(f"exit at step {out.exit_step} (h = {out.min_barrier:.4g}); replay: {path}")
        assert out.min_barrier >= -1e-3

    check()


def test_removing_the_robust_term_under_wind_is_caught(tmp_path: Path) -> None:
    # the randomised search alone (no hand-made start case) must find it
    res = search("car", "nominal", max_examples=60, out_dir=tmp_path, seed=0, steps=100, start_adversarial=False)
    assert res.found_exit, "the falsifier must be able to break a non-robust filter"
    assert res.case_path is not None
    again = replay(Path(res.case_path))
    assert again.exited
    recorded = json.loads(Path(res.case_path).read_text())["_outcome"]
    assert again.exit_step == recorded["exit_step"]
    assert again.min_barrier == pytest.approx(recorded["min_barrier"], abs=0.0)


@pytest.mark.parametrize("robot", ["point", "car", "f110"])
def test_adversarial_start_separates_robust_from_nominal(robot: str) -> None:
    cls = DeclaredClass.for_robot(robot)
    assert not simulate(adversarial_case(robot, "robust", cls, steps=100)).exited
    assert simulate(adversarial_case(robot, "nominal", cls, steps=100)).exited


def test_the_same_case_with_the_robust_filter_stays_safe() -> None:
    bad = simulate(_case(), stop_on_exit=False)
    assert bad.exited
    good = simulate(_case(mode="robust"), stop_on_exit=False)
    assert not good.exited and good.min_barrier > 0


def test_case_json_round_trip_is_exact(tmp_path: Path) -> None:
    case = _case(x0=(-0.5600000000000001, 1e-17, 0.1, 0.3, 0.0, 0.0))
    assert FalsificationCase.from_json(case.to_json()) == case
    out = simulate(case)
    path = save_case(case, out, tmp_path, name="c")
    assert load_case(path) == case
    np.testing.assert_array_equal(replay(path).trajectory, out.trajectory)


def test_malformed_cases_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(InvalidInputError):
        FalsificationCase.from_json('{"robot": "car"}')
    with pytest.raises(InvalidInputError):
        _case(robot="boat")
    with pytest.raises(InvalidInputError):
        _case(x0=(float("nan"),) * 6)
    with pytest.raises(InvalidInputError):
        _case(mode="off")


def test_the_running_class_gives_the_falsifier_power_without_a_hand_made_case() -> None:
    """Random members of the running class (full-strength wind, slow turns likely) catch the nominal CBF.

    The declared class (uniform, Lipschitz-capped wind) finds nothing in the same number of
    cases; the full filter stays inside for the Point in both.
    """
    from resdob.verification.falsify import count_exits

    running = count_exits("point", "nominal", cases=30, seed=0, steps=100)
    declared = count_exits("point", "nominal", cases=30, seed=0, steps=100, running=False)
    robust = count_exits("point", "robust", cases=30, seed=0, steps=100)
    assert running.exits >= 10 > declared.exits
    assert robust.exits == 0 and robust.worst_min_barrier > 0
    assert any("log-uniform" in a for a in running.assumptions)


def test_a_saved_case_replays_with_the_settings_it_was_found_with(tmp_path: Path) -> None:
    from resdob.verification.falsify import LoopSettings, load_case_settings

    case = _case(mode="robust")
    mine = LoopSettings(alphas=(6.0, 6.0), dob_input_lag_s=(0.05, 0.2), circulation=False)
    out = simulate(case, mine, stop_on_exit=False)
    path = save_case(case, out, tmp_path, name="c", settings=mine)
    assert load_case_settings(path) == mine
    np.testing.assert_array_equal(replay(path).trajectory, out.trajectory)
    default = simulate(case, stop_on_exit=False)
    assert not np.array_equal(default.trajectory, out.trajectory)  # the settings matter: replay used the stored ones
    data = json.loads(path.read_text())
    data["_settings"]["alphas"] = [-1.0, 3.0]
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError):
        replay(path)
    data["_settings"] = "alphas=6"
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError, match="_settings"):
        replay(path)
