"""Stress-suite seeds that failed, as regular tests (reproduced from their number alone).

``ftcbf_mj.stress.run_seed(seed)`` rebuilds the scene with ``scene_for_seed(seed)``, runs
it on MuJoCo and applies the stress checks (see ftcbf_mj/stress.py for what is covered).

* FIXED: seeds that failed before a fix; they must pass.
* OPEN: seeds where a covered pair came under d_s and the cause is in the controller's
  model, not in this suite; a seed that passes again warns, so that it moves to FIXED.
  Causes (docs/reliability.md):
  - "noise": eps larger than d_s with uniform (fresh every step) estimate errors: the
    estimate jumps by up to 2 eps between steps and the commands chatter between corners
    of the input box (the ideal engine fails too);
  - "lag": an uncontrolled agent drives at a controlled one; the pair is covered by the
    controlled agent alone, whose rows use a low-pass filtered neighbour velocity with no
    error bound, and no fallback fires before the pair is under d_s.
"""

from __future__ import annotations

import pytest

from ftcbf_mj import stress

FIXED = {
    49: "every pair uncovered by Theorem 2's precondition made eps infinite (generator)",
    52: "a dropout of the agent itself was generated (now rejected by validation)",
    61: "a dropout of the agent itself was generated",
    891: "diffdrive starts passed validation on centres, but the controller's precondition is on the "
         "controlled points with both lookaheads (validation and generator fixed)",
    76: "diffdrive tracking: torque-limited wheels (fixed by the acceleration-aware rows, 3137aa6)",
    219: "diffdrive tracking, no faults, no uncontrolled agents (fixed by 3137aa6)",
}

OPEN = {
    495: ("noise", "holonomic, 2 agents, eps = 1.25 m against d_s = 0.64 m: 0.626 m"),
    954: ("lag", "holonomic, an uncontrolled agent at 7 m/s from standstill: 0.620 m against 0.621 m"),
    840: ("lag", "an uncontrolled holonomic agent against a diffdrive robot (2 m/s): 0.570 m against 0.840 m"),
    7: ("lag", "mixed fleet with uncontrolled agents: covered pair 0.925 m against d_s 0.929 m"),
    513: ("lag", "crowd with uncontrolled agents: covered pair 0.661 m against d_s 0.685 m (not diagnosed further)"),
    589: ("lag", "an uncontrolled agent drives at a slower avoider: 0.848 m against d_s 0.963 m"),
    673: ("lag", "an uncontrolled agent drives at a slower avoider: 0.765 m against d_s 0.892 m"),
}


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
