"""The typed table reader: every key of a scene (or a fault, or a fleet) is read through one.

A :class:`TableReader` wraps one parsed TOML table.  Each read (:meth:`~TableReader.number`,
:meth:`~TableReader.integer`, :meth:`~TableReader.string`, :meth:`~TableReader.vector`, ...)
checks the value's type and range, rejects NaN and infinities, and raises
:class:`~ftcbf_mj.errors.SceneError` naming the file and the full dotted key:
``<source>: <table>.<key>: <problem>``.

Unknown keys come first: each reader calls :meth:`~TableReader.expect` with every key its
table may hold *before* any read, so a misspelled key (``duraton = 5``) is reported as unknown,
with a "did you mean" from the table's keys (``duraton: unknown key (did you mean
'duration'?)``), and not as the required key it was meant to be (``duration: missing``).
:meth:`~TableReader.finish` then names the first key of the table that no read asked for (a
key that is known but not allowed in this case, e.g. one of another fault kind's keys).

Nothing here knows what a scene is; :mod:`.reader`, :mod:`.fleet` and the fault reading use it.
"""

from __future__ import annotations

import math
from typing import Any

from ..errors import SceneError, did_you_mean, unknown_key
from .model import MAX_COORDINATE


def _bounds_text(gt: float | None, ge: float | None, le: float | None) -> str:
    """" > 0", " >= 0 and <= 1", ...: the bounds of :meth:`TableReader.number`, for its messages."""
    parts = ([f"> {gt:g}"] if gt is not None else []) + ([f">= {ge:g}"] if ge is not None else []) + \
        ([f"<= {le:g}"] if le is not None else [])
    return " " + " and ".join(parts) if parts else ""


