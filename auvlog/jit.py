"""Where numba caches the compiled kernels, and a hook for the first compilation.

numba writes its cache next to the sources (``__pycache__``) or, failing that, under the
user's cache folder; with neither writable (a read-only install run by a user whose HOME is
read-only: a container, a CI runner) every ``@njit(cache=True)`` fails when its module is
imported. :func:`configure_cache`, run when ``auvlog`` is imported, then points
``NUMBA_CACHE_DIR`` at ``$XDG_CACHE_HOME/auvlog/numba`` (``~/.cache/auvlog/numba``) or, if
that cannot be written either, at a folder in the temporary directory.

The first run compiles the kernels (about a minute of CPU, once); :func:`on_first_compile`
lets the CLI say so, :func:`auvlog.precompile.compile_kernels` does it ahead of time (``make
install``). Library code never prints.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """True if ``folder`` can be written, or created in a writable parent."""
    while not folder.exists():
        folder = folder.parent
    return os.access(folder, os.W_OK)


def _usable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def cache_roots() -> list[Path]:
    """auvlog's cache folders, in order of preference: ``$XDG_CACHE_HOME/auvlog``
    (``~/.cache/auvlog``), then ``$TMPDIR/auvlog-<uid>``."""
    out = []
    base = os.environ.get("XDG_CACHE_HOME")
    with contextlib.suppress(RuntimeError):  # no HOME and no passwd entry
        out.append(Path(base or Path.home() / ".cache") / "auvlog")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    out.append(Path(tempfile.gettempdir()) / f"auvlog-{uid}")
    return out


def cache_candidates() -> list[Path]:
    """Folders tried, in order, when the sources' ``__pycache__`` cannot be written."""
    return [root / "numba" for root in cache_roots()]


def cache_folder(name: str) -> Path | None:
    """A writable folder ``name`` under the first usable of :func:`cache_roots`, for caches
    other than numba's (pint's parsed unit definitions); None if none is usable."""
    for root in cache_roots():
        if _usable(root / name):
            return root / name
    return None


def configure_cache(package: Path = PACKAGE) -> Path | None:
    """Set ``NUMBA_CACHE_DIR`` to a writable folder if it is unset and the ``__pycache__``
    folders of ``package`` cannot be written; returns the folder chosen, else None."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    sources = [d for d in (package, *package.iterdir()) if (d / "__init__.py").exists()]
    if all(_writable(d / "__pycache__") for d in sources):
        return None
    for folder in cache_candidates():
        if _usable(folder):
            os.environ["NUMBA_CACHE_DIR"] = str(folder)
            if "numba" in sys.modules:  # imported before auvlog: its config is already read
                sys.modules["numba"].config.CACHE_DIR = str(folder)
            return folder
    return None


@contextlib.contextmanager
def on_first_compile(notify: Callable[[], None]) -> Iterator[None]:
    """Within the block, call ``notify()`` once when numba starts compiling a kernel (that
    is, when it is not in the cache yet)."""
    from numba.core import event

    class FirstCompile(event.Listener):
        done = False

        def on_start(self, ev: event.Event) -> None:
            if not self.done:
                self.done = True
                notify()

        def on_end(self, ev: event.Event) -> None:
            pass

    with event.install_listener("numba:compile", FirstCompile()):
        yield
