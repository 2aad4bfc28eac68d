"""The reachable floor against the behaviour before it, on MuJoCo: docs/estimation.md, "Reachable rows".

    python benchmarks/reachability_table.py [--engine mujoco|ideal] [--jsonl OUT.jsonl] [SCENE ...]

For every scene (default: the five of the page) at its own eps and at the other of 0.1 / 0.2,
runs "before" (``estimator = "raw"``, ``row_reachability = "none"``: main's behaviour), raw +
floor and set-membership + floor, and at the scene's eps also set-membership + floor with
``reach_budget = 0``; one run at a time, recording off.  Prints the page's markdown table and
appends one JSON line per run to ``--jsonl``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

from ftcbf_mj.api import run
from ftcbf_mj.options import ENGINES

ROOT = Path(__file__).resolve().parents[1]
SCENES = ("paper_antipodal", "mixed_crossing", "paper_antipodal_diffdrive", "dense_random", "diffdrive_100")
EPS, EST, ROWS, BUDGET = ("controller.measurement_error", "controller.estimator", "controller.row_reachability",
                          "controller.reach_budget")


def variants(scene_eps: float) -> list[dict]:
    """The override sets of one scene (module doc)."""
    out = []
    for eps in (scene_eps, 0.2 if scene_eps == 0.1 else 0.1):
        out += [{EPS: eps, EST: "raw", ROWS: "none"}, {EPS: eps, EST: "raw", ROWS: "floor"},
                {EPS: eps, EST: "set_membership", ROWS: "floor"}]
        if eps == scene_eps:
            out.append({EPS: eps, EST: "set_membership", ROWS: "floor", BUDGET: 0.0})
    return out


def one(path: Path, engine: str, overrides: dict) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = run(path, engine=engine, recording=False, overrides=overrides).summary
    arr = [a for a in s["arrival_time_s"] if a is not None]
    return dict(scene=s["scene"], set=overrides, fallbacks=s["qp_failures"], solves=s["qp_solves"],
                by_cause=s["qp_fallbacks_by_cause"], min_pair=s["min_pair_distance_m"],
                goals=f'{s["goals_reached"]}/{s["n_agents"]}', last_arrival=max(arr) if arr else None,
                path=s["total_path_length_m"], deadlocks=s["deadlocks"], rows_lifted=s["rows_lifted"],
                lift_closing_m=s["row_lift_closing_m"], excess_max=s["fallback_pair_excess_max_m_s"])


def label(o: dict) -> str:
    if o[ROWS] == "none":
        return f"before: {o[EST]}, none"
    return f"{o[EST]} + floor" + (f" (budget {o[BUDGET]:g})" if BUDGET in o else "")


def table_row(r: dict) -> str:
    c = ", ".join(f"{k} {v}" for k, v in r["by_cause"].items() if v) or "-"
    la = f'{r["last_arrival"]:.2f}' if r["last_arrival"] else "-"
    return (f'| {r["scene"]} | {r["set"][EPS]:g} | {label(r["set"])} | {r["fallbacks"]} / {r["solves"]} '
            f'({100 * r["fallbacks"] / r["solves"]:.2f} %) | {c} | {r["rows_lifted"]} | {r["lift_closing_m"]:.3f} | '
            f'{r["excess_max"]:.3f} | {r["min_pair"]:.3f} | {r["goals"]} | {la} | {r["deadlocks"]} |')


HEADER = ("| scene | eps | rows | fallbacks / QPs | by cause | rows lifted | lift closing (m) | "
          "fallback excess max (m/s) | min pair (m) | goals | last arrival (s) | deadlock episodes |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*")
    ap.add_argument("--engine", default="mujoco", choices=ENGINES)
    ap.add_argument("--jsonl", type=Path)
    a = ap.parse_args(argv)
    print(HEADER)
    for name in a.scenes or SCENES:
        path = ROOT / "scenes" / f"{name}.toml"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from ftcbf_mj.scene import load_scene
            eps = load_scene(path).agents[0].controller.measurement_error
        for o in variants(eps):
            r = one(path, a.engine, o)
            if a.jsonl:
                with a.jsonl.open("a") as f:
                    f.write(json.dumps(r) + "\n")
            print(table_row(r), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
