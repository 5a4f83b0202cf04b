"""File input and output, the one place auvlog touches paths.

Inputs: :func:`check_input` refuses anything but a regular file *before* opening it (a FIFO
would block the reader forever, a device would be read without end) and records the file
while :func:`tracking_inputs` is active, so that no output can overwrite it.
:func:`read_toml` and :func:`load_json` turn unreadable, invalid or absurdly nested text
into one-line errors.

Outputs: :func:`atomic_path` writes through a temporary file in the target's folder, created
with the mode the umask gives (not ``mkstemp``'s 0600), and renames it onto the target only
if the block succeeds; the temporary file is removed on any error, on SIGINT and (with
:func:`sigterm_raises`) on SIGTERM. The target must not be an input, a symbolic link or
anything but a regular file. Inside :func:`transaction` every output of the block is
committed together at its end, or none is (a vehicle file and a table, a set of sample logs).
"""

from __future__ import annotations

import contextlib
import contextvars
import datetime as _dt
import json
import math
import os
import re
import signal
import stat
import tempfile
import threading
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.errors import AuvlogError, OutputError

MAX_TEXT_BYTES = 16 << 20
"""Largest TOML file read (vehicle, scenario, mapping, tank map): 16 MiB."""


@dataclass(frozen=True)
class _Input:
    given: str
    real: str
    inode: tuple[int, int]


_INPUTS: contextvars.ContextVar[list[_Input] | None] = contextvars.ContextVar("inputs",
                                                                             default=None)
_OPTIONS: contextvars.ContextVar[dict[str, str] | None] = contextvars.ContextVar("options",
                                                                               default=None)
_PENDING: contextvars.ContextVar[list[tuple[Path, Path]] | None] = contextvars.ContextVar(
    "pending", default=None)


# ----------------------------------------------------------------------------- inputs
@contextlib.contextmanager
def tracking_inputs() -> Iterator[None]:
    """Record every input checked in the block; outputs may then not overwrite one (a
    command of the CLI runs inside one of these)."""
    token, names = _INPUTS.set([]), _OPTIONS.set({})
    try:
        yield
    finally:
        _INPUTS.reset(token)
        _OPTIONS.reset(names)


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def declare_input(path: str | Path, st: os.stat_result | None = None) -> None:
    """Record ``path`` as an input of the running command (no-op outside
    :func:`tracking_inputs`); a missing file is recorded by its resolved path only."""
    inputs = _INPUTS.get()
    if inputs is None:
        return
    if st is None:
        try:
            st = os.stat(path)
        except OSError:
            st = None
    inode = (st.st_dev, st.st_ino) if st is not None else (-1, -1)
    inputs.append(_Input(str(path), os.path.realpath(path), inode))


def check_input(path: str | Path, error: type[AuvlogError]) -> Path:
    """``path`` as a :class:`Path` if it is a readable regular file (or a symbolic link to
    one), else ``error`` naming it; records it as an input. Never opens the file."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise error("file not found", path=p) from None
    except OSError as err:
        raise error(f"cannot read: {err.strerror}", path=p) from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"is {_kind(st.st_mode)}, expected a regular file", path=p)
    if not os.access(p, os.R_OK):
        raise error("cannot read: permission denied", path=p)
    declare_input(p, st)
    return p


def read_toml(path: str | Path, error: type[AuvlogError]) -> tuple[dict[str, Any], str]:
    """Parse a TOML file: ``(table, text)``. A missing, unreadable, oversized or invalid file
    raises ``error`` naming the file."""
    p = check_input(path, error)
    if p.stat().st_size > MAX_TEXT_BYTES:
        raise error(f"larger than {MAX_TEXT_BYTES >> 20} MiB: not a TOML input file", path=p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"cannot read: {err}", path=p) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        raise error(f"not valid TOML: {err}", path=p) from None
    except RecursionError:
        raise error("not valid TOML: nested too deeply", path=p) from None


def load_json(text: str | bytes, error: type[AuvlogError], path: str | Path | None,
              field: str | None = None) -> Any:
    """``json.loads`` with one-line errors (invalid, nested too deeply)."""
    try:
        return json.loads(text)
    except (ValueError, UnicodeDecodeError) as err:
        raise error(f"not valid JSON ({err})", path=path, field=field) from None
    except RecursionError:
        raise error("not valid JSON: nested too deeply", path=path, field=field) from None


# ----------------------------------------------------------------------------- TOML out
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f",
            "\r": "\\r"}


def toml_string(text: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped, so the value
    stays on one line; a lone surrogate (not representable in TOML) becomes U+FFFD."""
    out = []
    for ch in text:
        code = ord(ch)
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        elif 0xD800 <= code <= 0xDFFF:
            out.append("\ufffd")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: Any) -> str:
    key = str(key)
    return key if _BARE_KEY.match(key) else toml_string(key)


