"""Rerun recordings of fleet runs: the only module of the package that imports ``rerun``.

The simulation loop hands plain numpy data to a :class:`Recorder`:

* once, a :class:`RecordingStatic` (scene, sets, obstacles, per-agent constants);
* every ~50 control steps, a :class:`StepChunk`, sent in bulk with ``send_columns`` and
  flushed to disk before ``log_chunk`` returns, so a process killed with SIGKILL leaves a
  readable ``.rrd`` that holds every chunk logged before the kill;
* events (fallbacks, contacts, goals, deadlocks, faults) as a text log.

Timelines: ``sim_time`` (a duration, seconds of simulated time) and ``step`` (a sequence).

Entity layout (``<a>`` is the agent name, e.g. ``agent_0``)::

    world                     AnnotationContext: class id i = agent i, its name and colour
    world/arena               arena outline                                  (static)
    world/goals/outline|fill  goal sets: thin circle + faint disk                (static)
    world/safe_sets           safe sets, ellipse/box outlines                 (static)
    world/obstacles           circular obstacles: red outline + translucent disk (static)
    world/starts              start markers: hollow squares of the body size  (static)
    world/fleet/bodies        body outline (circle of the body radius) per step
    world/fleet/headings      differential drive only: light line from the centre along the
                              heading, 1.6 body radii long, per step
    world/fleet/points        controlled point per step
    world/fleet/commands      QP velocity command x 0.5 s, arrow from the controlled point,
                              skipped above ``commands_max_agents``
    world/fleet/sensing       sensing circle (thin), skipped above ``sensing_max_agents``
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

Why ``agents/<q>`` with N instances rather than ``agents/<name>/<q>``: each entity costs
one ``send_columns`` call (~60 us) and one Arrow chunk (~2.5 kB) per ``log_chunk``. With
per-agent entities a 10-agent chunk of 50 steps took 15 ms and 500 steps 3.6 MB; with one
entity per quantity it takes ~5 ms and 1.3 MB, and the cost no longer grows with N in
calls. :func:`read_scalar_series` still accepts ``agents/<name>/<q>`` and returns that
agent's column.
"""

from __future__ import annotations

import colorsys
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

__all__ = [
    "EllipseSet",
    "BoxSet",
    "CircleObstacle",
    "RecordingStatic",
    "StepChunk",
    "Event",
    "Recorder",
    "agent_colors",
    "make_blueprint",
    "read_scalar_series",
    "list_entities",
    "verify",
    "open_viewer",
    "rerun_executable",
    "SERIES_QUANTITIES",
]

APPLICATION_ID = "ftcbf_mj"
TIMELINE = "sim_time"
STEP_TIMELINE = "step"

# Per-agent scalar quantities: entity leaf name -> StepChunk attribute.
SERIES_QUANTITIES: dict[str, str] = {
    "margin": "agent_margin",
    "V": "V",
    "h_S": "hS",
    "delta_1": "delta1",
    "delta_2": "delta2",
    "input_norm": "input_norm",
    "solve_time_us": "solve_time_us",
    "qp_status": "qp_status",
    "qp_rows": "n_rows",
}


# --------------------------------------------------------------------------- data types
@dataclass
class EllipseSet:
    center: tuple[float, float]
    semi_axes: tuple[float, float]
    angle: float  # rad


@dataclass
class BoxSet:
    lo: tuple[float, float]
    hi: tuple[float, float]


@dataclass
class CircleObstacle:
    center: tuple[float, float]
    radius: float
    name: str


@dataclass
class RecordingStatic:
    scene_name: str
    scene_text: str
    params_json: str
    agent_names: list[str]
    kinds: list[str]  # "holonomic" | "diffdrive"
    radii: np.ndarray  # (N,)
    lookahead: np.ndarray  # (N,)
    goals: np.ndarray  # (N,2)
    goal_radius: np.ndarray  # (N,)
    starts: np.ndarray  # (N,2)
    safe_sets: list[EllipseSet | BoxSet | None]
    obstacles: list[CircleObstacle]
    arena: tuple[float, float, float, float]  # xmin, xmax, ymin, ymax
    safety_distance: float
    sensing_radius: np.ndarray  # (N,)
    input_bound: np.ndarray  # (N,)
    cooperative: np.ndarray  # (N,) bool
    avoids_agents: np.ndarray  # (N,) bool


