"""The default viewer layout of a run's recording (what the Rerun viewer shows when it opens the file).

Left: the arena (top-down, trails up to the time cursor) over the event log and the scene
text. Right: the safety plot (min distance against d_s), every agent's margin, and tabs of
controller internals, inputs and QP figures. The entities it shows are listed in
recorder.py.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from .types import TIMELINE, RecordingStatic

__all__ = ["make_blueprint"]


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
    if static.scene_obstacles:  # the obstacle clearance beside the pair margin
        margins = rrb.Horizontal(margins, ts("Obstacle clearance: body to nearest obstacle (m)",
                                             series("obstacle_clearance")))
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