def _toml_inline(value: Any, where: str) -> str:
    if isinstance(value, bool | np.bool_):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        x = float(value)
        return ("nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")) if not math.isfinite(
            x) else repr(x)
    if isinstance(value, str):
        return toml_string(value)
    if isinstance(value, _dt.datetime | _dt.date | _dt.time):
        return value.isoformat()
    if isinstance(value, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_inline(v, f"{where}[{i}]") for i, v in enumerate(value)) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_inline(v, f'{where}.{k}')}"
                               for k, v in value.items() if v is not None) + "}"
    raise TypeError(f"{where}: cannot write {type(value).__name__} {value!r} to TOML")


def _toml_table(lines: list[str], keys: list[str], table: dict[str, Any]) -> None:
    scalars = [(k, v) for k, v in table.items() if v is not None and not isinstance(v, dict)]
    tables = [(k, v) for k, v in table.items() if isinstance(v, dict)]
    if keys and (scalars or not tables):  # a header also for an empty table
        lines += ["", "[" + ".".join(_toml_key(k) for k in keys) + "]"]
    where = ".".join(keys)
    for k, v in scalars:
        lines.append(f"{_toml_key(k)} = {_toml_inline(v, f'{where}.{k}' if where else k)}")
    for k, v in tables:
        _toml_table(lines, [*keys, str(k)], v)


def toml_dumps(data: dict[str, Any]) -> str:
    """TOML text of a table: nested dicts as tables, lists (also of tables) inline, strings
    escaped, datetimes, nan and inf as TOML writes them; ``None`` values are left out.
    Raises TypeError for a value TOML cannot hold."""
    lines: list[str] = []
    _toml_table(lines, [], data)
    return "\n".join(lines).lstrip("\n") + "\n"


# ----------------------------------------------------------------------------- outputs
def check_output(path: str | Path, option: str | None = None) -> Path:
    """``path`` as a :class:`Path` if a command may write it: not an input of the running
    command, not a symbolic link, a regular file if it exists, in a folder (or where one
    can be made). Raises :class:`OutputError` naming ``path`` and ``option`` (by default
    the option :func:`check_outputs` declared for it)."""
    p = Path(path)
    option = option or _option_of(p)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        st = None
    except OSError as err:
        raise OutputError(f"cannot write: {err.strerror}", path=p, field=option) from None
    if st is not None and stat.S_ISLNK(st.st_mode):
        raise OutputError("is a symbolic link: give the path of the file itself", path=p,
                          field=option)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(f"is {_kind(st.st_mode)}: refusing to replace it by a file", path=p,
                          field=option)
    real = os.path.realpath(p)
    for inp in _INPUTS.get() or ():
        if inp.real == real or (st is not None and inp.inode == (st.st_dev, st.st_ino)):
            raise OutputError(f"is also an input ({inp.given}): refusing to overwrite it",
                              path=p, field=option)
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"cannot write: {parent} is not a folder", path=p, field=option)
    return p


def _option_of(path: Path) -> str | None:
    """The option :func:`check_outputs` declared ``path`` as, if any."""
    return (_OPTIONS.get() or {}).get(os.path.realpath(path))


