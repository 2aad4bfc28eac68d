"""The randomised stress suite: ``pytest -m stress`` (not in the default run).

Runs ``FTCBF_STRESS_SEEDS`` (default 1000) seeded scenes from
:func:`ftcbf_mj.experiments.stress.scene_for_seed` on MuJoCo in a process pool (one worker per
core), every 20th one recorded and its recording verified, and applies
:func:`ftcbf_mj.experiments.stress.check_result` to each: no NaN, no covered pair under d_s and no
contact of a covered pair (the module doc states exactly which pairs the theory
covers), every fallback and deadlock counted in the summary and the event log, every
fault in the summary and, when recorded, in the recording's event log.  The figures go
to ``FTCBF_STRESS_OUT`` (default: stress-figures.json in pytest's tmp dir) and are printed.
A failing seed becomes a regular test in tests/regressions/.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest

from ftcbf_mj.experiments import stress

pytestmark = pytest.mark.stress


def _seeds() -> list[int]:
    spec = os.environ.get("FTCBF_STRESS_SEEDS", "1000")
    return stress.parse_seeds(spec if ":" in spec or "," in spec else f"0:{int(spec)}")


def test_randomised_scenes_on_mujoco(tmp_path):
    seeds = _seeds()
    t0 = time.perf_counter()
    checks = stress.run_many(seeds, jobs=int(os.environ.get("FTCBF_STRESS_JOBS", "0")) or None, record_every=20,
                             recording_dir=tmp_path / "recordings")
    figs = stress.figures(checks, time.perf_counter() - t0)
    out = Path(os.environ.get("FTCBF_STRESS_OUT", tmp_path / "stress-figures.json"))
    out.write_text(json.dumps({"figures": figs, "runs": [c.__dict__ for c in checks]}, indent=1, default=str))
    print(json.dumps(figs, indent=2))
    assert len(checks) == len(seeds) >= 1
    failed = {c.seed: c.problems for c in checks if c.problems}
    assert not failed, f"{len(failed)} failing seeds (add them to tests/regressions/): {dict(list(failed.items())[:10])}"
    assert figs["recordings_checked"] >= len(seeds) // 20 and figs["recordings_verified"] == figs["recordings_checked"]
