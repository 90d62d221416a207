"""
Motion of one obstacle from its points: trimmed rigid registration between two frames.

A laser sees only the surfaces facing it, so the part of a wall it sees slides as the robot
drives, and the centre of the ellipse fitted to that part slides with it: differencing centres
reads the view's change as motion (issue 16: walls at 0.6-1 m/s in sim lidar). Registering the
track's points of the last frame onto this frame's points measures how the SURFACE moved
instead: the overlap of the two views pins it, and points seen in only one of them (the ends
of a sliding view) fall outside the pairing distance and are left out (trimmed).

Along a straight wall the shift is unobservable (every shift along it pairs as well); the
iterations start from zero motion and, when a start at the tracker's prediction is also tried,
zero wins unless the prediction fits clearly better, so such a wall reads as static (the
regularisation toward "static" the issue asks for) while a mover, whose points leave the
pairing distance of their old places, is followed.

Pure numpy/scipy; used by :mod:`ellipsoid_perception.tracking` when
``TrackerConfig.motion_source == 'points'``.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

from ellipsoid_perception.nearest import NearestPoints
from ellipsoid_perception.numpy_direct import einsum, symmetric_eigh
import numpy as np

_QUARTER_TURN = np.array([[0.0, 1.0], [-1.0, 0.0]])   # (x, y) @ it = (-y, x)
_NO_PULL = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]   # every direction observed


@dataclass(frozen=True)
class RigidMotion:
    """``current ~= R(dtheta) previous + (dx, dy)``, and how well it fitted."""

    dx: float = 0.0           # [m]
    dy: float = 0.0           # [m]
    dtheta: float = 0.0       # [rad]
    inlier_share: float = 0.0  # share of the previous points paired within the gate
    rms: float = math.inf     # [m] RMS distance of the paired points
    # Projector (xx, xy, yy) on the translation directions the surface normals leave free
    # (along a straight wall: its direction), where the motion is the prior's, not measured.
    unobserved: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Upper triangle (h00, h01, h02, h11, h12, h22) of the fit's J^T J over (tx [m], ty [m],
    # dtheta [rad]) about the pivot, at the last pairing: the information the noise model
    # 'fit' turns into a covariance (ellipsoid_perception/registration_noise.py).
    information: tuple[float, ...] = (0.0,) * 6

    @property
    def ok(self) -> bool:
        """Tell whether any pair was found (the motion means something)."""
        return math.isfinite(self.rms)

    def apply(self, xy: np.ndarray) -> np.ndarray:
        """Return ``xy`` (.., 2) moved by this motion."""
        c, s = math.cos(self.dtheta), math.sin(self.dtheta)
        xy = np.asarray(xy, dtype=float)
        return xy @ np.array([[c, s], [-s, c]]) + np.array([self.dx, self.dy])

    def cost(self, gate_m: float) -> float:
        """Return the fit cost [m^2]: mean squared pair distance, unpaired points at the gate."""
        if not self.ok:
            return gate_m * gate_m
        return self.inlier_share * self.rms ** 2 + (1.0 - self.inlier_share) * gate_m ** 2


def surface_normals(points: np.ndarray, tree: NearestPoints, neighbours: int) -> np.ndarray:
    """
    Return the (m, 2) unit normal of the surface at each point (PCA of its nearest points).

    A point with fewer than 3 points in its cluster gets a zero normal (no surface), and then
    only the point-to-point term of :func:`register` holds it.
    """
    count = points.shape[0]
    if count < 3:
        return np.zeros_like(points)
    k = min(max(int(neighbours), 3), count)
    index = tree.nearest_indices(points, k)
    grouped = points[index]                                                  # (m, k, 2)
    # np.mean / np.sum's reductions, without their Python wrappers.
    near = grouped - np.add.reduce(grouped, axis=1, keepdims=True) / k
    sxx = np.add.reduce(near[..., 0] ** 2, axis=1)
    syy = np.add.reduce(near[..., 1] ** 2, axis=1)
    sxy = np.add.reduce(near[..., 0] * near[..., 1], axis=1)
    # Major axis angle of the 2x2 scatter; the normal is perpendicular to it.
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    normals = np.empty((count, 2))       # (-sin, cos), filled in place (np.stack: ~3x)
    np.negative(np.sin(angle), out=normals[:, 0])
    np.cos(angle, out=normals[:, 1])
    return normals


def _as_motion(shift: tuple[float, float], angle: float, pivot: tuple[float, float]
               ) -> RigidMotion:
    """Return ``p -> R(angle) (p - pivot) + pivot + shift`` as a :class:`RigidMotion`."""
    c, s = math.cos(angle), math.sin(angle)
    (px, py), (sx, sy) = pivot, shift
    return RigidMotion(px + sx - (c * px - s * py), py + sy - (s * px + c * py), float(angle))


def _pivot_shift(motion: RigidMotion, pivot: np.ndarray) -> tuple[float, float]:
    """
    Return how far ``motion`` moves ``pivot`` [m], as floats.

    Zero motion moves nothing: ``(0.0, 0.0)``, what ``motion.apply(pivot) - pivot`` gives
    for it exactly (times one plus zero terms, minus itself), without the arrays.
    """
    if motion.dx == 0.0 and motion.dy == 0.0 and motion.dtheta == 0.0:
        return 0.0, 0.0
    sx, sy = motion.apply(pivot[None, :])[0] - pivot
    return float(sx), float(sy)


def _weak_directions(scaled: np.ndarray, root_outer: np.ndarray, floor: float) -> np.ndarray:
    """Return the prior's ``S P S`` (:func:`_weak_pull`) of a ``scaled`` information."""
    values, vectors = symmetric_eigh(scaled)
    weak = vectors[:, values < floor]
    return root_outer * (weak @ weak.T)


