"""Stress-suite seeds that failed, as regular tests (reproduced from their number alone).

``ftcbf_mj.experiments.stress.run_seed(seed)`` rebuilds the scene with ``scene_for_seed(seed)``, runs
it on MuJoCo and applies the stress checks (see ftcbf_mj/experiments/stress/checks.py for what is covered).

* FIXED: seeds that failed before a fix; they must pass.
* OPEN: seeds where a covered pair came under d_s and the cause is in the controller's
  model, not in this suite; a seed that passes again warns, so that it moves to FIXED.
  (None is open now; the test stays for the next one.)
"""

from __future__ import annotations

import pytest

from ftcbf_mj.experiments import stress

FIXED = {
    49: "every pair uncovered by Theorem 2's precondition made eps infinite (generator)",
    52: "a dropout of the agent itself was generated (now rejected by validation)",
    61: "a dropout of the agent itself was generated",
    891: "diffdrive starts passed validation on centres, but the controller's precondition is on the "
         "controlled points with both lookaheads (validation and generator fixed)",
    76: "diffdrive tracking: torque-limited wheels (fixed by the acceleration-aware rows, 3137aa6)",
    219: "diffdrive tracking, no faults, no uncontrolled agents (fixed by 3137aa6)",
    # Fixed by the inside-the-reach cone rows and the latest-velocity pair rows (controller.py):
    495: "noise: eps = 1.25 m against d_s = 0.64 m, the plain row let the fresh estimate error "
         "ratchet the pair in (0.626 m)",
    954: "lag: an uncontrolled agent at 7 m/s from standstill, the filtered velocity lagged (0.620 m)",
    513: "lag: an agent under a dropout sped at its avoider in a crowd (0.661 m against 0.685 m)",
    7: "noise: a chattering avoider inside its reach ratcheted toward a slow uncontrolled robot (0.925 m)",
    589: "noise: an avoider inside its reach ratcheted toward a parked uncontrolled agent (0.848 m)",
    840: "an avoider stayed inside the reach of a parked uncontrolled agent after its fallbacks ended "
         "(0.570 m); now it recovers",
    673: "an avoider chased by an uncontrolled agent as fast as itself stays inside d_s after its fallbacks; "
         "it now holds the distance (inherited violation, stress.py) and recovers when the chaser turns",
    # Found in seeds 1000..4999 while the cone rows acted only against agents that do not avoid:
    1567: "a blind agent (dropout of all) and a diffdrive robot, eps = 0.75 m against d_s = 0.49 m, "
          "worst-case estimates: the printed row drove the robot into the blind agent after fallbacks",
    4819: "an avoider ratcheted into a robot whose command was saturated by a fault (0.654 m against "
          "0.664 m): its partner's row is the only one acting, so mutual pairs get the cone rows too",
    # Failed with the displacement estimate on (session 14) while the floor's lift spent the set's unused
    # margin eps - rho: with sets of 0.035 eps the lifted rows counted on the full reach and on the
    # neighbour braking its share of a_p, and a pushed neighbour does not (docs/estimation.md)
    1490: "a pushed diffdrive closed on its reliable observer after the push (-0.012 m): the lift kept no slack",
    1181: "mixed fleet, three uncontrolled robots (failed with displacement and the automatic accel limit)",
    3099: "mixed fleet, delay and saturate faults (failed with displacement and the automatic accel limit)",
}

OPEN: dict[int, tuple[str, str]] = {}


@pytest.mark.parametrize("seed", sorted(FIXED), ids=lambda s: f"seed{s}")
def test_fixed_seed_passes(seed):
    chk = stress.run_seed(seed)
    assert not chk.problems, (FIXED[seed], chk.problems)


@pytest.mark.parametrize("seed", sorted(OPEN), ids=lambda s: f"seed{s}-{OPEN[s][0]}")
def test_open_seed(seed):
    cause, what = OPEN[seed]
    chk = stress.run_seed(seed)
    if chk.problems:
        pytest.xfail(f"open ({cause}): {what}; {chk.problems[0]}")  # reproduced: still open
    # It passes now: report it rather than fail, since a chaotic closed loop may tip either way on
    # another CPU's floating point; a seed that keeps passing belongs in FIXED.
    import warnings

    warnings.warn(f"stress seed {seed} passes now ({cause} fixed?): move it to FIXED", stacklevel=1)
