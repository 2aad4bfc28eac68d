"""Obstacle shapes: exact signed distance, closest point and normal (against brute force and finite
differences), clearance helpers, and every bad [[obstacles]] spec as a one-line SceneError."""

import math
import tomllib
from pathlib import Path

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest
from scipy.spatial import cKDTree

from ftcbf_mj.engines import IdealEngine, MujocoEngine, make_engine
from ftcbf_mj.engines.mujoco_engine import OBSTACLE_HEIGHT, MujocoFleet
from ftcbf_mj.errors import SceneError
from ftcbf_mj.obstacle_toml import obstacles_from_toml
from ftcbf_mj.obstacles import (
    Box,
    Circle,
    ObstacleSet,
    Polygon,
    body_clearance,
    candidate_pairs,
    convex_ccw,
    label,
    nearest_clearance,
    outline,
    overlaps,
    point_clear,
    proximity,
    proximity_pairs,
    signed_distance,
)
from ftcbf_mj.robots import DIFFDRIVE, HOLONOMIC, default_params
from ftcbf_mj.routing import segment_clearance

SHAPES = [
    Circle((0.3, -0.2), 0.7),
    Box((1.0, 2.0), (3.0, 0.4), 0.0),
    Box((-1.0, 0.5), (1.2, 0.6), 0.7),
    Polygon([[0, 0], [2, 0], [1, 1.5]]),  # counter-clockwise
    Polygon([[0, 0], [0.4, 2.0], [3.0, 0.1]]),  # clockwise, acute corner at (0, 0)
    Polygon([[math.cos(t), 0.6 * math.sin(t)] for t in np.linspace(0, 2 * np.pi, 9)[:-1]]),  # octagon
]


SPACING = 2e-4  # m between brute-force boundary samples


def dense_boundary(o, spacing=SPACING):
    """Boundary samples at most ``spacing`` apart (brute force)."""
    if isinstance(o, Circle):
        return outline(o, segments=int(2 * np.pi * o.radius / spacing) + 1)[:-1]
    line = outline(o)
    pts = []
    for a, b in zip(line[:-1], line[1:]):
        n = max(2, int(np.linalg.norm(b - a) / spacing) + 1)
        pts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    return np.concatenate(pts)


def inside_brute(o, x):
    if isinstance(o, Circle):
        return np.linalg.norm(x - np.asarray(o.center), axis=1) < o.radius
    c = o.corners()
    d = np.roll(c, -1, axis=0) - c
    cross = d[None, :, 0] * (x[:, None, 1] - c[None, :, 1]) - d[None, :, 1] * (x[:, None, 0] - c[None, :, 0])
    return np.all(cross > 0, axis=1)


