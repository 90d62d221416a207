"""
Free space the beams saw, and ellipses that cover it (issue 16, lidar sensing).

A laser return at ``p`` seen from the sensor at ``o`` says that the segment from ``o`` to just
before ``p`` is empty this frame. Map sensing has no such evidence (every obstacle point is
given); a laser has one such segment per return, and the points are surfaces, so an ellipse
fitted to them may cover metres of space the beams crossed freely: on lidar Map-5 merges joined
two pluses into one 5.7 m ellipse and then the whole scene, robot included, into one; on random
seed 1007 the VB-GMM put most of the scene into one cluster. The planner then had an obstacle
round the vehicle, and its collision slack pushed the vehicle through a real one.

:func:`free_depth` measures how deep the beams' free space reaches into an ellipse: per beam
the least level of the quadratic form along its free part (a quadratic in the distance along
the beam, exact, vectorised), as the depth lower bound ``r1 (1 - sqrt(level))`` [m] (the gap
between an ellipse and its copy scaled by ``sqrt(level)`` about the centre is at least that).
A wall seen at a grazing angle runs inside its own thin ellipse for metres but never deeper
than ``r1``, so depth, not chord length, is the test. :func:`split_bridging` bisects clusters
whose ellipse is too deep in free space; the refinement undoes merges that are
(``refinement.free_space_depth_m``).
"""
from __future__ import annotations

from dataclasses import dataclass

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_perception.config import MveeConfig
from ellipsoid_perception.mvee import mvee_many
from ellipsoid_perception.numpy_direct import einsum
import numpy as np

LLOYD_ITERATIONS = 5   # 2-means iterations of one bisection (few points; converges fast)


@dataclass(frozen=True)
class Beams:
    """The free segments of one frame: unit directions and free lengths from one origin."""

    origin: np.ndarray       # (2,) sensor position [m]
    directions: np.ndarray   # (n, 2) unit vectors toward the returns
    free_m: np.ndarray       # (n,) free length of each beam: range minus the hit margin [m]

    @classmethod
    def from_returns(cls, origin: np.ndarray, points: np.ndarray, hit_margin_m: float
                     ) -> 'Beams':
        """
        Return the beams from ``origin`` to each return in ``points`` (n, 2) [m].

        The last ``hit_margin_m`` [m] before each return is not counted as free (range noise,
        the surface's own thickness); returns closer than that are dropped.
        """
        origin = np.asarray(origin, dtype=float).reshape(2)
        offsets = np.asarray(points, dtype=float).reshape(-1, 2) - origin
        ranges = np.hypot(offsets[:, 0], offsets[:, 1])
        keep = ranges > hit_margin_m
        return cls(origin, offsets[keep] / ranges[keep, None],
                   ranges[keep] - float(hit_margin_m))


def beam_min_levels(ellipse: Ellipse, beams: Beams) -> np.ndarray:
    """
    Return the least level of ``ellipse``'s quadratic form along each beam's free part.

    In the ellipse's unit-circle frame a beam is ``s + t u`` (``t`` in ``[0, free_m]`` [m]), so
    its level ``|s + t u|^2`` is least at ``t = -s.u / u.u`` clipped to that interval.
    """
    rotation = ellipse.rotation          # columns: the r2 axis, the r1 axis (world frame)
    scale = np.array([1.0 / ellipse.r2, 1.0 / ellipse.r1])
    start = (beams.origin - ellipse.center) @ rotation * scale       # (2,)
    step = beams.directions @ rotation * scale                       # (n, 2) per metre
    t_best = np.clip(-(step @ start) / einsum('ij,ij->i', step, step), 0.0, beams.free_m)
    nearest = start + t_best[:, None] * step
    return einsum('ij,ij->i', nearest, nearest)


def free_depth(ellipse: Ellipse, beams: Beams | None) -> float:
    """Return how deep [m] (lower bound) the beams' free space reaches into ``ellipse``."""
    if beams is None or beams.free_m.size == 0:
        return 0.0
    level = float(np.min(beam_min_levels(ellipse, beams)))
    return float(ellipse.r1 * (1.0 - np.sqrt(level))) if level < 1.0 else 0.0


def bisect(points: np.ndarray) -> np.ndarray:
    """
    Return a bool mask splitting ``points`` (n, 2) [m] in two by 2-means.

    Started from the two extreme points along the principal axis, so the cut falls across the
    set's long direction (a cluster over two obstacles is split between them).
    """
    centred = points - points.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    along = centred @ axis
    centres = np.stack([points[np.argmin(along)], points[np.argmax(along)]])
    side = along > 0.0
    for _ in range(LLOYD_ITERATIONS):
        distance = np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=2)
        side = distance[:, 1] < distance[:, 0]
        if side.all() or not side.any():
            return along > 0.0
        centres = np.stack([points[~side].mean(axis=0), points[side].mean(axis=0)])
    return side


def split_bridging(points: np.ndarray, members: list[np.ndarray], ellipses: list[Ellipse],
                   beams: Beams | None, depth_m: float, mvee_config: MveeConfig,
                   max_rounds: int, min_points: int
                   ) -> tuple[list[np.ndarray], list[Ellipse], np.ndarray]:
    """
    Return ``members`` (index arrays into ``points``) with bridging clusters bisected.

    ``ellipses`` are the clusters' covering ellipses; the pieces of a split are fitted anew
    and appended after the inputs. Returns the clusters, their ellipses and for each the
    index of the input cluster it came from. A cluster whose ellipse the beams' free space
    reaches deeper than ``depth_m`` [m] into (:func:`free_depth`) and with at least
    ``2 min_points`` points is split in two (:func:`bisect`), for at most ``max_rounds``
    rounds (up to ``2^max_rounds`` pieces). Nothing changes without beams or with
    ``depth_m`` 0.
    """
    out, fitted = list(members), list(ellipses)
    parents = list(range(len(members)))
    todo = list(range(len(out))) if beams is not None and depth_m > 0.0 else []
    for _ in range(int(max_rounds)):
        split = [k for k in todo
                 if len(out[k]) >= 2 * min_points and free_depth(fitted[k], beams) > depth_m]
        if not split:
            break
        todo = []
        for k in split:
            side = bisect(points[out[k]])
            if side.all() or not side.any():
                continue
            out.append(out[k][side])
            fitted.append(fitted[k])           # refitted below with the other pieces
            parents.append(parents[k])
            out[k] = out[k][~side]
            todo += [k, len(out) - 1]
        for k, ellipse in zip(todo, mvee_many([points[out[k]] for k in todo], mvee_config)):
            fitted[k] = ellipse
    return out, fitted, np.asarray(parents, dtype=np.int64)
