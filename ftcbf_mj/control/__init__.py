"""The distributed robust CBF controller (Garg & Panagou 2020): pure numpy, no scene, no MuJoCo.

* :class:`FleetParams` (:mod:`.params`): every agent's parameters as arrays, built from a scene
  by :func:`ftcbf_mj.inputs.fleet_params`.
* :class:`FleetController` (:mod:`.controller`): ``step(obs) -> ControlOutput``.
* the maths: :mod:`.sets` (goal, safe sets, pair barrier), :mod:`.reach` (robust reach,
  braking), :mod:`.cooperation` (Definition 2), :mod:`.rows` and :mod:`.pair_rows` (the QP's
  rows), :mod:`.deadlock` (Remark 4), :mod:`.barriers` (user barriers and goal sets),
  :mod:`.solvers` (QP solvers).
"""

from __future__ import annotations

from .controller import FleetController
from .diagnostics import ControlOutput
from .params import FleetParams

__all__ = ["ControlOutput", "FleetController", "FleetParams"]
