"""Provenance of derived files: which inputs (by SHA-256), which tool, when, which version."""

from __future__ import annotations

import datetime as _dt
import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from auvlog import __version__


def sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    with Path(path).open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def provenance(tool: str, sources: Sequence[str | Path], **fields: Any) -> dict[str, Any]:
    """A provenance record: tool, auvlog version, UTC date, sources and their SHA-256."""
    return {
        "tool": tool,
        "auvlog_version": __version__,
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "sources": [str(p) for p in sources],
        "source_sha256": [sha256(p) for p in sources],
        **fields,
    }
