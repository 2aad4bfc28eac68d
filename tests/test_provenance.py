"""ftcbf_mj.provenance: the machine and libraries a run's summary names (summary key ``environment``)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import numpy as np
import pytest

import ftcbf_mj as fm
from ftcbf_mj.provenance import blas_core, environment
from scene_texts import SAFE_SCENE


def test_environment_names_the_cpu_the_blas_kernels_and_the_versions() -> None:
    env = environment()
    assert env["python"] == platform.python_version()
    assert env["numpy"] == np.__version__
    import mujoco

    assert env["mujoco"] == mujoco.__version__
    assert isinstance(env["cpu"], str)


def test_the_blas_core_follows_openblas_coretype() -> None:
    if blas_core() is None:
        pytest.skip("this numpy has no bundled OpenBLAS to ask")
    code = "from ftcbf_mj.provenance import blas_core; print(blas_core())"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "OPENBLAS_CORETYPE": "Sandybridge"},
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "Sandybridge"


def test_a_runs_summary_carries_its_environment(tmp_path) -> None:
    res = fm.run(SAFE_SCENE, out_dir=tmp_path / "run", recording=False, overrides=["duration=0.2"])
    assert res.summary["environment"] == environment()
    import json

    assert json.loads((tmp_path / "run" / "summary.json").read_text())["environment"]["numpy"] == np.__version__
