"""The compile notice (ftcbf_mj.warmup): is numba's cache of the QP kernel cold, and what is said."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ftcbf_mj import warmup

REPO = Path(__file__).resolve().parents[1]
PROBE = "import ftcbf_mj.warmup as w; print(w.kernel_cache_cold())"
# every numba dispatcher of the package that a run calls from Python (compiled or loaded in a fresh
# process by short runs with pairs, obstacles, both robot kinds) and that warmup.KERNELS leaves out
UNLISTED = """
import dataclasses, importlib, pkgutil, warnings
warnings.simplefilter("ignore")
import ftcbf_mj
from numba.core.dispatcher import Dispatcher
from ftcbf_mj import warmup
from ftcbf_mj.catalog import resolve_scene
from ftcbf_mj.scene import build_scene, load_scene
from ftcbf_mj.simulation import simulate
mods = [importlib.import_module(m.name) for m in pkgutil.walk_packages(ftcbf_mj.__path__, "ftcbf_mj.")
        if not m.name.endswith("__main__") and not m.name.endswith("pytest_plugin")]
simulate(build_scene(warmup.WARM_UP_SCENE))
for name in ("doorway", "mixed_crossing"):
    simulate(dataclasses.replace(load_scene(resolve_scene(name)), duration=0.5))
listed = {id(k) for k in warmup.KERNELS}
print(sorted(f"{m.__name__}.{k}" for m in mods for k, v in vars(m).items()
             if isinstance(v, Dispatcher) and v.__module__ == m.__name__ and v.signatures and id(v) not in listed))
"""


def probe(env_extra: dict[str, str]) -> str:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""), **env_extra}
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env, timeout=300,
                         check=True)
    return out.stdout.strip()


def test_an_empty_numba_cache_is_cold(tmp_path: Path) -> None:
    assert probe({"NUMBA_CACHE_DIR": str(tmp_path)}) == "True"  # reads the index only: no compile


def test_a_filled_cache_is_warm_in_another_process() -> None:
    warmup.warm_up()  # compiles into (or loads from) this environment's cache
    assert warmup.kernel_cache_cold() is False  # compiled in this process
    assert probe({}) == "False"  # a fresh process: told from numba's index on disk


def test_every_kernel_a_run_calls_is_one_the_notice_checks() -> None:
    """A kernel missing from KERNELS would compile after a warm verdict (no notice), or, if listed but
    never run, keep every later run cold."""
    out = subprocess.run([sys.executable, "-c", UNLISTED], capture_output=True, text=True, timeout=600, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")})
    assert out.stdout.strip() == "[]"


def test_a_kernel_compiled_nowhere_is_cold() -> None:
    class Cache:
        class _cache_file:
            @staticmethod
            def _load_index() -> dict:
                return {}

    class Target:
        @staticmethod
        def codegen() -> None:
            return None

    class Kernel:
        signatures: list = []
        _cache = Cache()
        targetctx = Target()

    assert warmup.kernel_cache_cold([Kernel()]) is True
    assert warmup.kernel_cache_cold([object()]) is None  # not a numba dispatcher: cannot tell


@pytest.mark.parametrize(("state", "seconds", "said"), [
    (True, 31.25, ["compiling the QP kernel once (numba; about {s} s on an idle machine, longer on a busy one; "
                   "cached for later runs) ...",
                   "compiled the QP kernel in 31.2 s; later runs load it from numba's cache"]),
    (False, 40.0, []),  # told warm: nothing, whatever it took
    (None, 0.8, []),  # cannot tell, and it was quick: loaded from the cache
    (None, 30.0, ["compiled the QP kernel in 30.0 s; later runs load it from numba's cache"]),
])
def test_what_is_said(state: bool | None, seconds: float, said: list[str]) -> None:
    lines: list[str] = []
    order: list[str] = []

    def write(line: str) -> None:
        lines.append(line)
        order.append("line")

    def warm() -> float:
        order.append("warm")
        return seconds

    assert warmup.warm_up_kernel(write, warm=warm, cold=lambda: state) == seconds
    assert lines == [s.format(s=warmup.COLD_COMPILE_S) for s in said]
    if state:
        assert order == ["line", "warm", "line"]  # said before the compile starts


def test_which_runs_use_the_kernel() -> None:
    assert warmup.uses_compiled_kernel("distributed", "batched")
    assert not warmup.uses_compiled_kernel("distributed", "osqp")
    assert not warmup.uses_compiled_kernel("centralized", "batched")
    assert not warmup.uses_compiled_kernel("orca", "batched")


@pytest.mark.slow
def test_a_cold_run_says_it_compiles_and_a_second_does_not(tmp_path: Path) -> None:
    """A real cold compile in an empty NUMBA_CACHE_DIR (about a minute), then a warm run."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    cmd = [sys.executable, "-m", "ftcbf_mj.cli", "run", "paper_antipodal", "--engine", "ideal", "--set",
           "duration=0.2", "--no-recording"]
    first = subprocess.run(cmd + ["--out", str(tmp_path / "a")], capture_output=True, text=True, env=env, timeout=900)
    assert first.returncode == 0, first.stderr
    assert "compiling the QP kernel once" in first.stderr and "compiled the QP kernel in" in first.stderr
    second = subprocess.run(cmd + ["--out", str(tmp_path / "b")], capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and "QP kernel" not in second.stderr
