"""The machine and libraries a run was computed on (summary key ``environment``).

Runs repeat bit for bit on one machine, not across machines: numpy's OpenBLAS picks its kernels by
CPU at load time, and a different kernel rounds a crowd's trajectories differently
(docs/reliability.md, "Liveness").  :func:`environment` records what decides that, so two results
can be told apart: the CPU's model name, the OpenBLAS kernel set (``OPENBLAS_CORETYPE`` overrides
it), and the versions of Python, numpy, numba, MuJoCo and OSQP.
"""

from __future__ import annotations

import ctypes
import glob
import os
import platform
from functools import lru_cache
from importlib import metadata

PACKAGES = ("numpy", "numba", "mujoco", "osqp", "rerun-sdk")


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else :func:`platform.processor`), or ""."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            pairs = [[part.strip() for part in line.split(":", 1)] for line in f if ":" in line]
    except OSError:
        return platform.processor()
    name = {k: v for k, v in pairs if k in ("model name", "cpu family", "model")}
    if "model name" not in name:
        return platform.processor()
    extra = f" (family {name['cpu family']} model {name['model']})" if "cpu family" in name and "model" in name else ""
    return name["model name"] + extra


def blas_core() -> str | None:
    """The kernel set numpy's bundled OpenBLAS chose for this CPU (e.g. "Haswell"), or None."""
    import numpy

    here = os.path.dirname(numpy.__file__)
    for path in sorted(glob.glob(os.path.join(here, os.pardir, "numpy.libs", "*openblas*"))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename64_",
                       "openblas_get_corename"):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return None


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


@lru_cache(maxsize=1)
def environment() -> dict:
    """{"cpu", "blas_core", "python", <package>: version}: the same dict for the whole process."""
    env = {"cpu": cpu_model(), "blas_core": blas_core(), "python": platform.python_version()}
    env.update({p: _version(p) for p in PACKAGES})
    return env
