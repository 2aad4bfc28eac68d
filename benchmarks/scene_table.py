"""Run every shipped scene on MuJoCo with ``--check``'s checks and print the README's table rows.

    python benchmarks/scene_table.py [scenes/*.toml ...] [--engine mujoco|ideal] [--set KEY=VALUE ...]

One row per scene: min distance, contacts, arrivals, QP fallbacks over solves, safe-set exits,
the wall-clock real-time factor and whether ``--check`` passes.  Recording is off (as in the
README's table).  Wall-clock figures vary with the machine's load; the rest is deterministic.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ftcbf_mj.api import run
from ftcbf_mj.options import ENGINES

ROOT = Path(__file__).resolve().parents[1]


def row(path: Path, engine: str, overrides: list[str]) -> str:
    res = run(path, engine=engine, recording=False, overrides=overrides or None)
    s = res.summary
    arr = [a for a in s["arrival_time_s"] if a is not None]
    last = f" by {max(arr):.1f} s" if arr else ""
    ok = "pass" if not res.problems else "FAIL: " + "; ".join(res.problems)
    return (f"| `{s['scene']}` | {s['min_pair_distance_m']:.3f} m | {s['collisions']} | "
            f"{s['goals_reached']}/{s['n_agents']}{last} (T = {s['fixed_time_s']:g}) | "
            f"{s['qp_failures']} / {s['qp_solves']} | {s['safe_set_violations']} | "
            f"{s['real_time_factor']:.1f} | {ok} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", type=Path)
    ap.add_argument("--engine", default="mujoco", choices=ENGINES)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)")
    a = ap.parse_args(argv)
    scenes = a.scenes or sorted((ROOT / "scenes").glob("*.toml"))
    print("| scene | min distance | contacts | arrived | QP fallbacks / solves | safe-set exits | x real time | check |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for p in scenes:
        print(row(p, a.engine, a.set), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
