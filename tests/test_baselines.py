"""baselines.check_available: a controller's optional dependency, told before anything runs or is written."""

from __future__ import annotations

import sys

import pytest

from ftcbf_mj.baselines import check_available
from ftcbf_mj.errors import UsageError


def test_orca_without_pyrvo_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    with pytest.raises(UsageError) as info:
        check_available("orca", "--controller")
    assert str(info.value) == "--controller: orca needs pyrvo, which is not installed: pip install 'ftcbf-mj[bench]'"


def test_controllers_without_optional_dependencies_are_available(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pyrvo", None)
    check_available("distributed")
    check_available("centralized")


def test_an_unknown_controller() -> None:
    with pytest.raises(UsageError, match=r"^controller: unknown controller 'orcha': use one of distributed, "):
        check_available("orcha")
