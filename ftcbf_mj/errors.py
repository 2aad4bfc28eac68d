"""The package's exceptions: one root, so callers (the CLI, the pytest plugin, user code) catch one type.

* :class:`SceneError`: a scene, sweep file, override or API argument is malformed or impossible.
* :class:`UsageError`: a command-line flag or an optional dependency the user asked for is wrong or
  missing (not a scene problem).
* :class:`SolverError`: a QP solver could not be built or broke its own contract.

Every message is one line that names where, what, and the fix; :func:`did_you_mean` and
:func:`unknown_key` word the "misspelled name" case the same way everywhere (scene tables,
sweep files, fault tables, shipped scene names).
"""

from __future__ import annotations

import difflib
from typing import Iterable


class FtcbfError(Exception):
    """Root of every error this package raises on purpose."""


class SceneError(FtcbfError, ValueError):
    """A scene, sweep file, override or API argument is malformed or physically impossible.

    The message is one line: ``<source>: <key>: <what is wrong and what is allowed>``.
    """

    def __init__(self, source: str, key: str, problem: str):
        self.source = source
        self.key = key
        self.problem = problem
        where = f"{source}: " if source else ""
        what = f"{key}: " if key else ""
        super().__init__(f"{where}{what}{problem}")


class UsageError(FtcbfError, ValueError):
    """A command-line flag, API argument or missing optional dependency: ``<flag>: <problem and fix>``."""

    def __init__(self, flag: str, problem: str):
        self.flag = flag
        self.problem = problem
        super().__init__(f"{flag}: {problem}" if flag else problem)


class SolverError(FtcbfError, RuntimeError):
    """A QP solver could not be built, or returned something that breaks its contract."""


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the name of ``known`` closest to ``word``, else ``""``.

    Closeness is :func:`difflib.get_close_matches` (ratio >= 0.6), case-insensitive."""
    names = list(dict.fromkeys(known))
    close = difflib.get_close_matches(word.lower(), [n.lower() for n in names], n=1, cutoff=0.6)
    if not close:
        return ""
    match = next(n for n in names if n.lower() == close[0])
    return f" (did you mean '{match}'?)"


def unknown_key(key: str, known: Iterable[str], where: str = "") -> str:
    """The problem text for a key that is not one of ``known``: ``unknown key (did you mean 'x'?)``.

    Without a close match the known keys are listed instead: ``unknown key (known here: a, b)``.
    ``where`` qualifies it: ``unknown key for a dead fault (...)``."""
    names = sorted(set(known))
    qualifier = f" {where}" if where else ""
    hint = did_you_mean(key, names)
    return f"unknown key{qualifier}{hint}" if hint else f"unknown key{qualifier} (known here: {', '.join(names)})"
