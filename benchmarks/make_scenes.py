"""Write the shipped benchmark scenes (scenes/circle_100.toml, circle_1000.toml, diffdrive_100.toml).

    python benchmarks/make_scenes.py

The scenes are tiled circle swaps (``ftcbf_mj.experiments.bench.circle_tiles``): circles of 10
robots, radius 4 m, on a 10 m grid; every robot swaps with the antipodal robot of its
own circle.  The density is the same at every N (0.1 robot per m^2, the paper's
circle of 10 repeated), so N = 10, 100, 1000 differ only in size: the test of linear
cost.  One circle of N robots instead crushes every robot into its centre at once; see
docs/performance.md for why that is not a fixed-density benchmark (and what it does).
"""

from __future__ import annotations

from pathlib import Path

from ftcbf_mj.experiments.bench import SHIPPED, scene_toml

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    for name, kw in SHIPPED.items():
        path = ROOT / "scenes" / f"{name}.toml"
        path.write_text(scene_toml(name, **kw))
        print(f"wrote {path.relative_to(ROOT)}")
