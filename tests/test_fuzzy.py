"""comet_sim.controllers.fuzzy.triangular_basis: the basis of the RAFC (7 sets, 49 rules)."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from comet_sim.controllers.fuzzy import triangular_basis, triangular_memberships

CENTRES = np.linspace(-1.0, 1.0, 7)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-50, 50, allow_nan=False), min_size=2, max_size=2))
def test_xi_sums_to_one_and_is_nonnegative(x):
    xi = triangular_basis(np.array(x))
    assert xi.shape == (49,)
    assert np.all(xi >= 0)
    assert abs(xi.sum() - 1.0) < 1e-12
    assert np.count_nonzero(xi) <= 4           # at most 2 sets active per input


def test_vectorised_over_18_joints():
    x = np.random.default_rng(0).uniform(-2, 2, (18, 2))
    xi = triangular_basis(x)
    assert xi.shape == (18, 49)
    np.testing.assert_allclose(xi.sum(axis=1), 1.0, atol=1e-12)
    for j in range(18):
        np.testing.assert_array_equal(xi[j], triangular_basis(x[j]))


def test_hand_computed_points():
    xi = triangular_basis(np.array([0.0, 0.0]))
    assert xi[3 * 7 + 3] == pytest.approx(1.0)
    # e halfway between sets 3 and 4, edot on set 3
    xi = triangular_basis(np.array([1 / 6, 0.0]))
    assert xi[3 * 7 + 3] == pytest.approx(0.5) and xi[4 * 7 + 3] == pytest.approx(0.5)
    # e = -0.9: sets 0 (0.7) and 1 (0.3); edot = 0.5: sets 4 (0.5) and 5 (0.5)
    xi = triangular_basis(np.array([-0.9, 0.5]))
    expect = {0 * 7 + 4: 0.35, 0 * 7 + 5: 0.35, 1 * 7 + 4: 0.15, 1 * 7 + 5: 0.15}
    for rule, v in expect.items():
        assert xi[rule] == pytest.approx(v, abs=1e-12)
    assert xi.sum() == pytest.approx(1.0)
    assert np.count_nonzero(xi > 1e-15) == 4


def test_single_input_triangles():
    mu = triangular_memberships(np.array([-1 / 3 - 0.1]))
    # between centres -2/3 (set 1) and -1/3 (set 2): 0.1 of a width 1/3 from set 2
    assert mu[0, 1] == pytest.approx(0.3) and mu[0, 2] == pytest.approx(0.7)
    # symmetry: mu_i(x) == mu_{6-i}(-x)
    x = np.linspace(-1.2, 1.2, 101)
    np.testing.assert_allclose(triangular_memberships(x), triangular_memberships(-x)[:, ::-1], atol=1e-12)


def test_edges_and_outside_saturate():
    np.testing.assert_array_equal(triangular_basis(np.array([1.0, -1.0])), np.eye(49)[6 * 7 + 0])
    np.testing.assert_array_equal(triangular_basis(np.array([5.0, -7.0])), np.eye(49)[6 * 7 + 0])
    np.testing.assert_array_equal(triangular_basis(np.array([-1e9, 1e9])), np.eye(49)[0 * 7 + 6])
    # just inside the edge: mostly the edge set
    xi = triangular_basis(np.array([0.99, 0.0]))
    assert xi[6 * 7 + 3] == pytest.approx(1 - 0.01 * 3) and xi[5 * 7 + 3] == pytest.approx(0.03)


@pytest.mark.parametrize("i", range(7))
@pytest.mark.parametrize("j", range(7))
def test_rule_numbering_i7_plus_j(i, j):
    xi = triangular_basis(np.array([CENTRES[i], CENTRES[j]]))
    assert np.argmax(xi) == i * 7 + j
    assert xi[i * 7 + j] == pytest.approx(1.0)
