"""Support polygon and signed static stability margin."""
import numpy as np
import pytest

from comet_sim.gaits.stability import (com_projection, polygon_margin, project, static_margin,
                             static_margins, support_polygon)

SQUARE = np.array([[1, 1, -0.7], [-1, 1, -0.7], [-1, -1, -0.7], [1, -1, -0.7]], float)


def test_square_margins():
    assert static_margin(SQUARE) == pytest.approx(1.0)
    assert static_margin(SQUARE, com=(0.5, 0.2, 0.3)) == pytest.approx(0.5)
    assert static_margin(SQUARE, com=(3.0, 0.0, 0.0)) == pytest.approx(-2.0)
    assert static_margin(SQUARE, com=(2.0, 2.0, 0.0)) == pytest.approx(-np.sqrt(2))
    assert static_margin(SQUARE, com=(1.0, 0.0, 0.0)) == pytest.approx(0.0)


def test_polygon_is_ccw_hull_of_stance_feet_only():
    feet = np.vstack([SQUARE, [[0, 0, -0.7], [5, 5, -0.7]]])
    contact = np.array([1, 1, 1, 1, 1, 0], bool)
    poly = support_polygon(feet, contact)
    assert len(poly) == 4
    area = 0.5 * np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    assert area == pytest.approx(4.0)  # positive: counter-clockwise
    assert static_margin(feet, contact) == pytest.approx(1.0)


def test_degenerate_supports():
    two = np.array([[1, 0, 0], [-1, 0, 0]], float)
    assert static_margin(two) == pytest.approx(0.0)
    assert static_margin(two, com=(0, 0.3, 0)) == pytest.approx(-0.3)
    assert static_margin(two[:1], com=(1, 0.5, 0)) == pytest.approx(-0.5)
    assert static_margin(two, contact=[False, False]) == -np.inf
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    assert static_margin(line, com=(1, 0.2, 0)) == pytest.approx(-0.2)


def test_vectorised_matches_hull_reference():
    rng = np.random.default_rng(3)
    K = 2000
    feet = rng.normal(size=(K, 6, 3))
    contact = rng.random((K, 6)) < 0.7
    com = rng.normal(size=(K, 3)) * 0.5
    m = static_margins(feet, contact, com)
    ref = np.array([polygon_margin(support_polygon(feet[k], contact[k]), com[k, :2]) for k in range(K)])
    fin = np.isfinite(ref)
    assert np.abs(m[fin] - ref[fin]).max() < 1e-12
    assert np.all(m[~fin] == ref[~fin])
    assert (m > 0).any() and (m < 0).any()


def test_tilted_body_projects_along_gravity():
    # chassis pitched: a rotation about y moves the CoM projection
    a = 0.2
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    com = np.array([0.0, 0.0, 0.5])
    c = com_projection(com, R)
    assert c[0] == pytest.approx(0.5 * np.sin(a))
    m = static_margin(SQUARE, com=com, R=R)
    xy = project(SQUARE, R)
    assert m == pytest.approx(polygon_margin(support_polygon(xy), c))
