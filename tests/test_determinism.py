"""Two runs with the same seed are bitwise identical: in one process, and in a fresh one.

Every per-step array of the trajectory that the loop computes (poses, controlled points,
commands, QP status, safety margins, tracking) is hashed; the child process imports the same
package (its folder first on PYTHONPATH), so the numba kernels come from the same cache."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ftcbf_mj as fm

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_ROOT = Path(fm.__file__).resolve().parents[1]
FIELDS = ("position", "heading", "point", "command", "qp_status", "margin", "min_distance", "tracking_error")


def _digest(scene: str, engine: str, controller: str) -> str:
    res = fm.run(fm.load_scene(ROOT / "scenes" / f"{scene}.toml", {"duration": 1.0}), engine=engine,
                 controller=controller, out_dir=None, recording=False)
    h = hashlib.sha256()
    for f in FIELDS:
        a = np.ascontiguousarray(res.trajectory[f])
        h.update(f.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


CHILD = """
import sys
sys.path.insert(0, {tests!r})
from test_determinism import _digest
print(_digest({scene!r}, {engine!r}, {controller!r}))
"""


@pytest.mark.parametrize("scene,engine,controller", [("mixed_crossing", "mujoco", "distributed"),
                                                     ("pillars", "mujoco", "distributed"),
                                                     ("dense_random", "ideal", "distributed"),
                                                     ("paper_antipodal", "mujoco", "nominal")])
def test_same_seed_same_bits(scene, engine, controller):
    first = _digest(scene, engine, controller)
    assert _digest(scene, engine, controller) == first
    code = CHILD.format(tests=str(ROOT / "tests"), scene=scene, engine=engine, controller=controller)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip().splitlines()[-1] == first


def test_a_different_seed_gives_different_bits():
    """The digest can fail: another seed draws other measurement errors, so other commands."""
    res = [fm.run(fm.load_scene(ROOT / "scenes" / "paper_antipodal.toml", {"duration": 0.5, "seed": s}),
                  engine="ideal", out_dir=None, recording=False) for s in (1, 2)]
    assert not np.array_equal(res[0].trajectory["command"], res[1].trajectory["command"])
