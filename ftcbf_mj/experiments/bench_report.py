"""The bench's report: the table of every case and the ratios that matter, from the same run.

Rows come from :func:`ftcbf_mj.experiments.bench.run_bench` (one per case and repeat).  With
several repeats a row of the table is the median of a case's repeats, and each ratio is the
median over repeats of the ratio within one repeat (the two cases of a ratio ran next to each
other, so a drift in the machine's speed cancels).  Ratios, per robot kind and N:

* ``whole/nominal``: a controller's whole run (process CPU s: engine build, set-up, steps,
  recording) over the nominal run's; ``loop/nominal``: the same without the set-up (engine build,
  controller set-up).  The compiled kernels are loaded before either (``kload``, a fixed cost of a
  process, about 0.6 s with the warm-up run that loads them);
* ``whole/floor``: the same over a floor made of the nominal run's non-physics parts and this
  run's own physics: the nominal robots drive through each other, and their contacts make
  MuJoCo's step dearer than the avoiding controllers' (the floor would otherwise sink below
  what an avoiding controller pays for physics alone);
* ``ctrl/orca``: a controller's cost (neighbours + assembly + solve, us per agent-step) over ORCA's
  (its set-up + RVO2's step);
* ``rec on/off``: the distributed controller's whole run with the recording over without it;
* ``lin (/N=1000)``: a controller's whole-run cost per agent-step over the same at N = 1000;
* ``wall whole/nominal``: the first ratio on wall time (inflated when the machine is busy).
"""

from __future__ import annotations

import statistics
from typing import Callable

COLUMNS = [
    ("kind", "{}", 9), ("n", "{}", 5), ("controller", "{}", 11), ("recording", "{}", 3), ("sim_s", "{:.1f}", 4),
    ("neighbors_us", "{:.2f}", 6), ("assembly_us", "{:.2f}", 6), ("solve_us", "{:.2f}", 6),
    ("controller_us", "{:.2f}", 6), ("physics_us", "{:.2f}", 6), ("metrics_us", "{:.2f}", 6),
    ("recording_us", "{:.2f}", 6), ("other_us", "{:.2f}", 6), ("setup_us", "{:.2f}", 6), ("total_us", "{:.2f}", 7),
    ("kernel_load_s", "{:.2f}", 5),
    ("physics_us_robot_step", "{:.2f}", 6), ("rtf", "{:.2f}", 6), ("rtf_cpu", "{:.2f}", 6),
    ("peak_rss_mb", "{:.0f}", 6), ("min_distance_m", "{:.3f}", 6), ("collisions", "{}", 5),
    ("arrived", "{}", 6), ("last_arrival_s", "{:.2f}", 6), ("fallbacks", "{}", 6), ("load_avg", "{:.1f}", 4),
]
HEADERS = {"neighbors_us": "nbr", "assembly_us": "asm", "solve_us": "solve", "controller_us": "ctrl",
           "physics_us": "phys", "metrics_us": "metr", "recording_us": "rec", "other_us": "other", "setup_us": "setup",
           "total_us": "total", "kernel_load_s": "kload", "physics_us_robot_step": "ph/rs", "rtf_cpu": "rtfc", "peak_rss_mb": "MB",
           "min_distance_m": "dmin", "collisions": "coll", "arrived": "arr", "last_arrival_s": "t_arr",
           "fallbacks": "fb", "load_avg": "load", "sim_s": "sim", "recording": "rec"}

LEGEND = """\
us per agent-step (one control step of one agent), process CPU time: nbr = neighbour search, asm = QP assembly
(baselines: their set-up), solve = QP solve (orca: RVO2's step; centralized: one OSQP QP over all agents),
ctrl = nbr + asm + solve, phys = MuJoCo (5 physics steps per control step), metr = safety metrics, rec =
recording (Rerun, incl. closing the file), other = the rest of the steps (sensing, the trace, the loop), setup =
engine build and controller set-up, total = the whole run; kload = CPU s of the warm-up that loads the
compiled kernels from numba's cache before the run (as `ftcbf-mj run` does; not in total); ph/rs = physics us per robot per physics step; rtf = simulated s / wall s,
rtfc = the same on CPU time; MB = peak RSS of the case's process; dmin = minimum centre distance over every
physics substep (d_s = 0.5); coll = robot-robot contact events; arr = robots that reached their goal; t_arr =
last arrival (s); fb = QP fallbacks; load = 1-min load average when the case ended (2 cores)."""


def _key(r: dict) -> tuple:
    return (r.get("kind"), r.get("n"), r.get("controller"), bool(r.get("recording")))


