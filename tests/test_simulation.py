"""simulation.py: the loop alone."""

from __future__ import annotations

import pytest

from ftcbf_mj.experiments import bench
from ftcbf_mj.scene import build_scene
from ftcbf_mj.simulation import simulate


def test_unknown_controller_is_an_error():
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.1))
    with pytest.raises(ValueError, match="unknown controller"):
        simulate(scene, engine="ideal", controller="nope")
