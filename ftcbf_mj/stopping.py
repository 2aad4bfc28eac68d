"""The one stop request of a long command (``run``, ``sweep``, ``reproduce``): Ctrl-C or SIGTERM.

A :class:`StopFlag` is a ``should_stop()`` callable: the simulation loop polls it once per
control step, the sweep runner a few times a second.  The first SIGINT/SIGTERM sets it
(the run ends at its next step and flushes its outputs); a second one raises
``KeyboardInterrupt`` at once.
"""

from __future__ import annotations

import signal
from typing import Any


class StopFlag:
    """Set by SIGINT/SIGTERM once :meth:`install` ed; ``flag()`` is True once a stop was asked for."""

    def __init__(self) -> None:
        self.stop = False
        self.signal_name = ""  # "SIGINT" or "SIGTERM" once set by a signal
        self._old: dict[int, Any] = {}

    def __call__(self) -> bool:
        return self.stop

    def install(self) -> None:
        """Handle SIGINT and SIGTERM (the previous handlers are kept for :meth:`uninstall`)."""

        def handler(signum, frame):
            if self.stop:  # a second Ctrl-C: give up at once
                raise KeyboardInterrupt
            self.stop = True
            self.signal_name = signal.Signals(signum).name

        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, handler)

    def uninstall(self) -> None:
        """Put back the handlers that were there before :meth:`install`."""
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()