@dataclass
class StepChunk:
    step: np.ndarray  # (S,) int
    t: np.ndarray  # (S,) s
    centres: np.ndarray  # (S,N,2)
    headings: np.ndarray  # (S,N)
    points: np.ndarray  # (S,N,2)
    commands: np.ndarray  # (S,N,2)
    V: np.ndarray  # (S,N)
    hS: np.ndarray
    delta1: np.ndarray
    delta2: np.ndarray
    agent_margin: np.ndarray  # (S,N), inf/nan when alone
    min_distance: np.ndarray  # (S,)
    input_norm: np.ndarray  # (S,N)
    solve_time_us: np.ndarray  # (S,N)
    qp_status: np.ndarray  # (S,N) int
    n_rows: np.ndarray  # (S,N) int
    link_step: np.ndarray  # (L,) int index into the chunk
    link_i: np.ndarray
    link_j: np.ndarray
    link_constrained: np.ndarray  # (L,) bool


@dataclass
class Event:
    t: float
    step: int
    agent: int | None
    kind: str  # "fallback", "contact", "goal_reached", "deadlock", "fault", ...
    message: str


EVENT_LEVELS = {
    "fallback": "WARN",
    "contact": "ERROR",
    "goal_reached": "INFO",
    "deadlock": "WARN",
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


def _box_polyline(b: BoxSet) -> np.ndarray:
    (x0, y0), (x1, y1) = b.lo, b.hi
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=float)


