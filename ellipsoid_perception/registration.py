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

import numpy as np
from scipy.spatial import cKDTree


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


def surface_normals(points: np.ndarray, tree: cKDTree, neighbours: int) -> np.ndarray:
    """
    Return the (m, 2) unit normal of the surface at each point (PCA of its nearest points).

    A point with fewer than 3 points in its cluster gets a zero normal (no surface), and then
    only the point-to-point term of :func:`register` holds it.
    """
    count = points.shape[0]
    if count < 3:
        return np.zeros_like(points)
    k = min(max(int(neighbours), 3), count)
    _, index = tree.query(points, k=k)
    near = points[index] - points[index].mean(axis=1, keepdims=True)       # (m, k, 2)
    sxx = np.sum(near[..., 0] ** 2, axis=1)
    syy = np.sum(near[..., 1] ** 2, axis=1)
    sxy = np.sum(near[..., 0] * near[..., 1], axis=1)
    # Major axis angle of the 2x2 scatter; the normal is perpendicular to it.
    angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return np.stack((-np.sin(angle), np.cos(angle)), axis=1)


def _as_motion(shift: np.ndarray, angle: float, pivot: np.ndarray) -> RigidMotion:
    """Return ``p -> R(angle) (p - pivot) + pivot + shift`` as a :class:`RigidMotion`."""
    c, s = math.cos(angle), math.sin(angle)
    rotated = np.array([c * pivot[0] - s * pivot[1], s * pivot[0] + c * pivot[1]])
    offset = pivot + shift - rotated
    return RigidMotion(float(offset[0]), float(offset[1]), float(angle))


def _weak_projector(information: np.ndarray, scale: np.ndarray, floor: float) -> np.ndarray:
    """
    Return the prior's matrix ``S P S`` on the weakly observed directions of ``information``.

    ``P`` projects on the eigen-directions of ``S^-1 information S^-1`` below ``floor``.
    ``S = diag(sqrt(scale))`` puts the angle in metres (times the points' RMS radius), so a
    translation and a turn of the same point displacement weigh the same.
    """
    root = np.sqrt(scale)
    scaled = information / np.outer(root, root)
    values, vectors = np.linalg.eigh(scaled)
    weak = vectors[:, values < floor]
    return np.outer(root, root) * (weak @ weak.T)


def register(previous: np.ndarray, tree: cKDTree, current: np.ndarray, normals: np.ndarray,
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
    :param tree: ``cKDTree(current)`` (built once per measurement, shared by the starts).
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
    pivot = previous.mean(axis=0) if pivot is None else np.asarray(pivot, dtype=float)
    local = previous - pivot
    radius2 = max(float(np.mean(np.sum(local ** 2, axis=1))), 1e-4)   # [m^2]
    angle = start.dtheta
    # Translation of the pivot under ``start``.
    shift = start.apply(pivot[None, :])[0] - pivot
    scale = np.array([1.0, 1.0, radius2])
    target = np.zeros(3)
    if prior is not None:
        target[:2] = prior.apply(pivot[None, :])[0] - pivot
        target[2] = prior.dtheta
    share, rms = 0.0, math.inf
    unobserved = (0.0, 0.0, 0.0)
    for _ in range(max(int(iterations), 1)):
        c, s = math.cos(angle), math.sin(angle)
        rotated = local @ np.array([[c, s], [-s, c]])
        moved = rotated + pivot + shift
        distance, index = tree.query(moved, distance_upper_bound=gate_m)
        paired = np.isfinite(distance)
        count = int(np.count_nonzero(paired))
        if count == 0:
            share, rms = 0.0, math.inf
            break
        error = moved[paired] - current[index[paired]]                       # (k, 2)
        normal = normals[index[paired]]
        perpendicular = np.stack((-rotated[paired, 1], rotated[paired, 0]), axis=1)
        jacobian = np.column_stack((normal, np.sum(normal * perpendicular, axis=1)))  # (k, 3)
        residual = np.sum(normal * error, axis=1)
        share = count / previous.shape[0]
        rms = math.sqrt(float(np.mean(residual ** 2)
                              + point_weight * np.mean(np.sum(error ** 2, axis=1))))
        # Normal rows, then the point-to-point rows [1, 0, perp_x] and [0, 1, perp_y] summed
        # in closed form.
        sum_perp = perpendicular.sum(axis=0)
        point_h = np.array([[count, 0.0, sum_perp[0]], [0.0, count, sum_perp[1]],
                            [sum_perp[0], sum_perp[1], float(np.sum(perpendicular ** 2))]])
        point_g = np.array([error[:, 0].sum(), error[:, 1].sum(),
                            float(np.sum(perpendicular * error))])
        params = np.array([shift[0], shift[1], angle])
        normal_h = jacobian.T @ jacobian
        unobserved = _free_translation(normal_h[:2, :2], count * weak_share)
        pull = static_weight * count * _weak_projector(normal_h, scale, count * weak_share)
        hessian = normal_h + point_weight * point_h + pull
        gradient = jacobian.T @ residual + point_weight * point_g + pull @ (params - target)
        if not rotate:
            hessian[2, :] = hessian[:, 2] = 0.0
            hessian[2, 2] = 1.0
            gradient[2] = 0.0
        step = -np.linalg.solve(hessian, gradient)
        if abs(step[0]) + abs(step[1]) < 1e-4 and abs(step[2]) < 1e-4:
            break       # converged: the pairing and fit above are this motion's
        shift = shift + step[:2]
        angle = angle + float(step[2])
    motion = _as_motion(shift, angle, pivot)
    return RigidMotion(motion.dx, motion.dy, motion.dtheta, share, rms, unobserved)


def _free_translation(information: np.ndarray, floor: float) -> tuple[float, float, float]:
    """Return the projector (xx, xy, yy) on the eigen-directions of ``information`` < floor."""
    values, vectors = np.linalg.eigh(information)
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
    tree = cKDTree(current)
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
