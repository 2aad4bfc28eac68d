"""baselines/: the controller registry (make_controller) and the benchmark baselines,
centralized and orca, run through the same loop and the same API as the distributed controller.
baselines.check_available: a controller's optional dependency, told before anything runs or is written.
"""


from __future__ import annotations

import sys

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.baselines import check_available
from ftcbf_mj.errors import UsageError
from ftcbf_mj.experiments import bench
from ftcbf_mj.scene import build_scene
from ftcbf_mj.simulation import simulate
from scene_texts import SAFE_SCENE


@pytest.mark.parametrize("controller", ["centralized", "orca"])
def test_baselines_run_in_the_same_loop(controller):
    if controller == "orca":
        pytest.importorskip("pyrvo")
    scene = build_scene(bench.scene_dict("t", n=10, duration=0.3))
    data = simulate(scene, engine="ideal", controller=controller)
    assert data.steps_done == 30
    assert np.all(np.isfinite(data.command))
    assert np.all(np.abs(data.command) <= 10.0 + 1e-6)  # inside the input box


def test_centralized_keeps_its_pair_rows():
    scene = build_scene(bench.scene_dict("t", n=10, duration=1.5))
    data = simulate(scene, engine="ideal", controller="centralized")
    assert np.nanmin(data.min_distance) >= 0.5


def test_centralized_baseline_runs_through_the_same_api():
    res = fm.run(SAFE_SCENE, recording=False, controller="centralized")
    assert res.summary["controller"] == "centralized"
    fm.assert_safe(res)
    fm.assert_arrives(res)


def test_orca_without_pyrvo_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(UsageError) as info:
        check_available("orca", "--controller")
    assert str(info.value) == "--controller: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"


def test_controllers_without_optional_dependencies_are_available(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    check_available("distributed")
    check_available("centralized")


def test_an_unknown_controller() -> None:
    with pytest.raises(UsageError, match=r"^controller: unknown controller 'orcha': use one of distributed, "):
        check_available("orcha")