# --------------------------------------------------------------------------- blueprint
def make_blueprint(static: RecordingStatic) -> rrb.Blueprint:
    """Default layout: the arena on the left, safety plots and tabs of internals on the right."""
    names = static.agent_names
    xmin, xmax, ymin, ymax = static.arena
    pad = 0.05 * max(xmax - xmin, ymax - ymin)

    def series(q: str) -> list[str]:
        return [f"/agents/{q}"]

    def ts(name: str, contents: list[str], legend: bool = False) -> rrb.TimeSeriesView:
        # one colour per agent everywhere (same as the arena): legends only where they help
        return rrb.TimeSeriesView(
            name=name, origin="/", contents=contents,
            plot_legend=rrb.PlotLegend(corner="RightTop", visible=legend and len(names) <= 12),
        )

    trail_range = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    arena_view = rrb.Spatial2DView(
        name="Arena (top-down)",
        origin="/",
        contents=["/world/**"],
        visual_bounds=rrb.VisualBounds2D(
            x_range=[xmin - pad, xmax + pad],
            # the world is drawn through a y-flip (see Recorder), so y runs downwards here
            y_range=[-(ymax + pad), -(ymin - pad)],
        ),
        overrides={"/world/trails": trail_range},
    )
    safety = rrb.TimeSeriesView(
        name="Safety margin: min distance vs d_s",
        origin="/metrics",
        contents=["/metrics/min_distance", "/metrics/safety_distance"],
        plot_legend=rrb.PlotLegend(visible=True),
    )
    margins = ts("Agent margins: closest neighbour - d_s (m)", series("margin"), legend=True)
    internals = rrb.Grid(
        ts("V (goal, m²)", series("V")),
        ts("h_S (safe set)", series("h_S")),
        ts("delta_1", series("delta_1")),
        ts("delta_2", series("delta_2")),
        grid_columns=2,
        name="Controller internals",
    )
    inputs = ts("Input norm vs bound", series("input_norm") + series("input_bound"))
    qp = rrb.Grid(
        ts("QP solve time (us)", series("solve_time_us")),
        ts("QP status (0 ok, 1 infeasible, 2 solver)", series("qp_status") + ["/metrics/fallbacks"]),
        ts("QP rows", series("qp_rows")),
        rrb.TimeSeriesView(
            name="Links per step",
            origin="/metrics",
            contents=["/metrics/links_constrained", "/metrics/links_dropped"],
        ),
        grid_columns=2,
        name="QP",
    )
    docs = rrb.Tabs(
        rrb.TextLogView(name="Events", origin="/events"),
        rrb.TextDocumentView(name="Scene", origin="/scene/toml"),
        rrb.TextDocumentView(name="Parameters", origin="/scene/params"),
        name="Log and scene",
    )
    layout = rrb.Horizontal(
        rrb.Vertical(arena_view, docs, row_shares=[3.0, 1.0]),
        rrb.Vertical(
            safety,
            margins,
            rrb.Tabs(internals, inputs, qp, active_tab=0),
            row_shares=[1.0, 1.0, 1.6],
        ),
        column_shares=[1.15, 1.0],
    )
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
        auto_views=False,
        auto_layout=False,
    )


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
        rec.log(
            "world",
            rr.AnnotationContext(
                [rr.ClassDescription(info=rr.AnnotationInfo(id=i, label=st.agent_names[i], color=s.colors[i]))
                 for i in range(n)]
            ),
            static=True,
        )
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
            for q in list(SERIES_QUANTITIES) + ["input_bound"]:
                labels = [a + (" bound" if q == "input_bound" else "") for a in st.agent_names]
                widths = np.full(n, 1.0 if q == "input_bound" else 1.5, np.float32)
                rec.log(f"agents/{q}", rr.SeriesLines(colors=s.colors, names=labels, widths=widths), static=True)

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
        centres = np.asarray(chunk.centres, dtype=np.float32).reshape(S * n, 2)
        send("world/fleet/bodies", indexes=idx, columns=rr.Ellipses2D.columns(centers=centres).partition(per_step))
        pts = np.asarray(chunk.points, dtype=np.float32).reshape(S * n, 2)
        send("world/fleet/points", indexes=idx, columns=rr.Points2D.columns(positions=pts).partition(per_step))
        if self.draw_commands:
            cmd = np.asarray(chunk.commands, dtype=np.float32).reshape(S * n, 2) * self.arrow_scale
            send("world/fleet/commands", indexes=idx,
                 columns=rr.Arrows2D.columns(vectors=cmd, origins=pts).partition(per_step))
        dd = s.dd_idx
        if len(dd):
            c = np.asarray(chunk.centres, dtype=np.float32)[:, dd, :]  # (S,D,2)
            h = np.asarray(chunk.headings, dtype=np.float32)[:, dd]
            r = np.asarray(self.static.radii, dtype=np.float32)[dd][None, :]
            tip = c + 1.6 * np.stack([np.cos(h) * r, np.sin(h) * r], axis=-1)  # pokes out of the body
            strips = np.stack([c, tip], axis=2).reshape(S * len(dd), 2, 2)
            send("world/fleet/headings", indexes=idx,
                 columns=rr.LineStrips2D.columns(strips=strips).partition([len(dd)] * S))
        if self.draw_sensing:
            send("world/fleet/sensing", indexes=idx, columns=rr.Ellipses2D.columns(centers=centres).partition(per_step))
        self._log_trails(chunk)
        if self.draw_links:
            self._log_links(chunk, idx, S)

    def _log_trails(self, chunk: StepChunk) -> None:
        n = self._s.n
        steps = np.asarray(chunk.step, dtype=np.int64)
        sel = np.nonzero(steps % self.trail_stride == 0)[0]
        if len(sel) == 0:
            return
        c = np.asarray(chunk.centres, dtype=np.float32)[sel]  # (K,N,2)
        prev = np.empty_like(c)
        prev[1:] = c[:-1]
        prev[0] = c[0] if self._last_trail is None else self._last_trail
        self._last_trail = c[-1].copy()
        k = len(sel)
        t = np.asarray(chunk.t, dtype=np.float64)[sel]
        self.rec.send_columns(
            "world/trails",
            indexes=[rr.TimeColumn(TIMELINE, duration=t), rr.TimeColumn(STEP_TIMELINE, sequence=steps[sel])],
            columns=rr.LineStrips2D.columns(strips=np.stack([prev, c], axis=2).reshape(k * n, 2, 2)).partition([n] * k),
        )

    def _log_links(self, chunk: StepChunk, idx: list, S: int) -> None:
        ls = np.asarray(chunk.link_step, dtype=np.int64)
        li = np.asarray(chunk.link_i, dtype=np.int64)
        lj = np.asarray(chunk.link_j, dtype=np.int64)
        lc = np.asarray(chunk.link_constrained, dtype=bool)
        centres = np.asarray(chunk.centres, dtype=np.float32)
        for name, mask in (("constrained", lc), ("dropped", ~lc)):
            m = np.nonzero(mask)[0]
            m = m[np.argsort(ls[m], kind="stable")]
            counts = np.bincount(ls[m], minlength=S)[:S]
            strips = np.stack([centres[ls[m], li[m]], centres[ls[m], lj[m]]], axis=1)
            self.rec.send_columns(f"world/links/{name}", indexes=idx,
                                  columns=rr.LineStrips2D.columns(strips=strips.reshape(-1, 2, 2)).partition(counts))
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
        data = {q: np.asarray(getattr(chunk, attr), dtype=np.float64).reshape(-1, n)[sel]
                for q, attr in SERIES_QUANTITIES.items()}
        data["input_bound"] = np.broadcast_to(np.asarray(st.input_bound, np.float64)[None, :], (S, n))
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


