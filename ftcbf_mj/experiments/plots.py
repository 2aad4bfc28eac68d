"""Figures of ``ftcbf-mj reproduce`` (matplotlib, Agg: no display needed). Small PNGs.

``data[series][sweep]`` is the list of runs :mod:`.reproduce` loads (values, seed, summary,
trajectory arrays); a series is a controller preset times a configuration, described by a
:class:`SeriesInfo` (label, colour of its configuration, line style of its preset).  Figures with
one panel per run grid their panels as presets (rows) x configurations (columns); figures with
curves draw one curve per series.  Each ``figN_*`` returns the PNG's path.  matplotlib is
imported when the first figure is drawn, so importing this module (and the CLI) stays cheap.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..scene import Scene

DPI = 80
Runs = dict[str, dict[str, list[dict[str, Any]]]]  # series -> sweep name -> runs (reproduce._load_runs)
PRESET_COLOR = {"default": "tab:blue", "paper": "tab:red"}  # curves of both presets in one panel
PAPER_FIG4 = (360.0, 480.0)  # m: the paper's Fig. 4 range, N_nc = 0 -> saturation


@dataclass(frozen=True)
class SeriesInfo:
    """How one series is named and drawn."""

    preset: str
    configuration: str
    label: str
    color: str  # the configuration's colour
    style: str  # the preset's line style


Info = dict[str, SeriesInfo]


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


def _grid(info: Info, w: float = 4.0, h: float = 3.2, sharey: bool = True):
    """Panels presets (rows) x configurations (columns); returns (fig, {series: ax}, axes array)."""
    presets = list(dict.fromkeys(i.preset for i in info.values()))
    configs = list(dict.fromkeys(i.configuration for i in info.values()))
    fig, axes = _pyplot().subplots(len(presets), len(configs), figsize=(w * len(configs), h * len(presets)),
                                   squeeze=False, sharey=sharey)
    where = {}
    for s, i in info.items():
        where[s] = axes[presets.index(i.preset)][configs.index(i.configuration)]
    for r in range(len(presets)):
        for c in range(len(configs)):
            if not any(presets.index(i.preset) == r and configs.index(i.configuration) == c for i in info.values()):
                axes[r][c].set_visible(False)
    return fig, where, axes


def _configs(info: Info) -> list[str]:
    return list(dict.fromkeys(i.configuration for i in info.values()))


def fig1_paths(path: Path, data: Runs, scenes: dict[str, Scene], info: Info, shown: Sequence[int]) -> Path:
    """Fig. 1: every agent's path, start and goal, and the safe sets of the ``shown`` agents."""
    from matplotlib.patches import Ellipse

    plt = _pyplot()
    fig, where, axes = _grid(info, 4.0, 4.0)
    fig.subplots_adjust(wspace=0.1, hspace=0.25)
    cmap = plt.get_cmap("tab10")
    for s, ax in where.items():
        run = data[s]["base"][0]
        x = run["traj"]["position"]
        for i in range(x.shape[1]):
            c = cmap(i % 10)
            ax.plot(x[:, i, 0], x[:, i, 1], color=c, lw=0.9)
            ax.plot(*run["traj"]["start"][i, :2], "o", color=c, ms=4)
            ax.plot(*run["traj"]["goal"][i], "*", color=c, ms=8, mec="k", mew=0.4)
        for i in shown:
            e = scenes[s].agents[i].safe_set
            if e is not None and hasattr(e, "semi_axes"):
                ax.add_patch(Ellipse(e.center, 2 * e.semi_axes[0], 2 * e.semi_axes[1], angle=math.degrees(e.angle),
                                     fill=False, ls="--", lw=0.8, color=cmap(i % 10)))
        ax.set_aspect("equal")
        ax.set_xlim(-16, 16)
        ax.set_ylim(-16, 16)
        sm = run["summary"]
        ax.set_title(f"Fig. 1: {info[s].label}\npath {sm['total_path_length_m']:.0f} m raw, "
                     f"{sm['total_path_length_coarse_m']:.0f} m at 100 ms", fontsize=8)
        ax.grid(alpha=0.3)
    fig.text(0.5, 0.02, "circles: starts, stars: goals, dashed: safe sets of agents 1, 4, 8, 10", ha="center",
             fontsize=8)
    return _save(fig, path)


