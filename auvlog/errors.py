"""Errors raised by auvlog.

Every error is a one-line message that names the file, the field and what was expected.
The CLI catches :class:`AuvlogError`, prints the message and exits with code 2.
"""

from __future__ import annotations

from pathlib import Path


def first_line(err: BaseException) -> str:
    """The first line of a library's error message (or the error's type when it has none),
    to quote inside a one-line :class:`AuvlogError`."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


class AuvlogError(Exception):
    """Base class of every error auvlog raises on bad input."""

    def __init__(self, message: str, *, path: str | Path | None = None, field: str | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.field = field
        parts = [p for p in (self.path, field) if p]
        # one line, whatever a file name or a key holds (a TOML key may be "\n")
        text = ": ".join([*parts, message])
        super().__init__(text.replace("\r", "\\r").replace("\n", "\\n"))

    def naming(self, path: str | Path) -> AuvlogError:
        """This error naming ``path`` if it names no file yet (a library function given a
        frame does not know where the frame came from; its caller does)."""
        if self.path is not None:
            return self
        return type(self)(self.message, path=path, field=self.field)


class VehicleFileError(AuvlogError, ValueError):
    """A vehicle file is missing a key, has a wrong type or a non-physical value."""


class ScenarioError(AuvlogError, ValueError):
    """A scenario file is malformed."""


class LogFormatError(AuvlogError, ValueError):
    """A log file cannot be read: truncated, corrupt, wrong delimiter or encoding, empty."""


class MappingError(AuvlogError, ValueError):
    """A channel mapping names a missing column, an unknown unit or a unit of the wrong dimension."""


class QualityError(AuvlogError, ValueError):
    """A data-quality problem found while ``strict`` is set."""


class MissingChannelError(AuvlogError, KeyError):
    """A log lacks channels that a computation needs."""

    def __str__(self) -> str:  # KeyError would quote the message
        return Exception.__str__(self)


class FitError(AuvlogError, ValueError):
    """Identification failed or the data cannot support it."""


class TableError(LogFormatError):
    """A Parquet table's columns or its ``auvlog`` metadata have the wrong type or value."""


class OptionError(AuvlogError, ValueError):
    """A command option or function argument is out of range (``--max-gap 0``, ``--seed -1``)."""


class OutputError(AuvlogError):
    """An output cannot be written: it is an input, not a regular file, or not writable."""
