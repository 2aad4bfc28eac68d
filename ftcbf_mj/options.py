"""The only copy of every option name list: scene keys, CLI choices and registries all read these.

Nothing here imports the package, so any module (scene reading, the controller, the CLI) may
import it without creating a cycle.
"""

from __future__ import annotations

ENGINES = ("mujoco", "ideal")  # physics: MuJoCo, or integrated kinematics (engines/)
SOLVERS = ("osqp", "batched")  # per-agent OSQP (the reference) or the compiled exact active set
CONTROLLERS = ("distributed", "centralized", "orca", "nominal")  # the paper's QPs, two baselines, the floor
CONTROLLER_PRESETS = ("default", "paper")  # [controller] preset: tables in scene/presets.py
NEIGHBOR_POLICIES = ("noncooperative", "noncooperative_plain", "all")
ESTIMATE_MODELS = ("uniform", "worst_case", "correlated", "dropout")  # sensing.py; codes are the indices
ROW_REACHABILITY = ("floor", "none")  # control/reachability.py: bounded reachable floor + pair-first fallback, or neither
ESTIMATORS = ("set_membership", "raw")  # control/estimation.py: agent-side estimation, the first is the default
NEIGHBOR_VELOCITY_MODES = ("worst", "filtered")
SLACK_BOUNDS = ("discrete", "nonnegative", "free")  # delta_2, delta_j in [0, slack_max], [0, inf) or R
INSIDE_REACH_MODES = ("robust", "paper")
PAIR_BRAKING_MODES = ("asymmetric", "symmetric")  # control/reach.py: the stronger braker of a pair leaves the weaker room, or not
STALL_DETECTORS = ("progress", "speed")  # stalled: too little progress over a window, or too slow (the old rule)
CLF_NORMALIZATIONS = ("capped", "paper")  # slack coefficient of row (11c): min(V, L |grad V| / 2), or V
LAYOUTS = ("antipodal", "random")
ROBOT_KINDS = ("holonomic", "diffdrive")
FLEET_ROBOT_KINDS = ROBOT_KINDS + ("mixed",)  # [fleet] robot: one kind for all, or alternating
SWEEP_BACKENDS = ("process", "ray")
FAULT_KINDS = ("dropout", "worst_case", "delay", "saturate", "dead", "push")  # [[faults]] kind (faults.py)
ROUTES = ("straight", "auto")  # [[agents]] route: the given waypoints only, or a planned route round the obstacles