class TableReader:
    """One TOML table being validated: typed reads, and unknown keys reported at the end.

    ``path`` is the table's dotted key (``""`` for the top level, ``"agents[3]"``, ...) and
    ``src`` the file (or ``"<string>"``); both go into every error.  Each read marks its key
    as used, with or without a value present; :meth:`finish` then raises on the first key
    of the table that no read asked for.  A read with a ``default`` returns it, unchecked,
    when the key is absent; without one, an absent key is an error.
    """

    def __init__(self, data: Any, path: str, src: str):
        if not isinstance(data, dict):
            raise SceneError(src, path, f"must be a table, got {show_value(data)}")
        self.data, self.path, self.src = data, path, src
        self.used: set[str] = set()
        self.known: tuple[str, ...] = ()  # every key the table may hold (set by expect)

    def expect(self, known: tuple[str, ...] | list[str], *, where: str = "") -> None:
        """Raise on the first key (in file order) that is not in ``known``; call it before any read.

        The error says ``unknown key`` with a "did you mean" from ``known`` (or lists ``known``),
        so a misspelled required key is never reported as missing. ``where`` qualifies the
        message ("for a dead fault")."""
        self.known = tuple(known)
        for k in self.data:
            if k not in self.known:
                raise self.err(k, unknown_key(str(k), self.known, where))

    def _mark(self, name: str) -> None:
        """Record a read of ``name``; a key missing from the table's :meth:`expect` list is a bug here."""
        if self.known and name not in self.known:
            raise AssertionError(f"{self.src}: {self.key(name)} is read but not in the table's expect() list: "
                                 "add it there (a bug in the reader, not in the scene)")
        self.used.add(name)

    def key(self, name: str) -> str:
        """The full dotted key of ``name`` in this table."""
        return f"{self.path}.{name}" if self.path else name

    def err(self, name: str, problem: str) -> SceneError:
        """The error to raise about key ``name`` of this table."""
        return SceneError(self.src, self.key(name), problem)

    def has(self, name: str) -> bool:
        return name in self.data

    def raw(self, name: str, default: Any = None) -> Any:
        """The value as parsed, unchecked (the caller checks it)."""
        self._mark(name)
        return self.data.get(name, default)

    def number(self, name: str, default: float | None = None, *, gt: float | None = None,
               ge: float | None = None, le: float | None = None, what: str = "a number") -> float:
        """A finite int or float (not a bool) as float, optionally bounded: > gt, >= ge, <= le.

        ``what`` names the value in the missing and wrong-type messages."""
        self._mark(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, f"missing ({what} is required)")
            return float(default)
        v = self.data[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(name, f"must be {what}, got {show_value(v)}")
        v = float(v)
        if not math.isfinite(v):
            fix = f"; leave it out for the default ({default:g})" if default is not None else ""
            raise self.err(name, f"must be a finite number{_bounds_text(gt, ge, le)}, got {v}{fix}")
        if gt is not None and not v > gt:
            raise self.err(name, f"must be > {gt:g}, got {v:g}")
        if ge is not None and not v >= ge:
            raise self.err(name, f"must be >= {ge:g}, got {v:g}")
        if le is not None and not v <= le:
            raise self.err(name, f"must be <= {le:g}, got {v:g}")
        return v

    def integer(self, name: str, default: int | None = None, *, ge: int | None = None, le: int | None = None) -> int:
        """An integer (a float with an integral value, e.g. 1e3, is accepted), optionally in [ge, le]."""
        self._mark(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, "missing (an integer is required)")
            return int(default)
        v = self.data[name]
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(name, f"must be an integer, got {show_value(v)}")
        if ge is not None and v < ge:
            raise self.err(name, f"must be >= {ge}, got {v}")
        if le is not None and v > le:
            raise self.err(name, f"must be <= {le}, got {v}")
        return v

    def integer_in(self, name: str, lo: int, hi: int, *, what: str = "an integer",
                   required: bool = True) -> int | None:
        """A TOML integer in lo..hi, strictly: unlike :meth:`integer`, 2.0 and true are refused.

        For indices and counts (an agent index, a number of steps); every failure reads
        ``must be <what> lo..hi``.  An absent key is an error if ``required``, else None."""
        self._mark(name)
        if name not in self.data:
            if required:
                raise self.err(name, f"missing (must be {what} {lo}..{hi})")
            return None
        v = self.data[name]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise self.err(name, f"must be {what} {lo}..{hi}, got {show_value(v)}")
        return v

    def boolean(self, name: str, default: bool) -> bool:
        """``true`` or ``false``."""
        self._mark(name)
        v = self.data.get(name, default)
        if not isinstance(v, bool):
            raise self.err(name, f"must be true or false, got {show_value(v)}")
        return v

    def string(self, name: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        """A string, optionally one of ``choices`` (the error lists them, and suggests the closest)."""
        self._mark(name)
        if name not in self.data:
            if default is None:
                raise self.err(name, "missing (a string is required)")
            return default
        v = self.data[name]
        if not isinstance(v, str):
            raise self.err(name, f"must be a string, got {show_value(v)}")
        if choices is not None and v not in choices:
            raise self.err(name, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}"
                                 f"{did_you_mean(v, choices)}")
        return v

    def choice(self, name: str, choices: tuple[str, ...]) -> str:
        """A required key that selects what the rest of the table means (a fault's ``kind``).

        Every failure, an absent key included, reads ``must be one of a, b, c``: the list is the fix."""
        self._mark(name)
        v = self.data.get(name)
        if not isinstance(v, str) or v not in choices:
            got = show_value(v) if name in self.data else "nothing"
            hint = did_you_mean(v, choices) if isinstance(v, str) else ""
            raise self.err(name, f"must be one of {', '.join(choices)}, got {got}{hint}")
        return v

    def vector(self, name: str, sizes: tuple[int, ...], default: Any = None, *, what: str | None = None,
               bound: float | None = MAX_COORDINATE) -> tuple[float, ...]:
        """A list of ``sizes`` finite numbers (e.g. (2, 3): 2 or 3), each within +-``bound`` (None: any).

        ``what`` (e.g. "2 finite numbers [fx, fy] in N") replaces "<sizes> numbers" and
        "finite numbers" in the messages."""
        self._mark(name)
        shape = what or f"{_sizes(sizes)} numbers"
        if name not in self.data:
            if default is None:
                raise self.err(name, f"missing (must be {shape})")
            return tuple(default)
        v = self.data[name]
        if not isinstance(v, list) or len(v) not in sizes:
            raise self.err(name, f"must be {shape}, got {show_value(v)}")
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise self.err(name, f"must be {shape}, got {show_value(x)}")
            if not math.isfinite(float(x)):
                within = f" within +-{bound:g}" if bound is not None and what is None else ""
                raise self.err(name, f"must be {what or shape.replace('numbers', 'finite numbers')}{within}, got {x}")
            if bound is not None and abs(float(x)) > bound:
                raise self.err(name, f"must be numbers within +-{bound:g}, got {x:g}")
        return tuple(float(x) for x in v)

    def table(self, name: str) -> TableReader | None:
        """The sub-table ``name`` as its own reader, or None when absent."""
        self._mark(name)
        if name not in self.data:
            return None
        return TableReader(self.data[name], self.key(name), self.src)

    def finish(self, allowed_extra: tuple[str, ...] = (), *, where: str = "") -> None:
        """Raise on the first key that was never read: a typo must not pass silently.

        ``allowed_extra`` are keys allowed without a read; called before the reads with every
        allowed key there, it checks the keys up front.  ``where`` qualifies the message
        ("for a dead fault")."""
        for k in self.data:
            if k not in self.used and k not in allowed_extra:
                # after expect(), only a key of the table that this case does not allow gets here
                raise self.err(k, unknown_key(str(k), self.used | set(allowed_extra), where))


def _sizes(sizes: tuple[int, ...]) -> str:
    return " or ".join(str(s) for s in sizes)


def show_value(v: Any) -> str:
    """A value as an error message shows it: strings quoted, tables and long lists summarised."""
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return f"a list of {len(v)}" if len(v) > 4 else repr(v)
    return repr(v)
