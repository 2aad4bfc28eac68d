"""Figures of ``ftcbf-mj reproduce`` (matplotlib, Agg: no display needed). Small PNGs.

``data[configuration][sweep]`` is the list of runs :mod:`.reproduce` loads (values, seed,
summary, trajectory arrays); each ``figN_*`` draws one figure with one panel or one curve per
configuration and returns the PNG's path.  matplotlib is imported when the first figure is
drawn, so importing this module (and the CLI) stays cheap.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..scene import Scene

DPI = 80
Runs = dict[str, dict[str, list[dict[str, Any]]]]  # configuration -> sweep name -> runs (reproduce._load_runs)
Labels = dict[str, str]  # configuration -> legend label (or colour)


def _pyplot():
    """matplotlib.pyplot on the Agg backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    """PNG with a 256-colour palette (smaller than the RGBA file matplotlib writes)."""
    from PIL import Image  # matplotlib's own dependency

    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, bbox_inches="tight", format="png")
    plt.close(fig)
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
    return path


def _input_bound(scene: Scene) -> float:
    a = scene.agents[0]
    if a.robot.kind == "holonomic":
        return a.controller.input_limit * math.sqrt(2.0)
    return a.robot.wheel_radius * a.robot.max_wheel_speed


def _panels(n: int, w: float = 4.2, h: float = 3.6, sharey: bool = True):
    fig, axes = _pyplot().subplots(1, n, figsize=(w * n, h), squeeze=False, sharey=sharey)
    return fig, axes[0]


