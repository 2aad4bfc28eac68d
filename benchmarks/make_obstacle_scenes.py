"""Write the four shipped obstacle scenes of issue 15 (doorway, corridor, warehouse, pillars) to scenes/.

    python benchmarks/make_obstacle_scenes.py

Doorway and corridor waypoints are written by hand (lanes: right-hand traffic); warehouse and
pillars waypoints are what ``route = "auto"`` computes (ftcbf_mj.routing.plan_routes, clearance =
body radius + lookahead + tracking margin + ROUTE_MARGIN, shortcut down to half that margin),
rounded to the centimetre and checked
again after rounding.  Every start, goal and waypoint is checked clear of every obstacle by the
robot's inflation, and every leg of every route keeps that inflation from every obstacle.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ftcbf_mj.obstacles import Box, Circle, Obstacle, point_clear
from ftcbf_mj.robots import DIFFDRIVE, default_params
from ftcbf_mj.routing import ROUTE_MARGIN, path_length, plan_routes, segment_clearance

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "scenes"
TRACKING_MARGIN = 0.03  # m: the scenes' tracking_margin (pair rows and obstacle rows)

CONTROLLER = """[controller]
fixed_time = {T:.1f}
mu = 2.0
safety_distance = 0.5
sensing_radius = 3.0
measurement_error = 0.1
input_limit = 1.5
holonomic_accel_limit = 3.0
goal_radius = 0.1
tracking_margin = {margin}
neighbor_policy = "noncooperative"
solver = "batched"
"""


def inflation(kind: str) -> float:
    p = default_params(kind)
    return p.radius + p.lookahead + TRACKING_MARGIN


def fmt(v: float) -> str:
    return f"{v:.2f}" if abs(v - round(v, 2)) < 1e-9 else f"{v:.4f}"


def obstacle_toml(o: Obstacle) -> str:
    head = "[[obstacles]]\n" + (f'name = "{o.name}"\n' if o.name else "")
    if isinstance(o, Circle):
        return head + f"circle = {{ center = [{fmt(o.center[0])}, {fmt(o.center[1])}], radius = {fmt(o.radius)} }}\n"
    return head + (f"box = {{ center = [{fmt(o.center[0])}, {fmt(o.center[1])}], size = [{fmt(o.size[0])}, "
                   f"{fmt(o.size[1])}], angle = {fmt(o.angle)} }}\n")


def agent_toml(kind: str, start, yaw: float, goal, waypoints) -> str:
    wp = ", ".join(f"[{fmt(x)}, {fmt(y)}]" for x, y in waypoints)
    return (f'[[agents]]\nrobot = "{kind}"\nstart = [{fmt(start[0])}, {fmt(start[1])}, {yaw:.4f}]\n'
            f"goal = [{fmt(goal[0])}, {fmt(goal[1])}]\nwaypoints = [{wp}]\n")


def check(name: str, obstacles, agents, min_spacing: float) -> float:
    """Every point clear, every leg clear; starts and goals spaced.  Returns the longest route (m)."""
    longest = 0.0
    for i, (kind, s, g, w) in enumerate(agents):
        R = inflation(kind)
        pts = np.vstack([s, np.reshape(w, (-1, 2)), g])
        assert point_clear(pts, R, obstacles).all(), f"{name}: agent {i} has a point within {R} m of an obstacle"
        leg = segment_clearance(pts[:-1], pts[1:], obstacles).min()
        assert leg >= R, f"{name}: agent {i} route leg only {leg:.3f} m from an obstacle (needs {R})"
        longest = max(longest, path_length(s, np.reshape(w, (-1, 2)), g))
    for which in (1, 2):
        p = np.array([a[which] for a in agents])
        d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(len(p)) * 1e9
        assert d.min() >= min_spacing - 1e-9, f"{name}: two {'starts' if which == 1 else 'goals'} {d.min():.2f} m apart"
    return longest


def auto_waypoints(agents, obstacles, bounds):
    """plan_routes for every agent, rounded to 1 cm (and the rounding checked by ``check``)."""
    starts = np.array([a[1] for a in agents])
    goals = np.array([a[2] for a in agents])
    clear = np.array([inflation(a[0]) + ROUTE_MARGIN for a in agents])
    routes = plan_routes(starts, goals, clear, obstacles, bounds=bounds, min_clearances=clear - ROUTE_MARGIN / 2)
    return [(k, s, g, np.round(w, 2)) for (k, s, g, _), w in zip(agents, routes)]


def write(name: str, header: str, description: str, T: float, duration: float, seed: int, workspace, obstacles,
          agents) -> None:
    lo, hi = workspace
    parts = [header, f'name = "{name}"\ndescription = "{description}"\nduration = {duration:.1f}\nseed = {seed}\n'
             'control_dt = 0.01\nphysics_dt = 0.002\nengine = "mujoco"\n',
             CONTROLLER.format(T=T, margin=TRACKING_MARGIN),
             f"[workspace]\nbox = {{ lo = [{fmt(lo[0])}, {fmt(lo[1])}], hi = [{fmt(hi[0])}, {fmt(hi[1])}] }}\n"]
    parts += [obstacle_toml(o) for o in obstacles]
    for kind, s, g, w in agents:
        first = np.reshape(w, (-1, 2))[0] if len(w) else g
        yaw = math.atan2(first[1] - s[1], first[0] - s[0])
        parts.append(agent_toml(kind, s, yaw, g, np.reshape(w, (-1, 2))))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.toml").write_text("\n".join(parts))
    print(f"wrote {(OUT / f'{name}.toml').relative_to(ROOT)}")


def doorway() -> None:
    door, thick = 1.2, 0.3  # 3 robot diameters (0.4 m)
    ws = ((-7.0, -4.0), (7.0, 4.0))
    jamb = 4.2 - door / 2
    walls = [Box((0.0, door / 2 + jamb / 2), (thick, jamb), name="wall_north"),
             Box((0.0, -door / 2 - jamb / 2), (thick, jamb), name="wall_south")]
    lane = 0.33  # centres 0.27 m from each jamb (inflation 0.23 m), lanes 0.66 m apart (reach 0.63 m)
    ys = np.arange(6) - 2.5
    agents = []
    for y in ys:  # west group, eastbound in the southern lane, and its mirror image
        agents.append(("holonomic", np.array([-5.0, y]), np.array([5.0, y]), [[-1.0, -lane], [1.0, -lane]]))
    for y in ys:
        agents.append(("holonomic", np.array([5.0, y]), np.array([-5.0, y]), [[1.0, lane], [-1.0, lane]]))
    L = check("doorway", walls, agents, 1.0)
    T = 30.0
    header = f"""# Two groups of six holonomic robots swap sides through one door in a wall (issue 15).