def _all_eigenvalues_above(matrix: list[list[float]], floor: float) -> bool:
    """
    Tell whether every eigenvalue of the symmetric 3x3 ``matrix`` exceeds ``floor``.

    Sylvester's criterion on ``matrix - floor I``: positive definite iff its three leading
    minors are positive. ~40 % of the registration steps are observed in every direction
    (compact bodies); they skip the eigen-decomposition.
    """
    a, b, c = matrix[0][0] - floor, matrix[0][1], matrix[0][2]
    d, e, f = matrix[1][1] - floor, matrix[1][2], matrix[2][2] - floor
    minor = a * d - b * b
    return a > 0.0 and minor > 0.0 and a * (d * f - e * e) - b * (b * f - e * c) \
        + c * (b * e - d * c) > 0.0


def _gauss_newton_step(sums: list[list[float]], count: int, offset: tuple[float, ...],
                       root_outer: tuple[np.ndarray, list], weights: tuple[float, float, float],
                       rotate: bool) -> tuple[float, float, float]:
    """
    Return one Gauss-Newton step ``(d tx, d ty, d theta)`` of :func:`register`.

    The normal rows, the point-to-point rows ``[1, 0, perp_x]`` and ``[0, 1, perp_y]`` summed
    in closed form, and the pull toward the prior in the weak directions; the 3x3 algebra
    unrolled in Python floats (numpy's per-call cost on 3x3 arrays was most of a step).

    :param sums: :func:`_pair_sums` as nested lists.
    :param offset: the motion minus the prior's, ``(tx, ty, theta)``.
    :param weights: ``(point_weight, static_weight, weak floor)``.
    """
    point_weight, static_weight, floor = weights
    (h00, h01, h02, g0), (_, h11, h12, g1), (_, _, h22, g2) = (row[:4] for row in sums[:3])
    weak = _weak_pull((h00, h01, h02, h11, h12, h22), root_outer, floor)
    pull = static_weight * count
    (w00, w01, w02), (_, w11, w12), (_, _, w22) = weak
    o0, o1, o2 = offset
    sum_perp_x, sum_perp_y = sums[8][6], sums[8][7]
    # hessian = normal rows + point_weight * point rows + pull * weak; gradient likewise.
    a00 = h00 + point_weight * count + pull * w00
    a01 = h01 + pull * w01
    a02 = h02 + point_weight * sum_perp_x + pull * w02
    a11 = h11 + point_weight * count + pull * w11
    a12 = h12 + point_weight * sum_perp_y + pull * w12
    a22 = h22 + point_weight * (sums[6][6] + sums[7][7]) + pull * w22
    b0 = g0 + point_weight * sums[8][4] + pull * (w00 * o0 + w01 * o1 + w02 * o2)
    b1 = g1 + point_weight * sums[8][5] + pull * (w01 * o0 + w11 * o1 + w12 * o2)
    b2 = g2 + point_weight * (sums[6][4] + sums[7][5]) + pull * (w02 * o0 + w12 * o1
                                                                 + w22 * o2)
    if not rotate:
        a02 = a12 = b2 = 0.0
        a22 = 1.0
    x0, x1, x2 = _solve_symmetric3((a00, a01, a02, a11, a12, a22), (b0, b1, b2))
    return -x0, -x1, -x2


