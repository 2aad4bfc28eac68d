"""route = "auto": visibility-graph shortest paths around inflated obstacles (doors, corridors, pillar
fields), exact segment clearance, and a clear error when no route exists."""

import numpy as np
import pytest

from ftcbf_mj.errors import SceneError
from ftcbf_mj.obstacles import Box, Circle, Polygon, outline, point_clear, signed_distance
from ftcbf_mj.routing import (
    MAX_TURN,
    RouteGraph,
    advance_waypoints,
    current_targets,
    inflated_corners,
    path_length,
    plan_routes,
    segment_clearance,
    segments_clear,
    shortcut,
)

SHAPES = [Circle((0.5, 0.2), 0.6), Box((0, 0), (3, 0.4), 0.3), Polygon([[0, 0], [3, 0.25], [3, -0.25]]),
          Polygon([[0, 0], [2, 0], [2.5, 1], [1, 2], [-0.5, 1]])]


def polyline_clearance(points, obstacles):
    pts = np.asarray(points)
    return segment_clearance(pts[:-1], pts[1:], obstacles).min()


def route_points(start, waypoints, goal):
    return np.vstack([np.asarray(start, float)[None], waypoints, np.asarray(goal, float)[None]])


@pytest.mark.parametrize("k", range(len(SHAPES)))
def test_inflated_polygon_contains_the_inflated_obstacle(k):
    o, c = SHAPES[k], 0.35
    P = inflated_corners(o, c)
    d = np.roll(P, -1, axis=0) - P
    area2 = np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    assert area2 > 0  # counter-clockwise
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    assert np.all(cross > 0)  # convex
    assert np.all(signed_distance(P, [o])[:, 0] >= c - 1e-12)  # every node is in the free space
    assert segment_clearance(P, np.roll(P, -1, axis=0), [o]).min() >= c - 1e-9  # and every hull edge
    r = o.radius if isinstance(o, Circle) else 0.0
    assert np.all(signed_distance(P, [o])[:, 0] <= (r + c) / np.cos(MAX_TURN / 2) - r + 1e-9)  # tight
    # the rounded inflated boundary {sd = c} lies inside the polygon
    rng = np.random.default_rng(k)
    x = rng.uniform(-3, 4, size=(20000, 2))
    inside_round = signed_distance(x, [o])[:, 0] < c
    nrm = np.stack([d[:, 1], -d[:, 0]], axis=1)
    inside_poly = np.all(np.einsum("ej,mej->me", nrm, x[:, None] - P[None]) <= 1e-12, axis=1)
    assert np.all(inside_poly[inside_round])


def test_segment_clearance_matches_brute_force():
    rng = np.random.default_rng(2)
    E, samples = 100, 1001
    p0 = rng.uniform(-3, 4, size=(E, 2))
    p1 = rng.uniform(-3, 4, size=(E, 2))
    p1[:20] = p0[:20]  # points
    s = np.linspace(0, 1, samples)
    step = np.linalg.norm(p1 - p0, axis=1) / (samples - 1)
    for o in SHAPES:
        exact = segment_clearance(p0, p1, [o])
        path = p0[:, None] + s[None, :, None] * (p1 - p0)[:, None]
        brute = np.maximum(signed_distance(path.reshape(-1, 2), [o])[:, 0].reshape(E, -1), 0).min(axis=1)
        assert np.all(exact <= brute + 1e-12)  # never more than any sampled point's distance
        assert np.all(brute - exact <= 0.5 * step + 1e-12)  # and within half a sample step of the sampled min
        assert np.any(exact == 0) and np.any(exact > 0.5)
        need = np.full(E, 0.3)
        np.testing.assert_array_equal(segments_clear(p0, p1, [o], need), exact >= 0.3)
    assert np.all(np.isinf(segment_clearance(p0, p1, [])))


def test_straight_when_clear_and_around_a_single_pillar_near_optimal():
    pillar = Circle((0, 0), 1.0)
    assert plan_routes([[-5, 3]], [[5, 3]], 0.3, [pillar])[0].shape == (0, 2)
    c = 0.3
    w = plan_routes([[-5, 0]], [[5, 0]], c, [pillar])[0]
    assert len(w) >= 2
    pts = route_points([-5, 0], w, [5, 0])
    assert polyline_clearance(pts, [pillar]) >= c - 1e-9
    # the true shortest path: two tangents and the arc between them, about a disc of radius 1.3
    r, d = 1.0 + c, 5.0
    tangent = np.sqrt(d * d - r * r)
    arc = r * (np.pi - 2 * np.arccos(r / d))
    best = 2 * tangent + arc
    assert best - 1e-9 <= path_length([-5, 0], w, [5, 0]) <= best * 1.01