# The door is {door:g} m wide (three 0.4 m robot diameters); the wall closes the workspace from
# side to side, so the door is the only way.  Waypoints give right-hand lanes {lane:g} m either side
# of the door's centre line: centres {door / 2 - lane:.2f} m from each jamb (obstacle inflation
# 0.2 m body + {TRACKING_MARGIN:g} m tracking margin = {inflation('holonomic'):.2f} m) and {2 * lane:.2f} m apart (pair reach
# d_s + eps + margin = 0.63 m), so two robots can just pass in the door.
# T: the longest route is {L:.1f} m, about 8 s at 1.5 m/s; six robots filing through one lane
# about 0.7 m apart at about 1 m/s add about 5 s, and waiting for the other lane more: T = {T:g} s.
"""
    write("doorway", header, "12 holonomic robots swap sides through a 1.2 m door", T, T + 5, 21, ws, walls,
          agents)


def corridor() -> None:
    width, length = 1.8, 12.0
    ws = ((-11.0, -5.0), (11.0, 5.0))
    blocks = [Box((0.0, width / 2 + 2.3), (length, 4.6), name="block_north"),
              Box((0.0, -width / 2 - 2.3), (length, 4.6), name="block_south")]
    lane = 0.45  # inflation 0.33 m to the wall leaves 0.12 m; lanes 0.9 m apart > reach 0.83 m
    ys = [-3.0, -1.5, 1.5, 3.0]
    ex, mouth = length / 2 + 1.5, length / 2 - 1.0  # line up in the lane before the mouth, keep it inside
    agents = []
    for y in ys:
        agents.append(("diffdrive", np.array([-9.0, y]), np.array([9.0, y]),
                       [[-ex, -lane], [-mouth, -lane], [mouth, -lane], [ex, -lane]]))
    for y in ys:
        agents.append(("diffdrive", np.array([9.0, y]), np.array([-9.0, y]),
                       [[ex, lane], [mouth, lane], [-mouth, lane], [-ex, lane]]))
    L = check("corridor", blocks, agents, 1.2)
    T = 40.0
    header = f"""# Eight differential-drive robots pass each other in a corridor, four each way (issue 15).
