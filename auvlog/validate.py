"""Typed, bounded reads of parsed input (TOML tables, JSON metadata, command options).

One :class:`Check` per input file: each method returns the value in the expected type or
raises the file's error class (:class:`~auvlog.errors.VehicleFileError`,
:class:`~auvlog.errors.ScenarioError`, ...) naming the file, the field and what was
expected, in one line. Numbers are finite unless told otherwise; ``bool`` is never a number.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NoReturn

from auvlog.errors import AuvlogError


def shown(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for one-line messages."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class Check:
    """Validation of one input: ``Check(ScenarioError, path).number(v, "dt_s", positive=True)``."""

    def __init__(self, error: type[AuvlogError], path: str | Path | None = None):
        self.error = error
        self.path = None if path is None else str(path)

    def fail(self, message: str, field: str | None = None) -> NoReturn:
        """Raise the input's error naming its file and ``field``."""
        raise self.error(message, path=self.path, field=field)

    def table(self, value: Any, field: str | None) -> dict[str, Any]:
        """A table (dict with string keys)."""
        if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
            self.fail(f"expected a table, got {shown(value)}", field)
        return value

    def keys(self, value: Any, allowed: Iterable[str], field: str | None) -> dict[str, Any]:
        """A table whose keys are all in ``allowed``."""
        table = self.table(value, field)
        allowed = tuple(allowed)
        for key in table:
            if key not in allowed:
                close = difflib.get_close_matches(key, list(allowed), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else " (typo?)"
                self.fail(f"unknown key{hint}; expected one of {', '.join(allowed)}",
                          f"{field}.{key}" if field else key)
        return table

    def number(self, value: Any, field: str, *, positive: bool = False, nonneg: bool = False,
               allow_inf: bool = False, at_least: float | None = None,
               at_most: float | None = None) -> float:
        """A float: finite (``allow_inf``: or +-inf), > 0 or >= 0 if asked, in
        [``at_least``, ``at_most``]."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(f"expected a number, got {shown(value)}", field)
        x = float(value)
        if math.isnan(x) or (math.isinf(x) and not allow_inf):
            self.fail(f"expected a finite number, got {shown(value)}", field)
        if positive and not x > 0:
            self.fail(f"must be > 0, got {shown(value)}", field)
        if nonneg and not x >= 0:
            self.fail(f"must be >= 0, got {shown(value)}", field)
        if at_least is not None and x < at_least:
            self.fail(f"must be >= {at_least:g}, got {shown(value)}", field)
        if at_most is not None and x > at_most:
            self.fail(f"must be <= {at_most:g}, got {shown(value)}", field)
        return x

    def integer(self, value: Any, field: str, *, lo: int | None = None,
                hi: int | None = None) -> int:
        """An int in ``[lo, hi]``."""
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"expected an integer, got {shown(value)}", field)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            self.fail(f"expected an integer in [{lo}, {hi}], got {shown(value)}", field)
        return value

    def boolean(self, value: Any, field: str) -> bool:
        """``true`` or ``false`` (never a string such as ``"false"``)."""
        if not isinstance(value, bool):
            self.fail(f"expected true or false, got {shown(value)}", field)
        return value

    def string(self, value: Any, field: str, *, choices: tuple[str, ...] | None = None,
               nonempty: bool = False) -> str:
        """A string, one of ``choices`` if given."""
        if not isinstance(value, str):
            self.fail(f"expected a string, got {shown(value)}", field)
        if nonempty and not value:
            self.fail("expected a non-empty string", field)
        if choices is not None and value not in choices:
            self.fail(f"expected one of {', '.join(map(repr, choices))}, got {shown(value)}",
                      field)
        return value

    def optional_string(self, value: Any, field: str) -> str | None:
        """A string or ``None``."""
        return None if value is None else self.string(value, field)

    def numbers(self, value: Any, field: str, n: int | None = None, **bounds: Any) -> tuple[
            float, ...]:
        """A list of ``n`` numbers (any length if ``n`` is None), each as :meth:`number`."""
        if not isinstance(value, list | tuple) or (n is not None and len(value) != n):
            what = f"a list of {n} numbers" if n is not None else "a list of numbers"
            self.fail(f"expected {what}, got {shown(value)}", field)
        return tuple(self.number(x, f"{field}[{i}]", **bounds) for i, x in enumerate(value))