def door_walls(gap, x0=0.0, half=6.0, thick=0.3):
    side = half - gap / 2
    return [Box((x0 - gap / 2 - side / 2, 0), (side, thick), name="left"),
            Box((x0 + gap / 2 + side / 2, 0), (side, thick), name="right")]


def test_doorway_routes_go_through_the_door():
    walls = door_walls(1.2)  # three 0.4 m robot diameters
    bounds = ((-6, -5), (6, 5))
    c = 0.33  # 0.2 m body + 0.1 m lookahead + 0.03 m margin
    starts = np.array([[-4, -3], [-2, -3], [0, -3], [2, -3], [4, -3], [3.5, -1.5]])
    goals = starts * np.array([-1, -1])  # swap sides through the door
    routes = plan_routes(starts, goals, c, walls, bounds=bounds)
    for s, w, g in zip(starts, routes, goals):
        pts = route_points(s, w, g)
        assert polyline_clearance(pts, walls) >= c - 1e-9
        crossing = np.flatnonzero(np.sign(pts[:-1, 1]) != np.sign(pts[1:, 1]))
        assert len(crossing) == 1  # crosses the wall line once ...
        a, b = pts[crossing[0]], pts[crossing[0] + 1]
        x_at_wall = a[0] + (b[0] - a[0]) * (0 - a[1]) / (b[1] - a[1])
        assert abs(x_at_wall) <= 0.6 - c + 1e-9  # ... through the door, clear of both jambs
        assert np.all((pts >= np.array(bounds[0])) & (pts <= np.array(bounds[1])))


def test_door_too_narrow_is_a_clear_error():
    walls = door_walls(0.6)
    with pytest.raises(SceneError) as e:
        plan_routes([[-2, -3], [0, -3]], [[2, 3], [0, 3]], 0.33, walls, bounds=((-6, -5), (6, 5)), source="door.toml",
                    keys=["agents[0].route", "agents[1].route"])
    msg = str(e.value)
    assert msg.startswith("door.toml: agents[0].route: no route from (-2, -3) to (2, 3) keeps 0.33 m")
    assert "widen the gap" in msg and "\n" not in msg
    # without the workspace bound the robots go round the ends of the wall
    w = plan_routes([[-2, -3]], [[2, 3]], 0.33, walls)[0]
    assert np.max(np.abs(w[:, 0])) > 6.0


def test_corridor_with_a_bend():
    # an L-shaped corridor 1.0 m wide: in along +x at y in [0, 1], then up along +y at x in [5, 6]
    walls = [Box((2.5, -0.15), (5.3, 0.3)), Box((2.0, 1.15), (4.3, 0.3)), Box((6.15, 3.0), (0.3, 6.3)),
             Box((3.85, 4.15), (0.3, 6.3)), Box((-0.15, 0.5), (0.3, 1.6))]
    c = 0.3
    start, goal = np.array([0.5, 0.5]), np.array([5.5, 6.5])
    assert point_clear(np.stack([start, goal]), c, walls).all()
    w = plan_routes([start], [goal], c, walls, bounds=((-1, -1), (7, 8)))[0]
    pts = route_points(start, w, goal)
    assert polyline_clearance(pts, walls) >= c - 1e-9
    assert 1 <= len(w) <= 4  # round the inner corner
    assert path_length(start, w, goal) < 1.05 * (np.linalg.norm([4.0 + 0.5, 0.0]) + 6.5)


def test_pillar_field_routes_are_clear_and_short():
    rng = np.random.default_rng(11)
    pillars = []
    while len(pillars) < 20:
        c = rng.uniform(-6, 6, 2)
        if all(np.linalg.norm(c - np.asarray(p.center)) > 1.6 for p in pillars):
            pillars.append(Circle(tuple(c), 0.35))
    starts = np.c_[np.full(6, -9.0), np.linspace(-6, 6, 6)]
    goals = np.c_[np.full(6, 9.0), np.linspace(6, -6, 6)]
    c = 0.33
    routes = plan_routes(starts, goals, c, pillars)
    for s, w, g in zip(starts, routes, goals):
        pts = route_points(s, w, g)
        assert polyline_clearance(pts, pillars) >= c - 1e-9
        assert path_length(s, w, g) < 1.15 * np.linalg.norm(g - s)
    again = plan_routes(starts, goals, c, pillars)
    assert all(np.array_equal(a, b) for a, b in zip(routes, again))