def _weak_pull(upper: tuple[float, ...], root_outer: tuple[np.ndarray, list], floor: float
               ) -> list[list[float]]:
    """
    Return the prior's matrix ``S P S`` on the weakly observed directions of ``upper``.

    ``upper`` is the information's upper triangle; ``P`` projects on the eigen-directions of
    ``S^-1 information S^-1`` below ``floor``. ``S = diag(sqrt(scale))`` puts the angle in
    metres (times the points' RMS radius), so a translation and a turn of the same point
    displacement weigh the same; ``root_outer`` is ``outer(sqrt(scale), sqrt(scale))`` and its
    ``tolist()`` (made once per registration). The scaling and the eigenvalue test run in
    Python floats (the same divisions numpy's elementwise ``information / root_outer`` makes),
    so the ~40 % of steps observed in every direction make no array at all.
    """
    h00, h01, h02, h11, h12, h22 = upper
    outer, r = root_outer
    s01, s02, s12 = h01 / r[0][1], h02 / r[0][2], h12 / r[1][2]
    scaled = [[h00 / r[0][0], s01, s02], [s01, h11 / r[1][1], s12], [s02, s12, h22 / r[2][2]]]
    if _all_eigenvalues_above(scaled, floor):
        return _NO_PULL
    return _weak_directions(np.array(scaled), outer, floor).tolist()


