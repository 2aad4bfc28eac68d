"""The stress suite: randomised seeded scenes, run on MuJoCo, and the checks applied to each run.

* :mod:`.scenes`: ``scene_for_seed(seed)`` (the same seed always gives the same scene) and
  ``symmetric_swap(n)``;
* :mod:`.checks`: ``check_result(result)``: no NaN, every fallback, deadlock and stall accounted for,
  no *covered* pair under d_s or in contact (the module states exactly what is covered);
* :mod:`.runner`: ``run_seed``, ``run_many`` (a process pool), ``figures``, ``swap_table``.

``python -m ftcbf_mj.experiments.stress --seeds 0:1000 --jobs 2`` runs a batch and prints the
figures that docs/reliability.md reports (arguments: :func:`ftcbf_mj.cli.stress_main`);
``tests/test_stress.py`` runs the same under ``pytest -m stress``.  ``--set KEY=VALUE`` runs
the same seeds and checks on a variant (e.g. ``--set controller.neighbor_policy=noncooperative_plain``).
"""

from __future__ import annotations

from . import checks, scenes
from .checks import (BREAKING_FAULTS, GRACE_S, HOLD_TOL_M, RunCheck, check_result, recording_event_texts,
                     verify_recording)
from .runner import figures, parse_seeds, run_many, run_seed, swap_outcome, swap_table
from .scenes import scene_for_seed, symmetric_swap

__all__ = ["scenes", "checks", "scene_for_seed", "symmetric_swap", "RunCheck", "check_result", "GRACE_S",
           "HOLD_TOL_M", "BREAKING_FAULTS", "recording_event_texts", "verify_recording", "run_seed", "run_many",
           "figures", "parse_seeds", "swap_outcome", "swap_table"]