def test_mixed_clearances_use_their_own_graph():
    walls = door_walls(1.0)
    routes = plan_routes([[-1, -3], [-1, -3]], [[1, 3], [1, 3]], [0.2, 0.45], walls, bounds=((-6, -5), (6, 5)))
    for c, w in zip([0.2, 0.45], routes):
        clearance = polyline_clearance(route_points([-1, -3], w, [1, 3]), walls)
        assert c - 1e-9 <= clearance
    assert polyline_clearance(route_points([-1, -3], routes[0], [1, 3]), walls) < 0.45  # the small robot cuts closer
    with pytest.raises(SceneError, match=r"agents\[1\]\.route: no route"):
        plan_routes([[-1, -3], [-1, -3]], [[1, 3], [1, 3]], [0.2, 0.55], walls, bounds=((-6, -5), (6, 5)))


def test_start_near_a_wall_can_leave_it_and_start_inside_is_an_error():
    wall = Box((0, 0), (4, 0.4), name="wall")
    w = plan_routes([[0, 0.35]], [[0, -3]], 0.33, [wall])[0]  # 0.15 m from the wall, inside the clearance
    assert len(w) >= 1
    with pytest.raises(SceneError, match=r"^s.toml: agents\[0\]\.route: the start \(0, 0.1\) is inside obstacle 'wall'"):
        plan_routes([[0, 0.1]], [[0, -3]], 0.33, [wall], source="s.toml")
    with pytest.raises(SceneError, match=r"the goal \(0, 0\) is inside obstacle obstacles\[0\]"):
        plan_routes([[0, 3]], [[0, 0]], 0.33, [Circle((0, 0), 1)])


def test_enclosed_goal_has_no_route():
    ring = [Box((0, 2), (4.4, 0.4)), Box((0, -2), (4.4, 0.4)), Box((2, 0), (0.4, 4.4)), Box((-2, 0), (0.4, 4.4))]
    with pytest.raises(SceneError, match="no route"):
        plan_routes([[5, 5]], [[0, 0]], 0.3, ring)
    graph = RouteGraph.build(ring, 0.3)
    assert graph.route([5, 5], [0, 0]) is None
    assert graph.route([5, 5], [-5, 5]).shape == (0, 2)
    assert RouteGraph.build([], 0.3).route([0, 0], [1, 1]).shape == (0, 2)
    assert len(outline(ring[0])) == 5


def test_shortcut_collapses_corner_nodes_and_keeps_its_clearance():
    shelves = [Box((x, y), (5.0, 1.0)) for x in (-3.5, 3.5) for y in (-3.0, 0.0, 3.0)]
    s, g = np.array([-7.0, -4.25]), np.array([7.0, 4.25])
    bounds = ((-8, -5), (8, 5))
    full = plan_routes([s], [g], 0.43, shelves, bounds=bounds)[0]
    short = plan_routes([s], [g], 0.43, shelves, bounds=bounds, min_clearances=0.38)[0]
    assert 0 < len(short) < len(full)
    assert polyline_clearance(route_points(s, short, g), shelves) >= 0.38 - 1e-9
    assert path_length(s, short, g) <= path_length(s, full, g) + 1e-9  # skipping corners never lengthens
    pts = route_points(s, full, g)
    np.testing.assert_array_equal(shortcut(pts, shelves, 0.43)[[0, -1]], pts[[0, -1]])


def test_waypoints_switch_only_when_the_next_target_is_in_sight():
    shelf = Box((0.0, 0.0), (4.0, 1.0), name="shelf")
    goal = np.array([[-1.0, -1.5]])  # behind the shelf's west end, seen from its north side only past the corner
    wps = [np.array([[-2.45, 0.95], [-2.45, -1.5]])]
    near_corner = np.array([[-2.1, 0.9]])  # 0.35 m from waypoint 0, but waypoint 1 is behind the corner
    idx = advance_waypoints(near_corner, wps, np.array([0]), goal, 0.4, 0.33, [shelf])
    assert idx.tolist() == [0]
    past = np.array([[-2.45, 0.6]])  # round the corner: waypoint 1 is in sight
    assert advance_waypoints(past, wps, np.array([0]), goal, 0.4, 0.33, [shelf]).tolist() == [1]
    np.testing.assert_array_equal(current_targets(wps, np.array([1]), goal), [[-2.45, -1.5]])
    # several at once, and the goal once every waypoint is passed
    at_last = np.array([[-2.45, -1.4]])
    assert advance_waypoints(at_last, wps, np.array([1]), goal, 0.4, 0.33, [shelf]).tolist() == [2]
    np.testing.assert_array_equal(current_targets(wps, np.array([2]), goal), goal)
    chain = [np.array([[0.0, 3.0], [0.1, 3.0], [0.2, 3.0]])]
    assert advance_waypoints(np.array([[0.0, 3.0]]), chain, np.array([0]), np.array([[5.0, 3.0]]), 0.4, 0.3,
                             [shelf]).tolist() == [3]
