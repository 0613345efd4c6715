r"""Obstacle-aware path length to the goal: the planner's way round a keep-out zone.

The paper's f1 is the straight distance ``||r_ef - r_e(t+1)||``. With an obstacle beside the straight
approach, a one-step optimiser of it walks the end effector up to the keep-out boundary (10) and stays
there: every candidate that lowers d breaks a keep-out row, every one that keeps the rows raises d. That
is a local minimum of the straight distance, not of the task.

The remedy here is a *navigation function*: the length of the shortest path from the end-effector point
to the goal that stays outside every obstacle's keep-out sphere, inflated by what the end-effector link
needs (its radius, d_critical, the keep-out margin and a pad),

    ``R_k = r_k + d_critical + keepout_margin + r_link + pad``.

Round a single sphere the shortest path is analytic (a taut string in the plane through p, g and the
centre c): with ``a = |p - c|``, ``b = |g - c|``, ``theta`` the angle between ``p - c`` and ``g - c``,
``alpha = arccos(R / a)``, ``beta = arccos(R / b)``,

    ``L = |p - g|``                                                   if ``theta <= alpha + beta``,
    ``L = sqrt(a^2 - R^2) + sqrt(b^2 - R^2) + R (theta - alpha - beta)``  otherwise

(tangent, great-circle arc, tangent; continuous and C1 where the segment grazes the sphere). It has no
local minimum but the goal, so descending it goes round the zone on the shorter side. For several
spheres the detours are summed, ``L = |p - g| + sum_k (L_k - |p - g|)`` (exact when at most one sphere
blocks the straight path, which the sampled tasks have). A point inside a sphere adds its radial way out
(``R - a``) to the length from the surface point, so the function never rewards going deeper in; a sphere
that holds the goal is shrunk to just exclude it (the keep-out rows, not this function, keep the robot
out of the zone itself).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cfsr_gym.util import row_norm

#: Fraction of ``|g - c|`` to which a sphere holding the goal is shrunk.
SHRINK = 0.999


def detour_length(points: np.ndarray, goal: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Shortest path length (m) from each of ``points`` (N, 3) to ``goal`` (3,) outside the spheres.

    Args:
        points: (N, 3) start points (the candidates' end-effector positions).
        goal: (3,) the grasp point.
        centers: (K, 3) sphere centres; K = 0 gives the straight distance.
        radii: (K,) inflated radii R_k (m), >= 0.

    Returns:
        (N,) path lengths, >= the straight distance.
    """
    p = np.atleast_2d(np.asarray(points, dtype=float))
    g = np.asarray(goal, dtype=float).reshape(3)
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    r = np.asarray(radii, dtype=float).reshape(-1)
    straight = row_norm(p - g[None])
    if len(c) == 0:
        return straight
    u = p[:, None, :] - c[None]  # (N, K, 3)
    w = g[None, :] - c  # (K, 3)
    a = row_norm(u)  # (N, K)
    b = row_norm(w)[None, :]  # (1, K)
    R = np.broadcast_to(np.minimum(r[None, :], SHRINK * b), a.shape)
    # A point inside a sphere counts its way out radially, then the path from the surface point.
    a_out = np.maximum(a, R)
    p_out = c[None] + u * (a_out / np.maximum(a, 1e-12))[..., None]  # (N, K, 3)
    straight_out = row_norm(p_out - g[None, None, :])
    cos_t = np.einsum("nkj,kj->nk", u, w) / np.maximum(a * b, 1e-12)
    theta = np.arccos(np.clip(cos_t, -1.0, 1.0))
    alpha = np.arccos(np.clip(R / np.maximum(a_out, 1e-12), -1.0, 1.0))
    beta = np.arccos(np.clip(R / np.maximum(b, 1e-12), -1.0, 1.0))
    wrap = theta - alpha - beta
    around = np.sqrt(np.maximum(a_out**2 - R**2, 0.0)) + np.sqrt(np.maximum(b**2 - R**2, 0.0)) + R * wrap
    length = (a_out - a) + np.where(wrap > 0.0, around, straight_out)
    return straight + np.maximum(length - straight[:, None], 0.0).sum(axis=1)


def witness_route(
    start: np.ndarray,
    goal: np.ndarray,
    approach_dir: np.ndarray,
    clear: Callable[[np.ndarray], np.ndarray],
    exempt: float,
    step: float = 0.02,
    standoffs: tuple[float, ...] = (0.15, 0.25, 0.35, 0.45, 0.6),
    hops: tuple[float, ...] = (0.15, 0.3),
) -> np.ndarray | None:
    """The shortest clear end-effector route ``[start, (via), (pre-grasp), goal]`` among a few candidates.

    The planner's way past the target's own non-grasp parts (a client's overhanging array, say), which no
    sphere detour can model: candidates are the straight line, a *pre-grasp* point ``goal - e_p s`` on the
    approach axis for each standoff ``s`` (then straight in along e_p), and a *via* point ``start + h u``
    (``u`` one of the 26 directions of a cube's faces, edges and corners, ``h`` in ``hops``) before each
    pre-grasp point. They are tried shortest first; the first whose points, every ``step`` along it, are all
    ``clear`` (points within ``exempt`` of the goal count as clear: the grasp itself touches the target)
    is returned. None if none is.

    Args:
        clear: (M, 3) points -> (M,) bool, True where an end-effector sphere there keeps its clearance.
    """
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    e_p = np.asarray(approach_dir, dtype=float) / np.linalg.norm(approach_dir)
    pre = [goal - e_p * s for s in standoffs]
    dirs = [u for u in (np.array(t, dtype=float) - 1.0 for t in np.ndindex(3, 3, 3)) if np.any(u)]
    routes = [[start, goal]] + [[start, p, goal] for p in pre]
    routes += [[start, start + h * u / np.linalg.norm(u), p, goal] for p in pre for u in dirs for h in hops]

    def length(way: list[np.ndarray]) -> float:
        return float(sum(np.linalg.norm(b - a) for a, b in zip(way[:-1], way[1:], strict=True)))

    for way in sorted(routes, key=length):
        pts = []
        for a, b in zip(way[:-1], way[1:], strict=True):
            m = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
            pts.append(a + np.linspace(0.0, 1.0, m + 1)[:, None] * (b - a))
        pts = np.concatenate(pts)
        check = np.linalg.norm(pts - goal[None], axis=1) > exempt
        if np.all(clear(pts[check])) if check.any() else True:
            return np.array(way)
    return None


__all__ = ["detour_length", "witness_route"]
