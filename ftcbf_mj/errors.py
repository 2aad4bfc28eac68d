"""One root exception, so callers (the CLI, the pytest plugin, user code) catch one type."""

from __future__ import annotations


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