def fig2_inputs(path: Path, data: Runs, scenes: dict[str, Scene], info: Info) -> Path:
    """Fig. 2: every agent's input norm over time, with the input bound."""
    fig, where, _ = _grid(info, 4.0, 2.8, sharey=False)
    fig.subplots_adjust(hspace=0.45)
    for s, ax in where.items():
        tr = data[s]["base"][0]["traj"]
        u = np.linalg.norm(tr["command"], axis=2)
        for i in range(u.shape[1]):
            ax.plot(tr["t"], u[:, i], lw=0.6)
        b = _input_bound(scenes[s])
        kind = scenes[s].agents[0].robot.kind
        ax.axhline(b, color="r", ls=":", lw=1.2,
                   label=("bound 10 sqrt 2 m/s" if kind == "holonomic" else "r w_max (wheel limit)"))
        ax.set_xlim(0, _tmax(data[s]["base"][0]))
        ax.set_title(f"Fig. 2: ||u_i(t)||, {info[s].label}", fontsize=8)
        ax.set_xlabel("t (s)", fontsize=8)
        ax.set_ylabel("input norm (m/s)", fontsize=8)
        ax.legend(fontsize=6, loc="upper right")
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _tmax(run) -> float:
    """Time axis: to a little after the last arrival."""
    arr = [a for a in run["summary"]["arrival_time_s"] if a is not None]
    return min(float(run["traj"]["t"][-1]), 1.2 * max(arr) + 0.3) if arr else float(run["traj"]["t"][-1])


def fig3_min_distance(path: Path, data: Runs, info: Info) -> Path:
    """Fig. 3: the minimum pair distance over time of the Fig. 1 run, with d_s: both presets per panel."""
    configs = _configs(info)
    fig, axes = _panels(len(configs), 4.0, 3.2)
    for ax, c in zip(axes, configs):
        tmax = 0.0
        for s, i in info.items():
            if i.configuration != c:
                continue
            run = data[s]["base"][0]
            tr = run["traj"]
            sm = run["summary"]
            ax.plot(tr["t"], tr["min_distance"], color=PRESET_COLOR.get(i.preset, "k"), ls=i.style, lw=1.1,
                    label=f"{i.preset}: min {sm['min_pair_distance_m']:.3f} m, {sm['collisions']} collisions")
            tmax = max(tmax, _tmax(run))
            ds = sm["safety_distance_m"]
            where = i.label.split(",")[0]
        ax.axhline(ds, color="k", ls=":", lw=1.0, label="d_s")
        ax.set_xlim(0, tmax)
        ax.set_ylim(0, 6)
        ax.set_xlabel("t (s)")
        ax.set_title(f"Fig. 3: min distance (eps = {run['summary']['measurement_error_m']:g}), {where}", fontsize=8)
        ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("min_{i != j} ||x_i - x_j|| (m)")
    return _save(fig, path)


def _band(ax, runs, key, field, color, label, marker="o", band=True, ls="-", scale=1.0, agg=np.mean):
    groups: dict = {}
    for r in runs:
        v = r["summary"][field]
        if v is not None:
            groups.setdefault(r["values"][key], []).append(scale * v)
    xs = sorted(groups)
    m = np.array([agg(groups[k]) for k in xs])
    lo = np.array([np.min(groups[k]) for k in xs])
    hi = np.array([np.max(groups[k]) for k in xs])
    ax.plot(xs, m, marker=marker, ms=3.5, color=color, lw=1.2, label=label, ls=ls)
    if band:
        ax.fill_between(xs, lo, hi, color=color, alpha=0.15, lw=0)
    return xs


