"""Ellipse forms, containment, boundary sampling and the OBB of two ellipses (no rclpy)."""
from ellipsoid_perception.geometry import (covered_mask, Ellipse, max_level_on,
                                           oriented_bounding_box, volume_ratio,
                                           volume_ratio_matrix, wrap_angle_pi)
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from numpy.testing import assert_allclose
import pytest

ellipses = st.builds(
    Ellipse.from_axes,
    st.floats(-50.0, 50.0), st.floats(-50.0, 50.0),
    st.floats(0.02, 10.0), st.floats(0.02, 10.0), st.floats(-10.0, 10.0))


def assert_same_ellipse(a: Ellipse, b: Ellipse) -> None:
    """Assert the same set: same centre and shape matrix (theta is ambiguous for circles)."""
    assert_allclose(a.center, b.center, atol=1e-9 * (1 + np.abs(a.center).max()))
    assert_allclose(a.shape_matrix(), b.shape_matrix(), rtol=1e-7,
                    atol=1e-9 * np.abs(a.shape_matrix()).max())


@settings(max_examples=60, deadline=None)
@given(ellipses)
def test_three_forms_round_trip(ellipse):
    assert ellipse.r1 <= ellipse.r2 and 0.0 <= ellipse.theta < np.pi
    assert_same_ellipse(Ellipse.from_general(*ellipse.general_form()), ellipse)
    assert_same_ellipse(Ellipse.from_quadratic(*ellipse.quadratic_form()), ellipse)
    assert_same_ellipse(Ellipse.from_shape_matrix(ellipse.center, ellipse.shape_matrix()),
                        ellipse)
    aq, bq, cq = ellipse.quadratic_form()
    assert_same_ellipse(Ellipse.from_quadratic(3.7 * aq, 3.7 * bq, 3.7 * cq), ellipse)


@settings(max_examples=40, deadline=None)
@given(ellipses)
def test_forms_agree_on_points(ellipse):
    rng = np.random.default_rng(0)
    points = ellipse.center + rng.uniform(-1.5, 1.5, (200, 2)) * ellipse.r2
    a_matrix, b_vector = ellipse.general_form()
    general = np.linalg.norm(points @ a_matrix.T + b_vector, axis=1) <= 1.0
    aq, bq, cq = ellipse.quadratic_form()
    quadratic = np.einsum('ni,ij,nj->n', points, aq, points) + 2 * points @ bq + cq <= 0.0
    level = ellipse.level(points)
    clear = np.abs(level - 1.0) > 1e-6          # away from the boundary, all must agree
    assert np.array_equal(general[clear], ellipse.contains(points)[clear])
    assert np.array_equal(quadratic[clear], ellipse.contains(points)[clear])
    assert_allclose(np.linalg.eigvalsh(a_matrix @ a_matrix),
                    sorted([ellipse.r2 ** -2, ellipse.r1 ** -2]), rtol=1e-9)


def test_normalisation_swaps_axes_and_wraps_angle():
    e = Ellipse.from_axes(0.0, 0.0, 1.0, 3.0, 0.2)     # long axis across
    assert (e.r1, e.r2) == (1.0, 3.0)
    assert e.theta == pytest.approx(0.2 + np.pi / 2)
    assert Ellipse.from_axes(0, 0, 3.0, 1.0, -0.5).theta == pytest.approx(np.pi - 0.5)
    assert Ellipse(0, 0, 3.0, 1.0, 4.0).normalized().theta < np.pi
    assert wrap_angle_pi(np.pi) == 0.0 and wrap_angle_pi(-1e-18) in (0.0, pytest.approx(np.pi))


def test_area_boundary_and_containment():
    e = Ellipse(1.0, -2.0, 0.5, 2.0, 0.3)
    assert e.area == pytest.approx(np.pi)
    ring = e.boundary(100)
    assert ring.shape == (100, 2)
    assert_allclose(e.level(ring), 1.0, rtol=1e-12)
    assert e.contains(ring).all()
    assert not e.contains(e.center + 1.01 * (ring - e.center)).any()
    assert e.contains(e.center + 0.99 * (ring - e.center)).all()
    assert e.contains([[1.0, -2.0]]).tolist() == [True]
    # The major axis points along theta.
    tip = e.center + 2.0 * np.array([np.cos(0.3), np.sin(0.3)])
    assert e.level(tip[None])[0] == pytest.approx(1.0)