def fig1_paths(path: Path, data: Runs, scenes: dict[str, Scene], label: Labels, shown: Sequence[int]) -> Path:
    """Fig. 1: every agent's path, start and goal, and the safe sets of the ``shown`` agents."""
    from matplotlib.patches import Ellipse

    plt = _pyplot()
    es = list(data)
    fig, axes = _panels(len(es), 4.3, 4.3)
    fig.subplots_adjust(wspace=0.08)
    for ax, e in zip(axes, es):
        run = data[e]["base"][0]
        x = run["traj"]["position"]
        n = x.shape[1]
        cmap = plt.get_cmap("tab10")
        for i in range(n):
            c = cmap(i % 10)
            ax.plot(x[:, i, 0], x[:, i, 1], color=c, lw=1.2)
            ax.plot(*run["traj"]["start"][i, :2], "o", color=c, ms=5)
            ax.plot(*run["traj"]["goal"][i], "*", color=c, ms=9, mec="k", mew=0.4)
        for i in shown:
            s = scenes[e].agents[i].safe_set
            if s is not None and hasattr(s, "semi_axes"):
                ax.add_patch(Ellipse(s.center, 2 * s.semi_axes[0], 2 * s.semi_axes[1], angle=math.degrees(s.angle),
                                     fill=False, ls="--", lw=0.8, color=cmap(i % 10)))
        ax.set_aspect("equal")
        ax.set_xlim(-16, 16)
        ax.set_ylim(-16, 16)
        ax.set_title(f"Fig. 1: paths, {label[e]}", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y (m)")
    fig.text(0.5, -0.02, "circles: starts, stars: goals, dashed: safe sets of agents 1, 4, 8, 10", ha="center",
             fontsize=8)
    return _save(fig, path)


def fig2_inputs(path: Path, data: Runs, scenes: dict[str, Scene], label: Labels) -> Path:
    """Fig. 2: every agent's input norm over time, with the input bound."""
    es = list(data)
    fig, axes = _panels(len(es), 4.0, 3.0, sharey=False)
    for ax, e in zip(axes, es):
        tr = data[e]["base"][0]["traj"]
        u = np.linalg.norm(tr["command"], axis=2)
        for i in range(u.shape[1]):
            ax.plot(tr["t"], u[:, i], lw=0.8)
        b = _input_bound(scenes[e])
        kind = scenes[e].agents[0].robot.kind
        ax.axhline(b, color="r", ls=":", lw=1.2,
                   label=("bound 10 sqrt 2 m/s" if kind == "holonomic" else "r w_max (wheel limit)"))
        ax.set_xlim(0, _tmax(data[e]["base"][0]))
        ax.set_title(f"Fig. 2: ||u_i(t)||, {label[e]}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("input norm (m/s)")
    return _save(fig, path)


def _tmax(run) -> float:
    """Time axis: to a little after the last arrival."""
    arr = [a for a in run["summary"]["arrival_time_s"] if a is not None]
    return min(float(run["traj"]["t"][-1]), 1.2 * max(arr) + 0.3) if arr else float(run["traj"]["t"][-1])


def fig3_min_distance(path: Path, data: Runs, label: Labels, color: Labels) -> Path:
    """Fig. 3: the minimum pair distance over time of the Fig. 1 run, with d_s."""
    es = list(data)
    fig, axes = _panels(len(es), 4.0, 3.2)
    for ax, e in zip(axes, es):
        run = data[e]["base"][0]
        tr = run["traj"]
        ax.plot(tr["t"], tr["min_distance"], color=color[e], lw=1.2, label="min distance")
        ds = run["summary"]["safety_distance_m"]
        ax.axhline(ds, color="r", ls=":", lw=1.2, label="d_s")
        ax.set_xlim(0, _tmax(run))
        ax.set_ylim(0, 6)
        ax.set_xlabel("t (s)")
        ax.set_title(f"Fig. 3: min distance (eps = {run['summary']['measurement_error_m']:g}), {label[e]}",
                     fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("min_{i != j} ||x_i - x_j|| (m)")
    return _save(fig, path)


def _band(ax, runs, key, field, color, label, marker="o", band=True, ls="-"):
    groups: dict = {}
    for r in runs:
        v = r["summary"][field]
        if v is not None:
            groups.setdefault(r["values"][key], []).append(v)
    xs = sorted(groups)
    m = np.array([np.mean(groups[k]) for k in xs])
    lo = np.array([np.min(groups[k]) for k in xs])
    hi = np.array([np.max(groups[k]) for k in xs])
    ax.plot(xs, m, marker=marker, ms=3.5, color=color, lw=1.2, label=label, ls=ls)
    if band:
        ax.fill_between(xs, lo, hi, color=color, alpha=0.2, lw=0)
    return xs


def fig4_path_length(path: Path, data: Runs, label: Labels, color: Labels) -> Path:
    """Fig. 4: total path length against the number of non-cooperative agents."""
    plt = _pyplot()
    ideal = data.get("ideal", {})
    extra = "uncontrolled" in ideal
    fig, axes = plt.subplots(1, 2 if extra else 1, figsize=(10.0 if extra else 5.2, 3.6), squeeze=False)
    ax = axes[0][0]
    for e in data:
        nseeds = len({r["seed"] for r in data[e]["noncooperative"]})
        _band(ax, data[e]["noncooperative"], "fleet.noncooperative", "total_path_length_m", color[e],
              f"{label[e]} (mean, min-max of {nseeds} seeds)")
    ax.plot([0, 10], [360, 480], color="0.5", ls="none")
    ax.axhspan(360, 480, color="0.85", alpha=0.5, lw=0, label="paper's range, about 360 -> 480 m")
    ax.set_ylim(150, 500)
    ax.set_xlabel("N_nc (agents marked non-cooperative: never dropped)")
    ax.set_ylabel("total path length (m)")
    ax.set_title("Fig. 4: total path length vs N_nc", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    if extra:
        ax = axes[0][1]
        _band(ax, ideal["noncooperative"], "fleet.noncooperative", "total_path_length_m", color["ideal"],
              "marked non-cooperative, safe dropping (left)")
        _band(ax, ideal["plain_policy"], "fleet.noncooperative", "total_path_length_m", "tab:purple",
              "marked non-cooperative, paper's plain dropping test", marker="s")
        _band(ax, ideal["uncontrolled"], "fleet.uncontrolled", "total_path_length_m", "tab:red",
              "N_nc agents ignore the others (goal + safe set only)", marker="^")
        ax.axhspan(360, 480, color="0.85", alpha=0.5, lw=0)
        ax.set_ylim(150, 500)
        ax.set_xlabel("N_nc")
        ax.set_title("Fig. 4, other readings of 'non-cooperative' (ideal engine)", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(alpha=0.3)
    return _save(fig, path)


def fig5_eps(path: Path, data: Runs, label: Labels) -> Path:
    """Fig. 5: minimum pair distance over time for each measurement error eps."""
    plt = _pyplot()
    es = list(data)
    fig, axes = _panels(len(es), 4.0, 3.2)
    for ax, e in zip(axes, es):
        runs = sorted(data[e]["eps"], key=lambda r: r["values"]["controller.measurement_error"])
        epss = [r["values"]["controller.measurement_error"] for r in runs]
        cmap = plt.get_cmap("coolwarm")
        lo, hi = min(epss), max(epss)
        for r, eps in zip(runs, epss):
            tr = r["traj"]
            ax.plot(tr["t"], tr["min_distance"], color=cmap((eps - lo) / (hi - lo) if hi > lo else 0.0), lw=1.0,
                    label=f"eps = {eps:g}" if eps in (lo, hi) else None)
        ds = runs[0]["summary"]["safety_distance_m"]
        ax.axhline(ds, color="r", ls=":", lw=1.2, label="d_s")
        ax.set_xlim(0, max(_tmax(r) for r in runs))
        ax.set_ylim(0, 6)
        ax.set_xlabel("t (s)")
        ax.set_title(f"Fig. 5: eps {lo:g} (blue) .. {hi:g} (red), {label[e]}", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("min_{i != j} ||x_i - x_j|| (m)")
    return _save(fig, path)


def fig6_qp_size(path: Path, data: Runs, label: Labels, color: Labels) -> Path:
    """Remark 1 measured: rows in the QP against N_nc, and what a row costs in solve time."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12.5, 3.4))
    for e in data:
        runs = data[e]["noncooperative"]
        _band(axes[0], runs, "fleet.noncooperative", "neighbors_mean", color[e], None, marker="x", band=False,
              ls="--")
        _band(axes[0], runs, "fleet.noncooperative", "qp_pair_rows_mean", color[e], label[e], band=False)
        _band(axes[1], runs, "fleet.noncooperative", "pair_rows_saved_fraction", color[e], label[e])
        rows = np.concatenate([r["traj"]["n_pair_rows"].ravel() for r in runs])
        us = np.concatenate([r["traj"]["solve_time_us"].ravel() for r in runs])
        ks = [k for k in range(int(rows.max()) + 1) if np.count_nonzero(rows == k) >= 20]
        med = [float(np.median(us[rows == k])) for k in ks]
        q1 = [float(np.percentile(us[rows == k], 25)) for k in ks]
        q3 = [float(np.percentile(us[rows == k], 75)) for k in ks]
        axes[2].errorbar(np.array(ks) + 6, med, yerr=[np.subtract(med, q1), np.subtract(q3, med)], marker="o",
                         ms=3.5, capsize=3, color=color[e], label=label[e])
    axes[0].plot([], [], "kx-", lw=0.8, label="neighbours inside R_s (each would be a row)")
    axes[0].plot([], [], "ko-", lw=0.8, label="pair rows (11e) in the QP")
    axes[0].set_title("pair rows per agent-step vs N_nc\n(QP rows = 6 + pair rows)", fontsize=9)
    axes[0].set_ylabel("rows per agent-step (run mean)")
    axes[1].set_title("fraction of neighbour rows dropped (Remark 1)", fontsize=9)
    axes[1].set_ylabel("dropped / neighbours")
    solvers = sorted({r["summary"]["solver"] for e in data for r in data[e]["noncooperative"]})
    axes[2].set_title(f"QP solve time vs QP rows, solver {'/'.join(solvers)}\n(median, quartiles, every agent-step)",
                      fontsize=9)
    axes[2].set_ylabel("us per solve (this machine)")
    axes[2].set_xlabel("rows in the QP")
    axes[0].set_xlabel("N_nc")
    axes[1].set_xlabel("N_nc")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def fig7_arrival_vs_T(path: Path, data: Runs, label: Labels, color: Labels) -> Path:
    """Arrival time of every agent against the fixed time T (with arrival = T)."""
    groups = [[e for e in data if e != "diffdrive"], [e for e in data if e == "diffdrive"]]
    groups = [g for g in groups if g]
    fig, axes = _panels(len(groups), 4.6, 3.8, sharey=False)
    for ax, es in zip(axes, groups):
        Ts = []
        for k, e in enumerate(es):
            for r in data[e]["fixed_time"]:
                T = r["values"]["controller.fixed_time"]
                first = not Ts or T == min(Ts)
                Ts.append(T)
                arr = [a for a in r["summary"]["arrival_time_s"] if a is not None]
                off = (k - (len(es) - 1) / 2) * 0.012 * max(Ts)
                ax.plot(np.full(len(arr), T + off), arr, "_", color=color[e], ms=8, label=label[e] if first else None)
                miss = sum(a is None for a in r["summary"]["arrival_time_s"])
                if miss:
                    ax.annotate(f"{miss} not arrived", (T, T), fontsize=6, color=color[e])
        hi = max(Ts)
        ax.plot([0, hi * 1.08], [0, hi * 1.08], "r:", lw=1.2, label="arrival = T")
        r0 = data[es[0]]["base"][0]
        dist = np.linalg.norm(r0["traj"]["goal"] - r0["traj"]["start"][:, :2], axis=1)
        speed = max(float(np.linalg.norm(r0["traj"]["command"], axis=2).max()), 1e-9)
        ax.axhline(float(dist.max()) / speed, color="0.4", ls="--", lw=0.8,
                   label=f"longest swap / top speed ({speed:.3g} m/s)")
        ax.set_xlabel("fixed time T (s)")
        ax.set_title("arrival time vs the fixed time T", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("arrival time of each agent (s)")
    return _save(fig, path)


def draw_all(fig_dir: Path, data: Runs, scenes: dict[str, Scene], label: Labels, color: Labels,
             shown: Sequence[int]) -> list[Path]:
    """Every figure into ``fig_dir``; returns their paths."""
    return [
        fig1_paths(fig_dir / "fig1_paths.png", data, scenes, label, shown),
        fig2_inputs(fig_dir / "fig2_inputs.png", data, scenes, label),
        fig3_min_distance(fig_dir / "fig3_min_distance.png", data, label, color),
        fig4_path_length(fig_dir / "fig4_path_length.png", data, label, color),
        fig5_eps(fig_dir / "fig5_eps.png", data, label),
        fig6_qp_size(fig_dir / "fig6_qp_size.png", data, label, color),
        fig7_arrival_vs_T(fig_dir / "fig7_arrival_vs_T.png", data, label, color),
    ]
