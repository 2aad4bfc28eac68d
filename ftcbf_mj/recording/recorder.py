"""The Rerun recorder of a run: the only writer of ``.rrd`` files.

The simulation loop hands plain numpy data (recording/types.py) to a :class:`Recorder`:

* once, a :class:`RecordingStatic` (scene, sets, obstacles, per-agent constants);
* every 50 control steps (500 for 10 agents: see ``simulation.CHUNK_AGENT_STEPS``), a
  :class:`StepChunk`, sent in bulk with ``send_columns`` and
  flushed to disk before ``log_chunk`` returns, so a process killed with SIGKILL leaves a
  readable ``.rrd`` that holds every chunk logged before the kill;
* events (fallbacks, contacts, goals, deadlocks, stalls, detours, faults) as a text log.

Timelines: ``sim_time`` (a duration, seconds of simulated time) and ``step`` (a sequence).

Entity layout (``<q>`` is a per-agent quantity, see ``SERIES_QUANTITIES``)::

    world                     AnnotationContext: class id i = agent i, its name and colour
    world/arena               arena outline                                  (static)
    world/goals/outline|fill  goal sets: thin circle + faint disk                (static)
    world/safe_sets           safe sets, ellipse/box outlines                 (static)
    world/obstacles           circular obstacles: red outline + translucent disk (static)
    world/walls/fill|outline  the scene's [[obstacles]]: filled (scanlines) + outline (static)
    world/walls/names         their names, at each obstacle's centre (static)
    world/starts              start markers: hollow squares of the body size  (static)
    world/fleet/bodies        body outline (circle of the body radius) per step
    world/fleet/headings      differential drive only: light line from the centre along the
                              heading, 1.6 body radii long, per step
    world/fleet/points        controlled point per step
    world/fleet/commands      QP velocity command x 0.5 s, arrow from the controlled point,
                              skipped above ``commands_max_agents``
    world/fleet/sensing       sensing circle (thin), skipped above ``sensing_max_agents``
    world/fleet/targets       a thin line from the controlled point to the point the agent steers
                              to, for the agents whose target is not their goal (a waypoint, a
                              detour point, a parked robot's yielding target), per step
    world/trails              one segment per agent per ``trail_stride`` steps; the
                              blueprint shows this entity's whole history up to the cursor
    world/links/constrained   neighbour links that entered the QP (bright)
    world/links/dropped       cooperative neighbours dropped from the QP (thin, dim);
                              both skipped above ``links_max_agents``
    metrics/min_distance      min pairwise centre distance, m (steps with N < 2 are skipped)
    metrics/safety_distance   d_s (constant line in the same plot)
    metrics/fallbacks         number of agents on a fallback input this step
    metrics/links_constrained, metrics/links_dropped   link counts per step
    agents/<q>                one multi-instance Scalars series per quantity, instance i =
                              agent i (named and coloured per agent in the legend):
                              margin (closest-neighbour centre distance - d_s), V, h_S,
                              delta_1, delta_2, input_norm, input_bound, solve_time_us,
                              qp_status, qp_rows. Non-finite values (inf margin when alone,
                              missing h_S) are written as NaN, a gap in the line.
    events                    TextLog
    scene/toml, scene/params  TextDocuments

One entity per quantity with N instances (not ``agents/<name>/<q>``) keeps the number of
``send_columns`` calls per chunk independent of N; :func:`read_scalar_series` still accepts
``agents/<name>/<q>`` and returns that agent's column.
"""

from __future__ import annotations

import colorsys
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from ..scene import BoxSet, EllipseSet
from ..steps import Event
from .arrow import annotation_context, line_strips
from .blueprint import make_blueprint
from .types import APPLICATION_ID, SERIES_QUANTITIES, STEP_TIMELINE, TIMELINE, RecordingStatic, StepChunk, input_norm

__all__ = ["Recorder", "agent_colors", "EVENT_LEVELS"]