# The corridor is {width:g} m wide and {length:g} m long, cut through a block that fills the
# workspace from side to side.  It fits two abreast: right-hand lanes {lane:g} m either side of
# its centre line keep each controlled point {width / 2 - lane:.2f} m from its wall (obstacle inflation
# 0.2 m body + 0.1 m lookahead + {TRACKING_MARGIN:g} m tracking margin = {inflation(DIFFDRIVE):.2f} m) and the two lanes {2 * lane:.1f} m
# apart (pair reach d_s + eps + 2 lookaheads + margin = 0.83 m).
# T: the longest route is {L:.1f} m, about 14 s at the robots' 1.59 m/s speed cap; four robots in
# a lane add a few seconds, and the turns in and out more: T = {T:g} s.  (A larger T would make
# the far-goal robots cruise slower: the CLF's cruise speed is about 63 / T m/s here.)
"""
    write("corridor", header, "8 differential-drive robots pass each other in a 1.8 m corridor", T, T + 5, 22, ws,
          blocks, agents)


def warehouse() -> None:
    ws = ((-9.0, -5.0), (9.0, 5.0))
    shelves = []
    for r, y in enumerate((-3.0, 0.0, 3.0)):  # each row: three shelves, two 2.0 m cross aisles
        for side, x, w in (("west", -5.25, 3.5), ("mid", 0.0, 3.0), ("east", 5.25, 3.5)):
            shelves.append(Box((x, y), (w, 1.0), name=f"shelf_{r}_{side}"))
    pts = []
    for k, (y, d) in enumerate(((-4.25, 1), (-1.5, -1), (1.5, 1), (4.25, -1))):  # one runner per aisle
        pts.append((("diffdrive", "holonomic")[k % 2], (-8.0 * d, y), (8.0 * d, y)))
    for k, (x, y0, y1) in enumerate(((-2.5, -4.25, 1.5), (-2.5, -1.5, 4.25), (2.5, 4.25, -1.5), (2.5, 1.5, -4.25))):
        pts.append((("holonomic", "diffdrive")[k % 2], (x, y0), (x, y1)))  # along the cross aisles
    for k, (x, y) in enumerate(((-5.25, -1.5), (5.25, -1.5), (-5.25, 1.5), (5.25, 1.5))):  # across a row
        pts.append((("diffdrive", "holonomic")[k % 2], (x, y), (-x, -y)))
    agents = auto_waypoints([(k, np.array(s), np.array(g), None) for k, s, g in pts], shelves, ws)
    L = check("warehouse", shelves, agents, 1.2)
    T = 35.0
    header = f"""# A mixed fleet crosses the aisles of a warehouse (issue 15): three rows of shelves (each
# three shelves 1.0 m deep between two 2.0 m cross aisles), 2.0 m aisles between the rows, 1.5 m
# aisles along the long walls and 2.0 m along the short ones.  Twelve robots (six differential
# drive, six holonomic): one runner along each aisle (alternating directions), two robots along
# each cross aisle (one direction per cross aisle), and four that cross the middle row to the
# opposite aisle on the other side.  Waypoints: route = "auto" (visibility graph, clearance =
# the robot's obstacle inflation + {ROUTE_MARGIN:g} m, shortcut to + {ROUTE_MARGIN / 2:g} m), written out.
# T: the longest route is {L:.1f} m, about {L / 1.5:.0f} s at 1.5 m/s; robots meet at every crossing of an
# aisle and a cross aisle: T = {T:g} s.
"""
    write("warehouse", header, "12 mixed robots cross the aisles between three rows of shelves", T, T + 5, 23,
          ws, shelves, agents)


def pillars() -> None:
    ws = ((-10.0, -10.0), (10.0, 10.0))
    rng = np.random.default_rng(15)
    field: list[Circle] = []
    while len(field) < 18:
        c = rng.uniform(-4.5, 4.5, 2)
        r = float(np.round(rng.uniform(0.25, 0.4), 2))
        gaps = [np.linalg.norm(c - np.asarray(p.center)) - r - p.radius for p in field]
        if min(gaps, default=np.inf) >= 1.3:  # two inflated robots fit between any two pillars
            field.append(Circle((float(np.round(c[0], 2)), float(np.round(c[1], 2))), r, name=f"pillar_{len(field)}"))
    kinds = ["diffdrive", "holonomic"]
    ys = np.linspace(-3.0, 3.0, 6)
    pts = [(kinds[k % 2], (-8.0, y), (8.0, y)) for k, y in enumerate(ys)]  # west -> east
    pts += [(kinds[(k + 1) % 2], (x, -8.0), (x, 8.0)) for k, x in enumerate(ys)]  # south -> north
    agents = auto_waypoints([(k, np.array(s), np.array(g), None) for k, s, g in pts], field, ws)
    L = check("pillars", field, agents, 1.2)
    T = 30.0
    header = f"""# A crossing fleet through a field of random pillars (issue 15): 18 pillars of radius
# 0.25-0.4 m in the central 9 m square, at least 1.3 m apart (surface to surface), drawn with
# seed 15; two groups of six mixed robots cross it at right angles (west -> east, south -> north).
# Waypoints: route = "auto" (visibility graph, clearance = the robot's obstacle inflation +
# {ROUTE_MARGIN:g} m, shortcut to + {ROUTE_MARGIN / 2:g} m), written out; straight lines would meet pillars.
# T: the longest route is {L:.1f} m, about 11 s at 1.5 m/s; the two groups meet in the field
# (scenes/mixed_crossing.toml: 12 m, T = 20 s): T = {T:g} s.
"""
    write("pillars", header, "12 mixed robots cross a field of 18 random pillars at right angles", T, T + 5, 24, ws,
          field, agents)


if __name__ == "__main__":
    doorway()
    corridor()
    warehouse()
    pillars()
