"""Shared CLI plumbing: library errors become one line on stderr and exit code 2."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from auvlog.errors import AuvlogError

F = TypeVar("F", bound=Callable[..., Any])


def handle_errors(func: F) -> F:
    """Turn :class:`AuvlogError` (and unreadable files) into ``error: ...`` and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except AuvlogError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(code=2) from None
        except (FileNotFoundError, IsADirectoryError, PermissionError) as err:
            typer.echo(f"error: {err.filename}: {err.strerror}", err=True)
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


def echo_json(obj: Any) -> None:
    """Print one JSON object."""
    typer.echo(json.dumps(obj, indent=2, default=float))
