"""The fleet controllers by name: the paper's distributed QPs and the two baselines.

:func:`make_controller` is the registry, keyed by :data:`ftcbf_mj.options.CONTROLLERS`.
Every controller has ``step(obs) -> ControlOutput``:

* ``distributed``: :class:`~ftcbf_mj.control.controller.FleetController` (one QP per agent);
* ``centralized``: :class:`.centralized.CentralizedController` (one barrier-certificate QP over all agents);
* ``orca``: :class:`.orca.OrcaController` (RVO2 through the optional ``pyrvo``).
"""

from __future__ import annotations

from typing import Callable, Protocol

from ..control import ControlOutput, FleetController, FleetParams
from ..errors import UsageError
from ..options import CONTROLLERS
from ..sensing import Observations
from .centralized import CentralizedController
from .orca import OrcaController


class Controller(Protocol):
    """What the simulation loop needs of a fleet controller."""

    def step(self, obs: Observations) -> ControlOutput: ...


_FACTORIES: dict[str, Callable[[FleetParams, str], Controller]] = {
    "distributed": lambda params, solver: FleetController(params, solver=solver),
    "centralized": lambda params, solver: CentralizedController(params),
    "orca": lambda params, solver: OrcaController(params),
}
assert set(_FACTORIES) == set(CONTROLLERS), "options.CONTROLLERS and the registry must name the same controllers"


def make_controller(name: str, params: FleetParams, solver: str) -> Controller:
    """The fleet controller ``name`` (one of ``options.CONTROLLERS``); ``solver`` is used by "distributed" only."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise UsageError("", f"unknown controller {name!r}: use one of {CONTROLLERS}")
    return factory(params, solver)


__all__ = ["Controller", "make_controller", "CentralizedController", "OrcaController"]
