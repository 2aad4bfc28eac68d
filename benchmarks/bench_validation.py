"""How long scene validation takes on hostile and on very large input (printed, never asserted).

    python benchmarks/bench_validation.py

Two figures the test suite used to assert with wall-clock limits (which flake on a loaded machine):
the slowest hostile scene of tests/test_scene.py's HOSTILE table, run through the CLI until it is
rejected, and the validation of a random fleet of 20 000 agents. Each is the fastest of 3 runs.
"""

from __future__ import annotations

import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from ftcbf_mj.cli import main  # noqa: E402
from ftcbf_mj.scene import load_scene  # noqa: E402
from scene_texts import FLEET  # noqa: E402
from test_scene import HOSTILE  # noqa: E402


def fastest(fn, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main_bench() -> None:
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, text, _ in HOSTILE:
            p = Path(tmp) / "s.toml"
            p.write_bytes(text) if isinstance(text, bytes) else p.write_text(text)
            args = ["run", str(p), "--out", str(Path(tmp) / "out"), "--engine", "ideal", "--quiet", "--no-recording"]
            with open("/dev/null", "w") as devnull:
                old, sys.stderr = sys.stderr, devnull
                try:
                    times.append((fastest(lambda: main(args), repeats=1), label))
                finally:
                    sys.stderr = old
    times.sort(reverse=True)
    print(f"hostile scenes: {len(times)}, slowest rejection {times[0][0]:.2f} s ({times[0][1]}), "
          f"median {times[len(times) // 2][0]:.3f} s")
    text = FLEET('layout = "random"\ncount = 20000\nlo = [-300, -300]\nhi = [300, 300]\nmin_spacing = 1.0')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = fastest(lambda: load_scene(text))
    print(f"random fleet of 20 000 agents: validated in {t:.2f} s (fastest of 3)")


if __name__ == "__main__":
    main_bench()
