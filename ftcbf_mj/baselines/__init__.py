"""The fleet controllers by name: the paper's distributed QPs and the two baselines.

:func:`make_controller` is the registry, keyed by :data:`ftcbf_mj.options.CONTROLLERS`.
Every controller has ``step(obs) -> ControlOutput``:

* ``distributed``: :class:`~ftcbf_mj.control.controller.FleetController` (one QP per agent);
* ``centralized``: :class:`.centralized.CentralizedController` (one barrier-certificate QP over all agents);
* ``orca``: :class:`.orca.OrcaController` (RVO2 through the optional ``pyrvo``);
* ``nominal``: :class:`.nominal.NominalController` (straight at the goal within the input
  limits, no avoidance: the physics-only floor the others are timed against).

A controller whose ``senses_neighbours`` attribute is False is given no neighbour estimates
(the loop skips the neighbour search); every other one gets them.
"""

from __future__ import annotations

from typing import Callable, Protocol

from ..control import ControlOutput, FleetController, FleetParams
from ..errors import UsageError
from ..options import CONTROLLERS
from ..sensing import Observations
from .centralized import CentralizedController
from .nominal import NominalController
from .orca import OrcaController, pyrvo_missing

_MISSING: dict[str, Callable[[], str | None]] = {"orca": pyrvo_missing}  # optional dependencies, by controller


class Controller(Protocol):
    """What the simulation loop needs of a fleet controller."""

    def step(self, obs: Observations) -> ControlOutput: ...


_FACTORIES: dict[str, Callable[[FleetParams, str], Controller]] = {
    "distributed": lambda params, solver: FleetController(params, solver=solver),
    "centralized": lambda params, solver: CentralizedController(params),
    "orca": lambda params, solver: OrcaController(params),
    "nominal": lambda params, solver: NominalController(params),
}
assert set(_FACTORIES) == set(CONTROLLERS), "options.CONTROLLERS and the registry must name the same controllers"


def check_available(name: str, flag: str = "controller") -> None:
    """UsageError (on ``flag``) if controller ``name`` is unknown or its optional dependency is missing.

    Cheap (an import attempt): callers run it before they write anything."""
    if name not in _FACTORIES:
        raise UsageError(flag, f"unknown controller {name!r}: use one of {', '.join(CONTROLLERS)}")
    missing = _MISSING.get(name, lambda: None)()
    if missing:
        raise UsageError(flag, missing)


def make_controller(name: str, params: FleetParams, solver: str) -> Controller:
    """The fleet controller ``name`` (one of ``options.CONTROLLERS``); ``solver`` is used by "distributed" only."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise UsageError("controller", f"unknown controller {name!r}: use one of {', '.join(CONTROLLERS)}")
    return factory(params, solver)


def senses_neighbours(controller: Controller) -> bool:
    """Whether the loop must search and estimate neighbours for ``controller`` (default True)."""
    return bool(getattr(controller, "senses_neighbours", True))


__all__ = ["Controller", "check_available", "make_controller", "senses_neighbours", "CentralizedController",
           "NominalController", "OrcaController"]