# --------------------------------------------------------------------------- read-back
def _chunks(path: str | os.PathLike, entity_path: str | None = None, is_static: bool | None = False):
    from rerun.chunk import RrdReader

    stream = RrdReader(str(path)).stream()
    kw = {}
    if entity_path is not None:
        kw["content"] = entity_path
    if is_static is not None:
        kw["is_static"] = is_static
    return stream.filter(**kw).to_chunks() if kw else stream.to_chunks()


def _norm(p: str) -> str:
    return "/" + p.strip("/")


def _series_names(path: str | os.PathLike, entity_path: str) -> list[str]:
    for c in _chunks(path, entity_path, True):
        rb = c.to_record_batch()
        if "SeriesLines:names" in rb.schema.names and rb.num_rows:
            return [str(x) for x in (rb.column("SeriesLines:names")[rb.num_rows - 1].as_py() or [])]
    return []


def _read_scalars(path: str | os.PathLike, want: str) -> tuple[np.ndarray, np.ndarray] | None:
    ts, vs = [], []
    for c in _chunks(path, want):
        if _norm(str(c.entity_path)) != want:
            continue
        rb = c.to_record_batch()
        names = rb.schema.names
        if TIMELINE not in names or "Scalars:scalars" not in names:
            continue
        tcol = rb.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
        scol = rb.column("Scalars:scalars")
        for k in range(rb.num_rows):
            v = scol[k].values
            if v is None:
                continue
            ts.append(tcol[k] * 1e-9)
            vs.append(np.asarray(v.to_numpy(zero_copy_only=False), np.float64))
    if not ts:
        return None
    t = np.asarray(ts)
    order = np.argsort(t, kind="stable")
    widths = {len(v) for v in vs}
    if widths == {1}:
        vals = np.array([v[0] for v in vs])
    else:
        vals = np.full((len(vs), max(widths)), np.nan)
        for k, v in enumerate(vs):
            vals[k, : len(v)] = v
    return t[order], vals[order]


