"""The planner's detour length (planners.detour) against an independent shortest-path computation."""

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from planners.detour import detour_length


def _visibility_graph_length(p, g, c, radius, n=720):
    """Shortest p -> g path outside the ball, by Dijkstra over a visibility graph in the plane of p, g, c.

    The ball's cross-section there is a disc; the graph's nodes are p, g and the vertices of the regular
    n-gon circumscribed about the disc (its edges touch the disc), an edge joins two nodes whose segment
    stays outside the disc.
    """
    e1 = (p - c) / np.linalg.norm(p - c)
    v = g - c - np.dot(g - c, e1) * e1
    e2 = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-12 else np.cross(e1, [0.0, 0.0, 1.0])
    to2 = lambda x: np.array([np.dot(x - c, e1), np.dot(x - c, e2)])  # noqa: E731
    ang = 2 * np.pi * np.arange(n) / n
    poly = radius / np.cos(np.pi / n) * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    nodes = np.vstack([to2(p), to2(g), poly])
    a, b = nodes[:, None, :], nodes[None, :, :]
    ab = b - a
    t = np.clip(-np.einsum("ijk,ijk->ij", a, ab) / np.maximum(np.einsum("ijk,ijk->ij", ab, ab), 1e-18), 0, 1)
    closest = np.linalg.norm(a + t[..., None] * ab, axis=-1)
    length = np.linalg.norm(ab, axis=-1)
    visible = closest >= radius * (1 - 1e-9)
    graph = np.where(visible, length, 0.0)
    return dijkstra(graph, directed=False, indices=0)[1]


@pytest.mark.parametrize("case", range(12))
def test_detour_matches_visibility_graph(case):
    rng = np.random.default_rng(case)
    c = rng.normal(size=3) * 0.1
    radius = rng.uniform(0.05, 0.2)
    # Points outside the ball on roughly opposite sides, so most cases wrap round it.
    d1, d2 = rng.normal(size=3), rng.normal(size=3)
    d2 = -d1 + 0.6 * d2 if case % 3 else d2
    p = c + d1 / np.linalg.norm(d1) * radius * rng.uniform(1.05, 3.0)
    g = c + d2 / np.linalg.norm(d2) * radius * rng.uniform(1.05, 3.0)
    got = detour_length(p[None], g, c[None], np.array([radius]))[0]
    want = _visibility_graph_length(p, g, c, radius)
    assert got >= np.linalg.norm(p - g) - 1e-12
    assert got == pytest.approx(want, rel=2e-5)


def test_clear_segment_and_no_obstacle_give_straight_distance():
    p = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    g = np.array([0.0, 0.0, 1.0])
    straight = np.linalg.norm(p - g, axis=1)
    np.testing.assert_allclose(detour_length(p, g, np.zeros((0, 3)), np.zeros(0)), straight)
    far = np.array([[5.0, 5.0, 5.0]])
    np.testing.assert_allclose(detour_length(p, g, far, np.array([0.5])), straight)


def test_head_on_sphere_gives_half_circumference_detour():
    # p and g on opposite sides at distance 2R: two zero tangents and a half great circle.
    R = 0.1
    got = detour_length(
        np.array([[-R, 0, 0]]) * 1.0 / 0.999, np.array([R / 0.999, 0, 0]), np.zeros((1, 3)), [R]
    )
    assert got[0] == pytest.approx(np.pi * R, rel=1e-3)


def test_no_local_minimum_along_the_way_round():
    # Descending the detour length from behind the sphere reaches the goal (unit steps along -grad).
    c, R = np.zeros(3), 0.1
    g = np.array([0.25, 0.0, 0.0])
    p = np.array([-0.2, 0.01, 0.0])
    for _ in range(400):
        h = 1e-6
        grad = np.array(
            [
                (
                    detour_length((p + h * e)[None], g, c[None], [R])
                    - detour_length((p - h * e)[None], g, c[None], [R])
                )[0]
                / (2 * h)
                for e in np.eye(3)
            ]
        )
        p = p - 0.005 * grad / max(np.linalg.norm(grad), 1e-12)
        assert np.linalg.norm(p - c) >= R * 0.98  # round the sphere, not through it
    assert np.linalg.norm(p - g) < 0.01
