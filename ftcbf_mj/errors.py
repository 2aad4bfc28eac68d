"""The package's exceptions: one root, so callers (the CLI, the pytest plugin, user code) catch one type.

* :class:`SceneError`: a scene, sweep file, override or API argument is malformed or impossible.
* :class:`UsageError`: a command-line flag or an optional dependency the user asked for is wrong or
  missing (not a scene problem).
* :class:`SolverError`: a QP solver could not be built or broke its own contract.

Every message is one line that names where, what, and the fix; :func:`did_you_mean` gives the
suggestion for a misspelt name.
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


def did_you_mean(word: str, names: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the known name closest to ``word`` (case-insensitive), or ``""``."""
    names = list(names)
    close = difflib.get_close_matches(word.lower(), [n.lower() for n in names], n=1, cutoff=0.6)
    if not close:
        return ""
    match = next(n for n in names if n.lower() == close[0])
    return f" (did you mean '{match}'?)"