def _solve_symmetric3(matrix: tuple[float, ...], rhs: tuple[float, float, float]
                      ) -> tuple[float, float, float]:
    """
    Return ``x`` with ``A x = rhs`` for the symmetric 3x3 ``A`` given as its upper triangle.

    ``matrix`` is ``(a00, a01, a02, a11, a12, a22)``; the adjugate over the determinant,
    unrolled (the Hessian of a step is positive definite: the pull and the point term make
    it so).

    :raises np.linalg.LinAlgError: for a singular matrix.
    """
    a00, a01, a02, a11, a12, a22 = matrix
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0 or not math.isfinite(det):
        raise np.linalg.LinAlgError('Singular matrix')
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    b0, b1, b2 = rhs
    return ((c00 * b0 + c01 * b1 + c02 * b2) / det, (c01 * b0 + c11 * b1 + c12 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det)


def _pair_sums(rotated: np.ndarray, error: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """
    Return every sum one Gauss-Newton step of :func:`register` needs, as one (9, 9) Gram matrix.

    Per pair the row is ``[n_x, n_y, n . q, n . e, e_x, e_y, q_x, q_y, 1]`` with ``n`` the
    normal, ``e`` the pair's error and ``q = (-rotated_y, rotated_x)`` the derivative of the
    moved point by the angle; ``rows^T rows`` holds the normal equations (``J^T J``, ``J^T r``,
    ``r . r`` in the first four), the point-to-point sums (``e . e``, ``q . q``, ``q . e``) and
    the plain sums (the last row). One matrix product instead of ~25 small array reductions:
    with tracks of ~20 points the per-call overhead of those was most of a frame's time.

    :param rotated: (k, 2) paired previous points, rotated, relative to the pivot [m].
    :param error: (k, 2) moved point minus its pair [m].
    :param normal: (k, 2) unit normal at each pair.
    """
    rows = _pair_rows(rotated.shape[0])
    rows[:, 4:6] = error
    return _gram(rows, rotated, normal)


def _pair_rows(count: int) -> np.ndarray:
    """Return the (count, 9) rows of :func:`_pair_sums` with its constant column set."""
    rows = np.empty((count, 9))     # filled in place: no per-column arrays
    rows[:, 8] = 1.0
    return rows


def _gram(rows: np.ndarray, rotated: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Fill :func:`_pair_sums`' ``rows`` (the error already in columns 4-5); return the Gram."""
    rows[:, 0:2] = normal
    perpendicular = np.matmul(rotated, _QUARTER_TURN, out=rows[:, 6:8])   # (-y, x): exact
    einsum('ij,ij->i', normal, perpendicular, out=rows[:, 2])
    einsum('ij,ij->i', normal, rows[:, 4:6], out=rows[:, 3])
    return rows.T @ rows


def register(previous: np.ndarray, tree: NearestPoints, current: np.ndarray, normals: np.ndarray,
             start: RigidMotion, gate_m: float, iterations: int, rotate: bool = True,
             point_weight: float = 1e-3, static_weight: float = 1.0,
             weak_share: float = 0.05, pivot: np.ndarray | None = None,
             prior: RigidMotion | None = None) -> RigidMotion:
    """
    Return the rigid motion of ``previous`` onto ``current`` (trimmed point-to-line ICP).

    Each iteration pairs every moved previous point with its nearest current point (pairs
    farther than ``gate_m`` are left out) and takes one Gauss-Newton step on
    ``sum (n_i . (p_i' - q_i))^2 + point_weight |p_i' - q_i|^2 + static_weight * N |W x|^2``:
    distances along the surface normal ``n_i`` at the current point (a laser's points on a
    wall are where the beams hit, not marks on the wall: they slide along it as the robot
    moves, so only the normal distance is evidence), a small point-to-point term (for points
    without a surface), and a pull of the motion ``x = (tx, ty, r * theta)`` toward zero (or
    ``prior``) in ``W``, the directions the normals leave free (information below
    ``weak_share`` of a fully observed direction's: along a straight wall), so observed motion
    is not shrunk.

    :param previous: (n, 2) last frame's points of the track [m].
    :param tree: ``NearestPoints(current)``, made once per measurement and shared by the
        starts.
    :param current: (m, 2) this frame's points of the matched ellipse [m].
    :param normals: (m, 2) :func:`surface_normals` of ``current``.
    :param gate_m: pairs farther apart than this are not paired [m].
    :param iterations: ICP iterations (each: pair nearest, one step, move).
    :param rotate: also estimate the rotation (False: translation only).
    :param pivot: the point the rotation is about [m] (default: the points' mean); the
        ellipse centre for a track, so that for a round body, whose turn about its centre
        no surface shows, the free direction is a pure turn and the pull keeps it at zero.
    :param prior: the motion the weak directions are pulled toward (default: zero motion);
        a track's predicted motion, so that along a moving bar, where its points cannot
        tell, the motion the track already has is kept instead of being pulled to rest.
    """
    count_previous = previous.shape[0]
    # np.mean's sum and division without its Python wrapper (the same reduction).
    pivot = (np.add.reduce(previous, axis=0) / count_previous if pivot is None
             else np.asarray(pivot, dtype=float))
    local = previous - pivot
    radius2 = max(float(np.add.reduce(np.add.reduce(local ** 2, axis=1)) / count_previous),
                  1e-4)   # [m^2]
    angle = start.dtheta
    # Translation of the pivot under ``start``, kept in Python floats (the same sums numpy's
    # elementwise adds gave, without an array per iteration).
    sx, sy = _pivot_shift(start, pivot)
    px, py = float(pivot[0]), float(pivot[1])
    root = np.sqrt(np.array([1.0, 1.0, radius2]))
    root_outer = np.multiply(root[:, None], root[None, :])     # np.outer's product
    root_outer = (root_outer, root_outer.tolist())
    target = (0.0, 0.0, 0.0)
    if prior is not None:
        target = (*_pivot_shift(prior, pivot), prior.dtheta)
    pair = tree.nearest_within
    share, rms, rows = 0.0, math.inf, None
    translation_information = None      # (J^T J on (tx, ty), weak floor) of the last pairing
    information = (0.0,) * 6
    for _ in range(max(int(iterations), 1)):
        c, s = math.cos(angle), math.sin(angle)
        rotated = local @ np.array([[c, s], [-s, c]])
        moved = rotated + np.array((px + sx, py + sy))
        index, paired = pair(moved, gate_m)
        count = int(np.count_nonzero(paired))
        if count == 0:
            share, rms = 0.0, math.inf
            break
        if count < paired.shape[0]:
            rotated, moved, index = rotated[paired], moved[paired], index[paired]
        if rows is None or rows.shape[0] != count:
            rows = _pair_rows(count)        # the count seldom changes between iterations
        np.subtract(moved, current[index], out=rows[:, 4:6])        # the pairs' errors
        sums = _gram(rows, rotated, normals[index]).tolist()
        share = count / count_previous
        rms = math.sqrt((sums[3][3] + point_weight * (sums[4][4] + sums[5][5])) / count)
        weights = (point_weight, static_weight, count * weak_share)
        translation_information = (((sums[0][0], sums[0][1]), (sums[0][1], sums[1][1])),
                                   weights[2])
        information = _fit_information(sums, count, point_weight, rotate)
        step = _gauss_newton_step(sums, count, (sx - target[0], sy - target[1],
                                                angle - target[2]), root_outer, weights, rotate)
        if abs(step[0]) + abs(step[1]) < 1e-4 and abs(step[2]) < 1e-4:
            break       # converged: the pairing and fit above are this motion's
        sx, sy = sx + step[0], sy + step[1]
        angle = angle + step[2]
    motion = _as_motion((sx, sy), angle, (px, py))
    unobserved = ((0.0, 0.0, 0.0) if translation_information is None
                  else _free_translation(np.array(translation_information[0]),
                                         translation_information[1]))
    return RigidMotion(motion.dx, motion.dy, motion.dtheta, share, rms, unobserved, information)


def _fit_information(sums: list[list[float]], count: int, point_weight: float,
                     rotate: bool) -> tuple[float, ...]:
    """
    Return the upper triangle of ``J^T J`` of one pairing's residuals (no pull toward a prior).

    The point-to-line rows plus ``point_weight`` times the point-to-point ones, as in
    :func:`_gauss_newton_step`; without ``rotate`` the turn rows are zero (not estimated).
    """
    h00 = sums[0][0] + point_weight * count
    h11 = sums[1][1] + point_weight * count
    if not rotate:
        return (h00, sums[0][1], 0.0, h11, 0.0, 0.0)
    h02 = sums[0][2] + point_weight * sums[8][6]
    h12 = sums[1][2] + point_weight * sums[8][7]
    h22 = sums[2][2] + point_weight * (sums[6][6] + sums[7][7])
    return (h00, sums[0][1], h02, h11, h12, h22)


def _free_translation(information: np.ndarray, floor: float) -> tuple[float, float, float]:
    """Return the projector (xx, xy, yy) on the eigen-directions of ``information`` < floor."""
    values, vectors = symmetric_eigh(information)
    free = vectors[:, values < floor]
    projector = free @ free.T
    return float(projector[0, 0]), float(projector[0, 1]), float(projector[1, 1])


def best_motion(previous: np.ndarray, current: np.ndarray, starts: list[RigidMotion],
                gate_m: float, iterations: int, static_preference: float,
                rotate: bool = True, neighbours: int = 5,
                pivot: np.ndarray | None = None,
                prior: RigidMotion | None = None) -> RigidMotion:
    """
    Return the best of the registrations started at zero motion and at each of ``starts``.

    A registration from another start must cost less than ``static_preference`` times the
    zero start's cost to win (where the surface leaves motion free, stay static). ``pivot``
    and ``prior`` are :func:`register`'s.
    """
    tree = NearestPoints(current)
    normals = surface_normals(current, tree, neighbours)
    best = register(previous, tree, current, normals, RigidMotion(), gate_m, iterations, rotate,
                    pivot=pivot, prior=prior)
    bar = static_preference * best.cost(gate_m)
    if best.inlier_share >= 0.95 and best.rms <= 0.1 * gate_m:
        return best     # zero motion (or what it converged to) already fits: no other start
    for start in starts:
        if math.hypot(start.dx, start.dy) < 0.25 * gate_m and abs(start.dtheta) < 0.02:
            continue      # next to zero motion: the zero start covers it
        moved = register(previous, tree, current, normals, start, gate_m, iterations, rotate,
                         pivot=pivot, prior=prior)
        if moved.cost(gate_m) < bar:
            best, bar = moved, moved.cost(gate_m)
    return best