def test_shapes_are_normalised():
    p = Polygon([[0, 0], [1, 1.5], [2, 0]])  # clockwise in, counter-clockwise stored
    assert p.points == ((2.0, 0.0), (1.0, 1.5), (0.0, 0.0))
    assert Polygon(p.points).points == p.points
    b = Box([0, 0], [2, 1], math.pi / 2)
    np.testing.assert_allclose(np.sort(b.corners()[:, 0]), [-0.5, -0.5, 0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(np.sort(b.corners()[:, 1]), [-1, -1, 1, 1], atol=1e-12)
    assert isinstance(Circle((0, 0), 1).center, tuple)
    for o in SHAPES:
        line = outline(o)
        np.testing.assert_array_equal(line[0], line[-1])
    assert label([Circle((0, 0), 1, name="pillar"), Circle((3, 0), 1)], 0) == "'pillar'"
    assert label([Circle((0, 0), 1, name="pillar"), Circle((3, 0), 1)], 1) == "obstacles[1]"


@pytest.mark.parametrize("k", range(len(SHAPES)))
def test_closest_point_and_distance_match_brute_force(k):
    o = SHAPES[k]
    rng = np.random.default_rng(k)
    lo = np.min(outline(o), axis=0) - 1.0
    hi = np.max(outline(o), axis=0) + 1.0
    x = rng.uniform(lo, hi, size=(400, 2))
    q = proximity(x, [o])
    d, p, n = q.distance[:, 0], q.closest[:, 0], q.normal[:, 0]
    samples = dense_boundary(o)
    tree = cKDTree(samples)
    brute, nearest = tree.query(x)
    np.testing.assert_allclose(np.abs(d), brute, atol=SPACING)  # the sampled min is within one spacing
    assert np.all(brute >= np.abs(d) - 1e-12)  # no boundary sample is nearer than p*
    np.testing.assert_allclose(p, samples[nearest], atol=2 * SPACING)  # and p* is where the brute min is
    np.testing.assert_allclose(np.linalg.norm(x - p, axis=1), np.abs(d), atol=1e-12)
    assert tree.query(p)[0].max() < SPACING  # p* lies on the boundary
    np.testing.assert_array_equal(d < 0, inside_brute(o, x))
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    out = d > 1e-9
    np.testing.assert_allclose(n[out], (x[out] - p[out]) / d[out, None], atol=1e-12)  # n points from p* to x
    # the supporting half-plane: no boundary sample is on the far side of the line through p* with normal n
    coarse = samples[::20]
    side = np.einsum("mj,msj->ms", n[out], coarse[None] - p[out][:, None])
    assert side.max() < 1e-9


@pytest.mark.parametrize("k", range(len(SHAPES)))
def test_normal_is_the_gradient_of_signed_distance(k):
    o = SHAPES[k]
    rng = np.random.default_rng(10 + k)
    lo = np.min(outline(o), axis=0) - 1.0
    hi = np.max(outline(o), axis=0) + 1.0
    x = rng.uniform(lo, hi, size=(600, 2))
    eps = 1e-6
    q = proximity(x, [o])
    fd = np.stack([(signed_distance(x + eps * e, [o])[:, 0] - signed_distance(x - eps * e, [o])[:, 0]) / (2 * eps)
                   for e in np.eye(2)], axis=1)
    # away from the ridges (inside: points equidistant from two edges), sd is differentiable with gradient n
    smooth = q.distance[:, 0] > 1e-4
    if not isinstance(o, Circle):
        corners = o.corners()
        edges = np.roll(corners, -1, axis=0) - corners
        nrm = np.stack([edges[:, 1], -edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]
        lines = np.einsum("ej,mej->me", nrm, x[:, None, :] - corners[None])  # signed line distances
        top2 = np.sort(lines, axis=1)[:, -2:]
        smooth |= (q.distance[:, 0] < -1e-4) & (top2[:, 1] - top2[:, 0] > 1e-4)
    else:
        smooth |= q.distance[:, 0] < -1e-4
    assert smooth.sum() > 300
    np.testing.assert_allclose(fd[smooth], q.normal[smooth, 0], atol=1e-6)


def test_signed_distance_is_convex_along_lines():
    """sd(y) >= sd(x) + n(x).(y - x) everywhere: the inequality the obstacle rows rest on."""
    rng = np.random.default_rng(3)
    for o in SHAPES:
        x = rng.uniform(-3, 4, size=(500, 2))
        y = rng.uniform(-3, 4, size=(500, 2))
        qx = proximity(x, [o])
        sy = signed_distance(y, [o])[:, 0]
        assert np.all(sy >= qx.distance[:, 0] + np.sum(qx.normal[:, 0] * (y - x), axis=1) - 1e-12)


def test_pairs_candidates_and_packed_set_agree():
    S = ObstacleSet.of(SHAPES)
    assert ObstacleSet.of(S) is S and len(S) == len(SHAPES)
    rng = np.random.default_rng(4)
    x = rng.uniform(-3, 4, size=(50, 2))
    full = proximity(x, S)
    i, k = np.divmod(np.arange(50 * len(S)), len(S))
    pq = proximity_pairs(x[i], k, S)
    np.testing.assert_array_equal(pq.distance, full.distance.reshape(-1))
    ci, ck = candidate_pairs(x, 0.5, S)
    hit = set(zip(ci.tolist(), ck.tolist()))
    want = set(zip(*np.nonzero(full.distance <= 0.5)))
    assert want <= hit  # bounding discs: a superset
    empty = proximity(x, [])
    assert empty.distance.shape == (50, 0)


def test_clearance_helpers():
    obs = [Circle((0, 0), 1.0, name="pillar"), Box((5, 0), (2, 2))]
    centres = np.array([[[1.5, 0.0], [3.7, 0.0]], [[0.0, 1.1], [8.0, 8.0]]])  # (S=2, N=2, 2)
    radii = np.array([0.2, 0.4])
    cl = body_clearance(centres, radii, obs)
    assert cl.shape == (2, 2, 2)
    np.testing.assert_allclose(cl[0, 0], [0.3, 2.3])
    np.testing.assert_allclose(cl[0, 1, 1], 0.3 - 0.4)
    m, k = nearest_clearance(centres, radii, obs)
    assert m.shape == (2, 2) and k.tolist() == [[0, 1], [0, 1]]
    np.testing.assert_allclose(m[1, 0], -0.1)
    assert overlaps(centres[0], radii, obs).tolist() == [[1, 1]]
    assert overlaps(centres[1], radii, obs).tolist() == [[0, 0]]
    assert point_clear(centres[0], radii, obs).tolist() == [True, False]
    assert point_clear(centres[0], 0.0, []).tolist() == [True, True]
    m0, k0 = nearest_clearance(centres, radii, [])
    assert np.all(np.isinf(m0)) and np.all(k0 == -1)


def test_obstacles_from_toml_reads_the_documented_format():
    items = [
        {"name": "pillar", "circle": {"center": [0.0, 0.0], "radius": 1.0}},
        {"name": "wall", "box": {"center": [0.0, 5.0], "size": [10.0, 0.4], "angle": 0.0}},
        {"box": {"center": [3, 3], "size": [1, 2]}},
        {"polygon": {"points": [[0, 0], [2, 0], [1, 1.5]]}},
    ]
    obs = obstacles_from_toml(items, "s.toml")
    assert [type(o).__name__ for o in obs] == ["Circle", "Box", "Box", "Polygon"]
    assert obs[0].name == "pillar" and obs[2].angle == 0.0 and obs[3].name is None
    assert obstacles_from_toml(None, "s.toml") == () and obstacles_from_toml([], "s.toml") == ()


BAD = [
    ({"circle": {"center": [0, 0], "radius": 0.0}}, "obstacles[1].circle.radius", "> 0"),
    ({"circle": {"center": [0, 0], "radius": -1}}, "obstacles[1].circle.radius", "> 0"),
    ({"circle": {"center": [0, float("nan")], "radius": 1}}, "obstacles[1].circle.center", "finite"),
    ({"circle": {"center": [0, 0], "radius": float("inf")}}, "obstacles[1].circle.radius", "finite"),
    ({"circle": {"center": [0, 0, 0], "radius": 1}}, "obstacles[1].circle.center", "2 numbers"),
    ({"circle": {"center": ["a", 0], "radius": 1}}, "obstacles[1].circle.center", "2 numbers"),
    ({"circle": {"center": [0, 0], "radius": True}}, "obstacles[1].circle.radius", "a number"),
    ({"circle": {"center": [0, 0]}}, "obstacles[1].circle.radius", "missing"),
    ({"circle": {"centre": [0, 0], "radius": 1}}, "obstacles[1].circle.centre", "did you mean 'center'"),
    ({"circle": [0, 0, 1]}, "obstacles[1].circle", "must be a table"),
    ({"box": {"center": [0, 0], "size": [1, 0]}}, "obstacles[1].box.size", "> 0"),
    ({"box": {"center": [0, 0], "size": [-1, 2]}}, "obstacles[1].box.size", "> 0"),
    ({"box": {"center": [0, 0], "size": [1, 2], "angle": float("nan")}}, "obstacles[1].box.angle", "finite"),
    ({"box": {"center": [0, 0], "size": [1, 2], "angel": 0.1}}, "obstacles[1].box.angel", "did you mean 'angle'"),
    ({"box": {"size": [1, 2]}}, "obstacles[1].box.center", "missing"),
    ({"box": {"center": [1e9, 0], "size": [1, 2]}}, "obstacles[1].box.center", "within"),
    ({"polygon": {"points": [[0, 0], [1, 0]]}}, "obstacles[1].polygon.points", "at least 3"),
    ({"polygon": {"points": [[0, 0], [1, 0], [2, 0]]}}, "obstacles[1].polygon.points", "collinear"),
    ({"polygon": {"points": [[0, 0], [1, 0], [2, 0], [1, 1]]}}, "obstacles[1].polygon.points", "collinear"),
    ({"polygon": {"points": [[0, 0], [1, 0], [1, 0], [0, 1]]}}, "obstacles[1].polygon.points", "same corner"),
    ({"polygon": {"points": [[0, 0], [2, 0], [1, 0.3], [1, 2]]}}, "obstacles[1].polygon.points", "not convex"),
    ({"polygon": {"points": [[0, 0], [2, 0], [0.5, 1], [1, -0.5], [1.5, 1]]}}, "obstacles[1].polygon.points",
     "crosses itself"),
    ({"polygon": {"points": [[0, 0], [1, 0], [0, float("inf")]]}}, "obstacles[1].polygon.points[2]", "finite"),
    ({"polygon": {"points": [[0, 0], [1, 0], 3]}}, "obstacles[1].polygon.points[2]", "2 numbers"),
    ({"polygon": {"points": "square"}}, "obstacles[1].polygon.points", "array"),
    ({"polygon": {"pts": [[0, 0], [1, 0], [0, 1]]}}, "obstacles[1].polygon.pts", "known here: points"),
    ({"name": "x"}, "obstacles[1]", "exactly one shape"),
    ({"circle": {"center": [0, 0], "radius": 1}, "box": {"center": [0, 0], "size": [1, 1]}}, "obstacles[1]",
     "circle and box"),
    ({"cirle": {"center": [0, 0], "radius": 1}}, "obstacles[1].cirle", "did you mean 'circle'"),
    ({"name": "", "circle": {"center": [0, 0], "radius": 1}}, "obstacles[1].name", "non-empty string"),
    ({"name": 3, "circle": {"center": [0, 0], "radius": 1}}, "obstacles[1].name", "non-empty string"),
    ({"name": "pillar", "circle": {"center": [5, 0], "radius": 1}}, "obstacles[1].name", "already the name"),
    ("circle", "obstacles[1]", "must be a table"),
]


@pytest.mark.parametrize("item,key,fragment", BAD)
def test_every_bad_spec_names_its_key(item, key, fragment):
    items = [{"name": "pillar", "circle": {"center": [0, 0], "radius": 1}}, item]
    with pytest.raises(SceneError) as e:
        obstacles_from_toml(items, "s.toml")
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"s.toml: {key}: "), msg
    assert e.value.key == key and e.value.source == "s.toml"
    assert fragment in msg, msg


def test_obstacles_must_be_an_array_of_tables():
    with pytest.raises(SceneError, match=r"^s.toml: obstacles: must be an array of tables"):
        obstacles_from_toml({"circle": {}}, "s.toml")


def test_api_constructors_validate_too():
    with pytest.raises(SceneError, match="circle.radius"):
        Circle((0, 0), 0)
    with pytest.raises(SceneError, match="box.size"):
        Box((0, 0), (1, 0))
    with pytest.raises(SceneError, match="polygon.points: is not convex"):
        Polygon([[0, 0], [2, 0], [1, 0.3], [1, 2]])
    with pytest.raises(SceneError, match="collinear"):
        convex_ccw([[0, 0], [1, 1], [2, 2]])


# --------------------------------------------------------------------------- engines

WALLS = [Box((2.0, 0.0), (0.4, 6.0), 0.0, name="wall"), Circle((0.0, 3.0), 0.5, name="pillar"),
         Polygon([[-3.0, -1.0], [-2.0, -1.2], [-2.2, 0.5], [-3.5, 0.3]], name="rock")]


def test_mujoco_obstacles_are_static_geoms_matching_the_analytic_clearance():
    hol, dd = default_params(HOLONOMIC), default_params(DIFFDRIVE)
    starts = np.array([[1.2, 0.3, 0.0], [0.4, 2.0, 0.3], [-1.5, -0.2, 1.0], [-3.0, -1.9, 0.0]])
    f = MujocoFleet([hol, dd, hol, dd], starts, obstacles=WALLS)
    m, d = f.model, f.data
    mat = m.material("obstacle").id
    for k, g in enumerate(f.obstacle_geom):
        geom = m.geom(f"obstacle_{k}")
        assert geom.id == g and m.geom_bodyid[g] == 0 and m.geom_matid[g] == mat
        assert m.geom_contype[g] == 2 and m.geom_conaffinity[g] == 2  # chassis bits only
    assert m.geom_type[f.obstacle_geom].tolist() == [int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CYLINDER),
                                                     int(mujoco.mjtGeom.mjGEOM_MESH)]
    mujoco.mj_forward(m, d)
    cl = body_clearance(f.centres(), f.radii, WALLS)
    for i in range(4):
        for k in range(3):
            dist = mujoco.mj_geomDistance(m, d, int(f.chassis_geom[i]), int(f.obstacle_geom[k]), 10.0, None)
            assert dist == pytest.approx(cl[i, k], abs=1e-6)
    aabb_top = m.geom_pos[f.obstacle_geom[0], 2] + m.geom_size[f.obstacle_geom[0], 2]
    assert aabb_top == pytest.approx(OBSTACLE_HEIGHT)


def test_mujoco_without_obstacles_adds_nothing():
    hol = default_params(HOLONOMIC)
    plain = MujocoFleet([hol], np.zeros((1, 3)))
    walled = MujocoFleet([hol], np.zeros((1, 3)), obstacles=WALLS)
    assert walled.model.ngeom == plain.model.ngeom + 3 and len(plain.obstacle_geom) == 0
    assert plain.step(2).obstacle_contacts.shape == (0, 3)


@pytest.mark.parametrize("kind,obstacle", [("holonomic", 0), ("diffdrive", 0), ("holonomic", 1), ("diffdrive", 2)])
def test_robot_driven_into_an_obstacle_makes_a_reported_contact_on_mujoco(kind, obstacle):
    robot = default_params(kind)
    target = {0: np.array([1.8, 0.0]), 1: np.array([0.0, 2.5]), 2: np.array([-2.6, -0.3])}[obstacle]
    start = target + {0: np.array([-1.0, 0.0]), 1: np.array([0.0, -1.2]), 2: np.array([1.2, 0.3])}[obstacle]
    d = target - start
    yaw = float(np.arctan2(d[1], d[0]))
    eng = MujocoEngine([robot], np.array([[start[0], start[1], yaw]]), 0.01, 0.002, obstacles=WALLS)
    contacts, clearance = [], []
    for _ in range(150):
        eng.apply((1.0 * d / np.linalg.norm(d))[None])  # 1 m/s straight at it
        log = eng.advance()
        contacts.append(log.obstacle_contacts)
        clearance.append(nearest_clearance(log.centres, robot.radius, WALLS)[0][:, 0])
    hits = np.concatenate(contacts)
    assert len(hits) > 0, "no contact reported"
    assert set(hits[:, 1].tolist()) == {0} and set(hits[:, 2].tolist()) == {obstacle}
    assert np.all((hits[:, 0] >= 0) & (hits[:, 0] < eng.n_substeps))
    cl = np.concatenate(clearance)
    assert cl.min() < 1e-3  # the body met the surface ...
    assert cl.min() > -0.05  # ... and the obstacle stopped it (no tunnelling)
    first = next(k for k, c in enumerate(contacts) if len(c))
    assert cl[first * eng.n_substeps: (first + 1) * eng.n_substeps].min() < 2e-3  # reported when touching


def test_ideal_engine_reports_an_overlap():
    hol = default_params(HOLONOMIC)
    eng = IdealEngine([hol, hol], np.array([[0.5, 0.0, 0.0], [-5.0, 5.0, 0.0]]), 0.01, obstacles=WALLS)
    seen = []
    for _ in range(150):  # through the wall at 1 m/s: kinematic bodies do not stop
        eng.apply(np.array([[1.0, 0.0], [0.0, 0.0]]))
        log = eng.advance()
        seen.append(log.obstacle_contacts)
        cl = body_clearance(log.centres[-1], 0.2, WALLS)
        assert (len(log.obstacle_contacts) > 0) == bool(np.any(cl < 0))
    hits = np.concatenate(seen)
    assert len(hits) > 0 and set(map(tuple, hits[:, 1:].tolist())) == {(0, 0)}
    assert np.all(hits[:, 0] == 0)
    plain = IdealEngine([hol], np.zeros((1, 3)), 0.01)
    assert plain.advance().obstacle_contacts.shape == (0, 3)


def test_make_engine_passes_obstacles():
    agent = SimpleNamespace(robot=default_params(HOLONOMIC), start=(0.0, 0.0, 0.0))
    scene = SimpleNamespace(agents=[agent], control_dt=0.01, physics_dt=0.002, arena=(-5.0, 5.0, -5.0, 5.0))
    assert len(make_engine("ideal", scene, obstacles=WALLS).obstacles) == 3
    assert len(make_engine("ideal", scene).obstacles) == 0


# --------------------------------------------------------------------------- draft scenes

DRAFTS = [Path(__file__).resolve().parents[1] / "scenes" / f"{n}.toml" for n in ("corridor", "doorway", "pillars", "warehouse")]


@pytest.mark.parametrize("path", DRAFTS, ids=[p.stem for p in DRAFTS])
def test_draft_scene_obstacles_parse_and_every_route_is_clear(path):
    data = tomllib.loads(path.read_text())
    obs = obstacles_from_toml(data["obstacles"], path.name)
    assert len(obs) >= 2
    margin = data["controller"]["tracking_margin"]
    for i, a in enumerate(data["agents"]):
        p = default_params(a["robot"])
        R = p.radius + p.lookahead + margin  # the obstacle rows' inflation
        pts = np.array([a["start"][:2], *a["waypoints"], a["goal"]], dtype=float)
        assert point_clear(pts, R, obs).all(), f"agent {i}"
        assert segment_clearance(pts[:-1], pts[1:], obs).min() >= R, f"agent {i}"
    assert {p.stem for p in DRAFTS} == {"doorway", "corridor", "warehouse", "pillars"}