def fig4_path_length(path: Path, data: Runs, info: Info) -> Path:
    """Fig. 4: total path length against N_nc, raw and resampled every 100 ms, the commands'
    reversals, the safety of the same runs, and the evidence runs (ideal engine, default preset)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(15.0, 7.6))
    fig.subplots_adjust(hspace=0.42, wspace=0.25)
    key = "fleet.noncooperative"
    panels = ((axes[0][0], "total_path_length_m", 1.0, "Fig. 4: total path length, raw (every 10 ms)", "m"),
              (axes[0][1], "total_path_length_coarse_m", 1.0, "the same paths resampled every 100 ms", "m"),
              (axes[0][2], "command_reversal_fraction", 100.0, "agent-steps whose command reverses (before arrival)",
               "%"),
              (axes[1][0], "min_pair_distance_m", 1.0, "lowest min distance of the same runs (d_s dotted)", "m"))
    for ax, field, scale, title, unit in panels:
        for s, i in info.items():
            nseeds = len({r["seed"] for r in data[s]["noncooperative"]})
            agg = np.min if field == "min_pair_distance_m" else np.mean
            _band(ax, data[s]["noncooperative"], key, field, i.color, f"{i.label} ({nseeds} seeds)", ls=i.style,
                  scale=scale, agg=agg)
        if unit == "m" and field != "min_pair_distance_m":
            ax.axhspan(*PAPER_FIG4, color="0.85", alpha=0.5, lw=0, label="paper's range, about 360 -> 480 m")
            straight = [r["summary"]["straight_line_length_m"] for s in data for r in data[s]["noncooperative"]]
            ax.axhline(float(np.mean(straight)), color="k", ls=":", lw=0.8, label="straight lines")
            ax.set_ylim(150, 520)
        if field == "min_pair_distance_m":
            ax.axhline(min(r["summary"]["safety_distance_m"] for s in data for r in data[s]["base"]), color="k",
                       ls=":", lw=1.0)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("N_nc (agents marked non-cooperative: never dropped)", fontsize=8)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=6, loc="upper left", ncol=2)
    ideal = next((s for s, i in info.items() if i.configuration == "ideal" and "uncontrolled" in data[s]), None)
    ax = axes[1][1]
    if ideal is not None:
        d = data[ideal]
        _band(ax, d["noncooperative"], key, "total_path_length_m", "tab:blue", "default preset (top left)")
        _band(ax, d["plain_policy"], key, "total_path_length_m", "tab:purple",
              "default, but the paper's plain dropping test", marker="s")
        _band(ax, d["uncontrolled"], "fleet.uncontrolled", "total_path_length_m", "tab:brown",
              "N_nc agents ignore the others (goal + safe set only)", marker="^")
        ax.axhspan(*PAPER_FIG4, color="0.85", alpha=0.5, lw=0)
        ax.set_ylim(150, 520)
        ax.legend(fontsize=6, loc="upper left")
    ax.set_title("other readings of 'non-cooperative' (ideal engine), raw", fontsize=9)
    ax.set_xlabel("N_nc", fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1][2]
    if ideal is not None and "additions" in data[ideal]:
        groups: dict = {}
        for r in data[ideal]["additions"]:
            v = r["values"]
            groups.setdefault((v["controller.velocity_filter"], v["controller.weight_smoothing"]), []).append(r)
        paper = next((s for s, i in info.items() if i.configuration == "ideal" and i.preset == "paper"), None)
        names = [f"filter {f:g} s\nsmooth {w:g}" for f, w in sorted(groups)]
        rows = [groups[k] for k in sorted(groups)]
        if paper is not None:
            seeds = {r["seed"] for r in rows[0]}
            rows.append([r for r in data[paper]["noncooperative"] if r["values"][key] == 0 and r["seed"] in seeds])
            names.append("paper preset")
        x = np.arange(len(rows))
        raw = [np.mean([r["summary"]["total_path_length_m"] for r in g]) for g in rows]
        coarse = [np.mean([r["summary"]["total_path_length_coarse_m"] for r in g]) for g in rows]
        ax.bar(x - 0.2, raw, 0.4, color="tab:blue", label="raw")
        ax.bar(x + 0.2, coarse, 0.4, color="tab:cyan", label="resampled every 100 ms")
        ax.set_xticks(x)
        ax.set_xticklabels(names, fontsize=7)
        ax.axhspan(*PAPER_FIG4, color="0.85", alpha=0.5, lw=0)
        ax.set_ylim(150, 520)
        ax.legend(fontsize=6, loc="upper left")
    ax.set_title("N_nc = 0, ideal engine: the additions on and off (mean of seeds)", fontsize=9)
    ax.set_ylabel("total path length (m)")
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def fig5_eps(path: Path, data: Runs, info: Info) -> Path:
    """Fig. 5: minimum pair distance over time for each measurement error eps."""
    plt = _pyplot()
    fig, where, _ = _grid(info, 4.0, 3.0)
    fig.subplots_adjust(hspace=0.4)
    cmap = plt.get_cmap("coolwarm")
    for s, ax in where.items():
        runs = sorted(data[s]["eps"], key=lambda r: r["values"]["controller.measurement_error"])
        epss = [r["values"]["controller.measurement_error"] for r in runs]
        lo, hi = min(epss), max(epss)
        for r, eps in zip(runs, epss):
            tr = r["traj"]
            ax.plot(tr["t"], tr["min_distance"], color=cmap((eps - lo) / (hi - lo) if hi > lo else 0.0), lw=0.9,
                    label=f"eps = {eps:g}" if eps in (lo, hi) else None)
        ds = runs[0]["summary"]["safety_distance_m"]
        low = min(r["summary"]["min_pair_distance_m"] for r in runs)
        ax.axhline(ds, color="k", ls=":", lw=1.2, label="d_s")
        ax.set_xlim(0, max(_tmax(r) for r in runs))
        ax.set_ylim(0, 6)
        ax.set_xlabel("t (s)", fontsize=8)
        ax.set_title(f"Fig. 5: {info[s].label}\neps {lo:g} (blue) .. {hi:g} (red), lowest {low:.3f} m", fontsize=8)
        ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    return _save(fig, path)


def fig6_qp_size(path: Path, data: Runs, info: Info) -> Path:
    """Remark 1 measured: rows in the QP against N_nc, and what a row costs in solve time."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.6))
    for s, i in info.items():
        runs = data[s]["noncooperative"]
        _band(axes[0], runs, "fleet.noncooperative", "neighbors_mean", i.color, None, marker="x", band=False,
              ls=":")
        _band(axes[0], runs, "fleet.noncooperative", "qp_pair_rows_mean", i.color, i.label, band=False, ls=i.style)
        _band(axes[1], runs, "fleet.noncooperative", "pair_rows_saved_fraction", i.color, i.label, ls=i.style)
        rows = np.concatenate([r["traj"]["n_pair_rows"].ravel() for r in runs])
        us = np.concatenate([r["traj"]["solve_time_us"].ravel() for r in runs])
        ks = [k for k in range(int(rows.max()) + 1) if np.count_nonzero(rows == k) >= 20]
        med = [float(np.median(us[rows == k])) for k in ks]
        q1 = [float(np.percentile(us[rows == k], 25)) for k in ks]
        q3 = [float(np.percentile(us[rows == k], 75)) for k in ks]
        axes[2].errorbar(np.array(ks) + 6, med, yerr=[np.subtract(med, q1), np.subtract(q3, med)], marker="o",
                         ms=3.5, capsize=3, color=i.color, ls=i.style, label=i.label)
    axes[0].plot([], [], "kx:", lw=0.8, label="neighbours inside R_s (each would be a row)")
    axes[0].plot([], [], "ko-", lw=0.8, label="pair rows (11e) in the QP")
    axes[0].set_title("pair rows per agent-step vs N_nc\n(QP rows = 6 + pair rows)", fontsize=9)
    axes[0].set_ylabel("rows per agent-step (run mean)")
    axes[1].set_title("fraction of neighbour rows dropped (Remark 1)", fontsize=9)
    axes[1].set_ylabel("dropped / neighbours")
    solvers = sorted({r["summary"]["solver"] for s in data for r in data[s]["noncooperative"]})
    axes[2].set_title(f"QP solve time vs QP rows, solver {'/'.join(solvers)}\n(median, quartiles, every agent-step)",
                      fontsize=9)
    axes[2].set_ylabel("us per solve (this machine)")
    axes[2].set_xlabel("rows in the QP")
    axes[0].set_xlabel("N_nc")
    axes[1].set_xlabel("N_nc")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    return _save(fig, path)


