"""Tied bounds (planner.segment_merge) against analytic optima of small segment QPs.

Truth: two or three points with the identity metric, where the optimum is known in closed
form: with a rate bound ``r`` between two estimates ``2 h`` apart the points move to ``+-r / 2``
about their mean; tied (``r`` solved as zero), both sit at the mean.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planner.segment_merge import clusters, pins, solve_merged, tied
from planner.segment_qp import TOLERANCE, idle
from planner.segment_rescue import FEASIBILITY, ZERO, excess


def _pair(r: float, h: float = 0.4):
    """Two points, estimates (0, +-h, 0) (inside the ball), rotations (0.3, 0, 0), one rate bound r."""
    data = idle(2)
    c = np.zeros((2, 6))
    c[:, 1] = [h, -h]
    c[:, 3] = 0.3
    return dataclasses.replace(data, c=c, rate=np.array([r]))


@pytest.mark.parametrize("r", [0.0, 3e-9])
def test_points_tied_below_the_level_share_their_mean(r) -> None:
    u, status = solve_merged(_pair(r), TOLERANCE)
    assert status == "Solved"
    np.testing.assert_allclose(u[:, :3], 0.0, atol=1e-9)        # both at the mean
    assert np.array_equal(u[0, :3], u[1, :3])                   # one variable: exactly one translation
    np.testing.assert_allclose(u[:, 3:], [[0.3, 0, 0]] * 2, atol=1e-9)  # rotations untouched


@pytest.mark.parametrize(("r", "below"), [(0.1, ZERO), (2e-7, 1e-7)])
def test_a_bound_at_or_above_the_level_is_a_cone(r, below) -> None:
    u, status = solve_merged(_pair(r), TOLERANCE, below)
    assert status == "Solved"
    np.testing.assert_allclose(u[:, 1], [r / 2, -r / 2], atol=1e-9)  # the step shrunk to r
    np.testing.assert_allclose(u[:, [0, 2]], 0.0, atol=1e-9)


def test_a_coarse_level_ties_what_the_fine_one_keeps() -> None:
    data = _pair(5e-8)
    assert not tied(data, ZERO).any() and tied(data, 1e-7).any()
    fine, _ = solve_merged(data, TOLERANCE)
    coarse, _ = solve_merged(data, TOLERANCE, 1e-7)
    assert abs((fine[0, 1] - fine[1, 1]) - 5e-8) < 1e-10 and coarse[0, 1] == coarse[1, 1]


def test_a_zero_anchor_pins_its_cluster() -> None:
    """Three points tied by zero steps, the first at a zero distance from its fixed
    neighbour at (0.2, 0, 0): all three sit there, whatever their estimates."""
    data = idle(3)
    c = np.zeros((3, 6))
    c[:, :3] = [[0.9, 0.1, 0.0], [0.5, -0.6, 0.2], [-0.4, 0.3, 0.3]]
    c[:, 4] = [1.5, -0.2, 0.0]  # point 0's rotation beyond the unit ball
    a_prev = np.zeros((3, 3))
    a_prev[0] = [0.2, 0.0, 0.0]
    data = dataclasses.replace(data, c=c, rate=np.zeros(2), a_prev=a_prev, b_prev=np.r_[0.0, 3.0, 3.0])
    tie = clusters(data, ZERO)
    pinned, at = pins(data, tie, ZERO)
    assert tie.tolist() == [0, 0, 0] and pinned.tolist() == [True]
    u, status = solve_merged(data, TOLERANCE)
    assert status == "Solved"
    assert np.array_equal(u[:, :3], np.tile([0.2, 0.0, 0.0], (3, 1)))  # a constant: exact
    np.testing.assert_allclose(u[:, 4], [1.0, -0.2, 0.0], atol=1e-9)  # rotations: projected on the ball


def test_two_anchors_pin_between_them_within_both_bounds() -> None:
    """A chain tied by zero steps whose prev anchor (bound 3e-9) and next anchor (bound 2e-9)
    are 5e-9 apart: the one translation within both is 3/5 of the way."""
    data = idle(3)
    a_prev, a_next = np.zeros((3, 3)), np.zeros((3, 3))
    a_prev[0] = [0.1, 0.0, 0.0]
    a_next[2] = [0.1 + 5e-9, 0.0, 0.0]
    data = dataclasses.replace(data, rate=np.zeros(2), a_prev=a_prev, b_prev=np.r_[3e-9, 3.0, 3.0],
                               a_next=a_next, b_next=np.r_[3.0, 3.0, 2e-9])
    pinned, at = pins(data, clusters(data, ZERO), ZERO)
    assert pinned.tolist() == [True]
    np.testing.assert_allclose(at[0], [0.1 + 3e-9, 0.0, 0.0], rtol=0, atol=1e-17)
    u, _ = solve_merged(data, TOLERANCE)
    assert excess(data, u) <= FEASIBILITY


def test_padding_and_untied_problems_are_solved_as_they_are() -> None:
    """Nothing tied (every bound inactive or large): the answer is the clipped estimate."""
    data = idle(4)
    c = np.zeros((4, 6))
    c[1, :3] = [3.0, 4.0, 0.0]  # beyond the unit ball: projected to (0.6, 0.8, 0)
    data = dataclasses.replace(data, c=c)
    assert not tied(data, 1e-5).any()
    u, status = solve_merged(data, TOLERANCE, 1e-5)
    assert status == "Solved"
    expected = np.zeros((4, 6))
    expected[1, :3] = [0.6, 0.8, 0.0]
    np.testing.assert_allclose(u, expected, atol=1e-8)
