"""
The registration's unrolled step algebra gives numpy's answers.

``registration.register`` solves its 3x3 Gauss-Newton systems, tests for weak directions and
takes its sums in Python floats / one Gram matrix (numpy's per-call cost on 3x3 arrays was most
of a laser frame); these pin each piece to the numpy expression it replaced.
"""
from ellipsoid_perception import registration
import numpy as np
import pytest


def _symmetric(rng: np.random.Generator, low: float, high: float) -> np.ndarray:
    """Return a random symmetric 3x3 matrix with eigenvalues drawn in [low, high]."""
    basis, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return basis @ np.diag(rng.uniform(low, high, 3)) @ basis.T


def test_solve_matches_numpy_on_well_and_badly_conditioned_systems() -> None:
    rng = np.random.default_rng(7)
    worst = 0.0
    for trial in range(300):
        low = 10.0 ** -rng.uniform(0.0, 6.0)      # condition numbers up to ~1e6
        matrix = _symmetric(rng, low, 1.0) * 10.0 ** rng.uniform(-3.0, 3.0)
        rhs = rng.normal(size=3)
        upper = (matrix[0, 0], matrix[0, 1], matrix[0, 2], matrix[1, 1], matrix[1, 2],
                 matrix[2, 2])
        got = np.array(registration._solve_symmetric3(upper, tuple(rhs)))
        want = np.linalg.solve(matrix, rhs)
        worst = max(worst, float(np.max(np.abs(got - want)) / np.max(np.abs(want))
                                 * low))   # error relative to the conditioning
    assert worst < 1e-9


def test_singular_system_raises() -> None:
    with pytest.raises(np.linalg.LinAlgError):
        registration._solve_symmetric3((1.0, 1.0, 0.0, 1.0, 0.0, 1.0), (1.0, 2.0, 3.0))


def test_eigenvalue_test_agrees_with_eigvalsh_away_from_the_floor() -> None:
    rng = np.random.default_rng(3)
    seen = set()
    for trial in range(500):
        matrix = _symmetric(rng, -1.0, 2.0)
        floor = float(rng.uniform(-0.5, 1.0))
        smallest = float(np.linalg.eigvalsh(matrix)[0])
        if abs(smallest - floor) < 1e-9:
            continue
        got = registration._all_eigenvalues_above(matrix.tolist(), floor)
        assert got == (smallest > floor), (matrix, floor)
        seen.add(got)
    assert seen == {True, False}


def test_weak_pull_is_zero_only_when_every_direction_is_observed() -> None:
    root = np.sqrt(np.array([1.0, 1.0, 0.3]))
    root_outer = np.outer(root, root)
    wall = np.diag([50.0, 1e-6, 8.0])            # along the wall (y) unobserved
    pull = registration._weak_pull(_upper(wall), (root_outer, root_outer.tolist()), 2.5)
    np.testing.assert_allclose(np.array(pull), np.diag([0.0, 1.0, 0.0]), atol=1e-12)
    compact = np.diag([50.0, 40.0, 8.0])
    pull = registration._weak_pull(_upper(compact), (root_outer, root_outer.tolist()), 2.5)
    assert not np.array(pull).any()


def _upper(matrix: np.ndarray) -> tuple[float, ...]:
    """Return a symmetric 3x3 matrix's upper triangle (a00, a01, a02, a11, a12, a22)."""
    return tuple(float(matrix[i, j]) for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)))


def test_pair_sums_hold_the_normal_equations() -> None:
    rng = np.random.default_rng(11)
    rotated, error = rng.normal(size=(25, 2)), rng.normal(scale=0.05, size=(25, 2))
    angle = rng.uniform(0.0, np.pi, 25)
    normal = np.column_stack((np.cos(angle), np.sin(angle)))
    sums = registration._pair_sums(rotated, error, normal)
    perpendicular = np.column_stack((-rotated[:, 1], rotated[:, 0]))
    jacobian = np.column_stack((normal, np.sum(normal * perpendicular, axis=1)))
    residual = np.sum(normal * error, axis=1)
    np.testing.assert_allclose(sums[:3, :3], jacobian.T @ jacobian, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sums[:3, 3], jacobian.T @ residual, rtol=1e-12, atol=1e-12)
    assert sums[3, 3] == pytest.approx(float(residual @ residual), rel=1e-12)
    assert sums[4, 4] + sums[5, 5] == pytest.approx(float(np.sum(error ** 2)), rel=1e-12)
    assert sums[8, 8] == 25.0
    np.testing.assert_allclose(sums[8, 6:8], perpendicular.sum(axis=0), rtol=1e-12,
                               atol=1e-12)
    assert sums[6, 4] + sums[7, 5] == pytest.approx(float(np.sum(perpendicular * error)),
                                                    rel=1e-12)


def test_pivot_shift_and_motion_floats_are_the_array_formulas_bitwise() -> None:
    rng = np.random.default_rng(13)
    for trial in range(200):
        pivot = rng.normal(scale=5.0, size=2)
        motion = registration.RigidMotion(*rng.normal(scale=0.3, size=3))
        want = motion.apply(pivot[None, :])[0] - pivot
        assert registration._pivot_shift(motion, pivot) == (want[0], want[1])
        zero = registration.RigidMotion(0.0, -0.0, 0.0)     # the zero start, any zero sign
        want = zero.apply(pivot[None, :])[0] - pivot
        assert registration._pivot_shift(zero, pivot) == (want[0], want[1]) == (0.0, 0.0)
        shift, angle = rng.normal(scale=0.2, size=2), float(rng.normal(scale=0.1))
        c, s = np.cos(angle), np.sin(angle)
        offset = pivot + shift - np.array([c * pivot[0] - s * pivot[1],
                                           s * pivot[0] + c * pivot[1]])
        got = registration._as_motion(tuple(shift), angle, tuple(pivot))
        assert (got.dx, got.dy, got.dtheta) == (offset[0], offset[1], angle)


def test_reused_rows_give_the_fresh_sums_bitwise() -> None:
    # register() keeps one rows buffer while the pair count holds and writes the errors in it.
    rng = np.random.default_rng(17)
    rows = registration._pair_rows(30)
    for trial in range(3):
        rotated, error = rng.normal(size=(30, 2)), rng.normal(scale=0.05, size=(30, 2))
        normal = rng.normal(size=(30, 2))
        rows[:, 4:6] = error
        got = registration._gram(rows, rotated, normal)
        assert np.array_equal(got, registration._pair_sums(rotated, error, normal))
