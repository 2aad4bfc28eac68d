"""Write the shipped benchmark scenes (scenes/circle_100.toml, circle_1000.toml, diffdrive_100.toml),
or one tiled circle swap of any size.

    python benchmarks/make_scenes.py                         # the shipped scenes
    python benchmarks/make_scenes.py --n 10000 --out /tmp    # /tmp/circle_10000.toml (not shipped: 1 MB)
    python benchmarks/make_scenes.py --n 1000 --robot diffdrive --out /tmp

The scenes are tiled circle swaps (``ftcbf_mj.experiments.bench.circle_tiles``): circles of 10
robots, radius 4 m, on a 10 m grid; every robot swaps with the antipodal robot of its
own circle.  The density is the same at every N (0.1 robot per m^2, the paper's
circle of 10 repeated), so N = 10, 100, 1000, 10 000 differ only in size: the test of linear
cost.  One circle of N robots instead crushes every robot into its centre at once; see
docs/performance.md for why that is not a fixed-density benchmark (and what it does).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ftcbf_mj.experiments.bench import SHIPPED, scene_toml
from ftcbf_mj.options import ROBOT_KINDS

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=None, help="write one scene of this many robots instead")
    ap.add_argument("--robot", choices=ROBOT_KINDS, default="holonomic")
    ap.add_argument("--out", default=str(ROOT / "scenes"), help="folder to write into (default scenes/)")
    args = ap.parse_args()
    out = Path(args.out)
    if args.n is None:
        todo = dict(SHIPPED)
    else:
        name = f"{'circle' if args.robot == 'holonomic' else 'diffdrive'}_{args.n}"
        todo = {name: dict(n=args.n, robot=args.robot)}
    for name, kw in todo.items():
        path = out / f"{name}.toml"
        path.write_text(scene_toml(name, **kw))
        print(f"wrote {path}")
