from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from imageglove.glove import default_glove
from imageglove.ik import CCDOptions, damping_weights, solve_ccd

GLOVE = default_glove()
FINGERS = ("index", "middle", "ring", "little")


@pytest.mark.parametrize("name", FINGERS)
def test_ccd_respects_joint_limits(name: str, rng: np.random.Generator) -> None:
    d = GLOVE.hand.digit(name)
    for _ in range(20):
        goal = d.T_palm_base[:3, 3] + rng.normal(0, 80, 3)  # mostly unreachable goals
        r = solve_ccd(d, goal, np.zeros(4))
        assert np.all(r.angles_rad >= d.limits_rad[:, 0] - 1e-12)
        assert np.all(r.angles_rad <= d.limits_rad[:, 1] + 1e-12)
        assert r.iterations <= CCDOptions().max_iterations


@settings(max_examples=40, deadline=None)
@given(u=st.floats(0.0, 1.0), du=st.floats(-0.08, 0.08))
def test_fk_ik_fk_round_trip_from_a_warm_start(u: float, du: float) -> None:
    d = GLOVE.hand.digit("index")
    th2 = u * d.limits_rad[2, 1]
    truth = d.coupled_angles([th2])[0]
    start = d.coupled_angles([np.clip(th2 + du * d.limits_rad[2, 1], 0, d.limits_rad[2, 1])])[0]
    goal = d.tip_palm(truth)
    r = solve_ccd(d, goal, start)
    assert r.converged and r.residual_mm <= CCDOptions().tolerance_mm
    assert np.linalg.norm(d.tip_palm(r.angles_rad) - goal) <= CCDOptions().tolerance_mm + 1e-9


def test_undo_if_worse_never_increases_the_residual(rng: np.random.Generator) -> None:
    d = GLOVE.hand.digit("ring")
    for _ in range(20):
        start = rng.uniform(d.limits_rad[:, 0], d.limits_rad[:, 1])
        start[0] = 0.0
        goal = d.tip_palm(rng.uniform(d.limits_rad[:, 0], d.limits_rad[:, 1]) * [0, 1, 1, 1])
        before = np.linalg.norm(d.tip_palm(start) - goal)
        r = solve_ccd(d, goal, start, options=CCDOptions(max_iterations=3))
        assert r.residual_mm <= before + 1e-9


def test_damped_ccd_follows_the_coupling_on_a_closing_finger() -> None:
    """The thesis's damping keeps warm-started CCD near the coupled pose."""
    d = GLOVE.hand.digit("index")
    prev = np.zeros(4)
    errs = []
    for th2 in np.linspace(0, d.limits_rad[2, 1], 30):
        truth = d.coupled_angles([th2])[0]
        r = solve_ccd(d, d.tip_palm(truth), prev)
        prev = r.angles_rad
        errs.append(np.degrees(np.abs(r.angles_rad - truth))[1:])
    assert np.median(errs) < 6.0
    undamped = []
    prev = np.zeros(4)
    for th2 in np.linspace(0, d.limits_rad[2, 1], 30):
        truth = d.coupled_angles([th2])[0]
        r = solve_ccd(d, d.tip_palm(truth), prev, options=CCDOptions(max_step_rad=np.radians(25)))
        prev = r.angles_rad
        undamped.append(np.degrees(np.abs(r.angles_rad - truth))[1:])
    assert np.median(errs) < np.median(undamped)


def test_damping_weights_follow_the_s_curve_slope() -> None:
    d = GLOVE.hand.digit("index")
    w_start = damping_weights(d, 0.0)
    w_mid = damping_weights(d, d.limits_rad[2, 1] / 2)
    assert max(w_start) == pytest.approx(1.0) and max(w_mid) == pytest.approx(1.0)
    assert w_start[0] < w_mid[0]  # MCP is damped where the S-curve is flat


def test_solving_abduction_reaches_a_spread_finger() -> None:
    d = GLOVE.hand.digit("index")
    truth = np.radians([12.0, 30.0, 40.0, 26.0])
    goal = d.tip_palm(truth)
    r = solve_ccd(
        d,
        goal,
        d.coupled_angles([np.radians(35)])[0],
        options=CCDOptions(solve_abduction=True, max_step_rad=np.radians(3)),
    )
    assert r.residual_mm < 0.5
    assert abs(np.degrees(r.angles_rad[0]) - 12.0) < 1.0
