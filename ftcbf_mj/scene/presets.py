"""Controller presets: named tables of ``[controller]`` key -> value (data only).

A scene selects one with ``[controller] preset = "<name>"`` (or ``preset`` in one agent's
table, or ``--set controller.preset=<name>``).  An agent's controller parameters are resolved in
this order, each step overriding the one before:

    ControllerParams() defaults  <  the scene's preset  <  the agent's preset
                                 <  keys set in [controller]  <  keys set in the agent's table

so any key set beside a preset wins over it, wherever it is set.  The names are
:data:`ftcbf_mj.options.CONTROLLER_PRESETS`.

* ``default``: this project's controller, every addition on (the ControllerParams defaults).
* ``paper``: QP (11) of Garg & Panagou (2020) as printed, with the two misprints fixed (the sign
  of the dx_i/dt term of Definition 2's (9), and the factor 2 of the last term of (11e); both
  are in the code whatever the preset: control/cooperation.py and control/pair_rows.py), and
  every addition of this project turned off, the discrete-time slack bounds included: the slacks
  delta_2, delta_j are free as printed (``slack_bounds = "free"``; set ``"discrete"`` beside the
  preset to put the project's [0, slack_max] back).  What stays, because the paper gives nothing
  to run instead (:data:`PAPER_KEEPS`): the weights w_u, w_1, w_2, w_n and q (the paper gives
  none), the least-violation fallback when a QP is infeasible (with free slacks only an agent
  exactly on a barrier's boundary can be), the independent row check that decides whether a
  solution is used, and the pair-slot cap ``max_neighbors``.  The world (eps, the velocity
  error bound, the estimate model) is the scene's, not the preset's.

Each preset may carry a one-line warning (:data:`PRESET_WARNINGS`), printed when a scene that
uses it is loaded; its figures are measured by the command docs/reproduction.md names.
"""

from __future__ import annotations

from typing import Any

from ..options import CONTROLLER_PRESETS

PRESETS: dict[str, dict[str, Any]] = {
    "default": {},
    "paper": {
        "weight_smoothing": 0.0,  # (11a): the printed cost has no 1/2 w_s |v - v_prev|^2 term
        "clf_normalization": "paper",  # (11c): delta_1's coefficient is V, not min(V, L |grad V| / 2)
        "estimator": "raw",  # the pair rows read the latest estimate and its eps-disc, no set-membership
        "velocity_filter": 0.0,  # the neighbour velocity estimate is the latest realised velocity, unfiltered
        "neighbor_velocity": "filtered",  # (11e) holds for that one estimate (with no filter: the raw one)
        "inside_reach": "paper",  # row (11e) as printed inside the robust reach too (no cone rows)
        "neighbor_policy": "noncooperative_plain",  # Definition 2's test alone drops neighbours (Remark 1)
        "tracking_margin": 0.0,  # d_s + eps, nothing added between controlled points
        "holonomic_accel_limit": 0.0,  # (11b) is the input box only: no rate rows ...
        "diffdrive_accel_limit": 0.0,  # ... for either robot kind (so no braking slack bound either)
        "speed_limit": 0.0,  # 0 with no rate rows: no speed cap
        "goal_damping": 0.0,  # no damped goal approach in the cost
        "deadlock_bias": 0.0,  # Remark 4 leaves deadlock open: no right-hand bias ...
        "deadlock_anticipation": 0.0,  # ... and none before a stall either
        "deadlock_anticipation_rate_limited": 0.0,
        "yield_margin": 0.0,  # an agent at its goal holds it (no yielding to a neighbour)
        "safe_set_tightening": False,  # (11d) with right-hand side 0, no discrete-time second-order term
        "surprise_margin": False,  # the reach is d_s + eps (+ lookaheads) against every neighbour
        "row_reachability": "none",  # no reachable floor, and the fallback as before (least violation of every row)
        "pair_braking": "symmetric",  # no pair treated apart for its robots' kinds (inert without rate rows anyway)
        "slack_bounds": "free",  # delta_2, delta_j free, as printed (the project bounds them to [0, slack_max])
    },
}
assert tuple(PRESETS) == CONTROLLER_PRESETS, "options.CONTROLLER_PRESETS must name every preset, in order"

# What the paper preset keeps of this project's discrete-time decisions, and why (README, "paper preset").
PAPER_KEEPS = ("weights", "fallback on an infeasible QP", "independent row check", "max_neighbors")

PRESET_WARNINGS: dict[str, str] = {
    "paper": ("preset 'paper' runs QP (11) as printed, which is known to be unsafe in discrete time: on the "
              "paper scene (N_nc = 0..10, seeds 1..5) 14 of 55 ideal-engine runs came under d_s = 0.5 m and 8 had "
              "collisions (lowest 0.023 m), 32 and 27 of 55 on MuJoCo (docs/reproduction.md)"),
}


def preset_values(name: str) -> dict[str, Any]:
    """The key -> value table of preset ``name`` (a copy); ``name`` must be in CONTROLLER_PRESETS."""
    return dict(PRESETS[name])