def read_scalar_series(path: str | os.PathLike, entity_path: str) -> tuple[np.ndarray, np.ndarray]:
    """(sim_time in s, values) of one Scalars entity, sorted by time, split chunks concatenated.

    values is (T,) for a single series and (T, N) for a multi-instance one (``agents/<q>``).
    ``agents/<name>/<q>`` selects that agent's column of ``agents/<q>`` (NaN kept: a NaN is
    a step where the value did not exist, e.g. a margin with no neighbour).
    Returns two empty arrays when the entity holds no scalars.
    """
    want = _norm(entity_path)
    got = _read_scalars(path, want)
    if got is None:
        parts = want.strip("/").split("/")
        if len(parts) == 3 and parts[0] == "agents":
            name, q = parts[1], parts[2]
            names = [x.removesuffix(" bound") for x in _series_names(path, f"/agents/{q}")]
            if name in names:
                multi = _read_scalars(path, f"/agents/{q}")
                if multi is not None:
                    t, v = multi
                    v = v.reshape(len(t), -1)
                    return t, v[:, names.index(name)]
        return np.zeros(0), np.zeros(0)
    return got


def list_entities(path: str | os.PathLike) -> list[str]:
    """Sorted entity paths holding data (static or temporal), excluding recording properties."""
    out = set()
    for c in _chunks(path, None, None):
        p = _norm(str(c.entity_path))
        if not p.startswith("/__"):
            out.add(p)
    return sorted(out)