def median_rows(rows: list[dict]) -> list[dict]:
    """One row per case: the median of its repeats' numbers (the first repeat's other fields)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_key(r), []).append(r)
    out = []
    for grp in groups.values():
        ok = [r for r in grp if "error" not in r]
        if not ok:
            out.append(grp[0])
            continue
        m = dict(ok[0])
        for k, v in ok[0].items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                vals = [r[k] for r in ok if isinstance(r.get(k), (int, float))]
                m[k] = statistics.median(vals)
        m["repeats"] = len(ok)
        out.append(m)
    return out


def _fmt(v, fmt: str) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float) and fmt == "{}":
        return f"{v:.0f}" if v == int(v) else f"{v:.2f}"
    return fmt.format(v)


def format_table(rows: list[dict]) -> str:
    """The rows as a fixed-width table (header line first; a failed case is one ERROR line)."""
    out = ["  ".join(f"{HEADERS.get(k, k):>{w}}" for k, _, w in COLUMNS)]
    for r in rows:
        if "error" in r:
            out.append(f"{r.get('kind', '?'):>9}  {r.get('n', '?'):>5}  {r.get('controller', '?'):>11}  "
                       f"ERROR {r['error']}")
            continue
        out.append("  ".join(f"{_fmt(r.get(k), fmt):>{w}}" for k, fmt, w in COLUMNS))
    return "\n".join(out)


def _ratio(rows: list[dict], num: Callable[[dict], bool], den: Callable[[dict], bool], field: str,
           per_agent_step: bool = False) -> float | None:
    """Median over repeats of num[field] / den[field], both cases of the same repeat."""
    vals = []
    for rep in sorted({r.get("repeat", 0) for r in rows}):
        a = [r for r in rows if r.get("repeat", 0) == rep and "error" not in r and num(r)]
        b = [r for r in rows if r.get("repeat", 0) == rep and "error" not in r and den(r)]
        if a and b and b[0][field] > 0:
            x, y = a[0][field], b[0][field]
            if per_agent_step:
                x, y = x / (a[0]["n"] * a[0]["steps"]), y / (b[0]["n"] * b[0]["steps"])
            vals.append(x / y)
    return statistics.median(vals) if vals else None


def _floor_ratio(rows: list[dict], num: Callable[[dict], bool], nominal: Callable[[dict], bool]) -> float | None:
    """Median over repeats of cpu / (nominal cpu - nominal physics + own physics), same repeat."""
    vals = []
    for rep in sorted({r.get("repeat", 0) for r in rows}):
        a = [r for r in rows if r.get("repeat", 0) == rep and "error" not in r and num(r)]
        b = [r for r in rows if r.get("repeat", 0) == rep and "error" not in r and nominal(r)]
        if a and b and "physics_us" in a[0] and "physics_us" in b[0]:
            x, y = a[0], b[0]
            phys = lambda r: r["physics_us"] * r["n"] * r["steps"] * 1e-6  # noqa: E731
            floor = y["cpu_s"] - phys(y) + phys(x)
            if floor > 0:
                vals.append(x["cpu_s"] / floor)
    return statistics.median(vals) if vals else None


def ratios(rows: list[dict]) -> list[dict]:
    """Every ratio of the module doc that the rows allow, one dict per (kind, N, controller)."""
    out = []
    cases = sorted({_key(r)[:3] for r in rows if "error" not in r}, key=lambda k: (k[0], k[1], k[2]))
    for kind, n, ctrl in cases:
        def case(c: str, rec: bool = False, size: int = n) -> Callable[[dict], bool]:
            return lambda r: r["kind"] == kind and r["n"] == size and r["controller"] == c and \
                bool(r.get("recording")) == rec
        me = case(ctrl)
        out.append({
            "kind": kind, "n": n, "controller": ctrl,
            "whole/nominal": _ratio(rows, me, case("nominal"), "cpu_s"),
            "loop/nominal": _ratio(rows, me, case("nominal"), "loop_cpu_s"),
            "whole/floor": _floor_ratio(rows, me, case("nominal")),
            "wall whole/nominal": _ratio(rows, me, case("nominal"), "wall_s"),
            "ctrl/orca": _ratio(rows, me, case("orca"), "controller_us"),
            "rec on/off": _ratio(rows, case(ctrl, True), me, "loop_cpu_s"),
            "lin (/N=1000)": _ratio(rows, me, case(ctrl, size=1000), "loop_cpu_s", per_agent_step=True)
            if n != 1000 else None,
        })
    return out


RATIO_COLUMNS = ("whole/nominal", "loop/nominal", "whole/floor", "ctrl/orca", "rec on/off", "lin (/N=1000)", "wall whole/nominal")
RATIO_LEGEND = """\
ratios, each the median over repeats of the two cases' ratio within one repeat: whole/nominal = whole run's process
CPU s over the nominal run's; loop/nominal = the same without the set-up (engine build, controller); whole/floor =
over the nominal run with this run's physics in place of its own (nominal robots collide: dearer physics); ctrl/orca =
controller us per agent-step over ORCA's; rec on/off = the loop with the recording over without; lin = loop CPU per
agent-step over the same controller's at N = 1000; wall whole/nominal = the first on wall time (noisy when busy)."""


def format_ratios(rs: list[dict]) -> str:
    """The ratios as a fixed-width table ("-" where the run had no case to compare with)."""
    head = f"{'kind':>9}  {'n':>5}  {'controller':>11}  " + "  ".join(f"{c:>14}" for c in RATIO_COLUMNS)
    lines = [head]
    for r in rs:
        cells = ["-" if r[c] is None else f"{r[c]:.3f}" for c in RATIO_COLUMNS]
        lines.append(f"{r['kind']:>9}  {r['n']:>5}  {r['controller']:>11}  " + "  ".join(f"{c:>14}" for c in cells))
    return "\n".join(lines)