EVENT_LEVELS = {
    "fallback": "WARN",
    "contact": "ERROR",
    "goal_reached": "INFO",
    "deadlock": "WARN",
    "stall": "WARN",
    "stall_end": "INFO",
    "detour": "INFO",
    "fault": "CRITICAL",
}


# --------------------------------------------------------------------------- colours
_BASE_PALETTE = np.array(
    [  # Tableau-10 then lighter companions: distinct on a dark background
        (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
        (140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207), (127, 127, 127),
        (174, 199, 232), (255, 187, 120), (152, 223, 138), (255, 152, 150), (197, 176, 213),
        (196, 156, 148), (247, 182, 210), (219, 219, 141), (158, 218, 229), (199, 199, 199),
    ],
    dtype=np.uint8,
)


def agent_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 stable distinct colours: agent i always gets the same colour."""
    out = np.empty((n, 3), dtype=np.uint8)
    m = min(n, len(_BASE_PALETTE))
    out[:m] = _BASE_PALETTE[:m]
    for i in range(m, n):  # golden-angle hues beyond the palette
        h = (i * 0.618033988749895) % 1.0
        s = 0.55 + 0.35 * ((i // 7) % 2)
        v = 0.95 - 0.25 * ((i // 3) % 2)
        out[i] = np.round(np.array(colorsys.hsv_to_rgb(h, s, v)) * 255).astype(np.uint8)
    return out


# --------------------------------------------------------------------------- geometry
def _ellipse_polyline(e: EllipseSet, n: int = 96) -> np.ndarray:
    a, b = e.semi_axes
    th = np.linspace(0.0, 2.0 * np.pi, n + 1)
    pts = np.stack([a * np.cos(th), b * np.sin(th)], axis=1)
    c, s = np.cos(e.angle), np.sin(e.angle)
    rot = np.array([[c, -s], [s, c]])
    return pts @ rot.T + np.asarray(e.center, dtype=float)


def _scanline(poly: np.ndarray, y: float) -> tuple[float, float] | None:
    """[x0, x1] where the horizontal line at ``y`` crosses the closed convex polyline, or None."""
    a, b = poly[:-1], poly[1:]
    cross = (a[:, 1] - y) * (b[:, 1] - y) <= 0
    dy = b[:, 1] - a[:, 1]
    ok = cross & (np.abs(dy) > 1e-12)
    if not np.any(ok):
        return None
    x = a[ok, 0] + (y - a[ok, 1]) * (b[ok, 0] - a[ok, 0]) / dy[ok]
    return float(x.min()), float(x.max())


def _box_polyline(b: BoxSet) -> np.ndarray:
    (x0, y0), (x1, y1) = b.lo, b.hi
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=float)


# --------------------------------------------------------------------------- recorder
@dataclass
class _Static:
    n: int
    colors: np.ndarray  # (N,3)
    class_ids: np.ndarray  # (N,) uint16
    dd_idx: np.ndarray  # differential-drive agents
    line: float  # base line radius, m


class Recorder:
    """Writes one run to an .rrd file; every ``log_chunk`` ends flushed to disk.

    Knobs for large fleets (defaults in brackets; see the module docstring for entities):
    ``sensing_max_agents`` [50] sensing circles up to this N;
    ``links_max_agents`` [200] neighbour links up to this N;
    ``commands_max_agents`` [200] command arrows up to this N;
    ``series_stride`` [None: 1 up to 100 agents, else 5] steps per point of the
    ``agents/<q>`` series (the ``metrics/*`` series are always at every step);
    ``trail_stride`` [None: 1 up to 50 agents, 5 up to 200, else 10] steps per trail segment.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        static: RecordingStatic,
        recording_id: str | None = None,
        *,
        sensing_max_agents: int = 50,
        links_max_agents: int = 200,
        commands_max_agents: int = 200,
        series_stride: int | None = None,
        trail_stride: int | None = None,
        command_arrow_scale: float = 0.5,
    ) -> None:
        self.path = Path(path)
        self.static = static
        n = len(static.agent_names)
        self.n = n
        self.draw_sensing = n <= sensing_max_agents
        self.draw_links = n <= links_max_agents
        self.draw_commands = n <= commands_max_agents
        if series_stride is None:
            series_stride = 1 if n <= 100 else 5
        self.series_stride = max(1, int(series_stride))
        if trail_stride is None:
            trail_stride = 1 if n <= 50 else (5 if n <= 200 else 10)
        self.trail_stride = max(1, int(trail_stride))
        self.arrow_scale = float(command_arrow_scale)
        xmin, xmax, ymin, ymax = static.arena
        self._s = _Static(
            n=n,
            colors=agent_colors(n),
            class_ids=np.arange(n, dtype=np.uint16),
            dd_idx=np.array([i for i, k in enumerate(static.kinds) if k == "diffdrive"], dtype=np.int64),
            line=0.0015 * float(np.hypot(xmax - xmin, ymax - ymin)),
        )
        self._last_trail: np.ndarray | None = None
        self._targets_shown = False  # some agent's target line was drawn (later steps must clear it)
        self._last_trail_step: int | None = None
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.rec.save(str(self.path), default_blueprint=make_blueprint(static))
        self._log_static()
        self.rec.flush()

    # ----------------------------------------------------------------- static
    def _log_static(self) -> None:
        st, s, rec = self.static, self._s, self.rec
        n, line = s.n, s.line
        # y-flip so that +y points up in the 2-D view (whose image convention has y down)
        rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        rec.log("world", rr.AnnotationContext(annotation_context(st.agent_names, s.colors)), static=True)
        xmin, xmax, ymin, ymax = st.arena
        rec.log(
            "world/arena",
            rr.LineStrips2D([[[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax], [xmin, ymin]]],
                            radii=2 * line, colors=[(200, 200, 200)]),
            static=True,
        )
        if n:
            gr = np.asarray(st.goal_radius, float)
            goals = np.asarray(st.goals, float)
            rec.log("world/goals/outline",
                    rr.Ellipses2D(centers=goals, half_sizes=np.stack([gr, gr], 1), line_radii=0.8 * line,
                                  class_ids=s.class_ids, draw_order=5.0, show_labels=False),
                    static=True)
            rec.log("world/goals/fill",  # faint disk: a goal reads as an area, a body as a ring
                    rr.Points2D(goals, radii=gr, colors=np.concatenate([s.colors, np.full((n, 1), 55, np.uint8)], 1),
                                draw_order=0.5, show_labels=False),
                    static=True)
            r0 = np.asarray(st.radii, float)
            rec.log("world/starts",  # hollow squares of the body size
                    rr.Boxes2D(centers=np.asarray(st.starts, float), half_sizes=np.stack([r0, r0], 1),
                               radii=0.6 * line, colors=np.concatenate([s.colors, np.full((n, 1), 150, np.uint8)], 1),
                               draw_order=6.0, show_labels=False),
                    static=True)
        strips, ids = [], []
        for i, ss in enumerate(st.safe_sets):
            if isinstance(ss, EllipseSet):
                strips.append(_ellipse_polyline(ss))
            elif isinstance(ss, BoxSet):
                strips.append(_box_polyline(ss))
            else:
                continue
            ids.append(i)
        if strips:
            cols = np.concatenate([s.colors[ids], np.full((len(ids), 1), 110, np.uint8)], axis=1)
            rec.log("world/safe_sets", rr.LineStrips2D(strips, radii=0.7 * line, colors=cols, draw_order=4.0),
                    static=True)
        if st.obstacles:
            c = np.array([o.center for o in st.obstacles], float)
            r = np.array([o.radius for o in st.obstacles], float)
            rec.log("world/obstacles/fill", rr.Points2D(c, radii=r, colors=[(220, 40, 40, 70)], draw_order=1.0),
                    static=True)
            rec.log("world/obstacles/outline",
                    rr.Ellipses2D(centers=c, half_sizes=np.stack([r, r], 1), line_radii=2 * line,
                                  colors=[(235, 50, 50)], draw_order=2.0),
                    static=True)
        if st.scene_obstacles:
            self._log_scene_obstacles(line)
        rec.log("scene/toml", rr.TextDocument(f"# Scene `{st.scene_name}`\n\n```toml\n{st.scene_text}\n```\n",
                                              media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log("scene/params", rr.TextDocument(f"# Resolved parameters\n\n```json\n{st.params_json}\n```\n",
                                                media_type=rr.MediaType.MARKDOWN), static=True)
        # label display of the per-step shapes (static, next to their temporal data)
        self._log_static_styles()
        # series styling (static): one name and colour per agent
        ds_col = (230, 60, 60)
        rec.log("metrics/min_distance", rr.SeriesLines(colors=[(240, 240, 240)], names=["min distance"], widths=[2.0]),
                static=True)
        rec.log("metrics/safety_distance", rr.SeriesLines(colors=[ds_col], names=["d_s"], widths=[2.0]), static=True)
        rec.log("metrics/fallbacks", rr.SeriesLines(colors=[(255, 80, 80)], names=["# fallbacks"]), static=True)
        rec.log("metrics/links_constrained", rr.SeriesLines(colors=[(255, 160, 0)], names=["constrained"]),
                static=True)
        rec.log("metrics/links_dropped", rr.SeriesLines(colors=[(150, 150, 150)], names=["dropped (cooperative)"]),
                static=True)
        if n:
            for q in list(SERIES_QUANTITIES) + ["input_bound"] + (["obstacle_clearance"] if st.scene_obstacles else []):
                labels = [a + (" bound" if q == "input_bound" else "") for a in st.agent_names]
                widths = np.full(n, 1.0 if q == "input_bound" else 1.5, np.float32)
                rec.log(f"agents/{q}", rr.SeriesLines(colors=s.colors, names=labels, widths=widths), static=True)

    def _log_scene_obstacles(self, line: float) -> None:
        """The scene's obstacles, filled: horizontal strokes clipped to each convex outline."""
        st, rec = self.static, self.rec
        outlines = [np.asarray(o.outline, float) for o in st.scene_obstacles]
        fill = []
        for poly in outlines:
            lo, hi = poly.min(axis=0), poly.max(axis=0)
            r = max(min(0.04, 0.25 * float(min(hi - lo))), 1e-3)  # stroke half-width
            for y in np.arange(lo[1] + r, hi[1] - 0.5 * r, 1.8 * r):
                xs = _scanline(poly, float(y))
                if xs is not None and xs[1] - xs[0] > 2 * r:
                    fill.append(([[xs[0] + r, y], [xs[1] - r, y]], r))
        if fill:
            rec.log("world/walls/fill", rr.LineStrips2D([f[0] for f in fill], radii=[f[1] for f in fill],
                                                        colors=[(120, 110, 100, 200)], draw_order=1.5), static=True)
        rec.log("world/walls/outline", rr.LineStrips2D(outlines, radii=1.2 * line, colors=[(205, 190, 170)],
                                                       draw_order=2.5), static=True)
        centres = np.array([0.5 * (p.min(axis=0) + p.max(axis=0)) for p in outlines])
        rec.log("world/walls/names", rr.Points2D(centres, radii=0.5 * line, colors=[(240, 230, 210)],
                                                 labels=[o.name for o in st.scene_obstacles], show_labels=True,
                                                 draw_order=2.6), static=True)

    def _log_static_styles(self) -> None:
        """Per-agent constants of the per-step shapes, logged once as static components.

        No labels in the arena: the viewer (0.41) places labels without applying the y-flip
        transform of ``world``, so they would sit at mirrored positions. Colours identify
        agents (the same colour in every plot legend); hovering shows the instance.
        """
        st, s, rec = self.static, self._s, self.rec
        n, line = s.n, s.line
        r = np.asarray(st.radii, np.float32)
        rec.log("world/fleet/bodies", rr.Ellipses2D.from_fields(
            half_sizes=np.stack([r, r], 1), class_ids=s.class_ids, line_radii=[2.0 * line], draw_order=20.0,
            show_labels=False), static=True)
        rec.log("world/fleet/points", rr.Points2D.from_fields(
            class_ids=s.class_ids, radii=[2.5 * line], draw_order=22.0, show_labels=False), static=True)
        if self.draw_commands:
            rec.log("world/fleet/commands", rr.Arrows2D.from_fields(
                class_ids=s.class_ids, radii=[0.8 * line], draw_order=19.0, show_labels=False), static=True)
        if len(s.dd_idx):
            rec.log("world/fleet/headings", rr.LineStrips2D.from_fields(
                colors=[(235, 235, 235, 230)], radii=[1.3 * line], draw_order=21.0, show_labels=False), static=True)
        if self.draw_sensing:
            rs = np.asarray(st.sensing_radius, np.float32)
            rec.log("world/fleet/sensing", rr.Ellipses2D.from_fields(
                half_sizes=np.stack([rs, rs], 1), colors=np.concatenate([s.colors, np.full((n, 1), 45, np.uint8)], 1),
                line_radii=[0.5 * line], draw_order=3.0, show_labels=False), static=True)
        rec.log("world/fleet/targets", rr.LineStrips2D.from_fields(
            radii=[1.0 * line], draw_order=11.0, show_labels=False), static=True)
        rec.log("world/trails", rr.LineStrips2D.from_fields(
            colors=np.concatenate([s.colors, np.full((n, 1), 200, np.uint8)], 1), radii=[line], draw_order=8.0,
            show_labels=False), static=True)
        if self.draw_links:
            rec.log("world/links/constrained", rr.LineStrips2D.from_fields(
                colors=[(255, 160, 0, 230)], radii=[1.2 * line], draw_order=10.0), static=True)
            rec.log("world/links/dropped", rr.LineStrips2D.from_fields(
                colors=[(170, 170, 170, 90)], radii=[0.4 * line], draw_order=9.0), static=True)

    # ----------------------------------------------------------------- per chunk
    def log_chunk(self, chunk: StepChunk) -> None:
        """Send S steps in bulk, then flush so that the data is on disk when this returns."""
        if self._closed:
            raise RuntimeError("Recorder is closed")
        rec, s, st = self.rec, self._s, self.static
        S, n = len(chunk.step), s.n
        if S == 0:
            return
        t = np.asarray(chunk.t, dtype=np.float64)
        steps = np.asarray(chunk.step, dtype=np.int64)
        idx = [rr.TimeColumn(TIMELINE, duration=t), rr.TimeColumn(STEP_TIMELINE, sequence=steps)]
        line = s.line
        send = rec.send_columns

        # ---- metrics
        md = np.asarray(chunk.min_distance, dtype=np.float64)
        ok = np.isfinite(md)
        if ok.any():
            send("metrics/min_distance", indexes=self._sub_idx(t, steps, ok),
                 columns=rr.Scalars.columns(scalars=md[ok]))
        send("metrics/safety_distance", indexes=idx,
             columns=rr.Scalars.columns(scalars=np.full(S, float(st.safety_distance))))

        if n:
            status = np.asarray(chunk.qp_status)
            send("metrics/fallbacks", indexes=idx,
                 columns=rr.Scalars.columns(scalars=(status != 0).sum(axis=1).astype(np.float64)))
            self._log_spatial(chunk, idx, S, line)
            self._log_series(chunk, t, steps)
        rec.flush()

    def _sub_idx(self, t: np.ndarray, steps: np.ndarray, mask: np.ndarray) -> list:
        return [rr.TimeColumn(TIMELINE, duration=t[mask]), rr.TimeColumn(STEP_TIMELINE, sequence=steps[mask])]

    def _log_spatial(self, chunk: StepChunk, idx: list, S: int, line: float) -> None:
        # Only what changes is sent per step; per-agent constants (sizes, class ids, widths,
        # draw order) are static components of the same entities (see _log_static_styles).
        s, send = self._s, self.rec.send_columns
        n = s.n
        per_step = [n] * S
        pos = np.asarray(chunk.position, dtype=np.float32)  # (S, N, 2): converted once for every shape below
        centres = pos.reshape(S * n, 2)
        send("world/fleet/bodies", indexes=idx, columns=rr.Ellipses2D.columns(centers=centres).partition(per_step))
        pts = np.asarray(chunk.point, dtype=np.float32).reshape(S * n, 2)
        send("world/fleet/points", indexes=idx, columns=rr.Points2D.columns(positions=pts).partition(per_step))
        if self.draw_commands:
            cmd = np.asarray(chunk.command, dtype=np.float32).reshape(S * n, 2) * self.arrow_scale
            send("world/fleet/commands", indexes=idx,
                 columns=rr.Arrows2D.columns(vectors=cmd, origins=pts).partition(per_step))
        dd = s.dd_idx
        if len(dd):
            c = pos[:, dd, :]  # (S,D,2)
            h = np.asarray(chunk.heading, dtype=np.float32)[:, dd]
            r = np.asarray(self.static.radii, dtype=np.float32)[dd][None, :]
            tip = c + 1.6 * np.stack([np.cos(h) * r, np.sin(h) * r], axis=-1)  # pokes out of the body
            strips = line_strips(np.stack([c, tip], axis=2).reshape(S * len(dd), 2, 2))
            send("world/fleet/headings", indexes=idx,
                 columns=rr.LineStrips2D.columns(strips=strips).partition([len(dd)] * S))
        if self.draw_sensing:
            send("world/fleet/sensing", indexes=idx, columns=rr.Ellipses2D.columns(centers=centres).partition(per_step))
        self._log_targets(chunk, idx, S, pts.reshape(S, n, 2))
        self._log_trails(chunk, pos)
        if self.draw_links:
            self._log_links(chunk, idx, S, pos)

    def _log_targets(self, chunk: StepChunk, idx: list, S: int, pts: np.ndarray) -> None:
        """Lines from the controlled points to the targets that are not the goals (entity layout)."""
        tg = np.asarray(chunk.target, dtype=np.float32)  # (S, N, 2), NaN where not reported
        goals = np.asarray(self.static.goals, dtype=np.float32)[None]
        off = np.all(np.isfinite(tg), axis=2) & np.any(np.abs(tg - goals) > 1e-4, axis=2)
        if not off.any() and not self._targets_shown:
            return  # nothing to draw yet (and nothing drawn to clear)
        self._targets_shown = True
        k, i = np.nonzero(off)
        strips = line_strips(np.stack([pts[k, i], tg[k, i]], axis=1))
        counts = off.sum(axis=1)
        self.rec.send_columns("world/fleet/targets", indexes=idx,
                              columns=rr.LineStrips2D.columns(strips=strips, class_ids=self._s.class_ids[i]).partition(counts))

    def _log_trails(self, chunk: StepChunk, pos: np.ndarray) -> None:
        n = self._s.n
        steps = np.asarray(chunk.step, dtype=np.int64)
        sel = np.nonzero(steps % self.trail_stride == 0)[0]
        if len(sel) == 0:
            return
        c = pos[sel]  # (K,N,2)
        prev = np.empty_like(c)
        prev[1:] = c[:-1]
        prev[0] = c[0] if self._last_trail is None else self._last_trail
        self._last_trail = c[-1].copy()
        k = len(sel)
        t = np.asarray(chunk.t, dtype=np.float64)[sel]
        self.rec.send_columns(
            "world/trails",
            indexes=[rr.TimeColumn(TIMELINE, duration=t), rr.TimeColumn(STEP_TIMELINE, sequence=steps[sel])],
            columns=rr.LineStrips2D.columns(strips=line_strips(np.stack([prev, c], axis=2).reshape(k * n, 2, 2)))
            .partition([n] * k),
        )

    def _log_links(self, chunk: StepChunk, idx: list, S: int, centres: np.ndarray) -> None:
        ls = np.asarray(chunk.link_step, dtype=np.int64)
        li = np.asarray(chunk.link_i, dtype=np.int64)
        lj = np.asarray(chunk.link_j, dtype=np.int64)
        lc = np.asarray(chunk.link_constrained, dtype=bool)
        for name, mask in (("constrained", lc), ("dropped", ~lc)):
            m = np.nonzero(mask)[0]
            m = m[np.argsort(ls[m], kind="stable")]
            counts = np.bincount(ls[m], minlength=S)[:S]
            strips = np.stack([centres[ls[m], li[m]], centres[ls[m], lj[m]]], axis=1)
            self.rec.send_columns(f"world/links/{name}", indexes=idx,
                                  columns=rr.LineStrips2D.columns(strips=line_strips(strips)).partition(counts))
            self.rec.send_columns(f"metrics/links_{name}", indexes=idx,
                                  columns=rr.Scalars.columns(scalars=counts.astype(np.float64)))

    def _log_series(self, chunk: StepChunk, t: np.ndarray, steps: np.ndarray) -> None:
        s, st, send = self._s, self.static, self.rec.send_columns
        n = s.n
        sel = np.nonzero(steps % self.series_stride == 0)[0] if self.series_stride > 1 else slice(None)
        t, steps = t[sel], steps[sel]
        S = len(t)
        if S == 0:
            return
        idx = [rr.TimeColumn(TIMELINE, duration=t), rr.TimeColumn(STEP_TIMELINE, sequence=steps)]
        data = {q: (input_norm(chunk.command[sel]) if attr == "input_norm" else getattr(chunk, attr)[sel])
                .astype(np.float64, copy=False) for q, attr in SERIES_QUANTITIES.items()}  # the sampled rows only
        data["input_bound"] = np.broadcast_to(np.asarray(st.input_bound, np.float64)[None, :], (S, n))
        if st.scene_obstacles:
            data["obstacle_clearance"] = chunk.obstacle_clearance[sel].astype(np.float64, copy=False)
        for q, v in data.items():
            v = np.where(np.isfinite(v), v, np.nan)  # inf (alone) -> NaN: a gap in the plot
            send(f"agents/{q}", indexes=idx, columns=rr.Scalars.columns(scalars=v.reshape(-1)).partition([n] * S))

    # ----------------------------------------------------------------- events
    def log_events(self, events: Sequence[Event]) -> None:
        """TextLog entries at each event's time; levels by kind (see EVENT_LEVELS). Flushed."""
        if self._closed:
            raise RuntimeError("Recorder is closed")
        if not events:
            return
        evs = sorted(events, key=lambda e: (e.t, e.step))
        names = self.static.agent_names
        texts, levels, colors = [], [], []
        for e in evs:
            who = names[e.agent] if e.agent is not None and 0 <= e.agent < len(names) else "fleet"
            texts.append(f"[{e.kind}] {who}: {e.message}")
            levels.append(EVENT_LEVELS.get(e.kind, "INFO"))
            if e.agent is not None and 0 <= e.agent < self.n:
                colors.append(self._s.colors[e.agent])
            else:
                colors.append(np.array((220, 220, 220), np.uint8))
        self.rec.send_columns(
            "events",
            indexes=[rr.TimeColumn(TIMELINE, duration=np.array([e.t for e in evs], np.float64)),
                     rr.TimeColumn(STEP_TIMELINE, sequence=np.array([e.step for e in evs], np.int64))],
            columns=rr.TextLog.columns(text=texts, level=levels, color=np.array(colors, np.uint8)),
        )
        self.rec.flush()

    def close(self) -> None:
        """Flush and finalise the file (writes the RRD footer). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

