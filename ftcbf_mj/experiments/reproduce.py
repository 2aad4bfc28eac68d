"""``ftcbf-mj reproduce``: the paper's Section V (Figs. 1-5) from fresh runs, in both controller presets.

Every figure comes from sweeps run through :mod:`ftcbf_mj.experiments.sweep` (one process pool
for all of them), one set per *series*: a controller preset (:data:`ftcbf_mj.options.
CONTROLLER_PRESETS`: ``default``, this project's controller, and ``paper``, QP (11) as printed)
times a reproduction configuration (:data:`CONFIGURATIONS`; ``--engines`` names them):

* ``ideal``: exact single integrators on the ideal engine (the paper's setting);
* ``mujoco``: holonomic MuJoCo robots (mass, velocity actuators, contacts);
* ``diffdrive``: differential-drive MuJoCo robots, if ``scenes/paper_antipodal_diffdrive.toml``
  exists (near-identity point, wheel-speed limits in the QP).

Sweeps per series (``OUT/<preset>/<configuration>/<part>/`` are ordinary, resumable sweep
folders): ``base`` (Figs. 1-3), ``noncooperative`` (Fig. 4 and Remark 1: ``fleet.noncooperative``
= N_nc, several seeds), ``eps`` (Fig. 5), ``fixed_time`` (arrival vs T).  On the ideal
configuration of the default preset three more sweeps are the evidence for Fig. 4:
``uncontrolled`` (agents that ignore the others), ``plain_policy`` (the paper's plain dropping
test with every other addition on) and ``additions`` (the velocity filter and the smoothing cost
each on and off, N_nc = 0); on the ideal configuration of the paper preset, one sweep per
addition of :data:`PAPER_WITH` turns that one back on (``paper_with_<key>``, N_nc = 0).  Figures go to ``OUT/figures/``, the numbers to ``OUT/report.json``
and ``OUT/report.md`` (:mod:`.reproduce_report`).
"""

from __future__ import annotations

import json
import os
import time
import warnings
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..api import check_out_dir
from ..catalog import scenes_dir as shipped_scenes_dir
from ..errors import SceneError, UsageError
from ..options import CONTROLLER_PRESETS
from ..scene import Scene, SceneWarning, load_scene
from . import plots
from .reproduce_report import build_report, report_markdown
from .sweep import LocalPool, Sweep, SweepOutcome, load_sweep, run_sweep

# The reproduction configurations: which physics and robots the paper's sweeps run on (not
# options.ENGINES: "diffdrive" is the MuJoCo engine with differential-drive robots).
CONFIGURATIONS = ("ideal", "mujoco", "diffdrive")
CONFIGURATION_LABEL = {"ideal": "ideal engine", "mujoco": "MuJoCo holonomic", "diffdrive": "MuJoCo diff-drive"}
CONFIGURATION_COLOR = {"ideal": "tab:blue", "mujoco": "tab:orange", "diffdrive": "tab:green"}
PRESET_STYLE = {"default": "-", "paper": "--"}  # line style of each preset's curves
SCENE_OF = {"ideal": "paper_antipodal.toml", "mujoco": "paper_antipodal.toml",
            "diffdrive": "paper_antipodal_diffdrive.toml"}
ENGINE_OF = {"ideal": "ideal", "mujoco": "mujoco", "diffdrive": "mujoco"}  # the physics engine of each
SHOWN_SAFE_SETS = (0, 3, 7, 9)  # the paper's Fig. 1 shows agents 1, 4, 8 and 10
# The paper preset with one of this project's additions back on (its default value), one sweep each
# ("paper_with_<key>", ideal engine, N_nc = 0): which addition buys the safety, which the smoothness.
PAPER_WITH = {"slack_bounds": "discrete", "neighbor_policy": "noncooperative", "inside_reach": "robust",
              "velocity_filter": 0.03, "weight_smoothing": 0.3}


def series_id(preset: str, configuration: str) -> str:
    """The name of one series: ``"<preset>/<configuration>"`` (also its output folder)."""
    return f"{preset}/{configuration}"


def series_label(preset: str, configuration: str) -> str:
    return f"{CONFIGURATION_LABEL[configuration]}, {preset}"


def scenes_dir() -> Path:
    """Where the paper scenes are: ``$FTCBF_MJ_SCENES``, else the shipped scenes (:func:`ftcbf_mj.catalog.scenes_dir`)."""
    env = os.environ.get("FTCBF_MJ_SCENES")
    path = Path(env).expanduser() if env else shipped_scenes_dir()
    if not (path / "paper_antipodal.toml").is_file():
        raise SceneError("reproduce", "scenes", f"paper_antipodal.toml not found in {path} "
                                                "(set FTCBF_MJ_SCENES to the scenes folder)")
    return path