def fig7_arrival_vs_T(path: Path, data: Runs, info: Info) -> Path:
    """Arrival time of every agent against the fixed time T (with arrival = T)."""
    groups = [[s for s, i in info.items() if i.configuration != "diffdrive"],
              [s for s, i in info.items() if i.configuration == "diffdrive"]]
    groups = [g for g in groups if g]
    fig, axes = _panels(len(groups), 5.0, 3.9, sharey=False)
    for ax, ss in zip(axes, groups):
        Ts: list[float] = []
        for k, s in enumerate(ss):
            for r in data[s]["fixed_time"]:
                T = r["values"]["controller.fixed_time"]
                first = r is data[s]["fixed_time"][0]
                Ts.append(T)
                arr = [a for a in r["summary"]["arrival_time_s"] if a is not None]
                off = (k - (len(ss) - 1) / 2) * 0.012 * max(Ts)
                ax.plot(np.full(len(arr), T + off), arr, "_", color=info[s].color, ms=7,
                        mew=1.6 if info[s].preset == "default" else 0.8, label=info[s].label if first else None)
                miss = sum(a is None for a in r["summary"]["arrival_time_s"])
                if miss:
                    ax.annotate(f"{miss} not arrived", (T, T), fontsize=6, color=info[s].color)
        hi = max(Ts)
        ax.plot([0, hi * 1.08], [0, hi * 1.08], "r:", lw=1.2, label="arrival = T")
        r0 = data[ss[0]]["base"][0]
        dist = np.linalg.norm(r0["traj"]["goal"] - r0["traj"]["start"][:, :2], axis=1)
        speed = max(float(np.linalg.norm(r0["traj"]["command"], axis=2).max()), 1e-9)
        ax.axhline(float(dist.max()) / speed, color="0.4", ls="--", lw=0.8,
                   label=f"longest swap / top speed ({speed:.3g} m/s)")
        ax.set_xlabel("fixed time T (s)")
        ax.set_title("arrival time vs the fixed time T", fontsize=9)
        ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("arrival time of each agent (s)")
    return _save(fig, path)