# --------------------------------------------------------------------------- CLI helpers
def rerun_executable() -> str:
    """The `rerun` executable of the installed rerun-sdk: next to sys.executable, else on PATH."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if found:
        return found
    raise FileNotFoundError("no `rerun` executable next to the interpreter or on PATH (is rerun-sdk installed?)")


def _cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RERUN_ANALYTICS", "0")
    return env


def verify(path: str | os.PathLike, *, check_footers: bool = True, timeout: float = 120.0) -> tuple[bool, str]:
    """Run ``rerun rrd verify`` on a file: (passed, combined output).

    A file whose writer was killed has no RRD footer; pass ``check_footers=False`` to check
    only that its data loads (footers are otherwise checked, the CLI default).
    """
    cmd = [rerun_executable(), "rrd", "verify", f"--check-footers={'true' if check_footers else 'false'}", str(path)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_cli_env())
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"{type(exc).__name__}: {exc}"
    return p.returncode == 0, (p.stdout + p.stderr).strip()


def open_viewer(path: str | os.PathLike, *, wait: bool = True) -> int:
    """Open the Rerun viewer on a recording (or a directory of .rrd files).

    wait=True blocks and returns the viewer's exit code (for a CLI ``main``); wait=False
    returns the spawned process id at once.
    """
    p = Path(path)
    files = sorted(str(f) for f in p.glob("*.rrd")) if p.is_dir() else [str(p)]
    if not files:
        raise FileNotFoundError(f"no .rrd files in {p}")
    proc = subprocess.Popen([rerun_executable(), *files], env=_cli_env())
    return proc.wait() if wait else proc.pid


# --------------------------------------------------------------------------- synthetic data
def synthetic_run(
    n: int = 10,
    steps: int = 500,
    *,
    chunk: int = 50,
    dt: float = 0.02,
    radius_m: float = 4.0,
    seed: int = 0,
) -> tuple[RecordingStatic, list[StepChunk], list[Event]]:
    """Antipodal circle swap on straight lines (no controller): data for tests, benches, demos.

    Agents start on a circle and move at constant speed to the opposite point; even agents
    are holonomic, odd ones differential drive. Quantities are plausible shapes, not physics.
    """
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * np.arange(n) / max(n, 1)
    starts = radius_m * np.stack([np.cos(ang), np.sin(ang)], 1)
    goals = -starts
    kinds = ["holonomic" if i % 2 == 0 else "diffdrive" for i in range(n)]
    body = np.full(n, 0.2 if n <= 100 else 0.05)
    d_s = 2 * float(body[0]) + 0.1
    safe_sets: list[EllipseSet | BoxSet | None] = []
    for i in range(n):
        mid = 0.5 * (starts[i] + goals[i])
        if i % 3 == 2:
            safe_sets.append(BoxSet(lo=(mid[0] - 1.2 * radius_m, mid[1] - 0.6), hi=(mid[0] + 1.2 * radius_m, mid[1] + 0.6))
                             if abs(np.cos(ang[i])) > 0.9 else None)
        else:
            safe_sets.append(EllipseSet(center=(float(mid[0]), float(mid[1])), semi_axes=(1.25 * radius_m, 0.8),
                                        angle=float(ang[i])))
    static = RecordingStatic(
        scene_name="antipodal_swap_synthetic",
        scene_text=f'name = "antipodal_swap_synthetic"\nagents = {n}\ncircle_radius = {radius_m}\n',
        params_json='{"dt": %g, "safety_distance": %g}' % (dt, d_s),
        agent_names=[f"agent_{i}" for i in range(n)],
        kinds=kinds,
        radii=body,
        lookahead=np.array([0.0 if k == "holonomic" else 0.1 for k in kinds]),
        goals=goals,
        goal_radius=np.full(n, 0.3),
        starts=starts,
        safe_sets=safe_sets,
        obstacles=[CircleObstacle(center=(0.0, 0.0), radius=0.6, name="pillar")] if n <= 100 else [],
        arena=(-radius_m - 1.0, radius_m + 1.0, -radius_m - 1.0, radius_m + 1.0),
        safety_distance=d_s,
        sensing_radius=np.full(n, 1.5),
        input_bound=np.full(n, 0.5 * np.sqrt(2)),
        cooperative=np.ones(n, bool),
        avoids_agents=np.ones(n, bool),
    )
    T = steps * dt
    all_t = np.arange(steps) * dt
    frac = np.clip(all_t / (0.9 * T), 0, 1)[:, None, None]
    pos = starts[None] + frac * (goals - starts)[None]  # (steps,N,2)
    pos = pos + 0.3 * np.sin(np.pi * frac) * np.stack([-np.sin(ang), np.cos(ang)], 1)[None]  # swerve
    heading = np.broadcast_to(ang[None] + np.pi + 0.3, (steps, n)).copy()
    vel = np.gradient(pos, dt, axis=0)
    events: list[Event] = []
    chunks: list[StepChunk] = []
    for k0 in range(0, steps, chunk):
        sl = slice(k0, min(steps, k0 + chunk))
        c = pos[sl]
        S = c.shape[0]
        diff = c[:, :, None, :] - c[:, None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        dist[:, np.arange(n), np.arange(n)] = np.inf
        nearest = dist.min(axis=2) if n > 1 else np.full((S, n), np.inf)
        md = nearest.min(axis=1) if n > 1 else np.full(S, np.nan)
        sd, si, sj = np.nonzero((dist <= 1.5) & (np.arange(n)[None, :, None] < np.arange(n)[None, None, :]))
        V = np.linalg.norm(c - goals[None], axis=-1) ** 2 - 0.09
        status = np.zeros((S, n), np.int64)
        status[rng.random((S, n)) < 0.003] = 1
        chunks.append(StepChunk(
            step=np.arange(sl.start, sl.start + S), t=all_t[sl], centres=c, headings=heading[sl],
            points=c + 0.1 * np.stack([np.cos(heading[sl]), np.sin(heading[sl])], -1),
            commands=vel[sl], V=V, hS=-0.5 + 0.4 * np.sin(np.pi * frac[sl, :, 0]).repeat(n, 1),
            delta1=np.tanh(V) - 0.5, delta2=0.1 * rng.standard_normal((S, n)),
            agent_margin=nearest - d_s, min_distance=md,
            input_norm=np.linalg.norm(vel[sl], axis=-1), solve_time_us=40 + 10 * rng.random((S, n)),
            qp_status=status, n_rows=3 + (dist < 1.5).sum(axis=2),
            link_step=sd, link_i=si, link_j=sj, link_constrained=(dist[sd, si, sj] < 1.0),
        ))
        for s_, a_ in zip(*np.nonzero(status)):
            events.append(Event(t=float(all_t[sl][s_]), step=int(sl.start + s_), agent=int(a_), kind="fallback",
                                message="QP infeasible, braking"))
    events.append(Event(t=float(0.9 * T), step=int(0.9 * steps), agent=None, kind="goal_reached",
                        message="all agents in their goal sets"))
    return static, chunks, events