def check_outputs(outputs: dict[str, str | Path | None],
                  inputs: tuple[str | Path | None, ...] = ()) -> None:
    """Check a command's outputs (option -> path) before any work: each as
    :func:`check_output`, none an input in ``inputs``, no two the same file."""
    for inp in inputs:
        if inp is not None:
            declare_input(inp)
    seen: dict[str, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        check_output(path, option)
        real = os.path.realpath(path)
        if real in seen:
            raise OutputError(f"is also the {seen[real]} output", path=path, field=option)
        seen[real] = option
    names = _OPTIONS.get()
    if names is not None:
        names.update(seen)


def _file_mode() -> int:
    """Mode of a new file under the current umask (0o666 & ~umask)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """SIGINT and SIGTERM arriving in the block are delivered after it (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    old = {s: signal.signal(s, lambda n, _f: pending.append(n)) for s in sigs}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        for n in pending:
            signal.raise_signal(n)


def _commit(files: list[tuple[Path, Path]]) -> None:
    """Rename every ``(tmp, target)``; if one fails, put back what was there before (a
    replaced file is kept as a hard link until the end)."""
    done: list[tuple[Path, Path | None, bool]] = []  # target, its backup, existed
    try:
        with _signals_deferred():
            for tmp, target in files:
                existed, backup = target.exists(), Path(f"{tmp}.old")
                try:
                    os.link(target, backup)
                except OSError:  # no old file, or no hard links on this file system
                    backup = None
                done.append((target, backup, existed))
                try:
                    os.replace(tmp, target)
                except OSError as err:
                    for t, b, had in reversed(done[:-1]):
                        if b is not None:
                            os.replace(b, t)
                        elif not had:
                            t.unlink(missing_ok=True)
                    raise OutputError(f"cannot write: {err.strerror}", path=target,
                                      field=_option_of(target)) from None
    finally:
        for _, backup, _ in done:
            if backup is not None:
                backup.unlink(missing_ok=True)
        for tmp, _ in files:
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def transaction() -> Iterator[None]:
    """Commit every output written in the block together at its end, or none of them
    (an error, SIGINT or SIGTERM in the block leaves the folder as it was)."""
    if _PENDING.get() is not None:  # nested: part of the outer transaction
        yield
        return
    pending: list[tuple[Path, Path]] = []
    token = _PENDING.set(pending)
    try:  # a signal up to the commit's deferred renames removes the temporary files too
        try:
            yield
        finally:
            _PENDING.reset(token)
        _commit(pending)
    except BaseException:
        for tmp, _ in pending:
            tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block
    succeeds (inside :func:`transaction`: when the transaction ends)."""
    target = check_output(path)
    pending = _PENDING.get()
    if pending is not None and any(os.path.realpath(t) == os.path.realpath(target)
                                   for _, t in pending):
        raise OutputError("written twice by one command", path=target)
    tmp_path: Path | None = None
    try:
        # a signal between creating the temp file and the cleanup below would leave it
        with _signals_deferred():
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                       dir=target.parent)
            tmp_path = Path(tmp)
            os.fchmod(fd, _file_mode())
            os.close(fd)
    except BaseException as err:  # an OSError, or the deferred signal as the block ended
        if tmp_path is not None:
            tmp_path.unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise OutputError(f"cannot write: {err.strerror}", path=target,
                              field=_option_of(target)) from None
        raise
    try:  # a signal before the file is handed on (or committed) removes it too
        try:
            yield tmp_path
        except OSError as err:
            detail = err.strerror or str(err).replace(str(tmp_path), str(target))
            raise OutputError(f"cannot write: {detail}", path=target,
                              field=_option_of(target)) from None
        if pending is not None:
            pending.append((tmp_path, target))
        else:
            _commit([(tmp_path, target)])
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write(path: str | Path, writer: Callable[[Path], None]) -> Path:
    """Call ``writer(tmp_path)`` and move the result onto ``path`` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write text atomically."""
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


# ----------------------------------------------------------------------------- signals
class Terminated(BaseException):
    """SIGTERM, raised as an exception so that temporary files are removed on the way out."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """In the block, SIGTERM raises :class:`Terminated` (as SIGINT raises
    KeyboardInterrupt); main thread only."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(_signum: int, _frame: Any) -> None:
        raise Terminated

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