def _variants(data: Runs, info: Info) -> list[tuple[str, list[dict]]]:
    """(label, runs) of the additions evidence: the default preset with the filter and the smoothing
    on and off, then the paper preset alone and with one addition back on (ideal engine, N_nc = 0)."""
    out: list[tuple[str, list[dict]]] = []
    for s, i in info.items():
        if i.configuration != "ideal":
            continue
        d = data[s]
        if "additions" in d:
            groups: dict = {}
            for r in d["additions"]:
                v = r["values"]
                groups.setdefault((v["controller.velocity_filter"], v["controller.weight_smoothing"]), []).append(r)
            out += [(f"default\nfilter {f:g}\nsmooth {w:g}", groups[k]) for k in sorted(groups, reverse=True)
                    for f, w in [k]]
        withs = [name for name in d if name.startswith("paper_with_")]
        if withs:
            out.append(("paper", [r for r in d["noncooperative"] if r["values"]["fleet.noncooperative"] == 0]))
            out += [(f"paper +\n{name.removeprefix('paper_with_').replace('_', chr(10))}", d[name]) for name in withs]
    return out


def fig8_additions(path: Path, data: Runs, info: Info) -> Path:
    """Which addition does what (ideal engine, N_nc = 0): every run's min distance, and path length
    raw and resampled, for the default preset with the filter / smoothing off and the paper preset
    with one addition back on."""
    plt = _pyplot()
    variants = _variants(data, info)
    fig, axes = plt.subplots(1, 2, figsize=(15.0, 3.9))
    if not variants:
        for ax in axes:
            ax.text(0.5, 0.5, "no additions sweeps in this reproduction", ha="center", transform=ax.transAxes)
        return _save(fig, path)
    x = np.arange(len(variants))
    names = [n for n, _ in variants]
    ds = min(r["summary"]["safety_distance_m"] for _, runs in variants for r in runs)
    for k, (_, runs) in enumerate(variants):
        d = [r["summary"]["min_pair_distance_m"] for r in runs]
        coll = [r["summary"]["collisions"] > 0 for r in runs]
        axes[0].scatter(np.full(len(d), k), d, c=["tab:red" if c else "tab:blue" for c in coll], s=14, zorder=3)
    axes[0].axhline(ds, color="k", ls=":", lw=1.0, label="d_s")
    axes[0].scatter([], [], c="tab:blue", s=14, label="run without collision")
    axes[0].scatter([], [], c="tab:red", s=14, label="run with a collision")
    axes[0].set_ylabel("min pair distance of the run (m)")
    axes[0].set_title("safety: every run's minimum distance", fontsize=9)
    raw = [np.mean([r["summary"]["total_path_length_m"] for r in runs]) for _, runs in variants]
    coarse = [np.mean([r["summary"]["total_path_length_coarse_m"] for r in runs]) for _, runs in variants]
    axes[1].bar(x - 0.2, raw, 0.4, color="tab:blue", label="raw (every 10 ms)")
    axes[1].bar(x + 0.2, coarse, 0.4, color="tab:cyan", label="resampled every 100 ms")
    axes[1].axhspan(*PAPER_FIG4, color="0.85", alpha=0.5, lw=0, label="paper's Fig. 4 range")
    axes[1].set_ylim(150, 500)
    axes[1].set_ylabel("total path length, mean of seeds (m)")
    axes[1].set_title("chatter: path length raw and resampled", fontsize=9)
    for ax, loc in zip(axes, ("lower right", "upper left")):
        ax.set_xticks(x)
        ax.set_xticklabels(names, fontsize=7)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7, loc=loc)
    fig.suptitle("the additions on and off, ideal engine, N_nc = 0", fontsize=9)
    return _save(fig, path)


def draw_all(fig_dir: Path, data: Runs, scenes: dict[str, Scene], info: Info, shown: Sequence[int]) -> list[Path]:
    """Every figure into ``fig_dir``; returns their paths."""
    return [
        fig1_paths(fig_dir / "fig1_paths.png", data, scenes, info, shown),
        fig2_inputs(fig_dir / "fig2_inputs.png", data, scenes, info),
        fig3_min_distance(fig_dir / "fig3_min_distance.png", data, info),
        fig4_path_length(fig_dir / "fig4_path_length.png", data, info),
        fig5_eps(fig_dir / "fig5_eps.png", data, info),
        fig6_qp_size(fig_dir / "fig6_qp_size.png", data, info),
        fig7_arrival_vs_T(fig_dir / "fig7_arrival_vs_T.png", data, info),
        fig8_additions(fig_dir / "fig8_additions.png", data, info),
    ]