def plan(quick: bool) -> dict:
    """The grids: full (the docs' figures) or quick (a smoke test)."""
    if quick:
        return {"seeds": [1, 2], "n_nc": [0, 5, 10], "eps": [0.05, 0.2, 0.5], "T": [2.0, 5.0],
                "evidence_seeds": [1]}
    return {"seeds": [1, 2, 3, 4, 5], "n_nc": list(range(11)),
            "eps": [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5],
            "T": [1.0, 1.5, 2.0, 3.0, 5.0, 8.0], "evidence_seeds": [1, 2, 3]}


def diffdrive_plan(p: dict, quick: bool) -> dict:
    """The lighter grid of the diff-drive configuration, whose runs last 35 s (T = 30 s, 2 m/s robots).

    Its cost is in docs/design-notes/experiments.md."""
    if quick:
        return {**p, "seeds": [1], "n_nc": [0, 10], "eps": [0.05, 0.5], "T": [20.0, 30.0]}
    return {**p, "seeds": [1, 2], "n_nc": [0, 5, 10], "eps": [0.05, 0.2, 0.35, 0.5],
            "T": [15.0, 20.0, 30.0]}


def _sweeps(preset: str, configuration: str, p: dict, quick: bool) -> dict[str, dict]:
    """The sweeps (as sweep dicts) of one series."""
    scene = SCENE_OF[configuration]
    fixed = {"engine": ENGINE_OF[configuration]}
    if preset != "default":
        fixed["controller.preset"] = preset
    if configuration == "diffdrive":
        p = diffdrive_plan(p, quick)
    out = {
        "base": {"scene": scene, "seeds": [1], "set": fixed},
        "noncooperative": {"scene": scene, "seeds": p["seeds"], "set": fixed,
                           "grid": {"fleet.noncooperative": p["n_nc"]}},
        "eps": {"scene": scene, "seeds": [1], "set": fixed, "grid": {"controller.measurement_error": p["eps"]}},
        "fixed_time": {"scene": scene, "seeds": [1], "set": {**fixed, "duration": max(p["T"]) + 2.0},
                       "grid": {"controller.fixed_time": p["T"]}},
    }
    if configuration == "ideal" and preset == "paper":
        for key, value in PAPER_WITH.items():
            out[f"paper_with_{key}"] = {"scene": scene, "seeds": p["evidence_seeds"] if quick else p["seeds"],
                                        "set": {**fixed, f"controller.{key}": value}}
    if configuration == "ideal" and preset == "default":
        out["uncontrolled"] = {"scene": scene, "seeds": p["evidence_seeds"], "set": fixed,
                               "grid": {"fleet.uncontrolled": p["n_nc"]}}
        out["plain_policy"] = {"scene": scene, "seeds": p["evidence_seeds"],
                               "set": {**fixed, "controller.neighbor_policy": "noncooperative_plain"},
                               "grid": {"fleet.noncooperative": p["n_nc"]}}
        out["additions"] = {"scene": scene, "seeds": p["evidence_seeds"], "set": fixed,
                            "grid": {"controller.velocity_filter": [0.0, 0.03],
                                     "controller.weight_smoothing": [0.0, 0.3]}}
    return out


TRAJECTORY_KEYS = ("t", "position", "command", "min_distance", "n_rows", "n_pair_rows", "n_neighbors",
                   "solve_time_us", "goal", "start", "wheel_speed", "delta1", "V")


def _load_runs(out: Path, sweep: Sweep) -> list[dict]:
    """Every run of a finished sweep: its values, seed, summary and trajectory."""
    runs = []
    for spec in sweep.runs:
        d = out / "runs" / spec.run_id
        summary = json.loads((d / "summary.json").read_text())
        with np.load(d / "trajectory.npz") as z:
            traj = {k: z[k] for k in TRAJECTORY_KEYS}
        runs.append({"values": spec.values, "seed": spec.seed, "summary": summary, "traj": traj, "dir": d})
    return runs


def _names(given: str | Sequence[str] | None, known: Sequence[str], flag: str) -> list[str] | None:
    """A comma list or sequence of names, each checked against ``known``; None when not given."""
    if not given:
        return None
    names = given.split(",") if isinstance(given, str) else list(given)
    wanted = [e.strip() for e in names if e.strip()]
    for e in wanted:
        if e not in known:
            raise UsageError(flag, f"{e}: unknown name (known: {', '.join(known)})")
    return wanted


