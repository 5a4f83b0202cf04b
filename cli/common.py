"""Shared CLI plumbing: library errors become one line on stderr and exit code 2; terminal
output is sanitised; SIGTERM removes temporary files like SIGINT does."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import signal
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import typer

from auvlog.errors import AuvlogError
from auvlog.io import Terminated, sigterm_raises, tracking_inputs

F = TypeVar("F", bound=Callable[..., Any])

_UNSAFE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200b-\u200f\u202a-\u202e\u2066-\u2069"
                     "\ud800-\udfff]")
"""Control characters (terminal escape sequences, carriage returns), bidi overrides and
undecodable bytes of file names: shown escaped, never sent to the terminal."""


def sanitize(text: str, *, one_line: bool = False) -> str:
    """``text`` safe for a terminal: unsafe characters as ``\\x1b`` / ``\\u202e`` escapes
    (``one_line``: newlines and tabs too)."""
    def escape(m: re.Match[str]) -> str:
        code = ord(m.group())
        return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"

    text = _UNSAFE.sub(escape, text)
    return text.replace("\n", "\\n").replace("\t", "\\t") if one_line else text


def echo(text: str = "", *, err: bool = False) -> None:
    """Print one sanitised message (names from logs may hold escape sequences)."""
    typer.echo(sanitize(text), err=err)


def note(text: str) -> None:
    """A progress line on stderr, only when stderr is a terminal (a script capturing stderr
    sees nothing but the error line of a failure)."""
    if sys.stderr.isatty():
        echo(text, err=True)


def echo_json(obj: Any) -> None:
    """Print one JSON object (JSON escapes control characters itself)."""
    typer.echo(json.dumps(obj, indent=2, default=float))


def handle_errors(func: F) -> F:
    """Run a command: :class:`AuvlogError` (and unreadable files) become ``error: ...`` on one
    line and exit code 2; inputs are tracked so no output overwrites one; Python warnings
    are not printed (the library reports through its results); SIGTERM unwinds (temporary
    files are removed) and then terminates the process as the signal would have."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            with tracking_inputs(), sigterm_raises(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return func(*args, **kwargs)
        except AuvlogError as err:
            message = str(err)
        except (FileNotFoundError, IsADirectoryError, PermissionError) as err:
            message = f"{err.filename}: {err.strerror}"
        except Terminated:
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            raise
        typer.echo("error: " + sanitize(message, one_line=True), err=True)
        raise typer.Exit(code=2)

    return wrapper  # type: ignore[return-value]


@contextlib.contextmanager
def naming(path: str | Path) -> Iterator[None]:
    """Errors of the block that name no file name ``path`` (the log a frame came from)."""
    try:
        yield
    except AuvlogError as err:
        raise err.naming(path) from None
