"""experiments/stress/: the seeded scene generator and the checks (in the default run), and the
randomised stress suite itself: ``pytest -m stress`` (not in the default run).

The suite runs ``FTCBF_STRESS_SEEDS`` (default 1000) seeded scenes from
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
import math
import os
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from ftcbf_mj.experiments import stress
from ftcbf_mj.scene import SceneWarning, load_scene


def _seeds() -> list[int]:
    spec = os.environ.get("FTCBF_STRESS_SEEDS", "1000")
    return stress.parse_seeds(spec if ":" in spec or "," in spec else f"0:{int(spec)}")


@pytest.mark.stress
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
    # what the controller's own infeasibility answers for (checks module doc): excused pair-steps of two
    # reliable agents, neither under forced motion, stay within 0.1 m of d_s (issue 14's bound)
    assert figs["worst_excused_unforced_margin_m"] >= -0.1, (
        f"excused, unforced pair-steps down to {figs['worst_excused_unforced_margin_m']:.3f} m under d_s")


# --------------------------------------------------------------------------------------
# the generator and the checks (default run)
# --------------------------------------------------------------------------------------


def test_stress_scene_for_seed_is_reproducible_and_valid():
    for seed in (0, 1, 17, 999, 123456):
        a, b = stress.scene_for_seed(seed), stress.scene_for_seed(seed)
        assert a == b
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneWarning)
            sc = load_scene(a)
        assert 2 <= sc.n_agents <= 20
        # eps never above what the starts allow (Theorem 2's precondition holds)
        ds, eps = a["controller"]["safety_distance"], a["controller"]["measurement_error"]
        assert stress.scenes._start_spacing(a) > ds + 2 * eps


def test_stress_run_seed_checks_a_run():
    chk = stress.run_seed(4, engine="ideal")
    assert chk.seed == 4 and chk.n_agents >= 2
    assert isinstance(chk.problems, list)


def test_stress_seed_runs_on_a_variant_of_the_controller():
    base = stress.run_seed(4, engine="ideal")
    paper = stress.run_seed(4, engine="ideal", overrides=["controller.neighbor_velocity=filtered"])
    assert base.seed == paper.seed == 4 and base.n_agents == paper.n_agents
    assert not any(p.startswith("run raised") for p in paper.problems), paper.problems


def test_inherited_violations_are_held_not_excused_forever():
    """A violation that began excused is no failure while the pair comes no closer; it is once
    the points close in by more than HOLD_TOL_M, and a violation that began strict always is."""
    tol = stress.HOLD_TOL_M
    # one pair, 6 steps: under d_s throughout; excused (not strict) at steps 0-1
    under = np.ones((6, 3), dtype=bool)
    strict = np.ones((6, 3), dtype=bool)
    strict[:2, :2] = False  # pairs 0 and 1 start excused; pair 2 is strict from the start
    dq = np.array([[0.50, 0.50, 0.50],
                   [0.48, 0.48, 0.48],
                   [0.48, 0.48 - 0.5 * tol, 0.47],
                   [0.49, 0.48 - 2 * tol, 0.47],
                   [0.50, 0.46, 0.47],
                   [0.52, 0.46, 0.47]])
    inh, deep = stress.checks._inherited(under, strict, dq)
    assert inh[2:, 0].all() and not deep[:, 0].any()  # held, then recovering
    assert inh[2:, 1].all() and deep[3:, 1].all() and not deep[2, 1]  # closes in past the tolerance
    assert not inh[:, 2].any()  # began strict: never inherited
    # a step above d_s ends the episode: a later violation is new (strict) again
    under[3, 0] = False
    inh, _ = stress.checks._inherited(under, strict, dq)
    assert inh[2, 0] and not inh[4:, 0].any()


def test_excused_pair_steps_are_split_by_whether_both_agents_are_reliable():
    """Seed 1995: every excused pair-step has an uncontrolled robot in the pair, closing faster than
    the avoider can leave (classified independently in docs/reliability.md), so none is between two
    reliable agents.  Seed 2170: an uncontrolled robot hits a differential drive and launches it at
    about 8 m/s into another one; that pair's agents are both reliable observers, so its excused
    pair-steps are counted in the split too."""
    unc = stress.run_seed(1995)
    assert unc.excused_pair_steps > 0 and unc.excused_reliable_pair_steps == 0
    assert unc.worst_excused_reliable_margin >= 0.0  # its reliable pairs stayed above d_s
    hit = stress.run_seed(2170)
    assert 0 < hit.excused_reliable_pair_steps <= hit.excused_pair_steps
    assert hit.worst_excused_reliable_margin >= hit.worst_excused_margin
    assert hit.worst_excused_reliable_margin < -0.3
    # ... and the launched drive is under forced motion, so none of them is left to the controller,
    # while the run's other excused steps of two reliable robots (unforced) stayed above d_s
    assert hit.excused_unforced_pair_steps == 0
    assert math.isfinite(hit.worst_excused_unforced_margin) and hit.worst_excused_unforced_margin > 0.0


def test_forced_motion_flags_a_robot_faster_than_its_actuators_for_the_grace_after():
    """A holonomic robot with a 2 m/s box (top speed 2.83 m/s) moves at 2.5 m/s, then is knocked to
    4 m/s for one step: flagged from that step through ``GRACE_S`` after, never before; a drive at
    its own top speed is never flagged."""
    from types import SimpleNamespace
    from ftcbf_mj.robots import default_params, max_point_speed
    dt, S = 0.02, 120
    t = np.arange(S) * dt
    hol, dd = default_params("holonomic"), default_params("diffdrive")
    v = np.full(S - 1, 2.5)
    v[30] = 4.0  # the displacement from step 30 to 31
    q = np.zeros((S, 2, 2))
    q[1:, 0, 0] = np.cumsum(v) * dt
    q[1:, 1, 1] = np.arange(1, S) * dt * max_point_speed(dd, None)
    agents = [SimpleNamespace(robot=hol, controller=SimpleNamespace(input_limit=2.0)),
              SimpleNamespace(robot=dd, controller=SimpleNamespace(input_limit=None))]
    res = SimpleNamespace(scene=SimpleNamespace(agents=agents, control_dt=dt), trajectory={"point": q})
    f = stress.checks._forced_motion(res, t)
    w = int(round(stress.checks.GRACE_S / dt))
    assert not f[:31, 0].any() and f[31:31 + w + 1, 0].all() and not f[31 + w + 1:, 0].any()
    assert not f[:, 1].any()