def reproduce(
    out_dir: str | Path,
    *,
    quick: bool = False,
    workers: int | None = None,
    engines: str | Sequence[str] | None = None,
    presets: str | Sequence[str] | None = None,
    progress: bool = True,
    should_stop: Callable[[], bool] | None = None,
    log: Callable[[str], None] = print,
    before_runs: Callable[[], None] | None = None,
) -> dict:
    """Run (or resume) every sweep, then draw the figures and write the report.

    ``engines``: the configurations to run (names of :data:`CONFIGURATIONS`, as a sequence or a
    comma list; default: every one whose scene is there); ``presets``: the controller presets
    (default: every one).  Returns the report (``{"interrupted": True}`` if ``should_stop`` ended
    it; the finished runs are kept for a resume).  Every input and ``out_dir`` are checked before
    anything is written; ``before_runs`` is then called once.
    """
    out = Path(out_dir)
    sdir = scenes_dir()
    available = [e for e in CONFIGURATIONS if (sdir / SCENE_OF[e]).is_file()]
    chosen = _names(engines, CONFIGURATIONS, "--engines") or available
    for e in chosen:
        if e not in available:
            raise UsageError("--engines", f"{e}: needs scenes/{SCENE_OF[e]}, which is not there")
    chosen_presets = _names(presets, CONTROLLER_PRESETS, "--presets") or list(CONTROLLER_PRESETS)
    p = plan(quick)
    series = [(pr, e) for pr in chosen_presets for e in chosen]
    # validate every sweep before the first run starts; a scene warning (the paper preset's) once
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sweeps = {series_id(pr, e): {name: load_sweep(spec, base_dir=sdir)
                                     for name, spec in _sweeps(pr, e, p, quick).items()} for pr, e in series}
    for message in dict.fromkeys(str(w.message) for w in caught):
        warnings.warn(message, SceneWarning, stacklevel=2)
    check_out_dir(out)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise UsageError("--workers", f"must be an integer >= 1, got {workers!r}")
    if before_runs is not None:
        before_runs()
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    timing: dict[str, dict[str, float]] = {}
    counts: dict[str, int] = {}
    with LocalPool(workers) as pool:  # one pool for every sweep: workers start once
        for pr, e in series:
            sid = series_id(pr, e)
            timing[sid] = {}
            for name, sw in sweeps[sid].items():
                log(f"reproduce: {series_label(pr, e)}: {name} ({len(sw.runs)} runs)")
                res = run_sweep(sw, out / sid / name, progress=progress, should_stop=should_stop, pool=pool)
                timing[sid][name] = _accumulate_time(out / sid / name, res)
                counts[f"{sid}/{name}"] = len(sw.runs)
                if res.interrupted:
                    return {"interrupted": True}
                if res.failed:
                    raise SceneError("reproduce", f"{sid}/{name}", f"{res.failed} run(s) failed: see {res.csv_path}")
    data = {series_id(pr, e): {name: _load_runs(out / series_id(pr, e) / name, sw)
                               for name, sw in sweeps[series_id(pr, e)].items()} for pr, e in series}
    fig_dir = out / "figures"
    fig_dir.mkdir(exist_ok=True)
    scenes = {series_id(pr, e): _base_scene(sdir / SCENE_OF[e], data[series_id(pr, e)]["base"][0]) for pr, e in series}
    info = {series_id(pr, e): plots.SeriesInfo(preset=pr, configuration=e, label=series_label(pr, e),
                                               color=CONFIGURATION_COLOR[e], style=PRESET_STYLE.get(pr, ":"))
            for pr, e in series}
    figures = plots.draw_all(fig_dir, data, scenes, info, SHOWN_SAFE_SETS)
    report = build_report(data, {sid: (i.preset, i.configuration) for sid, i in info.items()}, p, timing, counts,
                          quick)
    report["wall_time_total_s"] = time.monotonic() - t_start
    report["figures"] = [str(f.relative_to(out)) for f in figures]
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(report) + "\n")
    log(report_markdown(report))
    log(f"reproduce: figures in {fig_dir}, numbers in {out / 'report.json'}")
    return report


def _accumulate_time(folder: Path, res: SweepOutcome) -> float:
    """Wall time spent running this sweep, summed over invocations (a resume adds only what it ran)."""
    f = folder / "run_time.json"
    try:
        prev = json.loads(f.read_text()) if f.is_file() else {}
    except ValueError:
        prev = {}
    if res.skipped == 0:
        prev = {}
    total = float(prev.get("wall_time_s", 0.0)) + (res.wall_time_s if res.ran else 0.0)
    f.write_text(json.dumps({"wall_time_s": total, "runs": res.planned}) + "\n")
    return total


def _base_scene(path: Path, run: dict) -> Scene:
    return load_scene(path, {**{"engine": "ideal"}, "seed": run["seed"]})
