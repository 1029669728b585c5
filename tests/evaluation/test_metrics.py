"""Indicators on hand-computed fronts."""

import numpy as np
import pytest

from gpbppo.evaluation.metrics import (
    cardinality,
    expected_utility,
    hypervolume,
    pareto_mask,
    sparsity,
)

FRONT = np.array([[3.0, 1.0], [2.0, 2.0], [1.0, 3.0], [1.0, 1.0], [2.0, 2.0]])


def test_pareto_mask():
    np.testing.assert_array_equal(pareto_mask(FRONT), [True, True, True, False, True])


def test_hypervolume_2d_hand_computed():
    # staircase over reference (0, 0): 3*1 + 2*1 + 1*1 = 6
    assert hypervolume(FRONT, np.zeros(2)) == pytest.approx(6.0)
    # reference (1, 1): 2*0 ... = (3-1)*(1-1) + ... only strictly better points count
    assert hypervolume(FRONT, np.array([1.0, 1.0])) == pytest.approx(1.0)
    assert hypervolume(np.array([[0.5, 0.5]]), np.array([1.0, 1.0])) == 0.0


def test_hypervolume_3d_hand_computed():
    points = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 1.0, 1.0]])
    assert hypervolume(points, -np.ones(3)) == pytest.approx(8.0)  # the cube dominates all
    two = np.array([[2.0, 1.0, 1.0], [1.0, 2.0, 1.0]])
    # union of boxes [0,2]x[0,1]x[0,1] and [0,1]x[0,2]x[0,1]: 2 + 2 - 1 = 3
    assert hypervolume(two, np.zeros(3)) == pytest.approx(3.0)


def test_expected_utility_hand_computed():
    preferences = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 1.0]])
    # best utilities: 3, 2, 3
    assert expected_utility(FRONT, preferences) == pytest.approx(8 / 3)


def test_expected_utility_in_blocks_equals_the_whole_table():
    """More preferences than one block (256): the blocks' best utilities are the table's."""
    rng = np.random.default_rng(1)
    points, preferences = rng.random((40, 3)) * 5, rng.dirichlet(np.ones(3), 600)
    table = (points[None, :, :] * preferences[:, None, :]).sum(-1)  # (W, N)
    assert expected_utility(points, preferences) == float(table.max(1).mean())


def test_sparsity_and_cardinality():
    # front (3,1), (2,2), (1,3): gaps 1 on each objective: (1 + 1) * 2 / 2 = 2
    assert sparsity(FRONT) == pytest.approx(2.0)
    assert cardinality(FRONT) == 3
    assert sparsity(np.array([[1.0, 1.0]])) == 0.0