def test_max_level_on_detects_containment():
    outer = Ellipse(0.0, 0.0, 1.0, 2.0, 0.0)
    assert max_level_on(Ellipse(0.0, 0.0, 0.5, 1.0, 0.4), outer) < 1.0
    assert max_level_on(Ellipse(1.9, 0.0, 0.05, 0.2, 0.0), outer) > 1.0
    # A thin ellipse poking out between coarse samples is still found.
    poke = Ellipse(0.0, 0.9, 0.001, 0.2, np.pi / 2)
    assert max_level_on(poke, outer, samples=8) == pytest.approx(1.1 ** 2, rel=1e-6)


@settings(max_examples=40, deadline=None)
@given(ellipses, ellipses)
def test_obb_contains_both_ellipses(e1, e2):
    box = oriented_bounding_box(e1, e2)
    scale = max(e1.r2, e2.r2, np.abs(e1.center - e2.center).max())
    for e in (e1, e2):
        assert box.contains(e.boundary(256), tol=1e-9 * scale).all()
    # Tight: each side touches the union (shrinking by 0.1 % loses a boundary point).
    both = np.vstack((e1.boundary(2048), e2.boundary(2048)))
    shrunk = type(box)(box.cx, box.cy, box.half_u * 0.999, box.half_v, box.angle)
    assert not shrunk.contains(both).all()
    assert box.area >= max(e1.area, e2.area) * 4.0 / np.pi * (1 - 1e-9)


def test_obb_of_known_configurations():
    bar = Ellipse(0.0, 0.0, 0.1, 1.0, 0.0)
    touching = Ellipse(2.0, 0.0, 0.1, 1.0, 0.0)
    box = oriented_bounding_box(bar, touching)
    assert (box.half_u, box.half_v) == (pytest.approx(2.0), pytest.approx(0.1))
    assert volume_ratio(bar, touching) == pytest.approx(np.pi / 4)
    # The same, rotated: the OBB turns with the pair.
    rot = Ellipse(0.0, 0.0, 0.1, 1.0, 0.7)
    rot2 = Ellipse(2 * np.cos(0.7), 2 * np.sin(0.7), 0.1, 1.0, 0.7)
    assert volume_ratio(rot, rot2) == pytest.approx(np.pi / 4, rel=1e-6)
    # A plus-shape of two thin bars: the smallest box is the diamond turned by 45 degrees,
    # side 2 sqrt((1 + 0.1^2) / 2), and it is filled badly.
    cross = Ellipse(0.0, 0.0, 0.1, 1.0, np.pi / 2)
    side = 2.0 * np.sqrt((1.0 + 0.01) / 2.0)
    assert volume_ratio(bar, cross) == pytest.approx(2 * np.pi * 0.1 / side ** 2, rel=1e-6)
    assert oriented_bounding_box(bar, cross).angle == pytest.approx(np.pi / 4, abs=1e-5)
    # Far apart: tiny ratio.
    assert volume_ratio(bar, Ellipse(50.0, 0.0, 0.1, 1.0, 0.0)) == pytest.approx(
        2 * np.pi * 0.1 / (52.0 * 0.2), rel=1e-6)   # collinear: a long thin box
    assert volume_ratio(bar, Ellipse(30.0, 30.0, 0.1, 1.0, 0.0)) < 0.02   # far apart


def test_volume_ratio_matrix_matches_pairwise():
    rng = np.random.default_rng(3)
    items = [Ellipse.from_axes(*rng.uniform(-5, 5, 2), rng.uniform(0.1, 2), rng.uniform(0.1, 2),
                               rng.uniform(0, 3)) for _ in range(7)]
    matrix = volume_ratio_matrix(items)
    assert_allclose(matrix, matrix.T)
    assert_allclose(np.diag(matrix), 0.0)
    for i in range(7):
        for j in range(i + 1, 7):
            assert matrix[i, j] == pytest.approx(volume_ratio(items[i], items[j]), rel=1e-9)
    assert volume_ratio_matrix(items[:1]).shape == (1, 1)


def test_covered_mask():
    items = [Ellipse(0, 0, 1, 1, 0), Ellipse(5, 0, 1, 1, 0)]
    mask = covered_mask(items, [[0, 0], [5, 0.5], [2.5, 0]])
    assert mask.tolist() == [True, True, False]
    assert covered_mask([], [[0, 0]]).tolist() == [False]
